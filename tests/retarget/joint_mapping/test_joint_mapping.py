"""Joint-space mapping M (UniFucGrasp): the shipped defaults, the TOML format, the linear map, the calibration.

Synthetic data and the built-in hands only (no ../shared): the real-data checks are in test_joint_mapping_real.py.
"""
from __future__ import annotations

import tomllib
import warnings

import numpy as np
import pytest

from hands.errors import UnknownNameError
from hands.human.angles import ABDUCTION_SIGN, ANGLE_INDEX, ANGLE_LIMITS, K2J_ANGLE_NAMES
from hands.robot import load_hand
from retarget.errors import RetargetError
from retarget.joint_mapping import (
    ANGLE_NAMES,
    CalibrationError,
    CalibrationPairs,
    CalibrationWarning,
    JointMapping,
    LinearMap,
    MappingFileError,
    MappingShapeError,
    Row,
    SingularCalibrationError,
    angle_prediction_error,
    calibrate,
    default_mapping,
    fit_mapping,
    holdout_mask,
    load_mapping,
    mapping_names,
    resolve_rows,
)
from retarget.joint_mapping.matrix import MAPPING_DIR, mapping_from_dict
from retarget.joint_mapping.toml_writer import dumps

HANDS = ("schunk_svh", "shadow", "inspire", "allegro", "leap")


@pytest.fixture(scope="module")
def hands():
    return {n: load_hand(n) for n in HANDS}


def random_theta(rng, n):
    """Human angles uniform inside the anatomical limits of hands.human.angles."""
    lo, hi = ANGLE_LIMITS[:, 0], ANGLE_LIMITS[:, 1]
    return lo + rng.random((n, len(ANGLE_NAMES))) * (hi - lo)


# ---------------------------------------------------------------------------------------------- defaults
def test_every_builtin_hand_has_a_default_mapping(hands):
    assert set(HANDS) <= set(mapping_names())
    for name, hand in hands.items():
        m = default_mapping(hand)
        assert m.M.shape == (hand.n_independent, 21) and m.b.shape == (hand.n_independent,)
        assert m.joint_names == hand.independent_names
        assert not m.M.flags.writeable and not m.b.flags.writeable and not m.pattern.flags.writeable
        assert ANGLE_NAMES == K2J_ANGLE_NAMES


def test_inspire_index_is_one_row_over_mcp_pip_dip(hands):
    """The paper's rectangular block: the index's one independent joint reads MCP, PIP and DIP flexion."""
    m = default_mapping(hands["inspire"])
    i = m.joint_names.index("index_proximal_joint")
    read = [ANGLE_NAMES[k] for k in np.flatnonzero(m.pattern[i])]
    assert read == ["index_mcp_flexion", "index_pip_flexion", "index_dip_flexion"]
    # least squares through q_int = 1.06399 q_prox − 0.04545 of rows q_prox ← mcp, q_int ← pip + dip:
    # q_prox = (mcp + c (pip + dip) + c·0.04545) / (1 + c²)
    c = 1.06399
    np.testing.assert_allclose(m.M[i, [ANGLE_INDEX["index_mcp_flexion"], ANGLE_INDEX["index_pip_flexion"],
                                       ANGLE_INDEX["index_dip_flexion"]]], [1 / (1 + c * c), c / (1 + c * c),
                                                                           c / (1 + c * c)], rtol=1e-12)
    assert m.b[i] == pytest.approx(c * 0.04545 / (1 + c * c), rel=1e-12)
    assert m.M.shape == (6, 21)


def test_shadow_blocks_are_square_diagonal(hands):
    """ShadowHand: one human angle per finger joint (diagonal scaling), of the same finger."""
    hand = hands["shadow"]
    m = default_mapping(hand)
    d = hand.description
    human = {"FF": "index", "MF": "middle", "RF": "ring", "LF": "pinky", "TH": "thumb"}
    for i, j in enumerate(m.joint_names):
        read = [ANGLE_NAMES[k] for k in np.flatnonzero(m.pattern[i])]
        if j.startswith("WR"):
            assert read == [] and m.b[i] == 0.0
        elif j == "LFJ5":
            assert set(read) == {"pinky_mcp_abduction", "pinky_mcp_flexion"} and not m.M[i].any()
        else:
            assert len(read) == 1 and read[0].startswith(human[j[:2]]), (j, read)
            assert abs(m.M[i, ANGLE_INDEX[read[0]]]) == 1.0
            assert d.finger_of_joint(j) == human[j[:2]]
    blocks = m.blocks()
    assert blocks["index"][1] == tuple(a for a in ANGLE_NAMES if a.startswith("index"))


