"""The rule-based stand-in for refinement (from the validation's test fixtures): fit a robot hand onto human
keypoints, back the open hand off the object, close each finger until it touches, and MuJoCo "settle".

1. Rigid start: Kabsch alignment of the robot's keypoint links (dex-retargeting's offline config: 5 tips and 5
   middle links, human keypoints 4, 8, 12, 16, 20 and 2, 6, 10, 14, 18) at the mid-range pose to the human ones.
2. Damped least squares over the independent joints and the wrist twist (Hand.jacobians, independent=True,
   wrist=True), joints clipped to their limits.
3. Open each finger's own joints (those moving its tip and no other tip) to their rest value (0, clipped),
   translate the wrist out of the object (the capture has fingers inside the bottle) until the open hand is
   1 mm clear, then close each finger until its closest collision sample is within 2 mm of the surface
   (bisection along two straight closing paths; the touching configuration nearest the fitted pose wins).

:func:`settle_on_object` (MuJoCo collision, kinematic) closes a simple gripper onto an object: the pinch tests.
The optimisation-based refinement (:mod:`.optimise`, :func:`.refine.refine_grasps`) replaces this for real use.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from hands.robot.hand import closing_directions
from retarget.validation.hand_geometry import hand_geometry, object_box_world

from .execute import actuated_geoms


def load_mapped_grasp(path: Path, frame: int):
    """(q, T_world_wrist) of one frame of a ``retarget map --out`` GRASP.npz (the mapping's output)."""
    from retarget.validation.batch import load_grasp_file  # deferred: concurrent

    g = load_grasp_file(path)
    return g["q"][frame], g["T_world_wrist"][frame]


HUMAN_INDICES = (4, 8, 12, 16, 20, 2, 6, 10, 14, 18)
FIT_SPACING = 0.004  # m: coarser collision samples than the validation's 2 mm, the fit only needs the gaps


def config_links(yml: Path) -> list[str]:
    """target_link_names of a dex-retargeting YAML (read without a YAML dependency)."""
    text = yml.read_text()
    start = text.index("target_link_names:")
    block = text[start: text.index("]", start)]
    return [s.strip().strip("'\"") for s in block.split("[", 1)[1].replace("\n", " ").split(",") if s.strip()]


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """T (4,4) minimising Σ‖T src_i − dst_i‖² (rotation + translation)."""
    cs, cd = src.mean(0), dst.mean(0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cd - R @ cs
    return T


def fit_keypoints(hand, links, targets, iters: int = 150, damping: float = 0.01, weights=None):
    """(q, T_world_wrist, rms error m) of the DLS fit of ``links`` onto ``targets`` (k,3)."""
    w = np.ones(len(links)) if weights is None else np.asarray(weights, float)
    q_ind = 0.5 * (hand.lower_independent + hand.upper_independent)
    q = np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)
    T = kabsch(hand.positions(q, links), targets)
    n = hand.n_independent
    for _ in range(iters):
        r = (hand.positions(q, links, T) - targets) * w[:, None]
        J = hand.jacobians(q, links, T, independent=True, wrist=True)[:, :3, :] * w[:, None, None]
        J = J.reshape(-1, n + 6)
        dx = -np.linalg.solve(J.T @ J + damping**2 * np.eye(n + 6), J.T @ r.reshape(-1))
        q_ind = np.clip(q_ind + dx[:n], hand.lower_independent, hand.upper_independent)
        q = np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)
        T = pin.exp6(pin.Motion(dx[n:n + 3], dx[n + 3:])).homogeneous @ T
    err = np.linalg.norm(hand.positions(q, links, T) - targets, axis=1)
    return q, q_ind, T, float(np.sqrt(np.mean(err**2)))


def finger_joints(hand, q, tips) -> dict[str, np.ndarray]:
    """Independent joint columns of each tip that move it and no other tip (its "own" joints)."""
    J = hand.jacobians(q, tips, independent=True)
    moves = np.linalg.norm(J, axis=1) > 1e-9  # (tips, n_ind)
    return {t: np.flatnonzero(moves[i] & (moves.sum(0) == 1)) for i, t in enumerate(tips)}


