"""The live 3D view (``grabber view``): its pieces, and a real headless browser on a real fleet.

The browser test starts the ur10 fleet (simulator at full speed), ``grabber view`` on a free
loopback port and Debian's Chromium (software WebGL), and checks the screenshot for the robot:
the UR10's links are drawn in its bluish grey ``render.link_color`` on a warm grey background,
so the robot's pixels are those whose blue exceeds their red by a margin that neither the
background, the table, the pedestal nor the frames' saturated axes reach. After the example
client has picked and placed the block, a second screenshot must show the arm elsewhere.
"""

from __future__ import annotations

import asyncio
import contextlib
import http.client
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import psutil
import pytest
import tornado.httpclient
import tornado.websocket
from conftest import shared_fleet
from PIL import Image

from compose.testing import Fleet, free_port
from objectgrabber import example_task
from objectgrabber import transforms as tf
from objectgrabber.bus import codec
from objectgrabber.bus.service import Service
from objectgrabber.bus.session import open_client
from objectgrabber.transforms import yaw_pose
from objectgrabber.viewer.cloud import CloudSettings
from objectgrabber.viewer.drawing import Drawing
from objectgrabber.viewer.errors import ViewerBindError
from objectgrabber.viewer.robot_model import RobotModel
from objectgrabber.viewer.scene import Scene
from objectgrabber.viewer.viewer import Viewer, load_fleet_spec
from objectgrabber.viewer.web_server import SceneMemory, ViewerServer
from objectgrabber.viewer.world_model import load_world_spec, model_shapes
from robots.catalogue import load_object_catalogue
from robots.spec import load_robot
from robots.urdf import derived_urdf
from schemas import keys
from schemas.camera import CameraInfo, CameraInfoRequest
from schemas.geometry import Header, PoseStamped
from schemas.viewer import GoalKeyPoses, key_poses_key

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = Path("/usr/bin/chromium")
#: Screenshot size [px] and the centre region where the robot must show.
WIDTH, HEIGHT = 800, 600
CENTRE = (slice(100, 500), slice(150, 650))
#: Robot pixels in the centre region: ~11 000 at the waiting pose; fewer means no robot.
MIN_ROBOT_PIXELS = 3000
#: Robot pixels that must differ between the waiting pose and the pose after the task.
MIN_MOVED_PIXELS = 1500


# ------------------------------------------------------------------ pieces


class Recorder:
    """A scene sink that keeps every command, decoded."""

    def __init__(self) -> None:
        self.commands: list[tuple[str, str, dict[str, Any]]] = []

    def __call__(self, kind: str, path: str, data: bytes, prop: str) -> None:
        self.commands.append((kind, path, msgspec.msgpack.decode(data)))

    def transforms(self, path: str) -> list[np.ndarray]:
        """Every matrix set on ``path``, as 4×4 (meshcat sends them column-major)."""
        return [
            np.asarray(c["matrix"]).reshape(4, 4).T
            for kind, p, c in self.commands
            if kind == "set_transform" and p == path
        ]


def test_scene_memory_replays_the_latest_state_and_forgets_deleted_paths() -> None:
    memory = SceneMemory()
    memory.record("set_object", "/a/b", b"obj1")
    memory.record("set_transform", "/a/b", b"t1")
    memory.record("set_transform", "/a/b", b"t2")
    memory.record("set_property", "/a/b", b"vis-false", "visible")
    memory.record("set_property", "/a/b", b"vis-true", "visible")
    memory.record("set_object", "/a/c", b"obj2")
    memory.record("set_object", "/ab", b"obj3")
    assert memory.messages() == [b"obj1", b"vis-true", b"t2", b"obj2", b"obj3"]
    memory.record("delete", "/a", b"")
    assert memory.messages() == [b"obj3"]  # /ab is not under /a


