"""The viewer's web server: the page, meshcat's client bundle and a websocket, on loopback only.

It listens on ``127.0.0.1`` (never on all interfaces, unlike meshcat's stock server), refuses
requests whose ``Host`` is not this loopback address (DNS rebinding) and websockets from other
origins, and runs Tornado's event loop in its own thread. Scene commands submitted from any
thread are broadcast to every open websocket and remembered, so a browser that connects later
gets the whole scene first. ``POST /cloud`` (the page's point cloud button, from its own origin
only) asks the viewer for a new point cloud.
"""

from __future__ import annotations

import asyncio
import importlib.util
import json
import logging
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tornado.httpserver
import tornado.ioloop
import tornado.netutil
import tornado.web
import tornado.websocket

from objectgrabber.viewer.errors import ViewerAssetError, ViewerBindError, ViewerError
from objectgrabber.viewer.scene import CommandKind

log = logging.getLogger(__name__)

#: The only address the viewer listens on.
HOST = "127.0.0.1"
#: Longest wait for the server thread to start or stop [s].
THREAD_TIMEOUT = 5.0


def meshcat_client_dir() -> Path:
    """The folder of meshcat's bundled browser client (``main.min.js``), found without importing
    meshcat's Python package (which loads IPython and ZeroMQ)."""
    spec = importlib.util.find_spec("meshcat")
    if spec is None or not spec.submodule_search_locations:
        raise ViewerAssetError("the meshcat package is not installed (it brings the web client)")
    folder = Path(next(iter(spec.submodule_search_locations))) / "viewer" / "dist"
    if not (folder / "main.min.js").is_file():
        raise ViewerAssetError(f"meshcat's browser client is missing: no {folder / 'main.min.js'}")
    return folder


@dataclass
class _Node:
    object: bytes | None = None
    transform: bytes | None = None
    properties: dict[str, bytes] | None = None


class SceneMemory:
    """The latest command of each kind per path, replayed to browsers that connect later."""

    def __init__(self) -> None:
        self._nodes: dict[str, _Node] = {}

    def record(self, kind: CommandKind, path: str, data: bytes, prop: str = "") -> None:
        """Remember a command (``delete`` forgets ``path`` and everything under it)."""
        if kind == "delete":
            prefix = path.rstrip("/") + "/"
            for key in [k for k in self._nodes if k == path or k.startswith(prefix)]:
                del self._nodes[key]
            return
        node = self._nodes.setdefault(path, _Node())
        if kind == "set_object":
            node.object = data
        elif kind == "set_transform":
            node.transform = data
        else:
            if node.properties is None:
                node.properties = {}
            node.properties[prop] = data

    def messages(self) -> list[bytes]:
        """Every remembered command, objects before their properties and poses."""
        out: list[bytes] = []
        for node in self._nodes.values():
            if node.object is not None:
                out.append(node.object)
            out.extend((node.properties or {}).values())
            if node.transform is not None:
                out.append(node.transform)
        return out


def _check_host(handler: tornado.web.RequestHandler, hosts: frozenset[str]) -> None:
    if handler.request.host not in hosts:
        raise tornado.web.HTTPError(403, "the viewer serves requests to its loopback address only")


class _PageHandler(tornado.web.RequestHandler):
    def initialize(self, page: str, hosts: frozenset[str]) -> None:
        self._page = page
        self._hosts = hosts

    def prepare(self) -> None:
        _check_host(self, self._hosts)

    def get(self) -> None:
        self.set_header("Content-Type", "text/html; charset=utf-8")
        self.set_header("Cache-Control", "no-store")
        self.write(self._page)


class _StatusHandler(tornado.web.RequestHandler):
    def initialize(self, status: Callable[[], dict[str, Any]], hosts: frozenset[str]) -> None:
        self._status = status
        self._hosts = hosts

    def prepare(self) -> None:
        _check_host(self, self._hosts)

    def get(self) -> None:
        self.set_header("Content-Type", "application/json")
        self.set_header("Cache-Control", "no-store")
        self.write(json.dumps(self._status()))


#: What ``POST /cloud`` calls: (accepted, message).
CloudRequest = Callable[[], tuple[bool, str]]


class _CloudHandler(tornado.web.RequestHandler):
    """``POST /cloud``: a new point cloud, asked by the page (same origin; no body)."""

    def initialize(self, on_cloud: CloudRequest | None, hosts: frozenset[str]) -> None:
        self._on_cloud = on_cloud
        self._hosts = hosts

    def prepare(self) -> None:
        _check_host(self, self._hosts)
        origin = self.request.headers.get("Origin")
        if origin is not None and origin.removeprefix("http://") not in self._hosts:
            raise tornado.web.HTTPError(403, "the point cloud is asked from the viewer's page only")

    def post(self) -> None:
        self.set_header("Content-Type", "application/json")
        self.set_header("Cache-Control", "no-store")
        if self._on_cloud is None:
            self.set_status(404)
            self.write(json.dumps({"accepted": False, "message": "the point cloud is off"}))
            return
        accepted, message = self._on_cloud()
        self.set_status(202 if accepted else 409)
        self.write(json.dumps({"accepted": accepted, "message": message}))


class _NoIconHandler(tornado.web.RequestHandler):
    """``/favicon.ico``: no icon, and no 404 in the log for the browser's automatic request."""

    def get(self) -> None:
        self.set_status(204)