@pytest.mark.parametrize("name", HANDS)
def test_default_signs_move_the_robot_fingertip_like_the_human_angle(hands, name):
    """Flexion moves the tip palmar (+x of the human wrist frame), abduction radial/ulnar as the human sign says."""
    hand = hands[name]
    lmap = LinearMap(hand)
    d = hand.description
    R = d.T_humanwrist_root[:3, :3]  # root axes -> human wrist axes
    theta0 = np.zeros(21)
    for k, a in enumerate(ANGLE_NAMES):
        if "flexion" in a and not a.startswith("thumb"):
            theta0[k] = 0.4  # a mid pose: every finger bent, so twist-abduction axes (Allegro) act sideways
    checked = 0
    for k, a in enumerate(ANGLE_NAMES):
        finger = a.split("_")[0]
        if finger == "thumb" or finger not in d.fingers or not lmap.mapping.pattern[:, k].any():
            continue
        if not np.any(lmap.mapping.M[:, k]):
            continue
        q0 = lmap.expand((theta0 @ lmap.mapping.M.T + lmap.mapping.b)[None])[0]
        th = theta0.copy()
        th[k] += 1e-3
        q1 = lmap.expand((th @ lmap.mapping.M.T + lmap.mapping.b)[None])[0]
        tip = f"{finger}_tip"
        dp = R @ (hand.keypoints(q1, [tip])[0] - hand.keypoints(q0, [tip])[0])
        if "flexion" in a:
            assert dp[0] > 0.2 * np.linalg.norm(dp), (a, dp)  # palmar
        else:
            assert ABDUCTION_SIGN[finger] * dp[1] > 0.5 * np.linalg.norm(dp), (a, dp)  # radial for +1
        checked += 1
    assert checked >= 12


def test_resolve_rows_is_least_squares_through_the_coupling(hands):
    """M θ + b minimises Σ_r (q_r(A q_ind + b_c) − row_r(θ))²: the normal equations hold to round-off."""
    hand = hands["schunk_svh"]
    data = tomllib.loads((MAPPING_DIR / "schunk_svh.toml").read_text())
    rows = [Row(r["joint"], tuple(r["inputs"]), tuple(r["coefficients"]), r.get("bias", 0.0)) for r in data["rows"]]
    M, b, P = resolve_rows(hand, rows)
    idx = [hand.joint_index(r.joint) for r in rows]
    A, bc = np.asarray(hand.coupling.A)[idx], np.asarray(hand.coupling.b)[idx]
    rng = np.random.default_rng(1)
    for theta in random_theta(rng, 5):
        target = np.array([sum(c * theta[ANGLE_INDEX[a]] for a, c in zip(r.inputs, r.coefficients)) + r.bias
                           for r in rows])
        q_ind = M @ theta + b
        grad = A.T @ (A @ q_ind + bc - target)
        assert np.abs(grad).max() < 1e-12
    # every robot row reads only what its rows read; Finger_Spread drives three fingers' spread
    i = hand.independent_names.index("right_hand_Finger_Spread")
    assert {ANGLE_NAMES[k] for k in np.flatnonzero(P[i])} == {
        "index_mcp_abduction", "ring_mcp_abduction", "pinky_mcp_abduction"}


