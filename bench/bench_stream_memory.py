"""Peak memory and time of `retarget map --out` on long sequences: does streaming keep memory bounded?

Each run is a fresh `retarget map` process (its peak RSS from wait4's ru_maxrss) on a synthetic sequence: the
project's human-model power grasp (60 frames, closing and reopening) tiled to N frames, mapped onto a built-in
hand (rule C, fixed wrist, compiled LM) and written to an .npz. Usage:

    .venv/bin/python bench/bench_stream_memory.py [--frames 10000 100000] [--hand allegro] [--chunk 5000]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def sequence(n: int) -> np.ndarray:
    from hands.human.poses import closing_motion as synthetic_grasp

    base = synthetic_grasp(60)
    cycle = np.concatenate([base, base[::-1]])  # close, reopen: continuous for the warm start
    return np.concatenate([cycle] * (n // len(cycle) + 1))[:n]


def run(n: int, hand: str, chunk: int, folder: Path) -> dict:
    kp = folder / f"kp_{n}.npy"
    np.save(kp, sequence(n))
    out = folder / f"out_{n}.npz"
    cmd = [str(ROOT / ".venv" / "bin" / "retarget"), "map", str(kp), "--hand", hand, "--out", str(out), "--json",
           "--quiet", "--chunk", str(chunk)]
    tic = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - tic
    _stdout, stderr = proc.stdout.read(), proc.stderr.read()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"retarget map failed on {n} frames: {stderr.strip()}")
    with np.load(out) as z:
        assert z["q"].shape[0] == n
    return {"frames": n, "peak_rss_mb": usage.ru_maxrss / 1024, "wall_s": wall,
            "out_mb": out.stat().st_size / 2**20}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--hand", default="allegro")
    ap.add_argument("--chunk", type=int, default=5000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_stream_") as d:
        rows = [run(n, args.hand, args.chunk, Path(d)) for n in args.frames]
    base = rows[0]["peak_rss_mb"]
    print(f"| frames | peak RSS MB | vs {rows[0]['frames']} frames | wall s | out .npz MB |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['frames']} | {r['peak_rss_mb']:.0f} | {100 * (r['peak_rss_mb'] / base - 1):+.1f} % | "
              f"{r['wall_s']:.1f} | {r['out_mb']:.1f} |")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