class _StaticHandler(tornado.web.StaticFileHandler):
    def initialize(  # type: ignore[override]
        self, path: str, hosts: frozenset[str]
    ) -> None:
        super().initialize(path)
        self._hosts = hosts

    def prepare(self) -> None:
        _check_host(self, self._hosts)


class _SocketHandler(tornado.websocket.WebSocketHandler):
    def initialize(self, server: ViewerServer, hosts: frozenset[str]) -> None:
        self._server = server
        self._hosts = hosts

    def prepare(self) -> None:
        _check_host(self, self._hosts)

    def open(self, *args: str, **kwargs: str) -> None:
        self._server._opened(self)

    def on_message(self, message: str | bytes) -> None:
        pass  # the page sends nothing the viewer needs (meshcat's image captures are not used)

    def on_close(self) -> None:
        self._server._closed(self)


class ViewerServer:
    """The HTTP and websocket server of one viewer, on ``127.0.0.1:port`` (0: any free port)."""

    def __init__(
        self,
        page: str,
        status: Callable[[], dict[str, Any]],
        port: int = 0,
        on_cloud: CloudRequest | None = None,
    ) -> None:
        self._page = page
        self._status = status
        self._on_cloud = on_cloud
        self._requested_port = port
        self.port = port
        self._memory = SceneMemory()
        self._lock = threading.Lock()
        self._sockets: set[_SocketHandler] = set()
        self._loop: tornado.ioloop.IOLoop | None = None
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._failure: BaseException | None = None
        self._http: tornado.httpserver.HTTPServer | None = None
        #: Scene commands submitted so far.
        self.commands = 0

    @property
    def url(self) -> str:
        """``http://127.0.0.1:PORT``."""
        return f"http://{HOST}:{self.port}"

    @property
    def clients(self) -> int:
        """Number of browsers connected now."""
        return len(self._sockets)

    def start(self) -> None:
        """Listen on the loopback port and start serving; raise :class:`ViewerBindError`."""
        client_dir = meshcat_client_dir()
        try:
            listeners = tornado.netutil.bind_sockets(
                self._requested_port, address=HOST, family=socket.AF_INET
            )
        except OSError as exc:
            raise ViewerBindError(HOST, self._requested_port, exc.strerror or str(exc)) from exc
        self.port = int(listeners[0].getsockname()[1])
        hosts = frozenset({f"{HOST}:{self.port}", f"localhost:{self.port}"})
        app = tornado.web.Application(
            [
                (r"/", _PageHandler, {"page": self._page, "hosts": hosts}),
                (r"/status\.json", _StatusHandler, {"status": self._status, "hosts": hosts}),
                (r"/cloud", _CloudHandler, {"on_cloud": self._on_cloud, "hosts": hosts}),
                (
                    r"/static/(main\.min\.js)",
                    _StaticHandler,
                    {"path": str(client_dir), "hosts": hosts},
                ),
                (r"/favicon\.ico", _NoIconHandler),
                (r"/ws", _SocketHandler, {"server": self, "hosts": hosts}),
            ],
            websocket_max_message_size=1 << 16,
        )
        self._thread = threading.Thread(
            target=self._run, args=(app, listeners), name="viewer-web", daemon=True
        )
        self._thread.start()
        if not self._started.wait(THREAD_TIMEOUT):
            raise ViewerError(f"the viewer's web server did not start in {THREAD_TIMEOUT:g} s")
        if self._failure is not None:
            raise ViewerError(f"the viewer's web server failed: {self._failure}")

    def _run(self, app: tornado.web.Application, listeners: list[socket.socket]) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            self._loop = tornado.ioloop.IOLoop.current()
            self._http = tornado.httpserver.HTTPServer(app)
            self._http.add_sockets(listeners)
        except BaseException as exc:
            self._failure = exc
            self._started.set()
            raise
        self._started.set()
        try:
            loop.run_forever()
        finally:
            loop.close()

    def submit(self, kind: CommandKind, path: str, data: bytes, prop: str = "") -> None:
        """Remember a scene command and send it to every browser (any thread)."""
        with self._lock:
            self._memory.record(kind, path, data, prop)
            self.commands += 1
        loop = self._loop
        if loop is not None:
            loop.add_callback(self._broadcast, data)

    def _broadcast(self, data: bytes) -> None:
        for sock in list(self._sockets):
            try:
                sock.write_message(data, binary=True)
            except tornado.websocket.WebSocketClosedError:
                self._sockets.discard(sock)
                log.debug("viewer: a browser went away during a send")

    def _opened(self, sock: _SocketHandler) -> None:
        with self._lock:
            backlog = self._memory.messages()
        for data in backlog:
            sock.write_message(data, binary=True)
        self._sockets.add(sock)
        log.info("viewer: browser connected (%d open)", len(self._sockets))

    def _closed(self, sock: _SocketHandler) -> None:
        self._sockets.discard(sock)
        log.info("viewer: browser disconnected (%d open)", len(self._sockets))

    def close(self) -> None:
        """Stop serving and end the server thread (bounded)."""
        loop, thread = self._loop, self._thread
        if loop is None or thread is None:
            return

        def stop() -> None:
            if self._http is not None:
                self._http.stop()
            for sock in list(self._sockets):
                sock.close()
            asyncio.get_event_loop().stop()

        loop.add_callback(stop)
        thread.join(THREAD_TIMEOUT)
        self._loop = None
        if thread.is_alive():
            raise ViewerError(f"the viewer's web server did not stop in {THREAD_TIMEOUT:g} s")