# ---------------------------------------------------------------------------------------------- files
@pytest.mark.parametrize("name", HANDS)
def test_toml_round_trip_is_exact(hands, tmp_path, name):
    hand = hands[name]
    rng = np.random.default_rng(2)
    m0 = default_mapping(hand)
    M = np.where(m0.pattern, rng.normal(size=m0.M.shape), 0.0)
    m = JointMapping.from_arrays(hand, M, rng.normal(size=hand.n_independent) * 0.3, m0.pattern,
                                 calibration={"lambda": 0.01, "sources": ["a.npz", "b.npz"],
                                              "per_joint": {j: 1.5 for j in hand.independent_names}})
    path = m.save(tmp_path / "M.toml")
    back = load_mapping(path, hand)
    assert np.array_equal(back.M, m.M) and np.array_equal(back.b, m.b) and np.array_equal(back.pattern, m.pattern)
    assert back.calibration["sources"] == ["a.npz", "b.npz"]
    assert back.calibration["per_joint"][hand.independent_names[0]] == 1.5


def test_toml_writer_output_is_valid_toml():
    data = {"hand": "x", "n": 3, "f": 0.1, "flag": True, "names": ["a", "b \"q\""],
            "rows": [{"joint": "joint_0.0", "inputs": [], "coefficients": []}],
            "calibration": {"lambda": 1e-2, "per_joint_deg": {"joint_0.0": 2.0, "1": 3.0}}}
    assert tomllib.loads(dumps(data, "header")) == data
    with pytest.raises(ValueError, match="non-finite"):
        dumps({"x": float("nan")})


def _data(hand_name, rows):
    return {"hand": hand_name, "angles": "k2j", "rows": rows}


def test_bad_mapping_files_raise_one_clear_error(hands):
    hand = hands["inspire"]
    rows = tomllib.loads((MAPPING_DIR / "inspire.toml").read_text())["rows"]
    with pytest.raises(UnknownNameError, match="unknown joint 'index_joint'.*valid joints: index_proximal_joint"):
        mapping_from_dict(_data("inspire", rows + [{"joint": "index_joint", "inputs": [], "coefficients": []}]), hand)
    bad = [dict(r) for r in rows]
    bad[0]["inputs"] = ["index_mcp_flex"]
    with pytest.raises(UnknownNameError, match="unknown human angle 'index_mcp_flex'.*index_mcp_flexion"):
        mapping_from_dict(_data("inspire", bad), hand)
    bad = [dict(r) for r in rows]
    bad[0]["coefficients"] = [1.0, 2.0]
    with pytest.raises(MappingFileError, match="coefficients must be 1 finite numbers"):
        mapping_from_dict(_data("inspire", bad), hand)
    bad = [dict(r) for r in rows]
    bad[9]["bias"] = 40.0
    with pytest.raises(MappingFileError, match="radians \\(degrees given"):
        mapping_from_dict(_data("inspire", bad), hand)
    # drop every row that determines the ring's independent joint
    keep = [r for r in rows if not r["joint"].startswith("ring")]
    with pytest.raises(MappingFileError, match="do not determine the independent joint\\(s\\) ring_proximal_joint"):
        mapping_from_dict(_data("inspire", keep), hand)
    with pytest.raises(MappingFileError, match="is for hand 'shadow', not 'inspire'"):
        mapping_from_dict(_data("shadow", rows), hand)
    with pytest.raises(UnknownNameError, match="unknown mapping key 'matrix'"):
        mapping_from_dict({**_data("inspire", rows), "matrix": []}, hand)
    with pytest.raises(MappingFileError, match="joint 'index_proximal_joint' has two rows"):
        mapping_from_dict(_data("inspire", rows + [rows[0]]), hand)
    with pytest.raises(UnknownNameError, match="unknown mapping 'nohand'"):
        load_mapping("nohand", hand)
    with pytest.raises(MappingFileError, match="not found"):
        load_mapping("/nonexistent/M.toml", hand)


