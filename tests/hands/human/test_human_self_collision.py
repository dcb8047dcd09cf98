"""L_self = sum_i sum_{j != i} k_ij max(delta_ij - |h_i - h_j|, 0): value, gradient, batching."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_path
from hands.errors import InputError
from hands.human.model import HumanHandModel
from hands.human.self_collision import collision_radii, default_pair_weights, default_thresholds, self_collision_loss

MODEL = HumanHandModel()


def _reference(h, delta, k):
    """The paper's double sum, literally."""
    total = 0.0
    for i in range(21):
        for j in range(21):
            if j != i:
                total += k[i, j] * max(delta[i, j] - np.linalg.norm(h[i] - h[j]), 0.0)
    return total


def _open_hand():
    """Flat fingers, the thumb spread 45 deg away from the index (at zero it lies along the index)."""
    a = np.zeros(21)
    a[1] = np.deg2rad(-45.0)
    return np.array(MODEL.keypoints(MODEL.params(a)))


def _pinch(depth):
    """Thumb tip pushed ``depth`` m into the index tip (their spheres' surfaces overlapping)."""
    kp = _open_hand()
    r = collision_radii()
    direction = np.array([1.0, 0.3, -0.2]) / np.linalg.norm([1.0, 0.3, -0.2])
    kp[4] = kp[8] + (r[4] + r[8] - depth) * direction
    return kp


def test_defaults():
    k = default_pair_weights()
    assert np.array_equal(k, k.T) and np.all(np.diag(k) == 0) and k.sum() == 2 * 150
    assert k[4, 8] == 1 and k[8, 12] == 1  # thumb tip - index tip, index tip - middle tip
    assert k[5, 6] == 0 and k[7, 8] == 0  # same finger
    assert k[5, 9] == 0 and k[0, 8] == 0  # palm-level pair, wrist
    d = default_thresholds()
    r = collision_radii()
    assert d[4, 8] == pytest.approx(r[4] + r[8]) and 0.012 < d[4, 8] < 0.02


def test_value_on_a_known_penetration():
    for depth in (0.0, 0.002, 0.005):
        kp = _pinch(depth)
        res = self_collision_loss(kp)
        assert res.value == pytest.approx(_reference(kp, default_thresholds(), default_pair_weights()), abs=1e-15)
        # Only the thumb-tip/index-tip pair is in contact: counted twice by the ordered double sum.
        assert res.value == pytest.approx(2 * depth, abs=1e-12)
        assert res.max_penetration == pytest.approx(depth, abs=1e-12)
        assert res.n_active == (2 if depth > 0 else 0)
    flat = self_collision_loss(_open_hand())
    assert flat.value == 0 and np.all(flat.gradient == 0)
    # At zero angles the thumb lies along the index finger, through it: the loss says so.
    assert self_collision_loss(MODEL.keypoints(MODEL.params())).value > 0


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    kp = _pinch(0.004)
    kp[12] = kp[8] + np.array([0.002, -0.009, 0.004])  # and the middle tip close to the index tip
    K = rng.uniform(0.5, 2.0, (21, 21)) * default_pair_weights()  # non-symmetric weights
    res = self_collision_loss(kp, weights=K)
    assert res.n_active >= 4
    h = 1e-7
    num = np.zeros((21, 3))
    for i in range(21):
        for c in range(3):
            e = np.zeros((21, 3))
            e[i, c] = h
            num[i, c] = (self_collision_loss(kp + e, weights=K).value -
                         self_collision_loss(kp - e, weights=K).value) / (2 * h)
    np.testing.assert_allclose(res.gradient, num, atol=1e-6)
    assert np.abs(res.gradient).max() > 0.5


def test_batched_equals_per_frame_and_the_literal_sum():
    kp = np.load(shared_path("data", "human", "mediapipe_right_621.npz"))["keypoints"]
    res = self_collision_loss(kp)
    assert res.value.shape == (621,) and res.gradient.shape == (621, 21, 3)
    D, K = default_thresholds(), default_pair_weights()
    for t in np.linspace(0, 620, 25).astype(int):
        one = self_collision_loss(kp[t])
        assert one.value == pytest.approx(res.value[t], abs=1e-15)
        np.testing.assert_allclose(one.gradient, res.gradient[t], atol=1e-15)
        assert res.value[t] == pytest.approx(_reference(kp[t], D, K), abs=1e-12)
    # Measured on this free-motion sequence: 18 % of frames have touching or interpenetrating
    # non-adjacent fingers (MediaPipe folds occluded fingers into each other), deepest 13.6 mm.
    frac = np.mean(res.value > 0)
    assert 0.05 < frac < 0.35
    assert 0.005 < res.max_penetration.max() < 0.025


def test_bad_input():
    with pytest.raises(InputError, match=r"\(\.\.\., 21, 3\)"):
        self_collision_loss(np.zeros((21, 2)))
    with pytest.raises(InputError, match="NaN"):
        self_collision_loss(np.full((21, 3), np.nan))
    with pytest.raises(InputError, match=r"\(21, 21\)"):
        self_collision_loss(np.zeros((21, 3)), weights=np.ones((20, 20)))
