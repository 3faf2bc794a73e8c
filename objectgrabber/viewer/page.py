"""The browser page: meshcat's bundled viewer, our websocket, and a small status overlay.

The page loads ``/static/main.min.js`` (meshcat's client, shipped inside the meshcat package:
nothing comes from the internet), connects to ``/ws`` and reconnects after a restart of the
viewer, and shows ``/status.json`` (fleet, bus link, joint-state rate, simulated time, current
goal) in the top-left corner. When the viewer draws the depth camera's point cloud
(``grabber view --cloud``) a button in the top-left corner, or the key ``c``, asks for a new one
(``POST /cloud``).
"""

from __future__ import annotations

import html
from string import Template

_PAGE = Template(
    """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>$title</title>
<style>
  html, body { margin: 0; overflow: hidden; }
  #meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
  #og-status {
    position: absolute; left: 8px; top: 8px; padding: 6px 10px; max-width: 45vw;
    font: 12px/1.4 monospace; color: #222; background: rgba(255, 255, 255, 0.8);
    border-radius: 4px; pointer-events: none; white-space: pre-wrap; overflow-wrap: anywhere;
  }
  #og-cloud {
    position: absolute; left: 8px; bottom: 8px; display: none; font: 12px monospace;
  }
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="og-status">$fleet: connecting…</div>
<button id="og-cloud" title="key c">refresh point cloud</button>
<script src="static/main.min.js"></script>
<script>
  var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  var socketUp = false;
  function connect() {
    viewer.connect("ws://" + location.host + "/ws");
    viewer.connection.onopen = function () { socketUp = true; };
    viewer.connection.onclose = function () { socketUp = false; setTimeout(connect, 1000); };
  }
  connect();
  var box = document.getElementById("og-status");
  var cloudButton = document.getElementById("og-cloud");
  var cloudOn = false;
  function refreshCloud() { if (cloudOn) { fetch("cloud", {method: "POST"}); } }
  cloudButton.onclick = refreshCloud;
  document.addEventListener("keydown", function (e) {
    if (e.key === "c" && !e.ctrlKey && !e.metaKey && !e.altKey) { refreshCloud(); }
  });
  function poll() {
    fetch("status.json", {cache: "no-store"})
      .then(function (r) { return r.json(); })
      .then(function (s) {
        box.textContent = (socketUp ? "" : "(reconnecting) ") + s.text;
        cloudOn = !!s.cloud;
        cloudButton.style.display = cloudOn ? "block" : "none";
      })
      .catch(function () { box.textContent = "$fleet: viewer not reachable"; })
      .finally(function () { setTimeout(poll, 500); });
  }
  poll();
</script>
</body>
</html>
"""
)


def index_html(fleet: str, title: str) -> str:
    """The page for ``fleet`` with the window title ``title``."""
    return _PAGE.substitute(title=html.escape(title), fleet=html.escape(fleet))