def test_ur10_model_has_its_visuals_and_places_the_gripper_frame_on_the_cup() -> None:
    spec = load_robot("ur10")
    robot = RobotModel(spec, derived_urdf("ur10"))
    meshes = [v for v in robot.visuals if v.shape == "mesh"]
    assert len(meshes) == 7 and all(v.mesh is not None and v.mesh.is_file() for v in meshes)
    assert spec.render.link_color is not None
    assert all(v.rgba == tuple(spec.render.link_color) for v in meshes)  # no URDF materials
    assert {v.link for v in robot.visuals} >= {"pedestal", "vacuum_cup", "wrist_3_link"}
    assert robot.set_joints(spec.arm.joints, spec.arm.waiting_pose) == 6
    assert robot.set_joints(["no_such_joint"], [1.0]) == 0
    links = robot.link_poses()
    assert np.allclose(links["base_link"][:3, 3], [0.0, 0.0, 0.852])
    # tool0 is 0.0922 m along wrist_3_link's y, turned so that its z is that y; the generic
    # gripper frame is 0.020 m further, on the cup's face, and looks down at the waiting pose.
    wrist, grip = links["wrist_3_link"], links[spec.arm.tool_link]
    assert np.allclose(grip[:3, 3], wrist[:3, 3] + 0.1122 * wrist[:3, 1], atol=1e-6)
    assert np.allclose(grip[:3, 2], [0.0, 0.0, -1.0], atol=0.01)


def test_drawing_shows_the_goal_key_poses_where_they_are_published() -> None:
    recorder = Recorder()
    robot = RobotModel(load_robot("ur10"), derived_urdf("ur10"))
    objects = load_object_catalogue()
    drawing = Drawing(
        Scene(recorder),
        robot,
        model_shapes(load_world_spec("cafe_table")),
        {i: objects[i] for i in objects},
    )
    grasp = tf.from_rpy([0.5, -0.35, 0.81], [np.pi, 0.0, 0.0])
    goal = {"object": np.eye(4), "approach": grasp, "grasp": grasp, "depart": grasp}
    drawing.show_goal(1000, goal)
    assert np.allclose(recorder.transforms("/objectgrabber/goal/grasp")[-1], grasp)
    ghosts = [p for k, p, _ in recorder.commands if k == "set_object" and p.endswith("/ghost")]
    assert ghosts == ["/objectgrabber/goal/object/ghost"]  # the toy block, translucent
    drawing.move_model("toy_block", grasp)
    drawing.remove_model("toy_block")
    assert recorder.commands[-1][0] == "delete"


def _get(
    port: int, path: str, host: str | None = None, headers: dict[str, str] | None = None
) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.putrequest("GET", path, skip_host=True)
        conn.putheader("Host", host or f"127.0.0.1:{port}")
        for name, value in (headers or {}).items():
            conn.putheader(name, value)
        conn.endheaders()
        response = conn.getresponse()
        return response.status, response.read()
    finally:
        conn.close()


def test_web_server_serves_loopback_only_and_refuses_other_hosts() -> None:
    server = ViewerServer("<html>page</html>", lambda: {"text": "ok"}, 0)
    server.start()
    try:
        assert server.url == f"http://127.0.0.1:{server.port}"
        assert _get(server.port, "/") == (200, b"<html>page</html>")
        status, body = _get(server.port, "/static/main.min.js")
        assert status == 200 and b"MeshCat" in body[:2_000_000]
        assert json.loads(_get(server.port, "/status.json")[1]) == {"text": "ok"}
        assert _get(server.port, "/favicon.ico") == (204, b"")  # no 404 in the log
        assert _get(server.port, "/", host="attacker.example")[0] == 403  # DNS rebinding
        assert _get(server.port, "/ws", host="attacker.example")[0] == 403
        upgrade = {
            "Upgrade": "websocket",
            "Connection": "Upgrade",
            "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==",
            "Sec-WebSocket-Version": "13",
        }
        foreign = {**upgrade, "Origin": "http://attacker.example"}
        assert _get(server.port, "/ws", headers=foreign)[0] == 403  # another site's page
        own = {**upgrade, "Origin": f"http://127.0.0.1:{server.port}"}
        assert _get(server.port, "/ws", headers=own)[0] == 101
        assert _get(server.port, "/static/index.html")[0] == 404  # only the bundle is served
        with pytest.raises(ViewerBindError, match="--port"):
            ViewerServer("", dict, server.port).start()
    finally:
        server.close()


