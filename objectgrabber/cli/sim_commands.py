"""CLI commands for the simulator: ``grabber sim snapshot|models|reset|pose``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from objectgrabber.cli.common import (
    EXIT_USAGE,
    CliExit,
    add_fleet_argument,
    emit,
    fleet_of,
    session,
    to_plain,
)
from objectgrabber.sdk.sim import SimClient
from schemas.sim import Snapshot


def _vector(text: str | None) -> list[float]:
    if not text:
        return []
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as exc:
        raise CliExit(EXIT_USAGE, f"expected x,y,z, got {text!r}") from exc
    if len(values) != 3:
        raise CliExit(EXIT_USAGE, f"expected three numbers x,y,z, got {text!r}")
    return values


def depth_png(depth: bytes, width: int, height: int, min_range: float, scale: float) -> bytes:
    """A depth image as a grey PNG: near bright, far dark, no return black."""
    import io

    import numpy as np
    from PIL import Image

    metres = np.frombuffer(depth, dtype="<u2").reshape(height, width) * scale
    seen = metres > 0
    grey = np.zeros((height, width), dtype=np.uint8)
    if seen.any():
        far = float(np.percentile(metres[seen], 99))
        span = max(far - min_range, 1e-3)
        grey[seen] = np.clip(255 - 235 * (metres[seen] - min_range) / span, 20, 255)
    buffer = io.BytesIO()
    Image.fromarray(grey).save(buffer, format="PNG")
    return buffer.getvalue()


def cmd_snapshot(args: argparse.Namespace) -> int:
    """Save a PNG picture of a fleet's simulated scene (or of its depth camera's image)."""
    if args.depth:
        from objectgrabber.sdk.object_finder import ObjectFinder

        with session(args) as s:
            camera = ObjectFinder(s, args.fleet, timeout=args.timeout)
            info = camera.camera_info()
            image = camera.depth_image()
        png = depth_png(image.depth, image.width, image.height, info.min_range, info.depth_scale)
        Path(args.output).write_bytes(png)
        print(f"wrote {args.output} (depth, {image.width}x{image.height}, near bright)")
        return 0
    request = Snapshot(args.width, args.height, _vector(args.eye), _vector(args.target))
    with session(args) as s:
        png = SimClient(s, fleet_of(args), timeout=args.timeout).snapshot(request)
    Path(args.output).write_bytes(png)
    print(f"wrote {args.output} ({len(png)} bytes, {args.width}x{args.height})")
    return 0


def cmd_models(args: argparse.Namespace) -> int:
    """List the models of the world with their poses."""
    with session(args) as s:
        sim = SimClient(s, fleet_of(args), timeout=args.timeout)
        poses = {name: to_plain(sim.get_model_state(name)) for name in sim.list_models()}
    if args.json:
        emit(args, poses)
    else:
        for name, pose in poses.items():
            p, q = pose["position"], pose["orientation"]
            print(
                f"{name:<14} position ({p['x']:+.4f}, {p['y']:+.4f}, {p['z']:+.4f})  "
                f"orientation ({q['x']:+.4f}, {q['y']:+.4f}, {q['z']:+.4f}, {q['w']:+.4f})"
            )
    return 0


def cmd_reset(args: argparse.Namespace) -> int:
    """Reset the world: models back to their first poses, arm to waiting, gripper open."""
    with session(args) as s:
        SimClient(s, fleet_of(args), timeout=args.timeout).reset()
    print(
        json.dumps({"reset": fleet_of(args)})
        if args.json
        else f"fleet {fleet_of(args)}: world reset"
    )
    return 0


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register the simulator commands."""
    p = sub.add_parser("sim", help="the simulated world: pictures, models, reset")
    ssub = p.add_subparsers(dest="sim_command", required=True)
    snap = ssub.add_parser("snapshot", parents=[common], help="save a PNG of the scene")
    add_fleet_argument(snap)
    snap.add_argument("-o", "--output", default="scene.png", help="PNG file (default scene.png)")
    snap.add_argument("--width", type=int, default=640)
    snap.add_argument("--height", type=int, default=480)
    snap.add_argument("--eye", help="camera position x,y,z in world [m]")
    snap.add_argument("--target", help="point the camera looks at x,y,z [m]")
    snap.add_argument(
        "--depth", action="store_true", help="the world's depth camera image instead (grey)"
    )
    snap.set_defaults(func=cmd_snapshot)
    models = ssub.add_parser("models", parents=[common], help="list models and their poses")
    add_fleet_argument(models)
    models.set_defaults(func=cmd_models)
    reset = ssub.add_parser("reset", parents=[common], help="reset the world")
    add_fleet_argument(reset)
    reset.set_defaults(func=cmd_reset)
