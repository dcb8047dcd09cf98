"""Linear joint-space map (UniFucGrasp's q = M·θ + b): accuracy against the keypoint mapping, and speed.

Accuracy, per built-in hand: M self-calibrated on ../shared/data/human/mediapipe_right_621.npz (rule-C keypoint
mapping targets, ridge towards the default M, every 5th frame held out), then on the DexMV sequence
(dexmv_relocate_mustard.npz, camera frame, never seen by the fit): the angle prediction error mean |q_pred − q_C|
(deg, independent joints) and the keypoint error of the linear map next to the rule-C mapping's own, for the
calibrated M, the shipped default M and a constant predictor (the MediaPipe mean q: what a map that ignores θ
gets). Also the ridge weight sweep (blocked 5-fold CV on MediaPipe, and DexMV for information).

Speed: a batch of 100,000 frames (the MediaPipe frames tiled) through (a) the kernel clip(θ Mᵀ + b),
(b) LinearMap.map_angles (checks, clip flags, coupling expansion), (c) K2J + (b) from keypoints; the reference is
the rule-C keypoint optimiser (compiled LM) on the first 2,000 frames of the same batch. Minimum over repeats.

    .venv/bin/python bench/bench_linear_map.py [--hands inspire,shadow] [--frames 100000] [--no-sweep]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RETARGET_SHARED", ROOT.parent / "shared"))
HANDS = ("schunk_svh", "shadow", "inspire", "allegro", "leap")


def best_of(f, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        tic = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - tic)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hands", default=",".join(HANDS))
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--reference-frames", type=int, default=2_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-sweep", action="store_true")
    args = ap.parse_args()
    mp_path = SHARED / "data" / "human" / "mediapipe_right_621.npz"
    dx_path = SHARED / "data" / "human" / "dexmv_relocate_mustard.npz"
    if not mp_path.is_file() or not dx_path.is_file():
        print(f"real data not present under {SHARED}: this benchmark needs ../shared/data/human", file=sys.stderr)
        return 2

    from hands.human.k2j import k2j
    from hands.robot import load_hand
    from retarget.joint_mapping import (
        DEFAULT_LAMBDA,
        LinearMap,
        angle_prediction_error,
        calibrate,
        default_mapping,
        fit_mapping,
        keypoint_errors,
        self_calibration_pairs,
    )
    from retarget.mapping import Retargeter

    mp = np.load(mp_path)["keypoints"]
    dx = np.load(dx_path)["keypoints_cam"]
    th_dx = k2j(dx).angles
    hands = [h for h in args.hands.split(",") if h]

    acc_rows, sweep_rows, speed_rows = [], [], []
    reps = int(np.ceil(args.frames / len(mp)))
    kp_batch = np.tile(mp, (reps, 1, 1))[: args.frames]
    t0 = time.perf_counter()
    th_batch = np.ascontiguousarray(k2j(kp_batch).angles)
    print(f"K2J on {args.frames} frames: {time.perf_counter() - t0:.3f} s (first call)")
    lambdas = (1e-4, 1e-3, 1e-2, 3e-2, 1e-1, 1.0)
    for name in hands:
        hand = load_hand(name)
        rt = Retargeter(hand, "C", wrist="fixed")
        pairs = self_calibration_pairs(hand, [mp], names=[mp_path.name], retargeter=rt)
        seq_dx = rt.map_sequence(dx)
        names = hand.independent_names
        rule_kp = float(np.nanmean(seq_dx.keypoint_error) * 1e3)
        rows = {}
        for structure in ("pattern", "block"):
            res = calibrate(hand, pairs, structure=structure, lam=DEFAULT_LAMBDA, retargeter=rt)
            lm = LinearMap(hand, res.mapping)
            r = lm.map_angles(th_dx)
            ae = angle_prediction_error(r.q_independent, seq_dx.q_independent, names)
            ke = float(np.nanmean(keypoint_errors(rt, r.q_independent, dx, seq_dx.scale)) * 1e3)
            rows[structure] = (res, ae, ke, r.clip_fraction)
        dm = default_mapping(hand)
        rd = LinearMap(hand, dm).map_angles(th_dx)
        ae_d = angle_prediction_error(rd.q_independent, seq_dx.q_independent, names)
        ke_d = float(np.nanmean(keypoint_errors(rt, rd.q_independent, dx, seq_dx.scale)) * 1e3)
        q_const = np.broadcast_to(pairs.q_independent[pairs.usable].mean(axis=0), seq_dx.q_independent.shape)
        ae_c = angle_prediction_error(q_const, seq_dx.q_independent, names)
        ke_c = float(np.nanmean(keypoint_errors(rt, np.array(q_const), dx, seq_dx.scale)) * 1e3)
        res, ae, ke, clip = rows["pattern"]
        acc_rows.append((name, hand.n_independent, res.n_train, res.n_holdout, res.holdout_error.overall_deg,
                         res.prior_holdout_error.overall_deg, ae.overall_deg, ae_d.overall_deg, ae_c.overall_deg,
                         rows["block"][1].overall_deg, ke, ke_d, ke_c, rule_kp, res.train_clip_fraction, clip,
                         float(np.mean(seq_dx.converged))))
        worst = int(np.argmax(ae.per_joint_deg))
        print(f"{name}: DexMV per-joint angle error (deg): "
              + ", ".join(f"{j} {e:.1f}" for j, e in zip(names, ae.per_joint_deg)) + f"  (worst {names[worst]})")

        if not args.no_sweep:
            T = len(pairs)
            folds = np.array_split(np.arange(T), 5)
            cv, dexmv = [], []
            for lam in lambdas:
                errs = []
                for f in folds:
                    tr = pairs.usable.copy()
                    tr[f] = False
                    te = np.zeros(T, bool)
                    te[f] = True
                    te &= pairs.usable
                    m = fit_mapping(hand, pairs.theta[tr], pairs.q_independent[tr], lam=lam)
                    q = LinearMap(hand, m).map_angles(pairs.theta[te]).q_independent
                    errs.append(angle_prediction_error(q, pairs.q_independent[te], names).overall_deg)
                cv.append(float(np.mean(errs)))
                m = fit_mapping(hand, pairs.theta[pairs.usable], pairs.q_independent[pairs.usable], lam=lam)
                q = LinearMap(hand, m).map_angles(th_dx).q_independent
                dexmv.append(angle_prediction_error(q, seq_dx.q_independent, names).overall_deg)
            sweep_rows.append((name, cv, dexmv))

        # ------------------------------------------------------------------ speed
        lm = LinearMap(hand, rows["pattern"][0].mapping)
        out = np.empty((args.frames, hand.n_independent))
        t_kernel = best_of(lambda: lm.apply(th_batch, out=out), args.repeats)
        t_map = best_of(lambda: lm.map_angles(th_batch), args.repeats)
        t_k2j = best_of(lambda: lm.map_keypoints(kp_batch), max(2, args.repeats // 3))
        n_ref = min(args.reference_frames, args.frames)
        ref_in = kp_batch[:n_ref]
        s = rt.resolve_scale(ref_in)
        t_ref = best_of(lambda: rt.map_sequence(ref_in, scale=s), 2)
        t_lin_same = best_of(lambda: lm.map_keypoints(ref_in), args.repeats)
        speed_rows.append((name, args.frames / t_kernel, args.frames / t_map, args.frames / t_k2j,
                           n_ref / t_ref, n_ref / t_lin_same, (t_ref / n_ref) / (t_k2j / args.frames),
                           (t_ref / n_ref) / (t_kernel / args.frames)))

    print("\n### Accuracy (angles: independent joints, deg; keypoint error: mean over frames and keypoints, mm)")
    print("| hand | m | MP train / held-out frames | MP held-out: calibrated | MP held-out: default | "
          "DexMV: calibrated | DexMV: default | DexMV: constant | DexMV: block-calibrated | "
          "DexMV kp: linear calibrated | DexMV kp: default | DexMV kp: constant | DexMV kp: rule C | "
          "clip MP / DexMV | rule C converged on DexMV |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in acc_rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} / {r[3]} | {r[4]:.2f} | {r[5]:.2f} | {r[6]:.2f} | {r[7]:.2f} | {r[8]:.2f} | "
              f"{r[9]:.2f} | {r[10]:.1f} | {r[11]:.1f} | {r[12]:.1f} | {r[13]:.1f} | {r[14]:.1%} / {r[15]:.1%} | "
              f"{r[16]:.0%} |")
    if sweep_rows:
        print("\n### Ridge weight λ (rad²): blocked 5-fold CV on MediaPipe / DexMV (deg)")
        print("| hand | " + " | ".join(f"λ={x:g}" for x in lambdas) + " |")
        print("|---|" + "---|" * len(lambdas))
        for name, cv, dexmv in sweep_rows:
            print(f"| {name} | " + " | ".join(f"{a:.2f} / {b:.2f}" for a, b in zip(cv, dexmv)) + " |")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\nload average during the run: {load:.1f} on {os.cpu_count()} cores")
    print(f"\n### Speed ({args.frames} frames; frames/s; reference = rule-C LM optimiser on the first "
          f"{args.reference_frames} frames of the same batch)")
    print("| hand | M·θ + clip (kernel) | map_angles (checked, flags, expand) | K2J + map_angles | "
          "rule-C optimiser | K2J + map, same frames as optimiser | speed-up over optimiser: K2J + map | "
          "speed-up over optimiser: M·θ + clip |")
    print("|---|---|---|---|---|---|---|---|")
    for r in speed_rows:
        print(f"| {r[0]} | {r[1]:.3g} | {r[2]:.3g} | {r[3]:.3g} | {r[4]:.3g} | {r[5]:.3g} | {r[6]:.0f}x | "
              f"{r[7]:.0f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
