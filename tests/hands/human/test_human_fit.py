"""Fitting the hand model: round trip on the model's own keypoints, missing joints, bad input."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hands.errors import InputError
from hands.human.angles import ANGLE_INDEX
from hands.human.fit import fit_hand_model
from hands.human.model import N_BONES, HandParams, HumanHandModel

MODEL = HumanHandModel()


def _sequence(seed, T=24):
    rng = np.random.default_rng(seed)
    A = MODEL.random_angles(rng, T, margin=np.deg2rad(2))
    Tw = np.tile(np.eye(4), (T, 1, 1))
    Tw[:, :3, :3] = Rotation.random(T, random_state=seed).as_matrix()
    Tw[:, :3, 3] = rng.normal(size=(T, 3)) * 0.3
    p = HandParams(A, Tw, global_scale=rng.uniform(0.85, 1.15), bone_scale=rng.uniform(0.85, 1.15, N_BONES),
                   palm_angles=MODEL.template_palm_angles + rng.normal(size=7) * 0.05)
    return p, MODEL.keypoints(p)


def _observable(A):
    """Abduction-like angles are azimuths: observable unless their bone is near the pole (cos el small)."""
    obs = np.ones(A.shape, dtype=bool)
    for f in ("index", "middle", "ring", "pinky"):
        obs[:, ANGLE_INDEX[f"{f}_mcp_abduction"]] = np.abs(np.cos(A[:, ANGLE_INDEX[f"{f}_mcp_flexion"]])) > 0.1
    obs[:, ANGLE_INDEX["thumb_cmc_flexion"]] = np.abs(np.cos(A[:, ANGLE_INDEX["thumb_cmc_abduction"]])) > 0.1
    obs[:, ANGLE_INDEX["thumb_mcp_flexion"]] = np.abs(np.cos(A[:, ANGLE_INDEX["thumb_mcp_abduction"]])) > 0.1
    return obs


@pytest.mark.parametrize("seed", [0, 1])
def test_round_trip_random_parameters(seed):
    p, kp = _sequence(seed)
    res = fit_hand_model(kp, progress=False)
    assert res.all_converged, res.summary()
    assert np.nanmax(res.errors) < 1e-4  # 0.1 mm on every keypoint of every frame
    np.testing.assert_allclose(res.keypoints, kp, atol=1e-4)
    np.testing.assert_allclose(res.bone_lengths, MODEL.bone_lengths(p), atol=1e-5)
    np.testing.assert_allclose(res.palm_angles, p.palm_angles, atol=np.deg2rad(0.1))
    obs = _observable(p.angles)
    assert obs.mean() > 0.9
    err = np.rad2deg(np.abs(res.angles - p.angles))
    assert err[obs].max() < 0.5
    np.testing.assert_allclose(res.T_world_wrist, p.T_world_wrist, atol=1e-4)  # 0.006 deg, 0.1 mm
    # The result re-evaluates through the model to its own keypoints.
    np.testing.assert_allclose(MODEL.keypoints(res.params), res.keypoints, atol=1e-12)
    assert not res.angles.flags.writeable and not res.errors.flags.writeable


def test_fixed_shape_and_missing_keypoints():
    p, kp = _sequence(2, T=12)
    kp = np.array(kp)
    kp[3, 13] = np.nan  # a ring MCP and a middle MCP missing: the rigid palm still fixes them
    kp[7, 9] = np.nan
    res = fit_hand_model(kp, bone_lengths=MODEL.bone_lengths(p), palm_angles=p.palm_angles, progress=False)
    assert res.all_converged and res.message == "shape given, not fitted"
    assert np.isnan(res.errors[3, 13]) and np.isnan(res.errors[7, 9])
    assert np.nanmax(res.errors) < 1e-4
    # The missing keypoints are predicted by the model from the others.
    truth = np.array(MODEL.keypoints(p))
    assert np.linalg.norm(res.keypoints[3, 13] - truth[3, 13]) < 1e-4
    assert np.linalg.norm(res.keypoints[7, 9] - truth[7, 9]) < 1e-4
    # A missing fingertip leaves its DIP flexion unobservable: the weak prior holds it at 0 and the
    # residual of the present keypoints stays exact.
    kp[5, 12] = np.nan
    res = fit_hand_model(kp, bone_lengths=MODEL.bone_lengths(p), palm_angles=p.palm_angles, progress=False)
    assert abs(res.angles[5, ANGLE_INDEX["middle_dip_flexion"]]) < 1e-6 and np.nanmax(res.errors) < 1e-4


def test_noise_gives_an_honest_residual():
    p, kp = _sequence(3, T=16)
    rng = np.random.default_rng(3)
    noisy = kp + rng.normal(scale=0.002, size=kp.shape)
    res = fit_hand_model(noisy, progress=False)
    # 2 mm per coordinate: |error| ~ 3.2 mm, less what the 48 free parameters per frame absorb.
    assert 1.5e-3 < np.mean(res.residual) < 3.2e-3
    assert np.allclose(np.nanmean(res.errors, axis=1), res.residual)
    assert np.abs(res.bone_lengths - MODEL.bone_lengths(p)).max() < 2.5e-3


def test_bad_input():
    p, kp = _sequence(4, T=3)
    with pytest.raises(InputError, match=r"\(T, 21, 3\)"):
        fit_hand_model(np.zeros((3, 20, 3)), progress=False)
    bad = np.array(kp)
    bad[1, 5] = np.nan
    with pytest.raises(InputError, match="wrist, index_mcp and pinky_mcp must be present"):
        fit_hand_model(bad, progress=False)
    with pytest.raises(InputError, match="metres"):
        fit_hand_model(np.array(kp) * 1000 + 200, progress=False)
    with pytest.raises(InputError, match="limit_weight"):
        fit_hand_model(kp, limit_weight=-1, progress=False)
