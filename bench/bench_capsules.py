"""Capsule-capsule signed distances with gradients: C++ core (hands._core) vs the NumPy reference.

Real inputs from ../shared:
  * human hand: 20 bone capsules on the captured MediaPipe keypoints (621 frames, cycled to T), 165
    non-adjacent pairs, radius 8 mm;
  * Shadow hand (MuJoCo Menagerie): its 10 capsule + 3 sphere collision geoms at random joint angles, 69
    non-adjacent pairs; MuJoCo's own mj_geomDistance (one Python call per pair) is timed alongside.

Every run checks that C++ and NumPy agree (max |difference| printed) before printing times.
Run:  ./dev bench bench_capsules   (or  .venv/bin/python bench/bench_capsules.py [--repeat N])
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from hands import _core
from hands import collision as hc
from hands.keypoints import FINGER_KEYPOINTS

SHARED = Path(os.environ.get("RETARGET_SHARED", Path(__file__).resolve().parents[2] / "shared"))


def best_time(fn, repeat: int) -> float:
    """Best wall time of `repeat` calls (after one warm-up), seconds."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def human_case(T: int):
    kp = np.load(SHARED / "data" / "human" / "mediapipe_right_621.npz")["keypoints"]
    parents = np.full(21, -1)
    for chain in FINGER_KEYPOINTS.values():
        for prev, k in zip((0,) + chain[:-1], chain):
            parents[k] = prev
    frames = kp[np.arange(T) % len(kp)]
    seg = np.ascontiguousarray(np.stack([frames[:, parents[1:]], frames[:, 1:]], axis=2))
    pairs = hc.non_adjacent_pairs(parents, np.arange(1, 21), exclude_siblings=True)
    return seg, np.full(20, 0.008), pairs


def shadow_case(T: int, seed: int = 0):
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(SHARED / "data" / "hands_mjcf" / "shadow_hand" / "right_hand.xml"))
    d = mujoco.MjData(m)
    caps = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE))
    geoms = [g for g in range(m.ngeom) if m.geom_contype[g] and int(m.geom_type[g]) in caps]
    parents = m.body_parentid.copy()
    parents[0] = -1
    pairs = hc.non_adjacent_pairs(parents, m.geom_bodyid[geoms])
    half = np.where(m.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_CAPSULE, m.geom_size[geoms, 1], 0.0)
    rng = np.random.default_rng(seed)
    qpos = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1], size=(T, m.nq))
    seg = np.empty((T, len(geoms), 2, 3))
    for c in range(T):
        d.qpos[:] = qpos[c]
        mujoco.mj_kinematics(m, d)
        axis = d.geom_xmat[geoms].reshape(-1, 3, 3)[:, :, 2]
        seg[c, :, 0] = d.geom_xpos[geoms] - half[:, None] * axis
        seg[c, :, 1] = d.geom_xpos[geoms] + half[:, None] * axis

    def mujoco_all():
        fromto = np.zeros(6)
        out = np.empty((T, len(pairs)))
        for c in range(T):
            d.qpos[:] = qpos[c]
            mujoco.mj_kinematics(m, d)
            for k, (i, j) in enumerate(pairs):
                out[c, k] = mujoco.mj_geomDistance(m, d, geoms[i], geoms[j], 1.0, fromto)
        return out

    return seg, m.geom_size[geoms, 0].copy(), pairs, mujoco_all


def row(name, T, P, what, t_cpp, t_raw, t_np, extra=""):
    print(f"{name:<22} T={T:<5d} P={P:<4d} {what:<9} C++ {t_cpp * 1e3:8.3f} ms (core {t_raw * 1e3:8.3f} ms)  "
          f"NumPy {t_np * 1e3:8.2f} ms  NumPy/C++ {t_np / t_cpp:6.1f}x{extra}")


