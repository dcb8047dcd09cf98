"""FK + Jacobian time per call: plain Pinocchio vs the Hand API vs CasADi SX vs compiled CasADi, one run.

For each vendor hand in ../shared/data/hands (the built-in hand of the same name when ../shared is absent),
the keypoint frames below (tips, PIP/middle and proximal links, palm: 13-16 frames, taken from the
dex-retargeting offline configs and extended to the proximal links), fixed wrist at a random pose:
positions (3k) and position Jacobians (3k × n) of every frame.

Single call: plain Pinocchio via Python (computeJointJacobians + updateFramePlacements + a getFrameJacobian
loop), Hand.positions + Hand.jacobians(independent=True), the CasADi SX Function, the compiled
casadi.external Function, and the compiled ctypes kernel (``CompiledKinematics.__call__``, default checks
and copies; and the zero-copy solver path); also the compiled kernel with a free wrist (+6 variables).
Batched (T configurations): Pinocchio Python loop vs SX Function.map (serial / thread) vs compiled
external map vs the compiled C loop (``CompiledKinematics.batch``). Results are checked against Pinocchio
on the same inputs. Times are the minimum over repeats (robust to other load on the machine).

    .venv/bin/python bench/bench_kinematics.py [--hands shadow,leap] [--batch 1000] [--repeat 7]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hands.kinematics import symbolic_fk  # noqa: E402
from hands.robot import load_urdf  # noqa: E402

SHARED = Path(os.environ.get("RETARGET_SHARED", ROOT.parent / "shared"))
URDFS = {
    "schunk_svh": "schunk_svh/schunk_svh_hand_right.urdf",
    "shadow": "shadow/shadow_hand_right.urdf",
    "inspire": "inspire/inspire_hand_right.urdf",
    "allegro": "allegro/allegro_hand_right.urdf",
    "leap": "leap/leap_hand_right.urdf",
}
FRAMES = {
    "schunk_svh": ["right_hand_c", "right_hand_t", "right_hand_s", "right_hand_r", "right_hand_q",
                   "right_hand_b", "right_hand_p", "right_hand_o", "right_hand_n", "right_hand_i",
                   "right_hand_a", "right_hand_l", "right_hand_k", "right_hand_j"],
    "shadow": ["thtip", "fftip", "mftip", "rftip", "lftip", "thmiddle", "ffmiddle", "mfmiddle", "rfmiddle",
               "lfmiddle", "thproximal", "ffproximal", "mfproximal", "rfproximal", "lfproximal", "palm"],
    "inspire": ["thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip", "thumb_intermediate",
                "index_intermediate", "middle_intermediate", "ring_intermediate", "pinky_intermediate",
                "thumb_proximal", "index_proximal", "middle_proximal", "ring_proximal", "pinky_proximal"],
    "allegro": ["link_15.0_tip", "link_3.0_tip", "link_7.0_tip", "link_11.0_tip", "link_14.0", "link_2.0",
                "link_6.0", "link_10.0", "link_13.0", "link_1.0", "link_5.0", "link_9.0", "palm"],
    "leap": ["thumb_tip_head", "index_tip_head", "middle_tip_head", "ring_tip_head", "thumb_dip", "dip",
             "dip_2", "dip_3", "thumb_pip", "pip", "pip_2", "pip_3", "palm_lower"],
}


def load(name: str):
    path = SHARED / "data" / "hands" / URDFS[name]
    if path.is_file():
        return load_urdf(path), "vendor URDF"
    from hands.robot import builtin

    return builtin.build(name, "right"), "built-in (../shared absent)"


def best(fn, number: int, repeat: int) -> float:
    """Minimum seconds per call over `repeat` runs of `number` calls."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def pinocchio_fk_jac(model, data, q, fids):
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    p = np.empty((len(fids), 3))
    J = np.empty((len(fids), 6, model.nv))
    for k, fid in enumerate(fids):
        p[k] = data.oMf[fid].translation
        J[k] = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    return p, J


