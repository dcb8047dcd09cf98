"""Intra-class transfer: the paper's ablation (copy after alignment / + transfer / + transfer and L_self) and timing.

Transfers (human side, on the real data in ../shared):
  * DexMV mustard bottle (the captured hand, frames 42–52: the fingers within ~15 mm of the bottle) -> 021_bleach_cleanser
    and 022_windex_bottle;
  * power grasps synthesised on 065-a_cups and 043_phillips_screwdriver (seeds 0..S-1) -> 065-d_cups, 044_flat_screwdriver.
Per variant: mean penetration volume of the hand's capsules in the target (cm³), self-collision rate (% of grasps
whose deepest finger overlap exceeds 1 mm, transfer.metrics), mean max penetration (mm), contact agreement, and the
force-closure margin of the human contacts (touching samples' closest target points, inward normals, mu = 0.5; 0
when not in closure), and the simulation displacement (transfer.metrics.simulation_displacement: the hand's
capsules fixed, the object free under gravity −z for 1 s in MuJoCo; median, and the share under 20 mm).
Timing: one transfer (alignment + shape sequence + refinement) end to end, median.

    .venv/bin/python bench/bench_transfer.py [--seeds 3] [--frames 42:53] [--json out.json]
        [--hands schunk_svh shadow inspire allegro leap --robot-frames 44,48,52]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from _tables import held_figures  # bench/, the script's folder

SHARED = Path(__file__).resolve().parents[2] / "shared"
SIM_STABLE_MM = 20.0  # a grasp whose object moves less than this in the simulation (transfer.metrics) holds it


def _human_fc_margin(res, target) -> float:
    from retarget.validation.force_closure import force_closure
    from transfer.hand_fit import TOUCH_TOLERANCE, HandObjectProblem

    prob = HandObjectProblem(lambda p: target.signed_distance(p))
    P = prob.sample_points(res.keypoints)
    gap = target.signed_distance(P) - prob.radii
    touching = gap < TOUCH_TOLERANCE
    if touching.sum() < 2:
        return 0.0
    c, _, _, n = target.closest_points(P[touching])
    fc = force_closure(c, -n, 0.5, center=target.center_of_mass)
    return float(fc.margin) if fc.is_force_closure else 0.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--frames", default="42:53")
    ap.add_argument("--json")
    ap.add_argument("--hands", nargs="*", default=[],
                    help="also map, refine and execute each full-pipeline (transfer+self) grasp on these robot hands "
                         "(retarget.commands.transfer.robot_grasp: rule C, the target as object, refine_grasps)")
    ap.add_argument("--robot-frames", default=None,
                    help="DexMV frames whose transfers go to the robot hands (default: all of --frames), e.g. 44,48,52")
    args = ap.parse_args(argv)
    if not SHARED.exists():
        print(f"needs the real data in {SHARED}", file=sys.stderr)
        return 2
    from hands.human.model import HumanHandModel
    from transfer.alignment import align
    from transfer.grasp_synthesis import synthesize_grasp
    from transfer.interpolation import shape_sequence
    from transfer.metrics import simulation_displacement
    from transfer.objects import load_object, nearest_rotation
    from transfer.transport import VARIANTS, BaseHand, TransferOptions, transfer_grasp

    Y = SHARED / "data" / "objects" / "ycb"
    hand_model = HumanHandModel()  # the capsules' scale from the base hand's bones, as transfer_grasp
    H = SHARED / "data" / "human"
    ycb = {}

    def obj(name):
        if name not in ycb:
            ycb[name] = load_object(Y / name / "textured.obj")
        return ycb[name]

    cases = []  # (pair label, base object, target name, BaseHand)
    label_frame = {}  # id(BaseHand) -> DexMV frame
    mustard = load_object(H / "dexmv_mustard_bottle_centered.obj")
    z = np.load(H / "dexmv_relocate_mustard.npz")
    a, b = (int(v) for v in args.frames.split(":"))
    for f in range(a, b):
        T = np.eye(4)
        T[:3, :] = z["mustard_pose_cam"][f]
        T[:3, :3] = nearest_rotation(T[:3, :3])
        bh = BaseHand.from_keypoints(z["keypoints_cam"][f], T)
        label_frame[id(bh)] = f
        for tgt in ("021_bleach_cleanser", "022_windex_bottle"):
            cases.append((f"dexmv_mustard->{tgt}", mustard, tgt, bh))
    synth_seconds = []
    for base_name, tgt in (("065-a_cups", "065-d_cups"), ("043_phillips_screwdriver", "044_flat_screwdriver")):
        for seed in range(args.seeds):
            t = time.perf_counter()
            g = synthesize_grasp(obj(base_name), "power", seed=seed)
            synth_seconds.append(time.perf_counter() - t)
            print(f"base grasp {base_name} seed {seed}: {g.summary()}", file=sys.stderr)
            cases.append((f"{base_name}->{tgt}", obj(base_name), tgt, BaseHand.from_grasp(g)))

    cache = {}
    rows = []
    robot_rows = []
    robot_frames = None if args.robot_frames is None else {int(f) for f in args.robot_frames.split(",")}
    one_transfer = []
    for label, base, tgt, bh in cases:
        key = (id(base), tgt)
        if key not in cache:
            t = time.perf_counter()
            al = align(base, obj(tgt), warn=False)
            seq = shape_sequence(base, obj(tgt), al, TransferOptions().steps)
            cache[key] = (al, seq, time.perf_counter() - t)
        al, seq, setup_s = cache[key]
        for v in VARIANTS:
            r = transfer_grasp(base, obj(tgt), bh, TransferOptions(variant=v), alignment=al, sequence=seq)
            if v == "transfer+self":
                one_transfer.append(setup_s + r.seconds)
                frame = int(label_frame[id(bh)]) if id(bh) in label_frame else None
                if args.hands and (frame is None or robot_frames is None or frame in robot_frames):
                    from retarget.commands.transfer import robot_grasp

                    for hname in args.hands:
                        t_r = time.perf_counter()
                        out, _ = robot_grasp(hname, r.keypoints, obj(tgt))
                        g0 = out["per_frame"][0]
                        robot_rows.append({"pair": label, "frame": frame, "hand": hname, "status": g0["status"],
                                           "strategy": g0["strategy"], "reason": g0["reason"],
                                           "max_penetration_mm": g0["max_penetration_mm"],
                                           "settled_fc_margin": g0["settled_fc_margin"],
                                           "tip_displacement_mm": g0["tip_displacement_mm"],
                                           "seconds": time.perf_counter() - t_r})
                        print(f"  robot {hname} {label} {frame}: {g0['status']} [{g0['strategy']}] {g0['reason']}",
                              file=sys.stderr, flush=True)
            sim = simulation_displacement(r.keypoints, obj(tgt), scale=hand_model.global_scale_of(bh.bone_lengths))
            rows.append({"pair": label, "variant": v, "penetration_volume_cm3": 1e6 * r.penetration_volume,
                         "sim_displacement_mm": 1e3 * sim,
                         "max_penetration_mm": 1e3 * r.max_penetration, "self_collides": bool(r.self_collides),
                         "contact_agreement": r.contact_agreement, "fc_margin": _human_fc_margin(r, obj(tgt)),
                         "alignment_residual_mm": al.residual_mm, "seconds": r.seconds})
        print(f"{label}: " + ", ".join(f"{row['variant']} {row['penetration_volume_cm3']:.3f} cm³"
                                       for row in rows[-3:]), file=sys.stderr)

    # one transfer end to end, cold (alignment and shape sequence included), on the cup pair
    t = time.perf_counter()
    cup_case = next(c for c in cases if c[0].startswith("065-a"))
    transfer_grasp(cup_case[1], obj(cup_case[2]), cup_case[3])
    cold = time.perf_counter() - t

    def table(sel):
        out = {}
        for v in VARIANTS:
            rs = [r for r in rows if r["variant"] == v and sel(r)]
            out[v] = {"n": len(rs),
                      "penetration_volume_cm3": float(np.mean([r["penetration_volume_cm3"] for r in rs])),
                      "self_collision_pct": 100.0 * float(np.mean([r["self_collides"] for r in rs])),
                      "max_penetration_mm": float(np.mean([r["max_penetration_mm"] for r in rs])),
                      "contact_agreement": float(np.mean([r["contact_agreement"] for r in rs])),
                      "fc_margin": float(np.mean([r["fc_margin"] for r in rs])),
                      "fc_fraction": float(np.mean([r["fc_margin"] > 0 for r in rs])),
                      "sim_displacement_mm_median": float(np.median([r["sim_displacement_mm"] for r in rs])),
                      "sim_stable_fraction": float(np.mean([r["sim_displacement_mm"] < SIM_STABLE_MM for r in rs]))}
        return out

    pairs = sorted({r["pair"] for r in rows})
    result = {"all": table(lambda r: True), **{p: table(lambda r, p=p: r["pair"] == p) for p in pairs},
              "seconds_one_transfer_cold": cold, "seconds_transfer_median_with_setup": statistics.median(one_transfer),
              "seconds_synthesis_median": statistics.median(synth_seconds),
              "alignment_residual_mm": {p: next(r["alignment_residual_mm"] for r in rows if r["pair"] == p)
                                        for p in pairs}}
    print("| pair | variant | n | pen. volume cm³ | self-coll. % | max pen. mm | contact agr. | FC margin | FC % | "
          f"sim. displ. mm (median) | sim. < {SIM_STABLE_MM:.0f} mm % |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for p in ["all"] + pairs:
        for v, m in result[p].items():
            print(f"| {p} | {v} | {m['n']} | {m['penetration_volume_cm3']:.3f} | {m['self_collision_pct']:.0f} | "
                  f"{m['max_penetration_mm']:.2f} | {m['contact_agreement']:.2f} | {m['fc_margin']:.4f} | "
                  f"{100 * m['fc_fraction']:.0f} | {m['sim_displacement_mm_median']:.1f} | "
                  f"{100 * m['sim_stable_fraction']:.0f} |")
    print(f"\none transfer, cold (alignment + shape sequence + 4 refinement steps): {cold:.2f} s; median with "
          f"cached set-up counted: {result['seconds_transfer_median_with_setup']:.2f} s; synthesis median "
          f"{result['seconds_synthesis_median']:.2f} s")
    if robot_rows:
        print("\n| hand | transferred grasps | held (every MuJoCo check) | held by re-seat | max pen. mm (refined q) | "
              "FC > 0 (settled, held) | mean tip displ. mm | s/grasp (median) |")
        print("|---|---|---|---|---|---|---|---|")
        for hname in args.hands:
            rs = [r for r in robot_rows if r["hand"] == hname]
            held, by_seat, held_fc, pen, tips = held_figures(rs)
            print(f"| {hname} | {len(rs)} | {len(held)}/{len(rs)} ({100 * len(held) / max(len(rs), 1):.0f} %) | "
                  f"{by_seat} | {pen} | {held_fc}/{len(held)} | {tips:.1f} | "
                  f"{statistics.median([r['seconds'] for r in rs]):.1f} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": result, "rows": rows, "robot": robot_rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
