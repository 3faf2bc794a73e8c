"""The demo as a user runs it: ``grabber demo ur10 --rate max --record DIR`` (a real fleet)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from compose.testing import free_endpoint

pytestmark = pytest.mark.slow


def test_demo_with_recording(tmp_path: Path) -> None:
    env = {**os.environ, "GRABBER_RUN_DIR": str(tmp_path / "runs")}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "objectgrabber.cli.main",
            "demo",
            "ur10",
            "--rate",
            "max",
            "--record",
            str(tmp_path / "rec"),
            "--connect",
            free_endpoint(),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env=env,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["ok"] is True
    assert [s["return_code"] for s in report["steps"]] == [0, 0, 0]
    assert report["position_error"] < 0.01 and report["sim_time"] > 3.0
    names = [Path(p).name for p in report["pictures"]]
    for stage in ("grasp", "depart", "dropoff"):
        assert any(stage in n for n in names), names
    for picture in [*report["pictures"], report["plot"]]:
        assert Path(picture).read_bytes().startswith(b"\x89PNG")
