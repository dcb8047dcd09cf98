"""Keypoint mapping: rules, the CasADi problem, the compiled LM solver, the retargeter, bad input."""
from __future__ import annotations

import numpy as np
import pytest

from _mapping_support import fk_targets, rule_problem, solver_bounds
from hands.keypoints import KEYPOINT_INDEX
from hands.robot import load_hand
from hands.robot.builtin import BUILTIN_NAMES
from retarget.errors import RetargetError
from retarget.mapping import (
    MappingOptions,
    Retargeter,
    RuleError,
    SolverOptions,
    builtin_rule,
    custom_rule,
    resolve_rule,
)
from retarget.mapping.retargeter import mapping_spec
from retarget.mapping.solvers import CompiledProblem, _solve_lm_numpy, solve_lm


@pytest.fixture(scope="module")
def hands_by_name():
    return {n: load_hand(n) for n in BUILTIN_NAMES}


def test_rules_follow_the_paper():
    five = ["thumb", "index", "middle", "ring", "pinky"]
    a, b, c = (builtin_rule(r, five) for r in "ABC")
    tips = {"thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip"}
    assert set(a.keypoints) == {"wrist"} | tips
    assert set(b.keypoints) == set(a.keypoints) | {"thumb_mcp", "index_pip", "middle_pip", "ring_pip", "pinky_pip"}
    assert set(c.keypoints) == set(a.keypoints) | {"thumb_mcp", "index_pip", "middle_pip"}
    assert "thumb_ip" in builtin_rule("C", five, thumb_pip="thumb_ip").keypoints
    four = builtin_rule("B", ["thumb", "index", "middle", "ring"])
    assert "pinky_tip" not in four.keypoints and "ring_pip" in four.keypoints


def test_rule_errors_name_the_choices(hands_by_name):
    with pytest.raises(RuleError, match="valid rules: A, B, C"):
        builtin_rule("D", ["thumb"])
    with pytest.raises(RuleError, match="valid keypoints"):
        custom_rule("mine", ["wrist", "index_knuckle"])
    spec = mapping_spec(hands_by_name["allegro"])  # four fingers: no pinky
    with pytest.raises(RuleError, match="pinky_tip"):
        resolve_rule(custom_rule("mine", ["wrist", "pinky_tip"]), spec.keypoint_frames, list(spec.fingers))