def test_wrong_shape_M_names_rows_and_columns(hands):
    hand = hands["inspire"]
    with pytest.raises(MappingShapeError, match=r"must have shape \(6, 21\): rows are the independent joints "
                                                r"index_proximal_joint.*got \(5, 21\)"):
        JointMapping.from_arrays(hand, np.zeros((5, 21)))
    with pytest.raises(MappingShapeError, match="one row per joint \\(12\\)"):
        JointMapping.from_arrays(hand, np.zeros((12, 21)))
    with pytest.raises(MappingShapeError, match="transposed"):
        JointMapping.from_arrays(hand, np.zeros((21, 6)))
    with pytest.raises(MappingShapeError, match=r"b for hand 'inspire' must have shape \(6,\)"):
        JointMapping.from_arrays(hand, np.zeros((6, 21)), np.zeros(5))
    P = np.zeros((6, 21), bool)
    with pytest.raises(MappingShapeError, match="outside the block structure"):
        JointMapping.from_arrays(hand, np.ones((6, 21)), None, P)
    with pytest.raises(MappingFileError, match="for hand 'inspire', not 'shadow'"):
        LinearMap(hands["shadow"], default_mapping(hand))


# ---------------------------------------------------------------------------------------------- the linear map
@pytest.mark.parametrize("name", HANDS)
def test_linear_map_equals_a_per_frame_loop(hands, name):
    hand = hands[name]
    lmap = LinearMap(hand)
    rng = np.random.default_rng(3)
    theta = random_theta(rng, 200)
    res = lmap.map_angles(theta)
    M, b = lmap.mapping.M, lmap.mapping.b
    lo, hi = hand.lower_independent, hand.upper_independent
    for t in range(0, 200, 7):
        raw = M @ theta[t] + b
        q_ind = np.minimum(np.maximum(raw, lo), hi)
        np.testing.assert_allclose(res.q_independent[t], q_ind, rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.q[t], hand.coupling.expand(q_ind), rtol=0, atol=1e-12)
        assert np.array_equal(res.clipped[t], (raw < lo) | (raw > hi))
    assert np.allclose(res.q, hand.coupling.expand(res.q_independent), atol=1e-12)  # on the coupling exactly
    assert 0.0 < res.clip_fraction < 1.0  # random angles over the whole anatomical range do hit limits
    out = np.empty_like(res.q_independent)
    np.testing.assert_allclose(lmap.apply(theta, out=out), res.q_independent, atol=1e-12)
    for a in (res.q, res.q_independent, res.clipped, res.theta):
        assert not a.flags.writeable
    assert theta.flags.writeable  # the caller's array is not frozen


def test_clip_flags_and_fractions(hands):
    hand = hands["inspire"]
    lmap = LinearMap(hand)
    theta = np.zeros((4, 21))
    for a in ("index_mcp_flexion", "index_pip_flexion", "index_dip_flexion"):
        theta[1, ANGLE_INDEX[a]] = 2.0  # M·θ + b ≈ 2.96 rad, past the 1.47 rad limit
    theta[2, ANGLE_INDEX["thumb_cmc_abduction"]] = -1.0  # below the yaw's 0 lower limit
    res = lmap.map_angles(theta)
    i = hand.independent_names.index("index_proximal_joint")
    y = hand.independent_names.index("thumb_proximal_yaw_joint")
    assert res.clipped[1, i] and res.q_independent[1, i] == hand.upper_independent[i]
    assert res.clipped[2, y] and res.q_independent[2, y] == hand.lower_independent[y]
    assert res.per_joint_clip_fraction()["index_proximal_joint"] == pytest.approx(0.25)
    assert res.frames_clipped_fraction == pytest.approx(res.clipped.any(axis=1).mean())


def test_bad_angles_raise_one_clear_error(hands):
    lmap = LinearMap(hands["allegro"])
    with pytest.raises(MappingShapeError, match=r"shape \(21,\) or \(T, 21\)"):
        lmap.map_angles(np.zeros((3, 20)))
    th = np.zeros((5, 21))
    th[3, 4] = np.nan
    with pytest.raises(MappingShapeError, match=r"NaN or inf in 1 frame\(s\) \(first: \[3\]\)"):
        lmap.map_angles(th)
    with pytest.raises(MappingShapeError, match="thumb_ip_flexion reaches 80: angles must be radians"):
        lmap.map_angles(np.eye(21)[4] * 80.0)
    assert isinstance(MappingShapeError("x"), RetargetError)


