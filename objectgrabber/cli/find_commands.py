"""``grabber find FLEET OBJECT``: ask the object finder and print what it saw.

``OBJECT`` is an ID or a name: a catalogue object (``TOY_BLOCK_ID``, ``1001``),
``TABLE_SURFACE`` (1002) or ``ALL`` (0). Without ``--json`` each find is one line: id, name,
x, y, z [m] and yaw [deg] in ``system_ref_frame``, fit error [mm]. Exit 0 when found, 1 when not.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from objectgrabber.cli.common import EXIT_ERROR_REPLY, emit, session
from objectgrabber.cli.layer_commands import resolve_id
from objectgrabber.sdk.object_finder import ObjectFinder
from robots.catalogue import load_object_catalogue
from schemas.codes import FindCode, ObjectId
from schemas.geometry import Pose

#: Names ``grabber find`` takes besides the catalogue's.
SPECIAL_IDS = {"ALL": 0, "TABLE_SURFACE": int(ObjectId.TABLE_SURFACE)}


def _yaw_deg(pose: Pose) -> float:
    q = pose.orientation
    return math.degrees(math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)))


def cmd_find(args: argparse.Namespace) -> int:
    """Find an object (or the surface, or everything) and print it."""
    name = args.object.upper()
    object_id = SPECIAL_IDS[name] if name in SPECIAL_IDS else resolve_id(args.object, "object")
    with session(args) as s:
        reply = ObjectFinder(s, args.fleet, timeout=args.timeout).find(object_id, args.surface_ht)
    found = reply.found_object_code == FindCode.OBJECT_FOUND
    if args.json:
        emit(args, reply)
        return 0 if found else EXIT_ERROR_REPLY
    code = FindCode(reply.found_object_code)
    print(f"{code.value} {code.name}: {reply.message}")
    catalogue = load_object_catalogue()
    for obj in reply.objects:
        p = obj.object_pose.pose.position
        label = catalogue[obj.object_id].name if obj.object_id in catalogue else "?"
        print(
            f"  {obj.object_id} {label}: x {p.x:.4f} y {p.y:.4f} z {p.z:.4f} m, "
            f"yaw {_yaw_deg(obj.object_pose.pose):.2f} deg, fit {1000 * obj.fit_error:.2f} mm"
        )
    if object_id == ObjectId.TABLE_SURFACE and found and reply.object_pose is not None:
        c = reply.object_pose.pose.position
        print(f"  surface_ht {reply.surface_ht:.4f} m, centre x {c.x:.3f} y {c.y:.3f} m")
    return 0 if found else EXIT_ERROR_REPLY


def add_parsers(sub: Any, common: argparse.ArgumentParser) -> None:
    """Register ``find``."""
    p = sub.add_parser(
        "find", parents=[common], help="find an object or the table surface with the camera"
    )
    p.add_argument("fleet")
    p.add_argument("object", help="object ID or name, TABLE_SURFACE, or ALL")
    p.add_argument("--surface-ht", type=float, help="look on the surface nearest this z [m]")
    p.set_defaults(func=cmd_find)
