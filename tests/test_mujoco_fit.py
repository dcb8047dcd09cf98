"""A hand pose fitted to a captured human grasp, for the MuJoCo checks on real data (the mapping code does this
properly; this is a small stand-in so that the checks can be shown on the DexMV mustard grasp).

fit_grasp: damped least squares on [q_independent; wrist twist] that puts robot links (fingertips and middle
links, the pairs of dex-retargeting's offline configs) on the human keypoints, then, with the wrist fixed, opens
fingers out of the object and closes them until they touch it (MuJoCo collision detection, kinematic only).

The tests here check the fit itself: the DLS Jacobian step against finite differences, and the fitted
fingertips on the human ones.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest
from conftest import shared_path
from scipy.spatial.transform import Rotation

# Robot links and human keypoints matched (dex-retargeting 0.5.0 offline configs, ../shared/data/reference).
LINK_PAIRS = {
    "svh": (
        ["right_hand_c", "right_hand_t", "right_hand_s", "right_hand_r", "right_hand_q",
         "right_hand_b", "right_hand_p", "right_hand_o", "right_hand_n", "right_hand_i"],
        [4, 8, 12, 16, 20, 2, 6, 10, 14, 18],
    ),
    "shadow_right": (
        ["thtip", "fftip", "mftip", "rftip", "lftip", "thmiddle", "ffmiddle", "mfmiddle", "rfmiddle", "lfmiddle"],
        [4, 8, 12, 16, 20, 2, 6, 10, 14, 18],
    ),
}
HAND_URDFS = {"svh": ("schunk_svh", "schunk_svh_hand_right.urdf"), "shadow_right": ("shadow", "shadow_hand_right.urdf")}
FROZEN = {"shadow_right": ("WRJ1", "WRJ2")}  # wrist joints: the fit moves the arm, not the wrist
DEXMV_FRAME = 80  # the hand holds the bottle and has lifted it 7.7 cm


def se3_exp(twist: np.ndarray) -> np.ndarray:
    """exp of a world twist [v; ω] as a (4,4) left-multiplying transform (rotation about the world origin)."""
    v, w = twist[:3], twist[3:]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(w).as_matrix()
    th = np.linalg.norm(w)
    if th < 1e-12:
        T[:3, 3] = v
    else:
        K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / th
        V = np.eye(3) + (1 - np.cos(th)) / th * K + (th - np.sin(th)) / th * K @ K
        T[:3, 3] = V @ v
    return T


def kabsch(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """T (4,4) minimising Σ |T a_i − b_i|²."""
    ca, cb = A.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cb - R @ ca
    return T


@dataclass
class FittedGrasp:
    q: np.ndarray
    T_world_wrist: np.ndarray
    tip_error_m: np.ndarray  # per matched link after the DLS fit, before closing
    iterations: int
    closed_joints: tuple[str, ...]


def dls_fit(hand, links, targets, weights, T0, q0, iters=200, lam=1e-2, frozen=()):
    """Damped least squares on x = [q_ind; twist]: Δx = (JᵀWJ + λ²I)⁻¹ JᵀW r, r = targets − p(x).
    ``frozen`` independent joints keep their q0 value (the Shadow's wrist joints: the arm follows the palm)."""
    q_ind = hand.coupling.reduce(q0)[0]
    T = T0.copy()
    W = np.repeat(weights, 3)
    keep = np.array([n not in frozen for n in hand.independent_names] + [True] * 6, float)
    for it in range(iters):
        q = np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)
        p = hand.positions(q, links, T)
        r = (targets - p).ravel()
        J = hand.jacobians(q, links, T, independent=True, wrist=True)[:, :3, :].reshape(-1, hand.n_independent + 6)
        J = J * keep
        H = J.T @ (W[:, None] * J) + lam**2 * np.eye(J.shape[1])
        dx = np.linalg.solve(H, J.T @ (W * r))
        q_ind = np.clip(q_ind + dx[:hand.n_independent], hand.lower_independent, hand.upper_independent)
        T = se3_exp(dx[hand.n_independent:]) @ T
        if np.abs(dx).max() < 1e-7:
            break
    q = np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)
    return q, T, np.linalg.norm(targets - hand.positions(q, links, T), axis=1), it + 1


def _affected_geoms(scene, hand) -> np.ndarray:
    """(n_independent, ngeom) bool: geoms moved by each independent joint (through its coupled joints)."""
    m = scene.model
    out = np.zeros((hand.n_independent, m.ngeom), bool)
    parent = m.body_parentid
    for k in range(hand.n_independent):
        bodies = set()
        for j in np.flatnonzero(np.abs(hand.coupling.A[:, k]) > 1e-12):
            bodies.add(int(m.jnt_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, hand.joint_names[j])]))
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            while b > 0:
                if b in bodies:
                    out[k, g] = True
                    break
                b = int(parent[b])
    return out


def _touching_geoms(scene) -> set[int]:
    d = scene.data
    hits = set()
    for i in range(d.ncon):
        c = d.contact[i]
        for g, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if scene._hand_geom[g] and scene._obj_geom[other] and c.dist < 0:
                hits.add(int(g))
    return hits


