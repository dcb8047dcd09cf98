"""Refinement of mapped human grasps on every built-in hand: hold fraction in MuJoCo, penetration, force closure,
fingertip displacement, time per grasp (bench/RESULTS.md, "Refinement").

Grasp set: the DexMV frames where the capture touches the bottle with three or more fingers
(retarget.refinement.dexmv.DEXMV_GRASP_FRAMES: 41-52 and 80), mapped with the object-aware mapping
(``Retargeter(hand, "C", wrist="free", object_parts=<bottle hull>)``, as bench_mujoco_mapped.py; mapped poses
cached under /tmp/retarget_refine_cache, never in the repository), then ``refine_grasps`` with the capture's
contact intent, in the camera frame with the data's gravity. Independent checks of the same refined q on the
vendor URDF (../shared/data/hands): penetration against the bottle's convex hull (voxel check of
retarget.validation.penetration) and the same closed-loop MuJoCo execution on the vendor model's scene.

Human grasps on YCB objects (``--ycb``): ``transfer.grasp_synthesis.synthesize_grasp`` (the project's human hand
model fitted onto the scan, power and precision) on six objects (:data:`YCB`), in each object's own frame
(z up, gravity −z); mapped without the object (``Retargeter(hand, "C", wrist="free")``: one problem per hand,
no per-object compile; the refinement's penetration term takes the hand out of the object), then refined with the
synthesis's contact intent (its keypoints near the surface). Human grasps cached under /tmp too.

    .venv/bin/python bench/bench_refinement.py [--hands shadow ...] [--frames 41 42 ...] [--no-vendor] [--ycb]
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np  # noqa: E402
from _tables import held_figures  # noqa: E402  (bench/, the script's folder)

from hands.robot import load_hand  # noqa: E402
from retarget.refinement import RefineOptions, refine_grasps  # noqa: E402
from retarget.refinement.dexmv import DEXMV_GRASP_FRAMES, dexmv_gravity_dir, dexmv_object_poses  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
NPZ = SHARED / "human" / "dexmv_relocate_mustard.npz"
OBJ = SHARED / "human" / "dexmv_mustard_bottle_centered.obj"
HANDS = ("schunk_svh", "shadow", "inspire", "allegro", "leap")
CACHE = Path("/tmp/retarget_refine_cache")
YCB = ("021_bleach_cleanser", "022_windex_bottle", "025_mug", "035_power_drill", "048_hammer", "044_flat_screwdriver")


def ycb_grasps():
    """[(object id, ToolObject, grasp type, keypoints (21,3) object frame, usable)] of the synthesised human grasps."""
    from transfer.objects import load_object

    CACHE.mkdir(exist_ok=True)
    out = []
    for oid in YCB:
        obj = load_object(SHARED / "objects" / "ycb" / oid / "textured.obj")
        for gt in ("power", "precision"):
            path = CACHE / f"human_{oid}_{gt}.npz"
            if not path.is_file():
                from transfer.grasp_synthesis import synthesize_grasp

                g = synthesize_grasp(obj, gt)
                np.savez(path, keypoints=g.keypoints, success=g.success, summary=g.summary())
            z = np.load(path)
            out.append((oid, obj, gt, z["keypoints"], bool(z["success"])))
    return out


def ycb_rows(name, grasps):
    """refine_grasps on every synthesised YCB grasp of one hand: (summary, per-grasp labels)."""
    from retarget.mapping import Retargeter

    hand = load_hand(name)
    kp = np.stack([g[3] for g in grasps])
    seq = Retargeter(hand, "C", wrist="free").map_sequence(kp)
    records = []
    for i, (oid, obj, gt, k, usable) in enumerate(grasps):
        mapped = {"q": seq.q[i:i + 1], "T_world_wrist": seq.T_world_wrist[i:i + 1], "converged": seq.converged[i:i + 1]}
        r = refine_grasps(hand, mapped, obj, np.eye(4), keypoints=k[None], options=RefineOptions(progress=False))
        d = r.summary()["per_frame"][0]
        d.update(object=oid, grasp_type=gt, human_usable=usable)
        records.append(d)
    return records


def mapped_frames(hand, frames, kp, T_wo, parts):
    """The object-aware mapping of ``frames`` (cached .npz per hand and frame set)."""
    CACHE.mkdir(exist_ok=True)
    path = CACHE / f"{hand.name}_dexmv_{'-'.join(map(str, frames))}.npz"
    if not path.is_file():
        from retarget.mapping import Retargeter

        rt = Retargeter(hand, "C", wrist="free", object_parts=parts)
        rt.map_sequence(kp[list(frames)], T_wo[list(frames)]).save_npz(path)
    from retarget.validation.batch import load_grasp_file

    return load_grasp_file(path)


def vendor_checks(name, result, bottle, hull, T_wo, g):
    """(held on the vendor model, max penetration against the convex hull m) of the refined grasps."""
    from retarget.refinement.execute import execute_refined
    from retarget.refinement.refine import _scene
    from retarget.validation.penetration import penetration

    vendor = load_hand(name, model="vendor", vendor_dir=SHARED / "hands")
    if tuple(vendor.joint_names) != tuple(result.joint_names):
        return None, None
    scene = _scene(vendor, bottle, g)
    held, pen = [], []
    for x, T in zip(result.grasps, T_wo):
        if not x.refined:
            continue
        pen.append(penetration(vendor, x.q, x.T_world_wrist, hull, T).max_depth_m)
        held.append(execute_refined(scene, x.q, x.T_world_wrist, T, x.contact_links).passed)
    return held, pen


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hands", nargs="*", default=list(HANDS))
    ap.add_argument("--frames", nargs="*", type=int, default=list(DEXMV_GRASP_FRAMES))
    ap.add_argument("--no-vendor", action="store_true")
    ap.add_argument("--json", help="write every per-frame record here")
    ap.add_argument("--ycb", action="store_true", help="the synthesised human grasps on six YCB objects instead")
    ap.add_argument("--table-from", metavar="JSON", help="print the YCB table of a --ycb --json run again")
    args = ap.parse_args()
    from retarget.mapping import ConvexParts
    from transfer.objects import load_object, object_from_mesh

    if args.table_from:
        for name, rec in json.loads(Path(args.table_from).read_text()).items():
            print(ycb_row(name, rec))
        return None
    if args.ycb:
        return main_ycb(args)
    kp = np.load(NPZ)["keypoints_cam"]
    T_all = dexmv_object_poses(NPZ)
    g = dexmv_gravity_dir(NPZ)
    bottle = load_object(OBJ)
    hull = object_from_mesh(bottle.mesh.convex_hull, name="bottle_hull")
    parts = ConvexParts.from_meshes([bottle.mesh])
    frames = list(args.frames)
    T_wo = T_all[frames]
    records = {}
    print("| hand | grasps | mapped converged | refined | held (every MuJoCo check) | held by re-seat | FC margin > 0 "
          "(refined q) | FC margin > 0 (settled, held) | max pen. mm (refined q) | max pen. mm (settled, held) "
          "| self-coll. (refined q / settled) | mean tip displ. mm | ms/grasp wall / CPU (median) | vendor held "
          "| vendor hull pen. mm |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.hands:
        hand = load_hand(name)
        t0 = time.perf_counter()
        mapped = mapped_frames(hand, frames, kp, T_all, parts)
        t_map = time.perf_counter() - t0
        res = refine_grasps(hand, mapped, bottle, T_wo, keypoints=kp[frames], gravity_dir=g,
                            options=RefineOptions(progress=False))
        s = res.summary()
        for x, f in zip(s["per_frame"], frames):
            x["dexmv_frame"] = f
        records[name] = s
        v_held, v_pen = (None, None) if args.no_vendor else vendor_checks(name, res, bottle, hull, T_wo, g)
        n = s["frames"]
        conv = int(np.sum(mapped["converged"]))
        fc_pos = sum((x["fc_margin"] or 0) > 0 for x in s["per_frame"])
        sc = f"{sum(x['self_collision'] for x in s['per_frame'])} / " \
             f"{sum(bool(x.get('settled_self_collision')) for x in s['per_frame'])}"
        vh = "-" if v_held is None else f"{sum(v_held)}/{len(v_held)}"
        vp = "-" if not v_pen else f"{1000 * max(v_pen):.2f}"
        mp = "-" if s["max_penetration_mm"] is None else f"{s['max_penetration_mm']:.2f}"
        smp = "-" if s["settled_max_penetration_mm"] is None else f"{s['settled_max_penetration_mm']:.2f}"
        td = "-" if s["mean_tip_displacement_mm"] is None else f"{s['mean_tip_displacement_mm']:.1f}"
        held, by_seat, s_fc, _, _ = held_figures(s["per_frame"])
        print(f"| {name} | {n} | {conv}/{n} | {round(s['refined_fraction'] * n)}/{n} | "
              f"{round(s['hold_fraction'] * n)}/{n} ({100 * s['hold_fraction']:.0f} %) | {by_seat} | {fc_pos}/{n} | "
              f"{s_fc}/{len(held)} | {mp} | {smp} | {sc} | {td} | {s['ms_per_grasp']:.0f} / {s['cpu_ms_per_grasp']:.0f} "
              f"| {vh} | {vp} |", flush=True)
        for x in s["per_frame"]:
            print(f"    {x['dexmv_frame']}: {x['status']} [{x['strategy']}, {x['attempts']} attempts]: {x['reason']} "
                  f"(fc {x['fc_margin']}, settled fc {x['settled_fc_margin']}, pen {x['max_penetration_mm']} mm, "
                  f"settled pen {x['settled_max_penetration_mm']} mm, tips {x['tip_displacement_mm']} mm, wrist "
                  f"{x['wrist_turn_deg']}° {x['wrist_shift_mm']} mm, {x['ms']:.0f} ms)", flush=True)
        print(f"    (mapping {t_map:.0f} s for the set, cached after the first run)", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(records, indent=1))


def ycb_row(name: str, rec: list[dict]) -> str:
    """The YCB table's row of one hand from its per-grasp records."""
    n = len(rec)
    ref = [x for x in rec if x["status"] in ("held", "refined", "not_held")]
    held, by_seat, held_fc, pen, tips = held_figures(ref)
    spen = [x["settled_max_penetration_mm"] for x in held if x["settled_max_penetration_mm"] is not None]
    return (f"| {name} | {n} | {len(ref)}/{n} | {len(held)}/{n} ({100 * len(held) / n:.0f} %) | "
            f"{by_seat} | {sum((x['fc_margin'] or 0) > 0 for x in rec)}/{n} | {held_fc}/{len(held)} | "
            f"{pen} | {max(spen) if spen else '-'} | {sum(x['self_collision'] for x in rec)} / "
            f"{sum(bool(x.get('settled_self_collision')) for x in rec)} | "
            f"{tips:.1f} | {np.median([x['ms'] for x in rec]):.0f} / {_cpu(rec)} |")