def compare(cpp, ref) -> float:
    return max(float(np.abs(getattr(cpp, f) - getattr(ref, f)).max()) for f in
               ("distance", "s", "t", "axis_points", "witness_points", "normal", "gradient")
               if getattr(cpp, f) is not None)


def bench_pairs(name, seg, radii, pairs, repeat, mujoco_fn=None):
    """Times everything (points + gradient) and the lean call an optimiser makes (distance + gradient)."""
    T, P = seg.shape[0], len(pairs)
    pr = np.ascontiguousarray(pairs, dtype=np.int64)
    worst = 0.0
    for what, pts in (("all", True), ("d+grad", False)):
        cpp = hc.capsule_pair_distances(seg, radii, pairs, points=pts)
        diff = compare(cpp, hc.reference_capsule_pair_distances(seg, radii, pairs, points=pts))
        worst = max(worst, diff)
        t_cpp = best_time(lambda: hc.capsule_pair_distances(seg, radii, pairs, points=pts), repeat)
        t_raw = best_time(lambda: _core.capsule_pair_distances(seg, radii, pr, True, pts), repeat)
        t_np = best_time(lambda: hc.reference_capsule_pair_distances(seg, radii, pairs, points=pts),
                         max(1, repeat // 3))
        extra = f"  max|C++-NumPy| {diff:.0e}"
        if mujoco_fn is not None and not pts:
            mj = mujoco_fn()
            t_mj = best_time(mujoco_fn, 1)
            extra += (f"  | MuJoCo mj_geomDistance loop {t_mj * 1e3:7.1f} ms ({t_mj / t_cpp:4.0f}x C++), "
                      f"max|C++-MuJoCo| {np.abs(mj - cpp.distance).max():.0e}")
        row(name, T, P, what, t_cpp, t_raw, t_np, extra)
    return worst


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=30, help="timed repetitions per case (best is reported)")
    args = ap.parse_args()
    if not SHARED.exists():
        print(f"real data not present: {SHARED} (set RETARGET_SHARED or place shared/ beside the checkout)")
        return 1
    print(f"numpy {np.__version__}; best of {args.repeat} (NumPy: of {max(1, args.repeat // 3)}); "
          f"gradients on; single thread; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    worst = 0.0
    for T in (1, 1000):
        worst = max(worst, bench_pairs("human hand (bones)", *human_case(T), args.repeat))
    for T in (1, 1000):
        seg, radii, pairs, mj = shadow_case(T)
        worst = max(worst, bench_pairs("Shadow hand (MJCF)", seg, radii, pairs, args.repeat, mj))
    # all pairs between two sets: the 20 bones against the 13 Shadow primitives (a hand-vs-hand check)
    seg_h, r_h, _ = human_case(1000)
    seg_s, r_s, _, _ = shadow_case(1000)
    for what, pts in (("all", True), ("d+grad", False)):
        cpp = hc.capsule_cross_distances(seg_h, r_h, seg_s, r_s, points=pts)
        diff = compare(cpp, hc.reference_capsule_cross_distances(seg_h, r_h, seg_s, r_s, points=pts))
        worst = max(worst, diff)
        t_cpp = best_time(lambda: hc.capsule_cross_distances(seg_h, r_h, seg_s, r_s, points=pts), args.repeat)
        t_raw = best_time(lambda: _core.capsule_cross_distances(seg_h, r_h, seg_s, r_s, True, pts), args.repeat)
        t_np = best_time(lambda: hc.reference_capsule_cross_distances(seg_h, r_h, seg_s, r_s, points=pts),
                         max(1, args.repeat // 3))
        row("cross: human x Shadow", 1000, cpp.pairs.shape[0], what, t_cpp, t_raw, t_np,
            f"  max|C++-NumPy| {diff:.0e}")
    print(f"worst C++ vs NumPy difference over all outputs: {worst:.1e} (acceptance: 1e-12)")
    return 0 if worst <= 1e-12 else 1


if __name__ == "__main__":
    sys.exit(main())