@pytest.mark.parametrize("name", BUILTIN_NAMES)
@pytest.mark.parametrize("wrist", ["fixed", "free"])
def test_round_trip_recovers_robot_keypoints(hands_by_name, name, wrist):
    """random q -> FK keypoints -> map recovers them (acceptance: mean error < 0.5 mm, 100 % converged)."""
    hand = hands_by_name[name]
    corr, prob = rule_problem(hand, "B", wrist=wrist)
    rng = np.random.default_rng(7)
    n = 40
    q = hand.random_q(rng, n, margin=0.05)
    T_world_root = np.eye(4)
    T_world_root[:3, 3] = [0.1, -0.2, 0.5]
    params = np.array([np.concatenate([fk_targets(hand, corr, qt, T_world_root), T_world_root.ravel()]) for qt in q])
    if wrist == "free":
        # the reference pose is off by a few cm / degrees: the free wrist must find the true one
        T_ref = T_world_root.copy()
        T_ref[:3, 3] += [0.01, -0.01, 0.02]
        c, s = np.cos(0.1), np.sin(0.1)
        T_ref[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T_ref[:3, :3]
        params[:, 3 * len(corr):3 * len(corr) + 16] = T_ref.ravel()
    x0 = np.concatenate([np.clip(np.zeros(hand.n_independent), hand.lower_independent, hand.upper_independent),
                         np.zeros(prob.n_var - hand.n_independent)])
    # Every frame is a cold start. A single start can end in a local minimum (a finger folded the other way);
    # 16 deterministic restarts recover all of them on every hand (8, the default, leaves 2-3 of 40 on LEAP).
    sol = solve_lm(prob, params, x0, SolverOptions(warm_start=False, restarts=16))
    err = np.linalg.norm(sol.residuals[:, :3 * len(corr)].reshape(n, -1, 3), axis=2)
    assert err.mean() < 0.5e-3, f"{name}/{wrist}: mean error {err.mean() * 1e3:.3f} mm"
    assert np.all(np.isin(sol.status, (0, 1, 2))), f"{name}/{wrist}: statuses {np.bincount(sol.status)}"
    # converged in the retargeter's sense, with a 0.5 mm error tolerance: every frame
    assert np.all(err.mean(axis=1) < 0.5e-3), f"{name}/{wrist}: {np.sum(err.mean(axis=1) >= 0.5e-3)} frames off"


def test_compiled_solver_equals_numpy_reference(hands_by_name):
    hand = hands_by_name["schunk_svh"]
    corr, prob = rule_problem(hand, "C", wrist="free")
    rng = np.random.default_rng(3)
    q = hand.random_q(rng, 5, margin=0.1)
    params = np.array([np.concatenate([fk_targets(hand, corr, qt, np.eye(4)) + rng.normal(0, 0.005, 3 * len(corr)),
                                       np.eye(4).ravel()]) for qt in q])
    x0 = np.concatenate([np.full(hand.n_independent, 0.1), np.zeros(6)])
    opts = SolverOptions(smoothness=1e-4)
    fast = solve_lm(prob, params, x0, opts, CompiledProblem(prob))
    lo, hi = solver_bounds(prob)
    ref = _solve_lm_numpy(prob, params, x0, lo, hi, np.full(prob.n_var, 1e-4), opts)
    np.testing.assert_array_equal(fast.status, ref.status)
    np.testing.assert_allclose(fast.x, ref.x, atol=1e-8)
    np.testing.assert_allclose(fast.cost, ref.cost, rtol=1e-8)


def test_problem_jacobian_matches_finite_differences(hands_by_name):
    hand = hands_by_name["shadow"]
    corr, prob = rule_problem(hand, "C", wrist="free")
    rng = np.random.default_rng(0)
    x = np.concatenate([hand.coupling.reduce(hand.random_q(rng, margin=0.1))[0], rng.normal(0, 0.05, 6)])
    p = np.concatenate([rng.normal(0, 0.1, 3 * len(corr)), np.eye(4).ravel()])
    r, J = (np.asarray(v) for v in prob.residual_jacobian_fn(x, p))
    h = 1e-6
    Jfd = np.column_stack([
        (np.asarray(prob.residual_fn(x + h * e, p)).ravel() - np.asarray(prob.residual_fn(x - h * e, p)).ravel()) / (2 * h)
        for e in np.eye(len(x))
    ])
    np.testing.assert_allclose(J, Jfd, atol=1e-6)
    print(prob.describe())


@pytest.fixture(scope="module")
def mediapipe(shared_dir_module):
    return np.load(shared_dir_module / "data" / "human" / "mediapipe_right_621.npz")["keypoints"][::3]


@pytest.fixture(scope="module")
def shared_dir_module():
    from conftest import shared_path

    return shared_path()


def test_retargeter_on_mediapipe_reports_every_frame(hands_by_name, mediapipe):
    rt = Retargeter(hands_by_name["schunk_svh"], "C", wrist="free")
    seq = rt.map_sequence(mediapipe)
    s = seq.summary()
    assert s["frames"] == len(mediapipe)
    assert s["converged_fraction"] >= 0.95
    assert s["mean_keypoint_error_mm"] < 15.0
    assert seq.q.shape == (len(mediapipe), hands_by_name["schunk_svh"].n_joints)
    assert not seq.q.flags.writeable
    # the coupling holds exactly on every output frame
    _, resid = hands_by_name["schunk_svh"].coupling.reduce(seq.q)
    assert np.abs(resid).max() < 1e-12
    assert np.all(hands_by_name["schunk_svh"].within_limits(seq.q))


def test_nan_frames_fail_visibly_and_are_not_copied(hands_by_name, mediapipe):
    k = np.array(mediapipe[:10])
    k[4, 7] = np.nan
    seq = Retargeter(hands_by_name["allegro"], "C").map_sequence(k)
    assert not seq.converged[4]
    assert seq.reasons[4] == "skipped_nonfinite_input"
    assert np.isnan(seq.q[4]).all()
    # neighbours are solved normally (mean verdict: the Allegro's thumb_mcp is beyond the 40 mm per-keypoint
    # limit in most frames with a fixed wrist, bench/RESULTS.md)
    assert seq.converged_mean_only[5] and seq.converged_mean_only[3]


def test_bad_input_errors(hands_by_name):
    rt = Retargeter(hands_by_name["leap"], "A")
    with pytest.raises(RetargetError, match=r"\(21, 3\)"):
        rt.map_sequence(np.zeros((10, 20, 3)))
    k = np.zeros((21, 3))
    k[12] = [0, 0, 180.0]  # millimetres
    with pytest.raises(RetargetError, match="millimetres"):
        rt.map(k)
    with pytest.raises(RetargetError, match="valid modes"):
        Retargeter(hands_by_name["leap"], "A", wrist="floating")
    with pytest.raises(RetargetError, match="valid rules"):
        Retargeter(hands_by_name["leap"], "Z")


def test_infeasible_fixed_wrist_is_flagged(hands_by_name, mediapipe):
    """Human fingertips 30 cm away from a fixed wrist cannot be reached: frames fail, not silently pass."""
    k = np.array(mediapipe[:5])
    k[:, 1:] = k[:, [0]] + 3.0 * (k[:, 1:] - k[:, [0]])
    seq = Retargeter(hands_by_name["schunk_svh"], "C", scale=1.0).map_sequence(k)
    assert not seq.converged.any()
    assert set(seq.reasons) == {"error_above_tolerance"}
    assert np.all(seq.keypoint_error.mean(axis=1) > 0.02)


def test_keypoint_error_is_measured_against_targets(hands_by_name, mediapipe):
    hand = hands_by_name["shadow"]
    rt = Retargeter(hand, "B", wrist="fixed")
    seq = rt.map_sequence(mediapipe[:8])
    wrist = mediapipe[:8, [0]]
    for t in range(8):
        for j, c in enumerate(rt.correspondences):
            T = hand.fk(seq.q[t], c.frame, seq.T_world_wrist[t])[0]
            p = T[:3, :3] @ np.asarray(c.offset) + T[:3, 3]
            target = wrist[t, 0] + seq.scale * (mediapipe[t, KEYPOINT_INDEX[c.keypoint]] - wrist[t, 0])
            assert abs(np.linalg.norm(p - target) - seq.keypoint_error[t, j]) < 1e-9


def test_ipopt_reference_agrees_with_the_compiled_lm(hands_by_name, mediapipe):
    """Same problem, two solvers: IPOPT (cold, exact objective) never does better than the LM by much."""
    k = mediapipe[::20]
    hand = hands_by_name["allegro"]
    lm = Retargeter(hand, "C", wrist="free").map_sequence(k)
    ip = Retargeter(hand, "C", wrist="free", options=MappingOptions(solver="ipopt")).map_sequence(k)
    assert np.all(ip.reasons == np.array(["converged_gradient"] * len(k))) or ip.converged.all()
    assert np.all(np.isfinite(ip.cost))
    # the LM reaches IPOPT's objective within 5 % on every frame (both are local solvers; IPOPT solves tighter)
    assert np.all(lm.cost <= ip.cost * 1.05 + 1e-9), np.c_[lm.cost, ip.cost]
    assert abs(lm.summary()["mean_keypoint_error_mm"] - ip.summary()["mean_keypoint_error_mm"]) < 0.5


def test_map_accepts_loaded_human_keypoints(hands_by_name):
    from conftest import shared_path
    from hands.human import load_keypoints

    hk = load_keypoints(shared_path("data", "human", "mediapipe_right_621.npz"))
    rt = Retargeter(hands_by_name["schunk_svh"], "A", wrist="free")
    a = rt.map_sequence(hk.positions, scale=1.0)
    b = rt.map_sequence(hk, scale=1.0)  # the loader's dataclass directly
    np.testing.assert_array_equal(a.q, b.q)
    assert len(b) == 621


def test_renamed_npz_keys_are_written_and_read_under_their_old_names_too(tmp_path):
    """T_a_b keys (T_world_wrist, ...): writers add the 0.1 names, readers take a 0.1 file (wrist_pose only)."""
    from retarget.mapping.result import resolve_npz_aliases, with_npz_aliases
    from retarget.validation.batch import load_grasp_file

    q, W = np.zeros((2, 3)), np.stack([np.eye(4)] * 2)
    written = with_npz_aliases({"q": q, "T_world_wrist": W})
    assert written["wrist_pose"] is W and written["T_world_wrist"] is W
    assert set(resolve_npz_aliases(written)) == {"q", "T_world_wrist"}
    np.savez(tmp_path / "old.npz", q=q, wrist_pose=W)  # a file of 0.1
    g = load_grasp_file(tmp_path / "old.npz")
    assert "wrist_pose" not in g
    np.testing.assert_array_equal(g["T_world_wrist"], W)
    assert g["finite"].all()


def test_mapping_options_are_checked_when_made():
    from retarget.mapping import ContactOptions

    with pytest.raises(RetargetError, match="unknown solver 'newton'; valid solvers: lm, ipopt"):
        MappingOptions(solver="newton")
    with pytest.raises(RetargetError, match="retry_restarts must be >= 0"):
        MappingOptions(retry_restarts=-1)
    with pytest.raises(RetargetError, match="keypoint_limit must be > 0"):
        MappingOptions(keypoint_limit=float("nan"))
    with pytest.raises(RetargetError, match="contact_distance must be >= 0"):
        ContactOptions(contact_distance=-0.01)
    with pytest.raises(RetargetError, match="skin_tolerance must be >= 0"):
        ContactOptions(skin_tolerance=float("nan"))
