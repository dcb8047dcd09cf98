"""The parametric human hand: forward kinematics, its Jacobian, frames, capsules, parameter checks."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hands.errors import InputError
from hands.human.fit import _exp_so3_np, _Problem
from hands.human.frames import palm_frame_np, wrist_frame
from hands.human.model import BONES, CAPSULES, N_BONES, HandParams, HumanHandModel

MODEL = HumanHandModel()


def _random_params(rng, n=None, pose=True):
    A = MODEL.random_angles(rng, n)
    shape = () if n is None else (n,)
    T = None
    if pose:
        T = np.tile(np.eye(4), shape + (1, 1))
        T[..., :3, :3] = Rotation.random(n or 1, random_state=rng.integers(1 << 31)).as_matrix().reshape(shape + (3, 3))
        T[..., :3, 3] = rng.normal(size=shape + (3,)) * 0.3
    return HandParams(A, T, global_scale=rng.uniform(0.8, 1.2), bone_scale=rng.uniform(0.85, 1.15, N_BONES),
                      palm_angles=MODEL.template_palm_angles + rng.normal(size=7) * 0.05)


def test_base_frame_is_the_canonical_wrist_frame():
    rng = np.random.default_rng(0)
    p = _random_params(rng, 50)
    kp = MODEL.keypoints(p)
    np.testing.assert_allclose(wrist_frame(kp), p.T_world_wrist, atol=1e-12)


def test_bone_lengths_are_template_times_scales():
    rng = np.random.default_rng(1)
    p = _random_params(rng, 20)
    kp = MODEL.keypoints(p)
    want = MODEL.template_bone_lengths * p.global_scale * p.bone_scale
    for b, (_, i, j) in enumerate(BONES):
        np.testing.assert_allclose(np.linalg.norm(kp[:, j] - kp[:, i], axis=-1), want[b], rtol=0, atol=1e-14)


def test_numpy_and_casadi_forward_kinematics_agree():
    rng = np.random.default_rng(2)
    p = _random_params(rng, 10, pose=False)
    kp = MODEL.keypoints(p)
    L, pa = MODEL.bone_lengths(p), MODEL.palm_angles(p)
    f = MODEL.casadi_keypoints
    for t in range(10):
        np.testing.assert_allclose(np.asarray(f(p.angles[t], L, pa)).reshape(21, 3), kp[t], atol=1e-14)


def test_fit_jacobians_match_finite_differences():
    """The Jacobians the fitter uses (CasADi, w.r.t. pose, angles, lengths, palm) vs central differences."""
    rng = np.random.default_rng(3)
    prob = _Problem(MODEL, 1e-4, 0.0)
    for _ in range(3):
        z = np.concatenate([rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.2, MODEL.random_angles(rng)])
        xs = np.concatenate([MODEL.template_bone_lengths * rng.uniform(0.9, 1.1, N_BONES),
                             MODEL.template_palm_angles + rng.normal(size=7) * 0.03])
        R0 = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
        pred, jf, js = prob.eval_all(z[None], xs, R0[None])
        h = 1e-6
        num_f = np.stack([(prob.eval_all((z + h * e)[None], xs, R0[None])[0] -
                           prob.eval_all((z - h * e)[None], xs, R0[None])[0])[0] / (2 * h) for e in np.eye(27)], 1)
        num_s = np.stack([(prob.eval_all(z[None], xs + h * e, R0[None])[0] -
                           prob.eval_all(z[None], xs - h * e, R0[None])[0])[0] / (2 * h) for e in np.eye(27)], 1)
        np.testing.assert_allclose(jf[0], num_f, atol=1e-7)
        np.testing.assert_allclose(js[0], num_s, atol=1e-7)
        # The predicted keypoints are the model's, posed by R0 Exp(omega) and t.
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R0 @ _exp_so3_np(z[:3]), z[3:6]
        L, pa = xs[:N_BONES], xs[N_BONES:]
        scale = L / MODEL.template_bone_lengths
        direct = MODEL.keypoints(HandParams(z[6:], T, 1.0, scale, pa))
        np.testing.assert_allclose(pred[0].reshape(21, 3), direct, atol=1e-12)


def test_exp_so3_matches_scipy():
    rng = np.random.default_rng(4)
    w = rng.normal(size=(20, 3))
    w[0] = 0.0
    w[1] = 1e-9
    np.testing.assert_allclose(_exp_so3_np(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-14)


def test_zero_angles_give_a_flat_hand_with_straight_parallel_fingers():
    kp = MODEL.keypoints(MODEL.params())
    _, nu, l, d = palm_frame_np(kp)
    for mcp in (5, 9, 13, 17):
        for j in range(3):
            bone = kp[mcp + j + 1] - kp[mcp + j]
            np.testing.assert_allclose(bone / np.linalg.norm(bone), d, atol=1e-12)
    thumb = kp[2] - kp[1]
    np.testing.assert_allclose(thumb / np.linalg.norm(thumb), d, atol=1e-12)


def test_positive_flexion_moves_fingertips_towards_the_palm_and_abduction_spreads():
    a = np.zeros(21)
    base = MODEL.keypoints(MODEL.params(a))
    _, nu, l, d = palm_frame_np(base)
    for i, tip in ((6, 8), (10, 12), (14, 16), (18, 20)):  # MCP flexions
        b = a.copy()
        b[i] = 0.5
        assert (MODEL.keypoints(MODEL.params(b))[tip] - base[tip]) @ nu > 0.01
    for i, tip, side in ((5, 8, +1), (9, 12, +1), (13, 16, -1), (17, 20, -1)):  # abductions
        b = a.copy()
        b[i] = 0.3
        assert side * ((MODEL.keypoints(MODEL.params(b))[tip] - base[tip]) @ l) > 0.01
    b = a.copy()
    b[0] = 0.5  # thumb palmar abduction lifts the thumb tip in front of the palm
    assert (MODEL.keypoints(MODEL.params(b))[4] - base[4]) @ nu > 0.01
    b = a.copy()
    b[1] = 0.5  # thumb CMC flexion swings it towards the little finger
    assert (MODEL.keypoints(MODEL.params(b))[4] - base[4]) @ l < -0.01


def test_capsules_follow_keypoints_and_scale_radii():
    rng = np.random.default_rng(5)
    p = _random_params(rng, 4)
    kp = MODEL.keypoints(p)
    seg, rad = MODEL.capsules(p)
    assert seg.shape == (4, len(CAPSULES), 2, 3) and rad.shape == (len(CAPSULES),)
    for c, (_, a, b, r) in enumerate(CAPSULES):
        np.testing.assert_array_equal(seg[:, c, 0], kp[:, a])
        np.testing.assert_array_equal(seg[:, c, 1], kp[:, b])
        assert rad[c] == pytest.approx(r * p.global_scale)
    assert not seg.flags.writeable and not kp.flags.writeable


def test_params_reject_bad_input():
    with pytest.raises(InputError, match=r"angles must have shape \(\.\.\., 21\)"):
        HandParams(np.zeros(20))
    with pytest.raises(InputError, match="NaN"):
        HandParams(np.full(21, np.nan))
    with pytest.raises(InputError, match="rigid transform"):
        HandParams(np.zeros(21), np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match="global_scale"):
        HandParams(np.zeros(21), global_scale=-1.0)
    with pytest.raises(InputError, match=r"bone_scale must have shape \(20\)"):
        HandParams(np.zeros(21), bone_scale=np.ones(21))


def test_within_limits():
    lo, hi = MODEL.angle_limits.T
    assert MODEL.within_limits(0.5 * (lo + hi)).all()
    a = 0.5 * (lo + hi)
    a[7] = hi[7] + 0.01
    inside = MODEL.within_limits(a)
    assert not inside[7] and inside.sum() == 20