def open_fingers(hand, q_ind, own) -> np.ndarray:
    """q_ind with every finger's own joints at their rest value (0 clipped into the limits: the open hand)."""
    q_open = np.array(q_ind, dtype=float)
    for cols in own.values():
        q_open[cols] = np.clip(0.0, hand.lower_independent[cols], hand.upper_independent[cols])
    return q_open


def expand_clipped(hand, q_ind):
    """The full joint vector of independent joints, clipped into the joint limits."""
    return np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)


def _min_sd(geo, hand, q_ind, T_world_wrist, obj, T_world_object, which):
    pts, _ = geo.surface_points(geo.poses(expand_clipped(hand, q_ind), T_world_wrist), which)
    sd, grad = obj.signed_distance_and_gradient(pts, T_world_object)
    return sd, grad


def back_off(hand, q_ind, T_world_wrist, obj, T_world_object, gap=0.001, step_max=0.01, iters=60):
    """Translate the wrist out of the object until every collision sample is at least ``gap`` outside."""
    geo = hand_geometry(hand, FIT_SPACING)
    T_world_wrist = np.array(T_world_wrist, dtype=float)
    lo, hi = object_box_world(obj, T_world_object)
    for _ in range(iters):
        which = geo.near(geo.poses(expand_clipped(hand, q_ind), T_world_wrist), lo, hi, 0.0)
        if not which:
            break
        sd, grad = _min_sd(geo, hand, q_ind, T_world_wrist, obj, T_world_object, which)
        bad = sd < gap
        if not bad.any():
            break
        d = (grad[bad] * (gap - sd[bad])[:, None]).sum(0)  # outward, weighted by the violation
        T_world_wrist[:3, 3] += d / (np.linalg.norm(d) + 1e-12) * min(float(gap - sd.min()) + 1e-4, step_max)
    return T_world_wrist


def close_fingers(hand, q_open, q_fit, T_world_wrist, obj, T_world_object, tips, contact=0.002):
    """Close each finger's own joints from ``q_open`` until the finger's closest collision sample is within
    ``contact`` of the object. Two straight closing paths per finger: along the fitted pose's direction until a
    joint limit, and to the limits on the fitted pose's side; along each the first touching configuration is
    found (20 steps, then 8 bisections) and the one nearest the fitted pose (range-normalised) is kept. A finger
    that reaches nothing keeps its closest approach. Returns (q_ind, per-tip gap m)."""
    geo = hand_geometry(hand, FIT_SPACING)
    q_ind = q_open.copy()
    own = finger_joints(hand, expand_clipped(hand, q_fit), tips)
    links = sorted({s.link for s in geo.shapes})
    Jl = hand.jacobians(expand_clipped(hand, q_fit), links, independent=True)
    gaps = {}
    for tip in tips:
        cols = own[tip]
        moved = {l for l, J in zip(links, Jl) if np.linalg.norm(J[:, cols]) > 1e-9}
        which = [sh.index for sh in geo.shapes if sh.link in moved]
        lo, hi, x0, xf = (hand.lower_independent[cols], hand.upper_independent[cols], q_open[cols], q_fit[cols])
        d = xf - x0
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(d > 0, (hi - x0) / d, np.where(d < 0, (lo - x0) / d, np.inf))
        ends = [np.where(xf >= x0, hi, lo)]
        if np.isfinite(room.min()) and room.min() > 0:
            ends.insert(0, x0 + room.min() * d)

        def gap_of(x):
            qq = q_ind.copy()
            qq[cols] = x
            return float(_min_sd(geo, hand, qq, T_world_wrist, obj, T_world_object, which)[0].min())

        found, closest = [], (np.inf, x0)
        for end in ends:
            a, b = 0.0, None
            for t in np.linspace(0.05, 1.0, 20):
                g = gap_of(x0 + t * (end - x0))
                if 0 <= g < closest[0]:
                    closest = (g, x0 + t * (end - x0))
                if g <= contact:
                    b = t
                    break
                a = t
            if b is None:
                continue
            for _ in range(8):
                m = 0.5 * (a + b)
                a, b = (m, b) if gap_of(x0 + m * (end - x0)) > contact else (a, m)
            x = x0 + b * (end - x0)
            found.append((float(np.linalg.norm((x - xf) / (hi - lo + 1e-9))), x))
        x = min(found, key=lambda c: c[0])[1] if found else closest[1]
        q_ind[cols] = x
        gaps[tip] = gap_of(x)
    return q_ind, gaps


