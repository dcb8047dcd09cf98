"""MuJoCo checks of the object-aware mapping's DexMV grasps (not timed: the table of bench/RESULTS.md, "MuJoCo
checks of mapped DexMV grasps").

DexMV frames 40-79 mapped onto the built-in Shadow and Schunk SVH (rule C, free wrist, the bottle's convex hull
as the mapping's object: ``Retargeter(hand, "C", wrist="free", object_parts=...)``, as bench_mapping_study.py),
then every 5th converged frame validated end to end by ``validate_grasp`` with MuJoCo, in the camera frame with
the data's gravity (_grasp_fit.dexmv_gravity_dir), on the built-in hand's scene and, with the same q (the joint
names match), on the vendor URDF's. Per frame it prints contacts, force-closure margin, penetration, self-
collision, the MuJoCo numbers, the hand links within 3 mm of the bottle and the human capture's distances that
explain them (thumb tip, finger tips).

    .venv/bin/python bench/bench_mujoco_mapped.py [--every 5] [--rule C] [--frames 40 80] [--hands shadow ...]
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")

import _grasp_fit as gf  # noqa: E402  (bench/, the script's folder)
import numpy as np  # noqa: E402

from hands.robot import load_hand  # noqa: E402
from retarget.validation.hand_geometry import hand_geometry  # noqa: E402
from retarget.validation.mujoco_checks import CheckConfig  # noqa: E402
from retarget.validation.report import MujocoOptions, ValidationOptions, validate_grasp  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
NPZ = SHARED / "human" / "dexmv_relocate_mustard.npz"
OBJ = SHARED / "human" / "dexmv_mustard_bottle_centered.obj"
HANDS = ("shadow", "schunk_svh")
FRAMES = (40, 80)
TIPS = (4, 8, 12, 16, 20)  # human thumb, index, middle, ring, little tips


def near_links(hand, q, T_ww, bottle, T_wo, within=0.003) -> dict[str, float]:
    """{link: min signed distance (m)} of the hand links whose collision samples come within ``within`` of the bottle."""
    geo = hand_geometry(hand, 0.002)
    pts, idx = geo.surface_points(geo.poses(q, T_ww))
    sd, _ = bottle.signed_distance_and_gradient(pts, T_wo)
    out: dict[str, float] = {}
    for sh in geo.shapes:
        m = idx == sh.index
        if m.any():
            out[sh.link] = min(out.get(sh.link, np.inf), float(sd[m].min()))
    return {k: v for k, v in sorted(out.items(), key=lambda kv: kv[1]) if v <= within}


def row(rep) -> str:
    d, mj = rep.to_dict(), rep.mujoco
    fc = "-" if d["fc_margin"] is None else f"{d['fc_margin']:+.3f}"
    return (f"contacts {d['n_contacts']:2d}  fc {fc:>6s}  pen {d['max_penetration_mm']:4.1f} mm "
            f"{d['penetration_volume_cm3']:5.2f} cm3  self {int(d['self_collision'])}  "
            f"mj-contacts {mj.execution.contacts.count:2d}  dist {mj.disturbance.worst_translation_m * 1000:7.0f} mm "
            f"{mj.disturbance.worst_rotation_deg:5.0f} deg  lift {mj.lift.object_lift_m * 1000:6.0f} mm  "
            f"grav {mj.gravity.displacement_m * 1000:6.0f} mm  {mj.execution.pregrasp_mode:8s} "
            f"{'PASS' if rep.passed else 'fail'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--rule", default="C")
    ap.add_argument("--frames", type=int, nargs=2, default=FRAMES, metavar=("START", "STOP"))
    ap.add_argument("--hands", nargs="*", default=list(HANDS))
    args = ap.parse_args()
    from retarget.mapping import ConvexParts, Retargeter
    from transfer.objects import load_object

    kp = np.load(NPZ)["keypoints_cam"]
    T_wo = gf.dexmv_object_poses(NPZ)
    g = gf.dexmv_gravity_dir(NPZ)
    bottle = load_object(OBJ)
    parts = ConvexParts.from_meshes([bottle.mesh])
    a, b = args.frames
    for name in args.hands:
        hand = load_hand(name)
        vendor = load_hand(name, model="vendor", vendor_dir=SHARED / "hands")
        same = tuple(vendor.joint_names) == tuple(hand.joint_names)
        t0 = time.perf_counter()
        rt = Retargeter(hand, args.rule, wrist="free", object_parts=parts)
        t1 = time.perf_counter()
        seq = rt.map_sequence(kp[a:b], T_wo[a:b])
        t2 = time.perf_counter()
        conv = np.asarray(seq.converged, bool)
        print(f"\n== {name} rule {args.rule}: build {t1 - t0:.1f} s, map {t2 - t1:.1f} s, converged "
              f"{conv.sum()}/{len(conv)}; vendor joint names match: {same}")
        for f in range(a, b, args.every):
            i = f - a
            if not conv[i]:
                print(f"{f}: not converged ({seq.reasons[i]})")
                continue
            q, T_ww = seq.q[i], seq.T_world_wrist[i]
            sd_h, _ = bottle.signed_distance_and_gradient(kp[f], T_wo[f])
            for label, h in (("built-in", hand), ("vendor", vendor) if same else (None, None)):
                if h is None:
                    continue
                rep = validate_grasp(h, q, T_ww, bottle, T_wo[f], frame=f, options=ValidationOptions(mu=1.0),
                                     mujoco=MujocoOptions(config=CheckConfig()), gravity_dir=g)
                print(f"{f} {label:8s} {row(rep)}")
            near = near_links(hand, q, T_ww, bottle, T_wo[f])
            print(f"   links within 3 mm: {', '.join(f'{k} {v * 1000:.1f}' for k, v in near.items()) or 'none'}; "
                  f"human tips (thumb..little) {np.round(sd_h[list(TIPS)] * 1000).astype(int).tolist()} mm")


if __name__ == "__main__":
    main()
