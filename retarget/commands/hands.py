"""List the registered robot hands: name, side, joints, independent joints, actuators, fingers.

Built-in hands are listed for both sides (no vendor files needed). Hands that exist only as vendor models (the
MuJoCo Menagerie ones) are loaded when --vendor-dir points at their folder; otherwise their description alone is
listed ("model": null). With --vendor-dir, the vendor models of the built-in hands are listed as well.
"""
from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    p.add_argument("--vendor-dir", action="append", default=None, metavar="DIR",
                   help="folder holding vendor models (dex-urdf or Menagerie layout); repeatable")
    p.add_argument("--side", choices=("right", "left", "both"), default="both",
                   help="sides of the built-in hands to list (default: both)")


def hand_entry(hand, model: str) -> dict:
    """Plain-data summary of a loaded hand (what `retarget hands --json` prints per hand)."""
    d = hand.description
    return {
        "name": hand.name,
        "side": hand.side,
        "model": model,
        "source": hand.source,
        "joints": list(hand.joint_names),
        "independent_joints": list(hand.independent_names),
        "actuators": [] if d is None else d.summary()["actuators"],
        "fingers": {} if d is None else {f: list(js) for f, js in d.fingers.items()},
        "wrist_joints": [] if d is None else list(d.wrist_joints),
        "keypoints": [] if d is None else list(d.keypoint_names),
    }


def description_entry(desc) -> dict:
    """Summary of a description whose model is not loaded (joint lists are what the description names)."""
    s = desc.summary()
    return {
        "name": desc.name, "side": desc.side, "model": None, "source": None,
        "joints": list(desc.joint_names), "independent_joints": None, "actuators": s["actuators"],
        "fingers": s["fingers"], "wrist_joints": s["wrist_joints"], "keypoints": list(desc.keypoint_names),
        "note": "vendor model not loaded: pass --vendor-dir DIR",
    }


def collect(vendor_dirs=None, sides=("right", "left")) -> list[dict]:
    from hands.robot.description_io import description_names, load_description  # deferred: numpy, pinocchio, scipy
    from hands.robot.registry import builtin_names, load_hand, registered_names  # deferred: numpy, pinocchio, scipy

    out = []
    builtins = set(builtin_names())
    for name in registered_names():
        desc = load_description(name) if name in description_names() else None
        if name in builtins:
            for side in sides:
                out.append(hand_entry(load_hand(name, side, "builtin"), "builtin"))
        has_vendor = desc is not None and (desc.model.vendor_urdf or desc.model.vendor_mjcf)
        if has_vendor and vendor_dirs:
            out.append(hand_entry(load_hand(name, model="vendor", vendor_dir=vendor_dirs), "vendor"))
        elif name not in builtins and desc is not None:
            out.append(description_entry(desc))
    return out


def run(args: argparse.Namespace) -> int:
    side = getattr(args, "side", "both")
    sides = ("right", "left") if side == "both" else (side,)
    rows = collect(getattr(args, "vendor_dir", None), sides)
    if getattr(args, "json", False):
        print(json.dumps(rows, indent=1))
        return 0
    head = f"{'name':18s} {'side':5s} {'model':7s} {'joints':>6s} {'indep.':>6s} {'actu.':>5s}  fingers"
    print(head)
    print("-" * len(head))
    for r in rows:
        indep = "?" if r["independent_joints"] is None else str(len(r["independent_joints"]))
        fingers = ", ".join(f"{f}({len(js)})" for f, js in r["fingers"].items())
        print(f"{r['name']:18s} {r['side']:5s} {str(r['model'] or '-'):7s} {len(r['joints']):6d} {indep:>6s} "
              f"{len(r['actuators']):5d}  {fingers}")
    if any(r["model"] is None for r in rows):
        print("(model '-': vendor-only hand, description listed; pass --vendor-dir DIR to load it)")
    return 0
