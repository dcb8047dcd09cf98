"""Object-aware mapping: per-frame speed and quality, a second object on a warm hand, cold-cache start-up.

    .venv/bin/python bench/bench_mapping_object.py [--hands shadow ...] [--parts frames second cold nonconvex]
        [--json OUT.json] [--seeds 0 1 2] [--frames 12] [--scale 1]

- frames: DexMV frames 40–79 with the mustard bottle (../shared/data/human/dexmv_relocate_mustard.npz, keys
  keypoints_cam + mustard_pose_cam; mesh dexmv_mustard_bottle_centered.obj as one convex hull, the model of the
  mapping study in bench/RESULTS.md), rule C, free wrist, default scale: converged fraction, mean keypoint error,
  median ms per frame (as `retarget map --json` reports it), the mean over frames of the maximum penetration of
  the robot's collision geometry into the hull (retarget.validation.penetration, 4 mm voxels), and the same
  frames without the object (object-free speed).
- second: on a warm hand (a first Retargeter with the bottle has mapped a frame), the seconds from building a
  Retargeter with another YCB scan (025_mug, its V-HACD decomposition) to its first mapped frame, and whether
  anything was compiled.
- cold: for every built-in hand, `retarget map` of one DexMV frame with --object (YCB 021_bleach_cleanser, its
  V-HACD parts) --object-pose (the DexMV bottle pose) --self-collision in a fresh process with an empty
  RETARGET_CACHE_DIR, under /usr/bin/time -v: wall seconds from start to exit and peak resident memory.
- nonconvex (issue 11's non-convex acceptance; cases from tests/_nonconvex_support.py, as
  tests/retarget/mapping/test_mapping_nonconvex.py): on the YCB scans' V-HACD decompositions (048_hammer,
  025_mug), rule C, free wrist, ``--scale`` (default 1: the human grasp is made at the object's real size), with the
  retarget contact correction of the targets on (the default) and off; "real depth" is the deepest hand collision
  surface sample (2 mm) inside any part's exact planes.
  hammer: for each ``--seeds`` seed a human power grasp made with the human hand model
  (transfer.grasp_synthesis.synthesize_grasp(load_object(048_hammer), "power", seed)) and ``--frames`` frames of its
  fingers opening up to 8 deg and closing back; mapped without the object, with the decomposition and with the single
  hull: converged fraction, mean keypoint error (against the targets aimed at) and capture error (against the
  human keypoints), max/mean real depth; the tests' robot-pose hammer case too.
  mug: the human hand model pointing (index straight, the others curled) slides along its index axis until the
  index tip is at the centre of the handle's opening (16 frames, the last 4 held); the robot index tip over the
  held frames: distance to the human's tip, signed distance to the hull (< 0: inside it), real depth; the tests'
  robot-pose mug case too (each hand's own forward kinematics, solved with 16 restarts).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
FIVE = ("schunk_svh", "shadow", "inspire", "allegro", "leap")


def dexmv(frames=slice(40, 80)):
    from transfer.objects import nearest_rotation

    z = np.load(SHARED / "human" / "dexmv_relocate_mustard.npz")
    k = z["keypoints_cam"][frames]
    T = np.tile(np.eye(4), (len(k), 1, 1))
    T[:, :3, :] = z["mustard_pose_cam"][frames]
    T[:, :3, :3] = [nearest_rotation(R, "DexMV bottle pose") for R in T[:, :3, :3]]
    return k, T


def per_frame(hands) -> list[dict]:
    from hands.robot import load_hand
    from retarget.mapping import ConvexParts, Retargeter
    from retarget.validation.penetration import penetration
    from transfer.objects import load_object, object_from_mesh

    k, T_wo = dexmv()
    bottle = load_object(SHARED / "human" / "dexmv_mustard_bottle_centered.obj")
    hull = object_from_mesh(bottle.mesh.convex_hull, name="mustard_hull")
    parts = ConvexParts.from_meshes([bottle.mesh])
    rows = []
    for name in hands:
        hand = load_hand(name)
        free = Retargeter(hand, "C", wrist="free").map_sequence(k).summary()
        seq = Retargeter(hand, "C", wrist="free", object_parts=parts).map_sequence(k, T_wo)
        s = seq.summary()
        pen = [penetration(hand, seq.q[t], seq.T_world_wrist[t], hull, T_wo[t], voxel=0.004).max_depth_m
               for t in range(len(k)) if np.isfinite(seq.q[t]).all()]
        row = dict(hand=name, converged=s["converged_fraction"], error_mm=s["mean_keypoint_error_mm"],
                   capture_error_mm=s.get("mean_capture_error_mm"), ms_per_frame=s["ms_per_frame"],
                   solver_ms_median=float(np.median(seq.seconds) * 1e3), hull_penetration_mean_max_mm=float(np.mean(pen) * 1e3),
                   hull_penetration_max_mm=float(np.max(pen) * 1e3), free_ms_per_frame=free["ms_per_frame"],
                   free_converged=free["converged_fraction"], free_error_mm=free["mean_keypoint_error_mm"])
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def second_object(name="shadow") -> dict:
    from hands.robot import load_hand
    from retarget.mapping import ConvexParts, Retargeter
    from transfer.objects import load_object

    k, T_wo = dexmv(slice(40, 41))
    hand = load_hand(name)
    bottle = ConvexParts.from_meshes([load_object(SHARED / "human" / "dexmv_mustard_bottle_centered.obj").mesh])
    Retargeter(hand, "C", wrist="free", object_parts=bottle).map_sequence(k, T_wo)  # the warm hand
    tic = time.perf_counter()
    mug = ConvexParts.from_object(load_object(SHARED / "objects" / "ycb" / "025_mug" / "textured.obj"))
    rt = Retargeter(hand, "C", wrist="free", object_parts=mug)
    rt.map_sequence(k, T_wo)
    out = dict(hand=name, object="025_mug", parts=mug.n_parts, method=mug.method,
               seconds_to_first_frame=time.perf_counter() - tic, compiled=rt._compiled.library.compiled_now)
    print(json.dumps(out), flush=True)
    return out


def cold(hands) -> list[dict]:
    k, T_wo = dexmv(slice(40, 41))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        kp, pose = Path(tmp) / "kp.npy", Path(tmp) / "pose.npy"
        np.save(kp, k)
        np.save(pose, T_wo[0])
        obj = SHARED / "objects" / "ycb" / "021_bleach_cleanser" / "textured.obj"
        for name in hands:
            cache = Path(tmp) / f"cache_{name}"
            cache.mkdir()
            env = dict(os.environ, RETARGET_CACHE_DIR=str(cache), MUJOCO_GL="osmesa")
            cmd = ["/usr/bin/time", "-v", str(ROOT / ".venv" / "bin" / "retarget"), "map", str(kp), "--hand", name,
                   "--rule", "C", "--wrist", "free", "--object", str(obj), "--object-pose", str(pose),
                   "--self-collision", "--json"]
            p = subprocess.run(cmd, capture_output=True, text=True, env=env)
            wall = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", p.stderr)
            rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)
            cpu = sum(float(m) for m in re.findall(r"(?:User|System) time \(seconds\): ([\d.]+)", p.stderr))
            secs = (int(wall.group(1) or 0) * 3600 + int(wall.group(2)) * 60 + float(wall.group(3))) if wall else None
            libs = sorted(cache.glob("casadi/*.c"))
            row = dict(hand=name, returncode=p.returncode, wall_s=secs, cpu_s=cpu,
                       peak_rss_mb=int(rss.group(1)) / 1024 if rss else None,
                       generated_c_kb=[round(c.stat().st_size / 1024) for c in libs])
            if p.returncode:
                row["stderr"] = p.stderr[-500:]
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def _nonconvex_support():
    sys.path.insert(0, str(ROOT / "tests"))  # the cases the tests use (tests never import bench/)
    import _nonconvex_support

    return _nonconvex_support


def _mapped_row(ncs, hand, keypoints, parts, exact, scale, contact_targets, label) -> dict:
    tic = time.process_time()
    rt, seq, depth = ncs.map_and_measure(hand, keypoints, parts, exact, scale=scale, contact_targets=contact_targets)
    cap = seq.capture_error if seq.capture_error is not None else seq.keypoint_error
    return dict(hand=hand.name, shape=label, contact_targets=bool(contact_targets and parts is not None),
                frames=len(seq), converged=float(np.mean(seq.converged)),
                error_mm=float(np.nanmean(seq.keypoint_error) * 1e3), capture_error_mm=float(np.nanmean(cap) * 1e3),
                real_depth_max_mm=float(np.nanmax(depth) * 1e3), real_depth_mean_mm=float(np.nanmean(depth) * 1e3),
                ms_per_frame=float(np.median(seq.seconds) * 1e3), cpu_s=time.process_time() - tic,
                _rt=rt, _seq=seq, _depth=depth)


def _public(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith("_")}


def nonconvex(hands, seeds=(0, 1, 2), frames: int = 12, scale: float = 1.0) -> dict:
    from hands.robot import load_hand
    from transfer.objects import load_object

    ncs = _nonconvex_support()
    ycb = SHARED / "objects" / "ycb"
    hammer = ncs.HammerParts.load(ycb / "048_hammer" / "textured.obj")
    obj = load_object(ycb / "048_hammer" / "textured.obj")
    grasps = [ncs.hammer_sequence(obj, hammer, seed=s, frames=frames) for s in seeds]
    out = dict(scale=scale, hammer_grasps=[dict(seed=g.seed, contacts=f"{g.n_contacts}/{g.n_contact_samples}",
                                                scan_penetration_mm=g.grasp_penetration * 1e3, on_handle=g.on_handle,
                                                real_shape_gap_mm=g.human_gap * 1e3, synthesis_s=g.seconds)
                                           for g in grasps],
               hammer=[], hammer_robot_pose=[], mug=[], mug_robot_pose=[])
    for g in out["hammer_grasps"]:
        print(json.dumps(g), flush=True)
    keypoints = [g.keypoints for g in grasps]
    for name in hands:
        hand = load_hand(name)
        for label, parts, ct in (("free", None, True), ("decomposition", hammer.dec, True),
                                 ("decomposition", hammer.dec, False), ("hull", hammer.hull, True),
                                 ("hull", hammer.hull, False)):
            rows = [_mapped_row(ncs, hand, k, parts, hammer.exact, scale, ct, label) for k in keypoints]
            w = np.array([r["frames"] for r in rows], float)
            row = dict(rows[0], frames=int(w.sum()), cpu_s=sum(r["cpu_s"] for r in rows),
                       real_depth_max_mm=max(r["real_depth_max_mm"] for r in rows),
                       **{k: float(np.average([r[k] for r in rows], weights=w))
                          for k in ("converged", "error_mm", "capture_error_mm", "real_depth_mean_mm", "ms_per_frame")})
            out["hammer"].append(_public(row))
            print(json.dumps(out["hammer"][-1]), flush=True)
        try:
            case = ncs.robot_hammer_case(hand, hammer)
            free = ncs.solve_robot_hammer(case, None, hammer.exact)
            dec = ncs.solve_robot_hammer(case, hammer.dec, hammer.exact)
            r = dict(hand=name, placement_gap_mm=case.gap * 1e3, free_converged=free[0], free_error_mm=free[1] * 1e3,
                     converged=dec[0], error_mm=dec[1] * 1e3, real_depth_max_mm=dec[2] * 1e3)
        except ValueError as e:
            r = dict(hand=name, error=str(e))
        out["hammer_robot_pose"].append(r)
        print(json.dumps(r), flush=True)
    mug = ncs.MugParts.load(ycb / "025_mug" / "textured.obj")
    human = ncs.human_mug_case(mug)
    hold = 4
    out["mug_opening"] = dict(centre_m=mug.opening.centre.tolist(), clearance_mm=mug.opening.clearance * 1e3,
                              hull_depth_mm=mug.opening.hull_depth * 1e3)
    out["mug_human"] = dict(tip_from_centre_mm=human.tip_from_centre * 1e3, tip_clearance_mm=human.tip_clearance * 1e3,
                            tip_hull_depth_mm=human.tip_hull_depth * 1e3, human_gap_mm=human.human_gap * 1e3,
                            approach_gap_mm=human.approach_gap * 1e3, frames=len(human.keypoints), held_frames=hold)
    print(json.dumps(out["mug_human"]), flush=True)
    for name in hands:
        hand = load_hand(name)
        for label, parts, ct in (("free", None, True), ("decomposition", mug.dec, True),
                                 ("decomposition", mug.dec, False), ("hull", mug.hull, True)):
            row = _mapped_row(ncs, hand, human.keypoints, parts, mug.exact, scale, ct, label)
            rt, seq = row["_rt"], row["_seq"]
            i = list(seq.keypoint_names).index("index_tip")
            T = len(seq)
            tips = np.array([ncs.robot_keypoints(rt, seq, t)[i] for t in range(T - hold, T)])
            human_tip = human.keypoints[T - hold:, 8]
            row.update(tip_from_human_mm=float(np.mean(np.linalg.norm(tips - human_tip, axis=1)) * 1e3),
                       tip_hull_sd_mm=float(np.mean(mug.hull.signed_distance(tips)) * 1e3),
                       tip_real_sd_mm=float(np.mean(mug.exact.signed_distance(tips)) * 1e3),
                       held_real_depth_max_mm=float(np.nanmax(row["_depth"][T - hold:]) * 1e3))
            row["in_opening"] = bool(row["tip_hull_sd_mm"] < -10 and row["held_real_depth_max_mm"] <= 1.0)
            out["mug"].append(_public(row))
            print(json.dumps(out["mug"][-1]), flush=True)
        case = ncs.robot_mug_case(hand, mug)
        for label, parts in (("decomposition", mug.dec), ("hull", mug.hull)):
            r = dict(hand=name, shape=label, pose_depth_mm=case.depth * 1e3,
                     **{k: v * 1e3 if isinstance(v, float) else v
                        for k, v in ncs.solve_robot_mug(case, parts, mug).items()})
            out["mug_robot_pose"].append(r)
            print(json.dumps(r), flush=True)
    return out


def _section(caption: str, header: str, rows: list[str]) -> list[str]:
    """A caption and a markdown table (its separator from the header's column count)."""
    return ["", caption, "", header, "|" + "---|" * (header.count("|") - 1), *rows]


def _ct(row: dict) -> str:
    return "-" if row["shape"] == "free" else "on" if row["contact_targets"] else "off"


def nonconvex_markdown(nc: dict) -> str:
    """The RESULTS.md tables of a ``nonconvex`` run (its JSON rows)."""
    f = lambda v, d=2: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
    lines = ["Hammer grasps (human hand model): " + "; ".join(
        f"seed {g['seed']}: {g['contacts']} contacts, on the handle: {g['on_handle']}, scan penetration "
        f"{f(g['scan_penetration_mm'])} mm, capsule gap to the V-HACD shape {f(g['real_shape_gap_mm'])} mm"
        for g in nc["hammer_grasps"]), "",
        "| hand | object | contact targets | conv | err mm | capture err mm | capture err − free mm | real depth max / mean mm "
        "| ms/frame | met |", "|---|---|---|---|---|---|---|---|---|---|"]
    free = {r["hand"]: r for r in nc["hammer"] if r["shape"] == "free"}
    for r in nc["hammer"]:
        d = r["capture_error_mm"] - free[r["hand"]]["capture_error_mm"]
        met = "" if r["shape"] == "free" else ("yes" if r["converged"] >= 0.95 and d <= 5.0
                                               and r["real_depth_max_mm"] <= 1.0 else "no")
        lines.append(f"| {r['hand']} | {r['shape']} | {_ct(r)} | {f(r['converged'], 3)} "
                     f"| {f(r['error_mm'])} | {f(r['capture_error_mm'])} | {'' if r['shape'] == 'free' else f(d)} "
                     f"| {f(r['real_depth_max_mm'])} / {f(r['real_depth_mean_mm'])} | {f(r['ms_per_frame'])} | {met} |")
    lines += _section("Hammer, the tests' robot-pose case (the hand's own forward kinematics, 10 frames):",
                      "| hand | placement gap mm | free conv / err mm | decomposition conv / err mm | real depth max mm |",
                      [f"| {r['hand']} | {r['error']} | | | |" if "error" in r else
                       f"| {r['hand']} | {f(r['placement_gap_mm'])} | {f(r['free_converged'], 3)} / "
                       f"{f(r['free_error_mm'])} | {f(r['converged'], 3)} / {f(r['error_mm'])} "
                       f"| {f(r['real_depth_max_mm'])} |" for r in nc["hammer_robot_pose"]])
    m, o = nc["mug_human"], nc["mug_opening"]
    lines += _section(
        f"Mug handle opening: clearance {f(o['clearance_mm'])} mm (the largest sphere there), {f(o['hull_depth_mm'])} "
        f"mm inside the hull. Human hand model (pointing, {m['frames']} frames, the last {m['held_frames']} held): "
        f"index tip {f(m['tip_from_centre_mm'])} mm from the centre, its capsules {f(m['approach_gap_mm'])} mm clear "
        "of the real shape over all frames. Robot index tip over the held frames:",
        "| hand | object | contact targets | tip from human tip mm | tip signed distance to hull mm | tip real sd mm "
        "| real depth max (held) mm | in the opening |",
        [f"| {r['hand']} | {r['shape']} | {_ct(r)} | {f(r['tip_from_human_mm'])} | {f(r['tip_hull_sd_mm'])} "
         f"| {f(r['tip_real_sd_mm'])} | {f(r['held_real_depth_max_mm'])} | {'yes' if r['in_opening'] else 'no'} |"
         for r in nc["mug"]])
    lines += _section("Mug, the tests' robot-pose case (each hand's own pose through the opening, 16 restarts):",
                      "| hand | pose's own real depth mm | object | status | tip err mm | tip sd to hull mm "
                      "| real depth mm |",
                      [f"| {r['hand']} | {f(r['pose_depth_mm'])} | {r['shape']} | {r['status']} | {f(r['tip_error'])} "
                       f"| {f(r['tip_hull_sd'])} | {f(r['depth'])} |" for r in nc["mug_robot_pose"]])
    return "\n".join(lines)


def main() -> None:
    from hands.robot.builtin import BUILTIN_NAMES

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hands", nargs="*", default=list(FIVE))
    ap.add_argument("--cold-hands", nargs="*", default=list(BUILTIN_NAMES))
    ap.add_argument("--parts", nargs="*", default=["frames", "second", "cold"])
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2], help="nonconvex: hammer grasp seeds")
    ap.add_argument("--frames", type=int, default=12, help="nonconvex: frames per hammer grasp")
    ap.add_argument("--scale", type=float, default=1.0, help="nonconvex: the retargeter's scale")
    args = ap.parse_args()
    out = {}
    if "frames" in args.parts:
        out["frames"] = per_frame(args.hands)
    if "second" in args.parts:
        out["second"] = second_object()
    if "cold" in args.parts:
        out["cold"] = cold(args.cold_hands)
    if "nonconvex" in args.parts:
        out["nonconvex"] = nonconvex(args.hands, tuple(args.seeds), args.frames, args.scale)
        print(nonconvex_markdown(out["nonconvex"]), flush=True)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    sys.exit(main())
