"""Object-aware mapping: per-frame speed and quality, a second object on a warm hand, cold-cache start-up.

    .venv/bin/python bench/bench_mapping_object.py [--hands shadow ...] [--parts frames second cold]
        [--json OUT.json]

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


def main() -> None:
    from hands.robot.builtin import BUILTIN_NAMES

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hands", nargs="*", default=list(FIVE))
    ap.add_argument("--cold-hands", nargs="*", default=list(BUILTIN_NAMES))
    ap.add_argument("--parts", nargs="*", default=["frames", "second", "cold"])
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    out = {}
    if "frames" in args.parts:
        out["frames"] = per_frame(args.hands)
    if "second" in args.parts:
        out["second"] = second_object()
    if "cold" in args.parts:
        out["cold"] = cold(args.cold_hands)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    sys.exit(main())