# ---------------------------------------------------------------------------------------------- calibration
def _synthetic_pairs(hand, rng, n=400, noise=0.0):
    """θ over the anatomical range; q from a known M in the default's pattern (no clipping: unbounded truth)."""
    m0 = default_mapping(hand)
    M_true = np.where(m0.pattern, m0.M + 0.3 * rng.normal(size=m0.M.shape), 0.0)
    b_true = 0.2 * rng.normal(size=hand.n_independent)
    theta = random_theta(rng, n)
    q = theta @ M_true.T + b_true + noise * rng.normal(size=(n, hand.n_independent))
    return theta, q, M_true, b_true


@pytest.mark.parametrize("name", ["inspire", "shadow"])
def test_fit_recovers_a_known_mapping_and_keeps_the_structure(hands, name):
    hand = hands[name]
    rng = np.random.default_rng(4)
    theta, q, M_true, b_true = _synthetic_pairs(hand, rng)
    m = fit_mapping(hand, theta, q, lam=0.0, on_singular="raise")
    np.testing.assert_allclose(m.M, M_true, atol=1e-10)
    np.testing.assert_allclose(m.b, b_true, atol=1e-10)
    assert np.all(m.M[~default_mapping(hand).pattern] == 0.0)


def test_ridge_solution_matches_an_augmented_least_squares(hands):
    """The ridge fit, intercept free, is lstsq of [X 1; √(λT) I 0] [m; b] = [y; √(λT) m0]."""
    hand = hands["inspire"]
    rng = np.random.default_rng(5)
    theta, q, _, _ = _synthetic_pairs(hand, rng, n=150, noise=0.05)
    lam = 0.03
    m = fit_mapping(hand, theta, q, lam=lam)
    prior = default_mapping(hand)
    T = len(theta)
    for i in range(hand.n_independent):
        cols = np.flatnonzero(prior.pattern[i])
        X = np.hstack([theta[:, cols], np.ones((T, 1))])
        reg = np.hstack([np.sqrt(lam * T) * np.eye(cols.size), np.zeros((cols.size, 1))])
        sol = np.linalg.lstsq(np.vstack([X, reg]), np.concatenate([q[:, i], np.sqrt(lam * T) * prior.M[i, cols]]),
                              rcond=None)[0]
        np.testing.assert_allclose(m.M[i, cols], sol[:-1], atol=1e-10)
        assert m.b[i] == pytest.approx(sol[-1], abs=1e-10)


def test_block_structure_fits_whole_fingers(hands):
    hand = hands["shadow"]
    rng = np.random.default_rng(6)
    theta, q, _, _ = _synthetic_pairs(hand, rng)
    m = fit_mapping(hand, theta, q, structure="block")
    i = hand.independent_names.index("FFJ3")
    assert {ANGLE_NAMES[k] for k in np.flatnonzero(m.pattern[i])} == {a for a in ANGLE_NAMES if a.startswith("index")}
    assert not m.pattern[hand.independent_names.index("WRJ1")].any()
    with pytest.raises(UnknownNameError, match="unknown structure 'dense'"):
        fit_mapping(hand, theta, q, structure="dense")


def test_singular_calibration_data(hands):
    hand = hands["inspire"]
    rng = np.random.default_rng(7)
    theta, q, _, _ = _synthetic_pairs(hand, rng)
    k = ANGLE_INDEX["thumb_cmc_abduction"]
    theta[:, k] = 0.3  # the human never moved it
    with pytest.raises(SingularCalibrationError, match="thumb_cmc_abduction is constant over the frames.*read by "
                                                       "thumb_proximal_yaw_joint") as info:
        fit_mapping(hand, theta, q)
    assert info.value.angles == ("thumb_cmc_abduction",)
    with pytest.warns(CalibrationWarning, match="thumb_cmc_abduction is constant"):
        m = fit_mapping(hand, theta, q, on_singular="regularise")
    y = hand.independent_names.index("thumb_proximal_yaw_joint")
    assert m.M[y, k] == pytest.approx(default_mapping(hand).M[y, k], abs=1e-12)  # stays at the prior
    with pytest.raises(SingularCalibrationError, match="λ = 0 cannot regularise"):
        fit_mapping(hand, theta, q, on_singular="regularise", lam=0.0)
    # collinear inputs of one row: PIP and DIP always equal
    theta2, q2, _, _ = _synthetic_pairs(hand, rng)
    theta2[:, ANGLE_INDEX["index_dip_flexion"]] = theta2[:, ANGLE_INDEX["index_pip_flexion"]]
    with pytest.raises(SingularCalibrationError, match="index_pip_flexion, index_dip_flexion are collinear"):
        fit_mapping(hand, theta2, q2)
    with warnings.catch_warnings():  # varied data: no warning at all
        warnings.simplefilter("error")
        fit_mapping(hand, *_synthetic_pairs(hand, rng)[:2], on_singular="regularise")


