"""Hand FK and Jacobians against plain Pinocchio (1e-12) and against finite differences (1e-6), on the real hands.

Jacobian columns: full joints, independent joints (independent=True, J·A) and the wrist twist (wrist=True).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from _robot_support import VENDOR_MJCFS, VENDOR_URDFS
from conftest import shared_path
from hands.errors import InputError
from hands.robot import load_hand

ALL = list(VENDOR_URDFS) + list(VENDOR_MJCFS)
H = 1e-6


def _hand(name):
    return load_hand(name, model="vendor", vendor_dir=[shared_path("data", "hands"), shared_path("data", "hands_mjcf")])


def _plain_model(name):
    if name in VENDOR_URDFS:
        return pin.buildModelFromUrdf(str(shared_path("data", "hands", VENDOR_URDFS[name])))
    return pin.buildModelFromMJCF(str(shared_path("data", "hands_mjcf", VENDOR_MJCFS[name])))


def _pose(rng):
    A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    A *= np.sign(np.linalg.det(A))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = A, rng.normal(size=3) * 0.3
    return T


def _rot_fd(R_plus, R_minus, h):
    """World angular velocity by central differences: R(x+h) R(x−h)ᵀ ≈ exp([2hω]×), ω ≈ log(R₊ R₋ᵀ) / 2h."""
    return pin.log3(R_plus @ R_minus.T) / (2 * h)


@pytest.fixture(scope="module", params=ALL)
def hand(request):
    return _hand(request.param)


def test_fk_and_jacobians_equal_plain_pinocchio(hand):
    model = _plain_model(hand.name)
    data = model.createData()
    assert tuple(model.names[1:]) == hand.joint_names
    rng = np.random.default_rng(0)
    frames = [f.name for f in model.frames[1:]]
    for _ in range(3):
        q, T_ww = hand.random_q(rng), _pose(rng)
        pin.framesForwardKinematics(model, data, q)
        T = hand.fk(q, frames, T_ww)
        pin.computeJointJacobians(model, data, q)
        J = hand.jacobians(q, frames, T_ww)
        Ji = hand.jacobians(q, frames, T_ww, independent=True)
        R6 = np.kron(np.eye(2), T_ww[:3, :3])
        for k, f in enumerate(frames):
            fid = model.getFrameId(f)
            np.testing.assert_allclose(T[k], T_ww @ data.oMf[fid].homogeneous, rtol=0, atol=1e-12)
            Jp = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(J[k], R6 @ Jp, rtol=0, atol=1e-12)
            np.testing.assert_allclose(Ji[k], R6 @ Jp @ hand.coupling.A, rtol=0, atol=1e-12)


def test_batched_fk_equals_single_calls(hand):
    q = hand.random_q(np.random.default_rng(1), 4)
    frames = list(hand.description.keypoint_frames()[0])
    Tb = hand.fk(q, frames)
    assert Tb.shape == (4, len(frames), 4, 4)
    for t in range(4):
        np.testing.assert_array_equal(Tb[t], hand.fk(q[t], frames))


def test_jacobians_match_finite_differences(hand):
    rng = np.random.default_rng(2)
    frames = list(dict.fromkeys(hand.description.keypoint_frames()[0]))
    q, T_ww = hand.random_q(rng, margin=0.05), _pose(rng)
    J = hand.jacobians(q, frames, T_ww, wrist=True)
    n = hand.n_joints
    for i in range(n):
        dq = np.zeros(n)
        dq[i] = H
        Tp, Tm = hand.fk(q + dq, frames, T_ww), hand.fk(q - dq, frames, T_ww)
        for k in range(len(frames)):
            np.testing.assert_allclose(J[k, :3, i], (Tp[k, :3, 3] - Tm[k, :3, 3]) / (2 * H), atol=1e-6)
            np.testing.assert_allclose(J[k, 3:, i], _rot_fd(Tp[k, :3, :3], Tm[k, :3, :3], H), atol=1e-6)
    for c in range(6):  # wrist twist [v; ω] in world axes, applied on the left of T_world_wrist
        e = np.zeros(6)
        e[c] = H
        Tp = hand.fk(q, frames, pin.exp6(e).homogeneous @ T_ww)
        Tm = hand.fk(q, frames, pin.exp6(-e).homogeneous @ T_ww)
        for k in range(len(frames)):
            np.testing.assert_allclose(J[k, :3, n + c], (Tp[k, :3, 3] - Tm[k, :3, 3]) / (2 * H), atol=1e-6)
            np.testing.assert_allclose(J[k, 3:, n + c], _rot_fd(Tp[k, :3, :3], Tm[k, :3, :3], H), atol=1e-6)


def test_independent_jacobians_match_finite_differences(hand):
    rng = np.random.default_rng(3)
    frames = list(dict.fromkeys(hand.description.keypoint_frames()[0]))
    q_ind = hand.coupling.reduce(hand.random_q(rng, margin=0.05))[0]
    T_ww = _pose(rng)
    J = hand.jacobians(hand.coupling.expand(q_ind), frames, T_ww, independent=True)
    Jk = hand.keypoint_jacobians(hand.coupling.expand(q_ind), None, T_ww, independent=True, wrist=True)
    m = hand.n_independent
    for i in range(m):
        dq = np.zeros(m)
        dq[i] = H
        qp, qm = hand.coupling.expand(q_ind + dq), hand.coupling.expand(q_ind - dq)
        Tp, Tm = hand.fk(qp, frames, T_ww), hand.fk(qm, frames, T_ww)
        for k in range(len(frames)):
            np.testing.assert_allclose(J[k, :3, i], (Tp[k, :3, 3] - Tm[k, :3, 3]) / (2 * H), atol=1e-6)
            np.testing.assert_allclose(J[k, 3:, i], _rot_fd(Tp[k, :3, :3], Tm[k, :3, :3], H), atol=1e-6)
        fd = (hand.keypoints(qp, None, T_ww) - hand.keypoints(qm, None, T_ww)) / (2 * H)
        np.testing.assert_allclose(Jk[:, :, i], fd, atol=1e-6)
    q = hand.coupling.expand(q_ind)
    for c in range(6):
        e = np.zeros(6)
        e[c] = H
        fd = (hand.keypoints(q, None, pin.exp6(e).homogeneous @ T_ww)
              - hand.keypoints(q, None, pin.exp6(-e).homogeneous @ T_ww)) / (2 * H)
        np.testing.assert_allclose(Jk[:, :, m + c], fd, atol=1e-6)


def test_bad_kinematics_input_is_one_clear_error(hand):
    with pytest.raises(InputError, match=f"must end in dimension {hand.n_joints}"):
        hand.fk(np.zeros(hand.n_joints + 1))
    q = np.zeros(hand.n_joints)
    q[0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        hand.fk(q)
    with pytest.raises(InputError, match="proper rotation"):
        hand.fk(np.zeros(hand.n_joints), None, np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(KeyError, match="unknown frame 'nope'"):
        hand.fk(np.zeros(hand.n_joints), ["nope"])