def _cpu(rec: list[dict]) -> str:
    """The median CPU ms per grasp ('-' in records written before it was recorded)."""
    cpu = [x["cpu_ms"] for x in rec if x.get("cpu_ms") is not None]
    return f"{np.median(cpu):.0f}" if cpu else "-"


def main_ycb(args) -> None:
    grasps = ycb_grasps()
    print(f"human grasps: {sum(g[4] for g in grasps)}/{len(grasps)} usable (synthesis verdict)")
    print("| hand | grasps | refined | held (every MuJoCo check) | held by re-seat | FC margin > 0 (refined q) "
          "| FC margin > 0 (settled, held) | max pen. mm (refined q) | max pen. mm (settled, held) "
          "| self-coll. (refined q / settled) | mean tip displ. mm | ms/grasp wall / CPU (median) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    records = {}
    for name in args.hands:
        rec = ycb_rows(name, grasps)
        records[name] = rec
        print(ycb_row(name, rec), flush=True)
        for x in rec:
            print(f"    {x['object']} {x['grasp_type']}: {x['status']} [{x['strategy']}, {x['attempts']} attempts]: "
                  f"{x['reason']} (fc {x['fc_margin']}, settled fc {x['settled_fc_margin']}, pen "
                  f"{x['max_penetration_mm']} mm, settled pen {x['settled_max_penetration_mm']} mm, tips "
                  f"{x['tip_displacement_mm']} mm, {x['ms']:.0f} ms)", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(records, indent=1))


if __name__ == "__main__":
    main()