def test_bad_calibration_input(hands):
    hand = hands["inspire"]
    rng = np.random.default_rng(8)
    theta, q, _, _ = _synthetic_pairs(hand, rng, n=50)
    with pytest.raises(MappingShapeError, match=r"q_independent must be \(50, 6\)"):
        fit_mapping(hand, theta, q[:, :5])
    with pytest.raises(CalibrationError, match="cannot fit rows with 3 inputs and a bias"):
        fit_mapping(hand, theta[:3], q[:3])
    with pytest.raises(CalibrationError, match="λ must be >= 0"):
        fit_mapping(hand, theta, q, lam=-1.0)
    with pytest.raises(CalibrationError, match="50 human angle frames but 49 robot joint frames"):
        CalibrationPairs.from_arrays(hand, theta, q[:49])
    q_full = hand.coupling.expand(q)
    pairs = CalibrationPairs.from_arrays(hand, theta, q_full)  # all joints, on the coupling: reduced exactly
    np.testing.assert_allclose(pairs.q_independent, q, atol=1e-12)
    q_full[:, hand.joint_index("index_intermediate_joint")] += 0.1
    with pytest.raises(CalibrationError, match="violate the coupling.*index_intermediate_joint"):
        CalibrationPairs.from_arrays(hand, theta, q_full)


def test_calibrate_holds_out_every_fifth_frame_and_reports_errors(hands):
    hand = hands["allegro"]
    rng = np.random.default_rng(9)
    theta, q, _, _ = _synthetic_pairs(hand, rng, n=300, noise=0.02)
    q = np.clip(q, hand.lower_independent, hand.upper_independent)
    res = calibrate(hand, CalibrationPairs.from_arrays(hand, theta, q))
    assert (res.n_train, res.n_holdout) == (240, 60)
    assert res.holdout_error.overall_deg < res.prior_holdout_error.overall_deg
    assert res.mapping.calibration["frames_holdout"] == 60
    assert res.summary()["holdout_angle_error_deg"] == res.holdout_error.overall_deg
    assert list(np.flatnonzero(holdout_mask(12, 5))) == [4, 9]
    assert not holdout_mask(12, 0).any()
    with pytest.raises(CalibrationError, match="holdout_every must be 0"):
        holdout_mask(10, 1)


def test_angle_prediction_error_definition():
    names = ("a", "b")
    q_true = np.zeros((4, 2))
    q_pred = np.array([[0.01, 0.0], [-0.01, 0.0], [0.01, 0.02], [0.01, np.nan]])
    e = angle_prediction_error(q_pred, q_true, names)
    assert e.frames == 3
    np.testing.assert_allclose(e.per_joint_deg, np.rad2deg([0.01, 0.02 / 3]), rtol=1e-12)
    assert e.overall_deg == pytest.approx(np.rad2deg((0.01 + 0.02 / 3) / 2), rel=1e-12)
    with pytest.raises(MappingShapeError):
        angle_prediction_error(q_pred[:, :1], q_true, names)


@pytest.mark.parametrize("name", HANDS)
def test_left_builtin_hands_use_the_right_hands_mapping(hands, name):
    """Mirroring keeps every joint's meaning; only names change (the SVH's right_hand_* -> left_hand_*)."""
    left = load_hand(name, side="left")
    ml, mr = default_mapping(left), default_mapping(hands[name])
    assert ml.joint_names == left.independent_names
    assert np.array_equal(ml.M, mr.M) and np.array_equal(ml.b, mr.b)