def test_view_command_refuses_bad_fleet_names_and_unknown_fleet_files() -> None:
    from objectgrabber.cli.main import main

    assert main(["view", "bad/name"]) == 2
    assert main(["view", "no_such_fleet", "--port", "0"]) == 2
    assert main(["view", "ur10", "--world", "no_such_world", "--port", "0"]) == 2
    assert main(["view", "ur10", "--cloud-every", "0.1", "--port", "0"]) == 2  # under 0.5 s
    assert main(["view", "ur10", "--cloud", "--cloud-timeout", "0", "--port", "0"]) == 2


def test_view_without_a_fleet_says_so_and_stops_cleanly_on_repeated_signals(bus: Any) -> None:
    viewer = ViewerProcess("ur10", bus.endpoint, free_port())
    try:
        assert viewer.wait_url(30.0) == f"http://127.0.0.1:{viewer.port}"
        status = viewer.wait_status("the simulator's absence", lambda s: s["problems"], 10.0)
        assert status["sim_time"] is None and "none yet" in status["text"]
        assert "grabber/ur10/sim/list_models" in status["problems"]["simulator"]
        page = _get(viewer.port, "/")[1].decode()
        assert "static/main.min.js" in page and "ur10" in page
    finally:
        started = time.monotonic()
        code = viewer.stop()
    assert code == 0, viewer.lines[-20:]
    assert time.monotonic() - started < 10.0


# ------------------------------------------------------------------ the browser


def robot_mask(png: Path) -> np.ndarray:
    """Pixels of the UR10's bluish grey (blue 12-60 levels above red, green in between)."""
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    lead = b - r
    return (lead >= 12) & (lead <= 60) & (b >= g) & (g >= r) & (b >= 60)