def bench_hand(name: str, n_batch: int, repeat: int, rng) -> dict:
    hand, source = load(name)
    frames = FRAMES[name]
    model, data = hand.model, hand.model.createData()
    fids = [hand.frame_id(f) for f in frames]
    q = hand.random_q(rng)
    q_ind, resid = hand.coupling.reduce(q)
    q = hand.coupling.expand(q_ind)
    T = np.eye(4)  # Pinocchio's own frame is the wrist: the same input for every method

    t0 = time.perf_counter()
    kin = symbolic_fk(hand, frames, wrist="fixed")
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    fast = kin.compile()
    t_compile = time.perf_counter() - t0
    assert fast.backend == "compiled", fast.fallback_reason
    free = symbolic_fk(hand, frames, wrist="free").compile()
    x_free = np.concatenate([q_ind, np.zeros(6)])

    # same input, same answer (positions + joint Jacobians w.r.t. independent joints)
    p_ref, J_ref = pinocchio_fk_jac(model, data, q, fids)
    J_ref_ind = J_ref[:, :3] @ hand.coupling.A
    p_c, J_c, _, _ = fast(q_ind, T)
    err_p = np.abs(p_c - p_ref.ravel()).max()
    err_J = np.abs(J_c - J_ref_ind.reshape(-1, hand.n_independent)).max()

    number = 2000
    single = {
        "pinocchio": best(lambda: pinocchio_fk_jac(model, data, q, fids), number // 4, repeat),
        "hand_api": best(lambda: (hand.positions(q, frames), hand.jacobians(q, frames, independent=True)),
                         number // 10, repeat),
        "casadi_sx": best(lambda: kin.jacobian_fn(q_ind, T), number // 4, repeat),
        "compiled_external": best(lambda: fast.jacobian_fn(q_ind, T), number, repeat),
        "compiled_kernel": best(lambda: fast(q_ind, T), number * 5, repeat),
        "compiled_kernel_nocopy": best(lambda: fast(q_ind, T, copy=False, check=False), number * 5, repeat),
        "compiled_kernel_free_wrist": best(lambda: free(x_free, T), number * 5, repeat),
        "c_code_only": best(fast._kernel.run, number * 10, repeat),
    }

    Q_ind = hand.lower_independent + rng.random((n_batch, hand.n_independent)) * (
        hand.upper_independent - hand.lower_independent)
    Q = hand.coupling.expand(Q_ind)
    map_serial = kin.jacobian_fn.map(n_batch, "serial")
    map_thread = kin.jacobian_fn.map(n_batch, "thread", 2)
    ext_map = fast.jacobian_fn.map(n_batch, "serial")
    Qt = Q_ind.T.copy()

    def pin_loop():
        for qt in Q:
            pinocchio_fk_jac(model, data, qt, fids)

    rb = max(3, repeat // 2)
    batched = {
        "pinocchio_loop": best(pin_loop, 1, rb) / n_batch,
        "sx_map_serial": best(lambda: map_serial(Qt, T), 1, rb) / n_batch,
        "sx_map_thread2": best(lambda: map_thread(Qt, T), 1, rb) / n_batch,
        "compiled_map_serial": best(lambda: ext_map(Qt, T), 1, rb) / n_batch,
        "compiled_c_loop": best(lambda: fast.batch(Q_ind, T), 3, rb) / n_batch,
    }
    # batched results equal the per-configuration Pinocchio ones
    pb, Jb, _, _ = fast.batch(Q_ind[:50], T)
    err_batch = max(
        max(np.abs(pb[t] - pinocchio_fk_jac(model, data, Q[t], fids)[0].ravel()).max() for t in range(50)),
        max(np.abs(Jb[t] - (pinocchio_fk_jac(model, data, Q[t], fids)[1][:, :3] @ hand.coupling.A)
                   .reshape(-1, hand.n_independent)).max() for t in range(50)),
    )
    pm, Jm = map_serial(Qt, T)
    err_map = np.abs(np.asarray(pm).T - fast.batch(Q_ind, T)[0]).max()
    return dict(name=name, source=source, k=len(frames), n=hand.n_joints, m=hand.n_independent,
                ops=kin.n_ops, build=t_build, compile=t_compile, cached=not fast.library.compiled_now,
                single=single, batched=batched, err=max(err_p, err_J, err_batch, err_map))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hands", default=",".join(URDFS), help="comma-separated subset of " + ", ".join(URDFS))
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    names = [h.strip() for h in args.hands.split(",") if h.strip()]
    bad = [h for h in names if h not in URDFS]
    if bad:
        ap.error(f"unknown hand(s) {bad}; valid: {', '.join(URDFS)}")
    rng = np.random.default_rng(0)
    rows = []
    for name in names:
        r = bench_hand(name, args.batch, args.repeat, rng)
        rows.append(r)
        print(f"[{name}] {r['source']}: {r['k']} frames, {r['n']} joints ({r['m']} independent), kernel "
              f"{r['ops']} instructions, SX build {r['build'] * 1e3:.0f} ms, compile {r['compile']:.2f} s"
              f"{' (cache hit)' if r['cached'] else ''}, max |difference to Pinocchio| {r['err']:.1e}",
              file=sys.stderr)
    us = 1e6
    print(f"\nload average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; times in µs, "
          "ratio = Pinocchio time / method time\n")
    print("Single call, FK + Jacobian of all frames (fixed wrist):\n")
    cols = ["pinocchio", "hand_api", "casadi_sx", "compiled_external", "compiled_kernel",
            "compiled_kernel_nocopy", "compiled_kernel_free_wrist", "c_code_only"]
    print("| hand | frames | " + " | ".join(cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for r in rows:
        s = r["single"]
        cells = [f"{s[c] * us:.1f} ({s['pinocchio'] / s[c]:.2g}x)" if c != "pinocchio" else f"{s[c] * us:.1f}"
                 for c in cols]
        print(f"| {r['name']} | {r['k']} | " + " | ".join(cells) + " |")
    print(f"\nBatched, {args.batch} configurations, µs per configuration:\n")
    cols = ["pinocchio_loop", "sx_map_serial", "sx_map_thread2", "compiled_map_serial", "compiled_c_loop"]
    print("| hand | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for r in rows:
        b = r["batched"]
        cells = [f"{b[c] * us:.2f} ({b['pinocchio_loop'] / b[c]:.2g}x)" if c != "pinocchio_loop"
                 else f"{b[c] * us:.2f}" for c in cols]
        print(f"| {r['name']} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
