"""Throughput and memory of `retarget dataset build`.

  --case dexmv   the DexMV contact frames 40–52 (the bottle) on three hands, rule C: annotations per second with
                 the local process pool and with Ray on a local instance (same shards); ../shared needed.
  --case scale   N synthetic annotations (the hand model's power grasps on fitted handles, one handle per entry,
                 three hands, --mapping-only): the driver's and the workers' resident memory sampled every second
                 while the build runs, to show it does not grow with the number of annotations.

    .venv/bin/python bench/bench_dataset.py --case dexmv [--no-mujoco] [--engines local ray] [--refine] [--with-ycb]
    .venv/bin/python bench/bench_dataset.py --case scale --annotations 10000
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from retarget.refinement.dexmv import dexmv_manifest_entry
from retarget.study.grasps import manifest_toml

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
HANDS = ["schunk_svh", "shadow", "inspire"]


def rss_tree_mb(pid: int) -> tuple[float, float]:
    """(driver RSS, sum of its descendants' RSS) in MB, from /proc."""
    def rss(p):
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
        except OSError:
            pass
        return 0.0

    children, stack = [], [pid]
    while stack:
        p = stack.pop()
        try:
            kids = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            kids = []
        children += [int(k) for k in kids]
        stack += [int(k) for k in kids]
    return rss(pid), sum(rss(c) for c in children)


def run_build(args_list, out: Path, sample: bool = False) -> dict:
    cmd = [str(ROOT / ".venv" / "bin" / "retarget"), "dataset", "build", *args_list, "--out", str(out), "--json"]
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    samples = []

    def sampler():
        while proc.poll() is None:
            rows = sum(1 for _ in open(out / "done.log")) if (out / "done.log").exists() else 0
            samples.append((time.perf_counter() - t0, rows, *rss_tree_mb(proc.pid)))
            time.sleep(1.0)

    th = threading.Thread(target=sampler, daemon=True)
    if sample:
        th.start()
    stdout, _ = proc.communicate()
    if sample:
        th.join()
    if proc.returncode != 0:
        raise SystemExit(f"build failed ({proc.returncode}): {' '.join(cmd)}")
    rep = json.loads(stdout.strip().splitlines()[-1])
    rep["wall_s"] = time.perf_counter() - t0
    rep["annotations_per_s"] = rep["annotations"] / rep["wall_s"]
    rep["samples"] = samples
    return rep


def dexmv_manifest(folder: Path) -> Path:
    human = SHARED / "human"
    if not human.is_dir():
        raise SystemExit(f"{human} missing: the dexmv case reads ../shared")
    path = folder / "dexmv.toml"
    path.write_text(manifest_toml([dexmv_manifest_entry(human, "40:53")]))
    return path


def ycb_entries(folder: Path) -> str:
    """Manifest entries of the refinement issue's human grasps: the hand model fitted onto six YCB scans (power and
    precision), exactly bench_refinement.py's set and cache (:func:`bench_refinement.ycb_grasps`), each in its
    object's frame."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_refinement import SHARED as DATA
    from bench_refinement import ycb_grasps

    np.save(folder / "identity.npy", np.eye(4))
    out = []
    for oid, _, gt, keypoints, _ in ycb_grasps():
        kp = folder / f"{oid}_{gt}.npy"
        np.save(kp, np.asarray(keypoints)[None])
        out.append({"name": f"{oid}_{gt}", "keypoints": str(kp),
                    "object": str(DATA / "objects" / "ycb" / oid / "textured.obj"),
                    "T_world_object": str(folder / "identity.npy"), "gravity_dir": [0.0, 0.0, -1.0],
                    "category": oid.split("_", 1)[1], "intent": "use"})
    return manifest_toml(out)


def handle_manifest(folder: Path, entries: int, frames: int) -> Path:
    sys.path.insert(0, str(ROOT))
    from retarget.study.handle import closed_hand, handle_grasp

    grasps = []
    for i, c in enumerate(np.linspace(0.5, 0.65, entries)):
        sub = folder / f"h{i:04d}"
        g = handle_grasp(sub, closure=float(c), name=f"handle{i:04d}")
        np.save(sub / "kp.npy", np.stack([closed_hand(float(c) + 0.002 * j) for j in range(frames)]))
        np.save(sub / "pose.npy", g.T_world_object)
        grasps.append({"name": f"h{i:04d}", "keypoints": str(sub / "kp.npy"), "object": str(g.object_path),
                       "T_world_object": str(sub / "pose.npy"), "category": ["hammer", "knife", "drill"][i % 3],
                       "intent": "use"})
    path = folder / "handles.toml"
    path.write_text(manifest_toml(grasps))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", choices=["dexmv", "scale"], required=True)
    ap.add_argument("--engines", nargs="+", default=["local", "ray"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-mujoco", action="store_true")
    ap.add_argument("--no-object-term", action="store_true")
    ap.add_argument("--annotations", type=int, default=10000)
    ap.add_argument("--refine", action="store_true", help="dexmv case: refine every grasp (closed-loop MuJoCo)")
    ap.add_argument("--with-ycb", action="store_true",
                    help="dexmv case: add the human grasps synthesised on six YCB scans (power + precision)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "out"))
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_dataset_"))
    results = {}
    try:
        if args.case == "dexmv":
            manifest = dexmv_manifest(work)
            if args.with_ycb:
                manifest.write_text(manifest.read_text() + "\n" + ycb_entries(work))
            flags = [str(manifest), "--hands", *HANDS, "--rules", "C", "--workers", str(args.workers),
                     "--shard-size", "2"] + (["--no-mujoco"] if args.no_mujoco else []) + \
                    (["--no-object-term"] if args.no_object_term else []) + (["--refine"] if args.refine else [])
            for engine in args.engines:
                rep = run_build(flags + ["--engine", engine], work / f"ds_{engine}")
                rep.pop("samples")
                results[engine] = rep
                print(f"{engine}: {rep['annotations']} annotations ({rep['failed']} failed) in {rep['wall_s']:.1f} s "
                      f"= {rep['annotations_per_s']:.3f} /s", flush=True)
        else:
            per_hand = -(-args.annotations // len(HANDS))
            frames = 50
            manifest = handle_manifest(work, -(-per_hand // frames), frames)
            rep = run_build([str(manifest), "--hands", *HANDS, "--rules", "C", "--workers", str(args.workers),
                             "--shard-size", "50", "--mapping-only", "--no-object-term"], work / "ds", sample=True)
            s = np.array([x for x in rep.pop("samples") if x[1] > 0])  # after the first shard: warm workers
            results["scale"] = rep
            if len(s):
                q = [s[int(f * (len(s) - 1))] for f in (0.1, 0.5, 1.0)]
                rep["rss_mb_at_10_50_100pct"] = [[round(x[2], 1), round(x[3], 1)] for x in q]
                rep["driver_rss_mb_min_max"] = [float(s[:, 2].min()), float(s[:, 2].max())]
                rep["workers_rss_mb_min_max"] = [float(s[:, 3].min()), float(s[:, 3].max())]
            print(json.dumps(rep, indent=1))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / f"dataset_{args.case}.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
