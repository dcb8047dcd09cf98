"""The linear joint-space map on the real data of ../shared: self-calibration on the MediaPipe sequence, the
angle prediction error and keypoint error on the DexMV sequence (camera frame, never seen by the fit), the CLI.

Thresholds: the DexMV limits are the values measured with the shipped defaults, λ = 1e-2 and rule C
(bench/RESULTS.md, "Linear joint-space map") rounded up by about 25 %. They catch regressions in K2J, the
default M or the fit while leaving room for changes in the keypoint mapping that produces the targets.
The structural checks need no margin: calibration must beat the uncalibrated default on held-out frames of the
sequence it was fitted on, the keypoint optimiser must beat the linear map on the error it minimises, and the
linear map must beat a constant pose (the MediaPipe mean q) on keypoint error.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import shared_path
from hands.human.k2j import k2j
from hands.robot import load_hand
from retarget.joint_mapping import (
    DEFAULT_LAMBDA,
    LinearMap,
    angle_prediction_error,
    calibrate,
    default_mapping,
    keypoint_errors,
    load_mapping,
    map_sequence_linear,
    self_calibration_pairs,
)

pytestmark = pytest.mark.shared

HANDS = ("schunk_svh", "shadow", "inspire", "allegro", "leap")
# measured: SVH 7.5, Shadow 11.6, Inspire 5.2, Allegro 8.7, LEAP 18.2 deg; 14.7, 9.3, 22.0, 22.0, 24.1 mm
DEXMV_ANGLE_LIMIT_DEG = {"schunk_svh": 9.5, "shadow": 14.5, "inspire": 6.5, "allegro": 11.0, "leap": 23.0}
DEXMV_KEYPOINT_LIMIT_MM = {"schunk_svh": 18.5, "shadow": 12.0, "inspire": 27.5, "allegro": 27.5, "leap": 30.0}
# Hands whose rule-C joint targets on DexMV are determined by the matched keypoints. On Shadow and LEAP the
# ring/pinky chains only have their tip matched (rule C), so the optimiser's joint split is arbitrary (LEAP ring
# PIP sits at its −29° limit): no linear map of human angles can predict it, and a constant does as well.
ANGLE_BEATS_CONSTANT = ("schunk_svh", "inspire", "allegro")


@pytest.fixture(scope="module")
def data():
    mp = np.load(shared_path("data", "human", "mediapipe_right_621.npz"))["keypoints"]
    dx = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))["keypoints_cam"]
    return mp, dx


@pytest.fixture(scope="module")
def calibrated(data):
    from retarget.mapping import Retargeter

    mp, dx = data
    out = {}
    th_dx = k2j(dx).angles
    for name in HANDS:
        hand = load_hand(name)
        rt = Retargeter(hand, "C", wrist="fixed")
        pairs = self_calibration_pairs(hand, [mp], names=["mediapipe_right_621.npz"], retargeter=rt)
        res = calibrate(hand, pairs, lam=DEFAULT_LAMBDA, retargeter=rt)
        out[name] = dict(hand=hand, rt=rt, pairs=pairs, res=res, seq_dx=rt.map_sequence(dx), th_dx=th_dx)
    return out


@pytest.mark.parametrize("name", HANDS)
def test_keypoint_error_has_the_keypoint_mappings_definition(calibrated, data, name):
    c = calibrated[name]
    seq = c["seq_dx"]
    e = keypoint_errors(c["rt"], seq.q_independent, data[1], seq.scale)
    np.testing.assert_allclose(e, seq.keypoint_error, rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", HANDS)
def test_self_calibration_on_mediapipe(calibrated, name):
    c = calibrated[name]
    res = c["res"]
    assert res.n_holdout == 124 and res.n_train + res.n_holdout + res.n_unusable == 621
    assert res.n_unusable <= 6  # the keypoint mapping's solver fails on at most 1 % of the frames
    # calibration beats the uncalibrated default on frames it did not see (measured ratios 0.45-0.76)
    assert res.holdout_error.overall_deg < 0.85 * res.prior_holdout_error.overall_deg
    assert res.mapping.calibration["frames_train"] == res.n_train
    assert res.holdout_keypoint_error_mm > res.rule_holdout_keypoint_error_mm


@pytest.mark.parametrize("name", HANDS)
def test_dexmv_angle_prediction_and_keypoint_error(calibrated, data, name):
    c = calibrated[name]
    hand, rt, seq, pairs = c["hand"], c["rt"], c["seq_dx"], c["pairs"]
    lmap = LinearMap(hand, c["res"].mapping)
    r = lmap.map_angles(c["th_dx"])
    names = hand.independent_names
    ae = angle_prediction_error(r.q_independent, seq.q_independent, names)
    ke = float(np.nanmean(keypoint_errors(rt, r.q_independent, data[1], seq.scale)) * 1e3)
    rule_ke = float(np.nanmean(seq.keypoint_error) * 1e3)
    q_const = np.repeat(pairs.q_independent[pairs.usable].mean(axis=0)[None], len(seq), axis=0)
    ae_const = angle_prediction_error(q_const, seq.q_independent, names)
    ke_const = float(np.nanmean(keypoint_errors(rt, q_const, data[1], seq.scale)) * 1e3)
    assert ae.frames == 122 and ae.per_joint_deg.shape == (hand.n_independent,)
    assert ae.overall_deg < DEXMV_ANGLE_LIMIT_DEG[name]
    assert ke < DEXMV_KEYPOINT_LIMIT_MM[name]
    assert ke > rule_ke  # the optimiser minimises this error: the linear map cannot beat it on average
    assert ke < ke_const - 3.0  # the map carries the human pose: better than a constant pose by >= 3 mm
    if name in ANGLE_BEATS_CONSTANT:
        assert ae.overall_deg < ae_const.overall_deg - 1.0
    assert r.clip_fraction < 0.05


def test_calibrated_inspire_index_row_keeps_the_papers_structure(calibrated):
    m = calibrated["inspire"]["res"].mapping
    i = m.joint_names.index("index_proximal_joint")
    read = {m.angle_names[k]: m.M[i, k] for k in np.flatnonzero(m.pattern[i])}
    assert set(read) == {"index_mcp_flexion", "index_pip_flexion", "index_dip_flexion"}
    assert all(v > 0 for v in read.values())  # every flexion closes the finger
    assert np.count_nonzero(m.M[i]) == 3


def test_cli_calibrate_then_map_linear(tmp_path, capsys):
    from retarget.cli import main

    mp = shared_path("data", "human", "mediapipe_right_621.npz")
    dx = shared_path("data", "human", "dexmv_relocate_mustard.npz")
    out = tmp_path / "inspire_M.toml"
    assert main(["calibrate", "--hand", "inspire", str(mp), f"{dx}:keypoints_cam", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames_holdout"] == 124 + 24 and summary["sources"][1].endswith(":keypoints_cam")
    assert summary["holdout_angle_error_deg"] < summary["prior_holdout_angle_error_deg"]
    hand = load_hand("inspire")
    m = load_mapping(out, hand)
    assert m.calibration["frames_holdout"] == 148 and m.M.shape == (6, 21)

    npz = tmp_path / "lin.npz"
    assert main(["map", "--hand", "inspire", "--method", "linear", "--mapping", str(out), str(dx), "--key",
                 "keypoints_cam", "--json", "--out", str(npz)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["method"] == "linear" and s["frames"] == 122 and s["hand"] == "inspire"
    ref = map_sequence_linear(hand, np.load(dx)["keypoints_cam"], mapping=out)
    assert s["mean_keypoint_error_mm"] == pytest.approx(ref.summary()["mean_keypoint_error_mm"], rel=1e-9)
    z = np.load(npz)
    assert z["q"].shape == (122, 12) and z["actuators"].shape == (122, 6)
    np.testing.assert_allclose(z["actuators"], z["q"] @ np.asarray(hand.description.C).T, atol=1e-12)

    # the default mapping, and a clear error for what the linear map cannot do
    assert main(["map", "--hand", "shadow", "--method", "linear", str(dx), "--key", "keypoints_cam", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mapping"].endswith("shadow.toml")
    assert main(["map", "--hand", "shadow", "--method", "linear", "--wrist", "free", str(dx), "--key",
                 "keypoints_cam"]) == 1
    assert "use --wrist fixed" in capsys.readouterr().err
    assert main(["map", "--hand", "shadow", "--method", "linear", "--mapping", str(out), str(dx), "--key",
                 "keypoints_cam"]) == 1
    assert "is for hand 'inspire', not 'shadow'" in capsys.readouterr().err
    assert default_mapping(hand).source.name == "inspire.toml"


def test_linear_sequence_flags_nonfinite_frames(calibrated, data):
    """A NaN frame is skipped (NaN q, status skipped_nonfinite_input), never filled in; the others are mapped."""
    from retarget.mapping.result import STATUS_NAMES

    c = calibrated["allegro"]
    k = np.array(data[1][:10])
    k[4, 7] = np.nan
    seq = map_sequence_linear(c["hand"], k, mapping=c["res"].mapping, retargeter=c["rt"])
    assert np.isnan(seq.q[4]).all() and np.isnan(seq.keypoint_error[4]).all()
    assert seq.reasons[4] == "skipped_nonfinite_input" and not seq.converged[4]
    ok = np.delete(np.arange(10), 4)
    assert np.isfinite(seq.q[ok]).all()
    assert set(seq.status[ok]) <= {STATUS_NAMES.index("converged_step"), STATUS_NAMES.index("error_above_tolerance")}
    ref = LinearMap(c["hand"], c["res"].mapping).map_keypoints(k[ok])
    np.testing.assert_allclose(seq.q[ok], ref.q, atol=1e-12)
    assert seq.summary()["frames"] == 10 and seq.info["method"] == "linear"
