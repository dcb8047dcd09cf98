"""Benchmark of the human hand (hands.human) on the real sequences in ../shared, with references.

    .venv/bin/python bench/bench_human.py            (or ./dev bench bench_human)

1. L_self batched over the MediaPipe sequence vs the paper's double sum evaluated literally per frame.
2. K2J over the sequence.
3. Fitting both sequences (residual, limits, bone lengths); per-frame solves with the analytic
   (CasADi) Jacobian vs scipy's finite-difference Jacobian on the same frames and shape.
4. RGB-D recovery from rendered depth: exact, noisy (sigma 2 mm + 5 % holes), and on DexMV's poses.
Prints markdown tables (the "Human hand" section of bench/RESULTS.md is copied from this output).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import scipy.optimize

HERE = Path(__file__).resolve().parent
SHARED = HERE.parents[1] / "shared" / "data" / "human"

from hands.human.angles import K2J_ANGLE_NAMES  # noqa: E402
from hands.human.fit import _HI, _LO, _Problem, fit_hand_model  # noqa: E402
from hands.human.k2j import k2j  # noqa: E402
from hands.human.model import BONE_NAMES, CAPSULES, HandParams, HumanHandModel  # noqa: E402
from hands.human.render import project_points, render_depth  # noqa: E402
from hands.human.rgbd import _over_joint, backproject_keypoints  # noqa: E402
from hands.human.self_collision import default_pair_weights, default_thresholds, self_collision_loss  # noqa: E402


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def bench_self_collision(kp):
    D, K = default_thresholds(), default_pair_weights()

    def literal():
        vals = np.zeros(len(kp))
        for t, h in enumerate(kp):
            s = 0.0
            for i in range(21):
                for j in range(21):
                    if j != i and K[i, j]:
                        s += K[i, j] * max(D[i, j] - float(np.linalg.norm(h[i] - h[j])), 0.0)
            vals[t] = s
        return vals

    t_vec, res = best_of(lambda: self_collision_loss(kp))
    t_ref, ref = best_of(literal, repeat=1)
    print("\n### L_self over the MediaPipe sequence (621 x 21 keypoints, 150 pairs)\n")
    print("| implementation | time | per frame | max abs diff |")
    print("|---|---|---|---|")
    print(f"| paper's double sum, per frame (Python) | {t_ref * 1e3:.0f} ms | {t_ref / len(kp) * 1e6:.0f} us | reference |")
    print(f"| hands.human.self_collision_loss, batched, with gradient | {t_vec * 1e3:.2f} ms | "
          f"{t_vec / len(kp) * 1e6:.2f} us | {np.abs(res.value - ref).max():.1e} |")
    print(f"\nspeed-up {t_ref / t_vec:.0f}x; frames with L_self > 0: {100 * np.mean(res.value > 0):.1f} %, "
          f"deepest interpenetration {res.max_penetration.max() * 1e3:.1f} mm")


def bench_k2j(kp):
    t, J = best_of(lambda: k2j(kp))
    print(f"\n### K2J: {len(kp)} frames in {t * 1e3:.2f} ms ({t / len(kp) * 1e6:.1f} us per frame)")
    return J


def bench_fit(name, kp):
    model = HumanHandModel()
    t0 = time.perf_counter()
    res = fit_hand_model(kp, progress=False)
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    soft = fit_hand_model(kp, limit_weight=0.2, progress=False)
    t_soft = time.perf_counter() - t0
    s, ss = res.residual_stats_mm(), soft.residual_stats_mm()
    print(f"\n### Fit: {name} ({len(kp)} frames)\n")
    print("| fit | time | residual mean / p95 / max (mm) | frames converged | frames inside limits |")
    print("|---|---|---|---|---|")
    print(f"| plain least squares (default) | {t_fit:.1f} s | {s['mean']:.2f} / {s['p95']:.2f} / {s['max']:.2f} | "
          f"{int(res.converged.sum())}/{len(kp)} | {100 * res.fraction_within_limits():.1f} % |")
    print(f"| limit_weight=0.2 | {t_soft:.1f} s | {ss['mean']:.2f} / {ss['p95']:.2f} / {ss['max']:.2f} | "
          f"{int(soft.converged.sum())}/{len(kp)} | {100 * soft.fraction_within_limits():.1f} % "
          f"({100 * soft.fraction_within_limits(np.deg2rad(1.0)):.1f} % within 1 deg) |")
    per_kp = np.nanmean(res.errors, axis=0) * 1e3
    print(f"\nshape converged: {res.shape_converged} ({res.message}); global scale {res.global_scale:.3f}; "
          f"worst keypoint {per_kp.max():.1f} mm mean (#{int(per_kp.argmax())})")
    print("bone lengths (mm): " + ", ".join(f"{n} {v * 1e3:.1f}" for n, v in zip(BONE_NAMES, res.bone_lengths)))
    inside = model.within_limits(res.angles).mean(axis=0)
    worst = np.argsort(inside)[:4]
    print("angles most often outside the limits (plain fit): " +
          ", ".join(f"{K2J_ANGLE_NAMES[i]} {100 * (1 - inside[i]):.1f} %" for i in worst))
    return res


def bench_jacobian(kp, res, n=40):
    """Per-frame solves, shape fixed, from the same starts: analytic vs finite-difference Jacobian."""
    model = HumanHandModel()
    prob = _Problem(model, 1e-4, 0.0)
    xs = np.concatenate([res.bone_lengths, res.palm_angles])
    from hands.human.frames import to_wrist_frame, wrist_frame

    frames = np.linspace(0, len(kp) - 1, n).astype(int)
    T0 = np.array(wrist_frame(kp[frames]))
    local, _ = to_wrist_frame(kp[frames])
    z0 = np.concatenate([np.zeros((n, 3)), T0[:, :3, 3], np.array(k2j(local).angles)], axis=1)
    W = np.ones(63)

    def run(fd):
        costs, nfev = [], 0
        for k, i in enumerate(frames):
            ev = prob.fast
            ev.set_inputs(xs, T0[k, :3, :3])
            target = kp[i].reshape(63)

            def f(z):
                p, _ = ev(z)
                return np.concatenate([W * (p - target), prob.angle_rows(z[6:])[0]])

            def j(z):
                _, jf = ev(z)
                return np.vstack([jf, prob.angle_rows(z[6:])[1]])

            s = scipy.optimize.least_squares(f, np.clip(z0[k], _LO + 1e-9, _HI - 1e-9), jac="2-point" if fd else j,
                                             method="lm", xtol=1e-10, ftol=1e-10, gtol=1e-10)
            costs.append(s.cost)
            nfev += s.nfev + (0 if fd else s.njev)
        return np.array(costs), nfev

    t_a, (c_a, n_a) = best_of(lambda: run(False), repeat=1)
    t_f, (c_f, n_f) = best_of(lambda: run(True), repeat=1)
    print(f"\n### Per-frame solve, {n} MediaPipe frames, shape fixed\n")
    print("| Jacobian | time | per frame | model evaluations | final cost (sum, m^2) |")
    print("|---|---|---|---|---|")
    print(f"| scipy '2-point' finite differences (reference) | {t_f:.2f} s | {t_f / n * 1e3:.1f} ms | {n_f} | {c_f.sum():.6e} |")
    print(f"| analytic (CasADi, hands.human.fit) | {t_a:.2f} s | {t_a / n * 1e3:.1f} ms | {n_a} | {c_a.sum():.6e} |")
    print(f"\nspeed-up {t_f / t_a:.1f}x; max relative cost difference {np.max(np.abs(c_a - c_f) / c_f):.1e}")


def _rgbd_case(model, params_list, K, W, H, noise=0.0, holes=0.0, seed=0):
    inc = [[c for c, (_, a, b, _) in enumerate(CAPSULES) if k in (a, b)] for k in range(21)]
    errs, obs, times, palm = [], [], [], []
    for i, p in enumerate(params_list):
        truth = np.array(model.keypoints(p))
        seg, rad = model.capsules(p)
        depth, label = render_depth(seg, rad, K, W, H)
        rng = np.random.default_rng(seed + i)
        if noise:
            depth = depth + rng.normal(0, noise, depth.shape) * (depth > 0)
        if holes:
            depth[rng.random(depth.shape) < holes] = 0.0
        uv = project_points(truth, K)
        t = time.perf_counter()
        res = backproject_keypoints(uv, depth, K, model=model)
        times.append(time.perf_counter() - t)
        errs.append(np.linalg.norm(res.positions - truth, axis=-1))
        seen = np.array([label[int(round(v)), int(round(u))] in inc[k] for k, (u, v) in enumerate(uv)])
        obs.append(seen & _over_joint(res.surface, truth, np.ones(21, bool), model.capsule_radii))
        palm.append(np.linalg.norm(res.palm_centre - truth[[0, 5, 9, 13, 17]].mean(0)))
    return np.array(errs) * 1e3, np.array(obs), np.mean(times), np.array(palm) * 1e3


def bench_rgbd(dexmv_kp):
    model = HumanHandModel()
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    R = np.array([[0.0, 1, 0], [0, 0, -1], [-1, 0, 0]])
    rng = np.random.default_rng(5)
    lo, hi = model.angle_limits.T
    poses = []
    for _ in range(20):
        a = rng.uniform(lo * 0.3, hi * 0.4)
        a[0:5] = np.deg2rad([15.0, -50.0, 0.0, 10.0, 10.0])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, [0.0, 0.08, 0.45]
        poses.append(HandParams(a, T))
    frames = np.arange(0, len(dexmv_kp), 6)
    fit = fit_hand_model(dexmv_kp[frames], progress=False)
    dmodel = HumanHandModel(template_bone_lengths=fit.bone_lengths, template_palm_angles=fit.palm_angles)
    dposes = [HandParams(fit.angles[t], fit.T_world_wrist[t]) for t in range(len(frames))]
    print("\n### RGB-D: keypoints from rendered depth (640x480, f = 600 px)\n")
    print("| scene | depth | observable | error observable: median / p95 / max (mm) | all: median / p95 (mm), within 2 mm | palm centre median (mm) | time/frame |")
    print("|---|---|---|---|---|---|---|")
    cases = [("20 palm views at 45 cm", model, poses, 0.0, 0.0), ("20 palm views at 45 cm", model, poses, 0.002, 0.05),
             (f"DexMV fitted poses, {len(frames)} frames, 1.1 m", dmodel, dposes, 0.0, 0.0),
             (f"DexMV fitted poses, {len(frames)} frames, 1.1 m", dmodel, dposes, 0.002, 0.05)]
    for name, m, ps, noise, holes in cases:
        e, o, t, pc = _rgbd_case(m, ps, K, 640, 480, noise, holes)
        label = "exact" if not noise else "sigma 2 mm, 5 % holes"
        print(f"| {name} | {label} | {100 * o.mean():.0f} % | {np.median(e[o]):.2f} / {np.percentile(e[o], 95):.2f} / "
              f"{e[o].max():.1f} | {np.median(e):.2f} / {np.percentile(e, 95):.1f}, {100 * np.mean(e < 2):.1f} % | "
              f"{np.median(pc):.2f} | {t * 1e3:.0f} ms |")


def main() -> int:
    if not SHARED.is_dir():
        print(f"real data not found at {SHARED}; the benchmark needs ../shared beside the checkout")
        return 1
    mp = np.load(SHARED / "mediapipe_right_621.npz")["keypoints"]
    dex = np.load(SHARED / "dexmv_relocate_mustard.npz")["keypoints_cam"]
    print("## Human hand (hands.human)")
    bench_self_collision(mp)
    bench_k2j(mp)
    bench_fit("DexMV relocate-mustard, camera frame", dex)
    res_mp = bench_fit("MediaPipe right hand, free motion", mp)
    bench_jacobian(mp, res_mp)
    bench_rgbd(dex)
    return 0


if __name__ == "__main__":
    sys.exit(main())