def screenshot(url: str, out: Path, profile: Path, budget_ms: int, timeout: float) -> bool:
    """One headless Chromium screenshot of ``url`` (bounded); True if the file was written."""
    argv = [
        str(CHROMIUM),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--enable-unsafe-swiftshader",
        "--use-angle=swiftshader",
        "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={profile}",
        f"--window-size={WIDTH},{HEIGHT}",
        # Without it, about one screenshot in six never came on a loaded 2-core machine.
        "--run-all-compositor-stages-before-draw",
        f"--virtual-time-budget={budget_ms}",
        f"--screenshot={out}",
        url,
    ]
    out.unlink(missing_ok=True)
    proc = subprocess.Popen(
        argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        pass
    finally:
        _kill_group(proc)
    return out.is_file() and out.stat().st_size > 0


def _kill_group(proc: subprocess.Popen[Any]) -> None:
    """End a process started with its own session and everything left in its group."""
    with contextlib.suppress(ProcessLookupError):  # the group may have ended by itself
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(5)


def robot_screenshot(url: str, tmp: Path, name: str) -> np.ndarray:
    """Screenshots until the robot shows (the scene streams in after the page loads), bounded."""
    deadline = time.monotonic() + 55.0
    counts: list[int] = []
    seconds: list[float] = []
    for attempt, budget in enumerate((3000, 5000, 8000)):
        remaining = deadline - time.monotonic()
        if remaining < 5.0:
            break
        out = tmp / f"{name}-{attempt}.png"
        started = time.monotonic()
        taken = screenshot(
            url, out, tmp / f"profile-{name}-{attempt}", budget, min(30.0, remaining)
        )
        seconds.append(round(time.monotonic() - started, 1))
        if taken:
            mask = robot_mask(out)
            counts.append(int(mask[CENTRE].sum()))
            if counts[-1] >= MIN_ROBOT_PIXELS:
                print(f"{name}: robot pixels per screenshot {counts}, seconds {seconds}")
                return mask
        else:
            counts.append(-1)
    pytest.fail(
        f"no robot in the screenshots of {url}: robot pixels per attempt {counts} "
        f"(-1: no picture), seconds {seconds}"
    )


class ViewerProcess:
    """``grabber view`` in a subprocess with its output collected."""

    def __init__(self, fleet: str, endpoint: str, port: int, *extra: str) -> None:
        argv = [sys.executable, "-m", "objectgrabber.cli.main", "view", fleet]
        argv += ["--port", str(port), "--connect", endpoint, *extra]
        self.port = port
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            cwd=ROOT,
            start_new_session=True,
            text=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_url(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            for line in self.lines:
                found = re.search(r"http://127\.0\.0\.1:\d+", line)
                if found:
                    return found.group(0)
            time.sleep(0.05)
        pytest.fail(f"grabber view printed no address in {timeout:g} s: {self.lines[-20:]}")

    def status(self) -> dict[str, Any]:
        result: dict[str, Any] = json.loads(_get(self.port, "/status.json")[1])
        return result

    def wait_status(self, what: str, check: Any, timeout: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        status: dict[str, Any] = {}
        while time.monotonic() < deadline:
            status = self.status()
            if check(status):
                return status
            time.sleep(0.1)
        pytest.fail(f"viewer status: {what} not seen in {timeout:g} s; last {status}")

    def stop(self) -> int:
        """SIGTERM twice in a row (as ``timeout`` or an impatient Ctrl-C); the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                _kill_group(self.proc)
        self._reader.join(5)
        return int(self.proc.returncode)


def _publish_key_poses(endpoint: str, fleet: str) -> str:
    goal_id = "6f1c2d3e-0000-4000-8000-00000000a11c"
    obj = example_task.block_pose(example_task.PICK_YAW, "world")
    grip = PoseStamped(
        yaw_pose(*example_task.BLOCK_XY, example_task.BLOCK_Z + 0.0175, example_task.PICK_YAW),
        Header("world"),
    )
    message = GoalKeyPoses(goal_id, 101, 1000, obj, grip, grip, grip)
    session = open_client([endpoint])
    try:
        publisher = session.declare_publisher(key_poses_key(fleet), encoding=codec.MSGPACK)
        publisher.put(codec.encode(message, codec.WireFormat.MSGPACK))
        time.sleep(0.2)
        publisher.undeclare()
    finally:
        session.close()
    return goal_id


@pytest.mark.slow
@pytest.mark.timeout(200)
@pytest.mark.skipif(
    not CHROMIUM.exists(), reason="needs Debian's chromium (/usr/bin/chromium): apt-get install"
)
def test_browser_shows_the_robot_and_follows_it_through_the_example_task(tmp_path: Path) -> None:
    started = time.monotonic()
    phases: dict[str, float] = {}

    def phase(name: str) -> None:
        phases[name] = round(time.monotonic() - started, 1)

    with Fleet("ur10", overrides={"executor.rate": "max"}) as fleet:
        phase("fleet ready")
        viewer = ViewerProcess(fleet.name, fleet.endpoint, free_port())
        try:
            url = viewer.wait_url(30.0)
            phase("viewer serving")
            assert url == f"http://127.0.0.1:{viewer.port}"
            listening = [
                c.laddr
                for c in psutil.Process(viewer.proc.pid).net_connections("inet")
                if c.status == psutil.CONN_LISTEN
            ]
            assert listening and all(a.ip == "127.0.0.1" for a in listening), listening
            viewer.wait_status(
                "joint states and model poses",
                lambda s: s["sim_time"] is not None and "toy_block" in s["models"],
                20.0,
            )

            before = robot_screenshot(url, tmp_path, "waiting")
            phase("first picture")

            goal_id = _publish_key_poses(fleet.endpoint, fleet.name)
            viewer.wait_status(
                "the published key poses",
                lambda s: (s["goal"] or {}).get("goal_id") == goal_id,
                10.0,
            )

            commands = viewer.status()["commands"]
            example = ["examples/object_grabber_client.py", "--fleet", fleet.name, "--quiet"]
            client = subprocess.run(
                [sys.executable, *example, "--connect", fleet.endpoint],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert client.returncode == 0, client.stdout + client.stderr
            viewer.wait_status("the arm's motion", lambda s: s["commands"] > commands, 10.0)
            time.sleep(0.5)  # let the last joint state of the task reach the view

            phase("task done")
            after = robot_screenshot(url, tmp_path, "after")
            phase("second picture")
            moved = int((before ^ after)[CENTRE].sum())
            assert moved >= MIN_MOVED_PIXELS, f"only {moved} robot pixels changed"
        finally:
            code = viewer.stop()
        assert code == 0, viewer.lines[-20:]
    phase("fleet stopped")
    print(f"seconds since the start: {phases}")


def test_drawing_shows_the_depth_cameras_frustum() -> None:
    """Lines from the world file's camera eye to the image's corners, which straddle its
    optical axis (the target) symmetrically."""
    recorder = Recorder()
    world = load_world_spec("cafe_table")
    assert world.camera is not None
    drawing = Drawing(Scene(recorder), RobotModel(load_robot("ur10"), derived_urdf("ur10")), {})
    drawing.draw_camera(world.camera)
    [(_, path, obj)] = [c for c in recorder.commands if c[0] == "set_object"]
    assert path == "/objectgrabber/camera/frustum"
    position = obj["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    points = np.frombuffer(position.data, dtype=np.float32).reshape(-1, 3)
    assert points.shape == (16, 3) and np.allclose(points[0], world.camera.eye, atol=1e-6)
    far = points[1::4]  # the four far corners
    axis = np.subtract(world.camera.target, world.camera.eye)
    centre = far.mean(axis=0) - np.asarray(world.camera.eye)
    assert np.allclose(np.cross(centre, axis), 0.0, atol=1e-5)
    assert np.linalg.norm(centre) == pytest.approx(1.3 * np.linalg.norm(axis), rel=1e-5)


# ------------------------------------------------------------------ the point cloud


def _post(port: int, path: str, origin: str | None = None) -> tuple[int, dict[str, Any]]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        headers = {"Host": f"127.0.0.1:{port}", **({"Origin": origin} if origin else {})}
        conn.request("POST", path, body=b"", headers=headers)
        response = conn.getresponse()
        body = response.read()
        return response.status, json.loads(body) if body.startswith(b"{") else {}
    finally:
        conn.close()


def scene_object(port: int, path: str, timeout: float) -> dict[str, Any]:
    """The object a browser connecting now gets for scene node ``path`` (bounded)."""

    async def read() -> dict[str, Any]:
        request = tornado.httpclient.HTTPRequest(
            f"ws://127.0.0.1:{port}/ws", headers={"Origin": f"http://127.0.0.1:{port}"}
        )
        conn = await asyncio.wait_for(tornado.websocket.websocket_connect(request), timeout)
        try:
            while True:
                message = await asyncio.wait_for(conn.read_message(), timeout)
                assert isinstance(message, bytes), f"the scene stream ended: {message!r}"
                command = msgspec.msgpack.decode(message)
                if command["type"] == "set_object" and command["path"] == path:
                    result: dict[str, Any] = command["object"]
                    return result
        finally:
            conn.close()

    return asyncio.run(read())


@pytest.mark.slow
@pytest.mark.timeout(150)
def test_view_cloud_draws_the_tables_top_from_the_fleets_depth_camera() -> None:
    """``grabber view --cloud`` on the shared UR10 fleet: the scene gains a point cloud whose
    points rest on the table top where the table is, and the page's button refreshes it."""
    fleet = shared_fleet("ur10")
    viewer = ViewerProcess(fleet.name, fleet.endpoint, free_port(), "--cloud")
    try:
        viewer.wait_url(30.0)
        status = viewer.wait_status(
            "the first point cloud", lambda s: (s["cloud"] or {}).get("count", 0) >= 1, 30.0
        )
        last = status["cloud"]["last"]
        assert 0 < last["points"] <= 60_000 and last["returns"] > 100_000
        assert last["points"] == -(-last["returns"] // last["step"])  # every step-th return
        assert "point cloud #1:" in status["text"] and status["cloud"]["problem"] is None
        obj = scene_object(viewer.port, "/objectgrabber/camera/cloud", 10.0)
        attributes = obj["geometries"][0]["data"]["attributes"]
        points = np.frombuffer(attributes["position"]["array"].data, np.float32).reshape(-1, 3)
        colours = np.frombuffer(attributes["color"]["array"].data, np.uint8).reshape(-1, 3)
        assert len(points) == len(colours) == last["points"]
        table = load_world_spec("cafe_table").models[0]
        assert table.name == "table"
        [top] = [shape for shape in table.shapes if shape.name == "top"]
        height = table.pose.xyz[2] + top.xyz[2] + top.size[2] / 2.0  # 0.775 m
        half = np.asarray(top.size[:2]) / 2.0 - 0.02  # inside the edges
        over = np.all(np.abs(points[:, :2] - np.add(table.pose.xyz[:2], top.xyz[:2])) < half, 1)
        on_top = over & (np.abs(points[:, 2] - height) < 0.006)  # noise ~2.3 mm, 1 mm steps
        print(f"cloud: {len(points)} points, {on_top.sum()} on the table top at {height} m")
        assert on_top.sum() > 0.2 * len(points)
        assert np.median(points[on_top, 2]) == pytest.approx(height, abs=0.002)
        # the page asks for another from its own origin; another site may not
        assert _post(viewer.port, "/cloud", "http://attacker.example")[0] == 403
        code, reply = _post(viewer.port, "/cloud", f"http://127.0.0.1:{viewer.port}")
        assert (code, reply["accepted"]) == (202, True)
        viewer.wait_status("the refreshed point cloud", lambda s: s["cloud"]["count"] >= 2, 30.0)
    finally:
        code = viewer.stop()
    assert code == 0, viewer.lines[-20:]


def test_view_cloud_without_a_camera_or_with_a_silent_one_says_so_and_keeps_viewing(
    bus: Any,
) -> None:
    """A world without [camera] (cafe_table_posts): the reason at once, no request. A camera
    whose depth request never answers: the reason after the timeout; the page keeps serving and
    the view keeps its status either way."""
    spec = msgspec.structs.replace(load_fleet_spec("ur10"), world="cafe_table_posts")
    blind = Viewer(bus.session, "nocamera", spec, port=0, cloud=CloudSettings(timeout=1.0))
    try:
        blind.start()
        status = blind.status()
        assert "cafe_table_posts' has no depth camera" in status["cloud"]["problem"]
        assert "point cloud: world 'cafe_table_posts' has no depth camera" in status["text"]
        assert blind.request_cloud()[0] is False
        assert _post(blind.server.port, "/cloud")[0] == 409
        assert _get(blind.server.port, "/")[0] == 200
    finally:
        blind.close()

    fleet = "silentcamera"
    world = load_world_spec("cafe_table")
    assert world.camera is not None
    info = CameraInfo(
        640, 480, 525.0, 525.0, 319.5, 239.5, 0.001, 0.5, 4.0,
        PoseStamped(tf.to_pose(tf.look_at(world.camera.eye, world.camera.target)), Header("world")),
    )  # fmt: skip
    held: list[Any] = []  # queries kept unanswered: the depth request runs into its timeout
    camera_info: Service[CameraInfoRequest] = Service(
        bus.session, keys.service_key(fleet, keys.CAMERA_INFO), CameraInfoRequest, lambda r: info
    )
    silent = bus.session.declare_queryable(keys.service_key(fleet, keys.CAMERA_DEPTH), held.append)
    every = CloudSettings(every=1.0, timeout=1.0)  # periodic too: each request times out
    viewer = Viewer(bus.session, fleet, load_fleet_spec("ur10"), port=0, cloud=every)
    try:
        viewer.start()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not viewer.status()["cloud"]["problem"]:
            time.sleep(0.05)
        problem = viewer.status()["cloud"]["problem"]
        assert "the camera did not answer in 1 s" in problem, problem
        assert held, "the depth request never reached the camera"
        assert _post(viewer.server.port, "/cloud")[0] == 202  # asked again: the same answer
        assert _get(viewer.server.port, "/status.json")[0] == 200
        assert viewer.wait(0.1) is False  # the view goes on: no failure raised
    finally:
        viewer.close()
        silent.undeclare()
        camera_info.close()
        for query in held:
            query.drop()