def closing_directions(hand) -> np.ndarray:
    """+1 / −1 per independent joint that closes towards its far limit (the joint range lies mostly on one
    side of the open value 0: flexion), 0 for joints open in mid-range (abduction, thumb rotation)."""
    lo, hi = hand.lower_independent, hand.upper_independent
    return np.where(hi > 3 * np.maximum(-lo, 0), 1.0, np.where(-lo > 3 * np.maximum(hi, 0), -1.0, 0.0))


def settle_on_object(scene, hand, q, T_world_wrist, T_world_object, step=0.01, max_steps=300, frozen=(),
                     wrist_out_m=0.06):
    """Make the fitted pose touch the object instead of passing through it, then close the fingers onto it.

    1. Out: the wrist moves the palm out of the object along the palm's mean contact normal, 2 mm at a time,
       up to ``wrist_out_m``; then flexion joints whose geoms still penetrate open (towards 0 clipped into the
       limits), and where that is not enough the wrist moves out again, until nothing touches.
    2. In: every flexion joint (closing_directions) closes until a geom it moves touches the object (it then
       keeps half a step more: just in contact) or it reaches a limit.
    Returns (q, T_world_wrist, names of the joints that closed)."""
    aff = _affected_geoms(scene, hand)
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


def dexmv_world(frame: int = DEXMV_FRAME):
    """Human keypoints (21,3) and T_world_object of a DexMV frame, in a world whose z is up: the world frame is
    the bottle's frame at frame 0, when it stands on the table (its mesh z is its axis, cap up)."""
    d = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))
    P, K = d["mustard_pose_cam"], d["keypoints_cam"]
    T_cam_obj0 = np.vstack([P[0], [0, 0, 0, 1]])
    T_world_cam = np.linalg.inv(T_cam_obj0)
    T_world_obj = T_world_cam @ np.vstack([P[frame], [0, 0, 0, 1]])
    kp = K[frame] @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    # Re-orthonormalise: the stored rotations carry ~1e-6 of numerical error.
    U, _, Vt = np.linalg.svd(T_world_obj[:3, :3])
    T_world_obj[:3, :3] = U @ Vt
    return kp, T_world_obj


def fit_grasp(hand, scene, kp_world, T_world_object) -> FittedGrasp:
    links, idx = LINK_PAIRS[hand.name]
    targets = kp_world[idx]
    weights = np.array([1.0] * 5 + [0.3] * 5)
    q0 = np.clip(hand.coupling.expand(np.clip(0.0, hand.lower_independent, hand.upper_independent)), hand.lower, hand.upper)
    T0 = kabsch(hand.positions(q0, links), targets)
    frozen = FROZEN.get(hand.name, ())
    q, T, err, it = dls_fit(hand, links, targets, weights, T0, q0, frozen=frozen)
    q_closed, T, closed = settle_on_object(scene, hand, q, T, T_world_object, frozen=frozen)
    return FittedGrasp(q_closed, T, err, it, closed)


# ------------------------------------------------------------------------------------------------ tests
def _hand(name):
    from hands.robot import load_urdf

    folder, file = HAND_URDFS[name]
    return load_urdf(shared_path("data", "hands", folder, file))


def test_se3_exp_matches_first_order_twist():
    rng = np.random.default_rng(3)
    p = rng.normal(size=3)
    tw = rng.normal(size=6) * 1e-6
    moved = se3_exp(tw) @ np.append(p, 1.0)
    np.testing.assert_allclose(moved[:3] - p, tw[:3] + np.cross(tw[3:], p), atol=1e-11)


@pytest.mark.parametrize("name", ["svh", "shadow_right"])
def test_wrist_jacobian_columns_match_finite_differences(name):
    """The DLS step relies on Hand.jacobians(..., wrist=True) being the derivative of se3_exp-updated poses."""
    hand = _hand(name)
    links = LINK_PAIRS[name][0]
    rng = np.random.default_rng(0)
    q = hand.random_q(rng)
    T = se3_exp(rng.normal(size=6) * 0.3)
    J = hand.jacobians(q, links, T, independent=True, wrist=True)[:, :3, hand.n_independent:]
    eps = 1e-6
    for c in range(6):
        tw = np.zeros(6)
        tw[c] = eps
        fd = (hand.positions(q, links, se3_exp(tw) @ T) - hand.positions(q, links, se3_exp(-tw) @ T)) / (2 * eps)
        np.testing.assert_allclose(J[:, :, c], fd, atol=1e-7)


@pytest.mark.parametrize("name", ["svh", "shadow_right"])
def test_dls_fit_puts_fingertips_on_the_human_ones(name):
    hand = _hand(name)
    kp, _ = dexmv_world()
    links, idx = LINK_PAIRS[name]
    q0 = np.clip(hand.coupling.expand(np.clip(0.0, hand.lower_independent, hand.upper_independent)), hand.lower, hand.upper)
    T0 = kabsch(hand.positions(q0, links), kp[idx])
    q, T, err, _ = dls_fit(hand, links, kp[idx], np.array([1.0] * 5 + [0.3] * 5), T0, q0, frozen=FROZEN.get(name, ()))
    assert hand.within_limits(q)
    # Robot and human hands differ in size and joints: the fingertips land within a couple of centimetres.
    assert err[:5].mean() < 0.025, err
    start = np.linalg.norm(kp[idx] - hand.positions(q0, links, T0), axis=1)
    assert err[:5].mean() < 0.5 * start[:5].mean()
