"""The hand model fitted to the two captured sequences in ../shared (thresholds from measured values).

Measured (bench/bench_human.py, bench/RESULTS.md "Human hand"):
  DexMV mustard (122 frames, MANO-based): residual mean 1.26 mm, p95 1.41 mm, max 1.69 mm; all frames
      converged; 99.2 % of frames inside the anatomical limits (1 frame: index abduction -32 deg).
  MediaPipe (621 frames, free motion): mean 3.18 mm, p95 5.44 mm, max 7.2 mm; 70 % of frames inside
      the limits with the plain fit (MediaPipe folds occluded ring/pinky fingers implausibly and its bone
      lengths vary by 5-15 % between frames); with limit_weight=0.2 every frame is within 0.5 deg of
      the limits for +0.07 mm of mean residual.
Thresholds leave ~20 % margin on residuals and ~10 points on fractions; each fails on a model or solver
that is wrong (a 5 mm palm error, a swapped angle sign or an unconverged shape all break them).
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_path
from hands.human.fit import fit_hand_model
from hands.human.model import BONE_NAMES, BONES, HumanHandModel

MODEL = HumanHandModel()


def _load(name, key):
    return np.load(shared_path("data", "human", name))[key]


@pytest.fixture(scope="module")
def dexmv():
    kp = _load("dexmv_relocate_mustard.npz", "keypoints_cam")
    return kp, fit_hand_model(kp, progress=False)


@pytest.fixture(scope="module")
def mediapipe():
    kp = _load("mediapipe_right_621.npz", "keypoints")
    return kp, fit_hand_model(kp, progress=False)


def _check_bone_lengths(kp, res, tol_mm):
    L = res.bone_lengths * 1e3
    measured = np.array([np.median(np.linalg.norm(kp[:, j] - kp[:, i], axis=-1)) for _, i, j in BONES]) * 1e3
    # The fit reproduces the sequence's own (median) bone lengths ...
    np.testing.assert_allclose(L, measured, atol=tol_mm)
    # ... which are those of an adult hand: palm rays 60-120 mm, phalanges 12-50 mm, and each finger's
    # proximal phalanx its longest.
    for b, name in enumerate(BONE_NAMES):
        lo, hi = (60, 120) if name.endswith("metacarpal") and not name.startswith("thumb") else (12, 50)
        assert lo < L[b] < hi, (name, L[b])
    for f in range(1, 5):
        prox, mid, dist = L[4 * f + 1], L[4 * f + 2], L[4 * f + 3]
        assert prox > mid and prox > dist, BONE_NAMES[4 * f + 1]
    assert 0.85 < res.global_scale < 1.15


def test_dexmv_fit(dexmv):
    kp, res = dexmv
    stats = res.residual_stats_mm()
    assert res.all_converged, res.summary()
    assert stats["mean"] < 1.6 and stats["p95"] < 1.9, res.summary()
    assert res.fraction_within_limits() >= 0.95, res.summary()
    _check_bone_lengths(kp, res, tol_mm=1.0)


@pytest.mark.slow
def test_mediapipe_fit(mediapipe):
    kp, res = mediapipe
    stats = res.residual_stats_mm()
    assert res.shape_converged and res.converged.mean() >= 0.99, res.summary()
    assert stats["mean"] < 3.8 and stats["p95"] < 6.5, res.summary()
    assert res.fraction_within_limits() >= 0.6, res.summary()
    _check_bone_lengths(kp, res, tol_mm=2.5)


@pytest.mark.slow
def test_mediapipe_fit_with_soft_limits(mediapipe):
    kp, plain = mediapipe
    res = fit_hand_model(kp, limit_weight=0.2, bone_lengths=plain.bone_lengths, palm_angles=plain.palm_angles,
                         progress=False)
    assert res.converged.mean() >= 0.99
    assert res.fraction_within_limits(tolerance=np.deg2rad(1.0)) >= 0.99, res.summary()
    assert res.residual_stats_mm()["mean"] < plain.residual_stats_mm()["mean"] + 0.3