def _touching_geoms(scene) -> set[int]:
    d = scene.data
    hits = set()
    for i in range(d.ncon):
        c = d.contact[i]
        for g, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if scene._hand_geom[g] and scene._obj_geom[other] and c.dist < 0:
                hits.add(int(g))
    return hits


def settle_on_object(scene, hand, q, T_world_wrist, T_world_object, step=0.01, max_steps=300, frozen=(),
                     wrist_out_m=0.06):
    """Make the fitted pose touch the object instead of passing through it, then close the fingers onto it.

    1. Out: the wrist moves the palm out of the object along the palm's mean contact normal, 2 mm at a time,
       up to ``wrist_out_m``; then flexion joints whose geoms still penetrate open (towards 0 clipped into the
       limits), and where that is not enough the wrist moves out again, until nothing touches.
    2. In: every flexion joint (closing_directions) closes until a geom it moves touches the object (it then
       keeps half a step more: just in contact) or it reaches a limit.
    Returns (q, T_world_wrist, names of the joints that closed)."""
    aff = actuated_geoms(scene)  # URDF hands: one actuator per independent joint, same order
    q_ind = hand.coupling.reduce(q)[0]
    lo, hi = hand.lower_independent, hand.upper_independent
    q_open = np.clip(0.0, lo, hi)
    movable = np.array([n not in frozen for n in hand.independent_names])
    flex = closing_directions(hand)
    T = T_world_wrist.copy()

    def set_q(qi):
        qf = np.clip(hand.coupling.expand(qi), hand.lower, hand.upper)
        scene.reset(qf, T, T_world_object)
        return qf

    rigid = scene._hand_geom & ~aff.any(0)  # geoms no joint moves: the palm (and a forearm)
    rigid_links = {scene.model.body(int(scene.model.geom_bodyid[g])).name for g in np.flatnonzero(rigid)}
    for _ in range(int(wrist_out_m / 0.002)):
        # The palm out first, along its own contact normals: that keeps the fitted finger shape and, for a
        # pinch, slides the fingertips along the faces they are on rather than off them.
        set_q(q_ind)
        c = scene.contacts()
        sel = [i for i, link in enumerate(c.links) if link in rigid_links]
        if not sel:
            break
        n = c.normals[sel].mean(0)
        T[:3, 3] -= 0.002 * n / max(np.linalg.norm(n), 1e-9)
    for _ in range(60):
        for _ in range(max_steps):
            set_q(q_ind)
            hits = _touching_geoms(scene)
            movers = (aff[:, sorted(hits)].any(1) if hits else np.zeros(len(q_ind), bool)) & movable
            # Only flexion joints open (against their closing direction, never past the open value): turning
            # a thumb's rotation joint to 0 would undo the opposition that makes the grasp.
            towards = np.clip(q_open - q_ind, -step, step) * movers * (flex != 0)
            if not np.abs(towards).max(initial=0.0) > 1e-12:
                break
            q_ind = q_ind + towards
        set_q(q_ind)
        c = scene.contacts()
        if c.count == 0:
            break
        n = c.normals.mean(0)
        T[:3, 3] -= 0.002 * n / max(np.linalg.norm(n), 1e-9)

    closing = flex * movable
    active = closing != 0
    for _ in range(max_steps):
        if not active.any():
            break
        trial = np.clip(q_ind + step * closing * active, lo, hi)
        set_q(trial)
        hits = _touching_geoms(scene)
        stop = aff[:, sorted(hits)].any(1) if hits else np.zeros(len(q_ind), bool)
        at_limit = np.isclose(trial, lo) | np.isclose(trial, hi)
        q_ind = np.where(active & ~stop, trial, np.where(active & stop, q_ind + 0.5 * step * closing, q_ind))
        active &= ~stop & ~at_limit
    closed = tuple(n for n, c_ in zip(hand.independent_names, closing) if c_ != 0)
    q_out = np.clip(hand.coupling.expand(np.clip(q_ind, lo, hi)), hand.lower, hand.upper)
    return q_out, T, closed
