"""The refinement stage: contact intent, the contact optimisation (Jacobian, what it achieves), closed-loop
execution in MuJoCo on a case with a known outcome (the test gripper on a box), per-grasp statuses for bad input,
and the ``retarget refine`` command. The DexMV-based cases read ../shared and skip without it."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from _validation_grasp_fit import BOX_HALF, GRIPPER_URDF, Q_CONTACT, gripper_poses
from conftest import shared_path
from hands.robot import load_hand, load_urdf
from retarget.mapping import ConvexParts
from retarget.mapping.result import NPZ_KEY_ALIASES
from retarget.refinement import (
    ContactIntent,
    ExecuteOptions,
    OptimiseOptions,
    RefinementInputError,
    RefineOptions,
    execute_refined,
    intent_for_grasp_type,
    intent_from_capture,
    intent_from_contact_map,
    refine_grasps,
)
from retarget.refinement.optimise import ContactProblem
from retarget.validation.mujoco_checks import CheckConfig
from retarget.validation.mujoco_scene import build_scene
from transfer.objects import object_from_mesh


@pytest.fixture(scope="module")
def inspire():
    return load_hand("inspire")


def box_in_front(hand, q, T=np.eye(4), half=0.02):
    """A box object whose face is 15 mm beyond the index tip, and its pose (world = hand root frame)."""
    tip = hand.keypoints(q, ["index_tip"], T)[0]
    palm = hand.keypoints(q, ["index_mcp"], T)[0]
    d = (tip - palm) / np.linalg.norm(tip - palm)
    T_wo = np.eye(4)
    T_wo[:3, 3] = tip + d * (half + 0.015)
    box = trimesh.creation.box(extents=[2 * half] * 3)
    return object_from_mesh(box, name="box"), T_wo


# ------------------------------------------------------------------------------------------------ intent
def test_grasp_type_intents_name_their_links(inspire):
    power = intent_for_grasp_type(inspire, "power")
    assert "palm" in power.keypoints and "thumb_tip" in power.keypoints
    assert len(power.keypoints) == len(power.links) and power.source == "grasp_type"
    prec = intent_for_grasp_type(inspire, "precision")
    assert prec.keypoints == ("thumb_tip", "index_tip", "middle_tip")
    assert set(prec.links) < set(power.links)
    with pytest.raises(RefinementInputError, match="valid: power, precision"):
        intent_for_grasp_type(inspire, "hook")


def test_contact_map_intent_thresholds_and_adds_opposition(inspire):
    it = intent_from_contact_map(inspire, {"index_tip": 0.9, "middle_tip": 0.7, "ring_tip": 0.2})
    assert it.keypoints == ("index_tip", "middle_tip", "thumb_tip")
    assert it.added == ("thumb_tip",) and it.source == "contact_map"
    with pytest.raises(RefinementInputError, match=r"in \[0, 1\]"):
        intent_from_contact_map(inspire, {"index_tip": 1.5})
    o = it.override(inspire, add=["palm"], remove=["middle_tip"])
    assert o.keypoints == ("index_tip", "thumb_tip", "palm") and o.source == "given"
    assert o.to_dict()["links"] == list(o.links)


def test_capture_intent_on_dexmv_frame_45(shadow_dexmv):
    hand, kp, T_wo, bottle = shadow_dexmv
    it = intent_from_capture(hand, kp[45], bottle, T_wo[45])
    # the capture's fingers touch the bottle, its thumb is 55 mm off: the opposition rule adds the thumb tip
    assert {"index_tip", "middle_tip", "ring_dip"} <= set(it.keypoints)
    assert it.added == ("thumb_tip",)
    d = dict(zip(it.keypoints, it.distances_m))
    assert d["thumb_tip"] > 0.04 and d["middle_tip"] < 0.02


@pytest.fixture(scope="module")
def shadow_dexmv():
    from retarget.refinement.dexmv import dexmv_object_poses
    from transfer.objects import load_object

    npz = shared_path("data", "human", "dexmv_relocate_mustard.npz")
    bottle = load_object(shared_path("data", "human", "dexmv_mustard_bottle_centered.obj"))
    return load_hand("shadow"), np.load(npz)["keypoints_cam"], dexmv_object_poses(npz), bottle


# ------------------------------------------------------------------------------------------------ optimisation
def _problem(hand, q, obj, T_wo, intent, options=None):
    parts = ConvexParts.from_meshes([obj.mesh], max_faces=64)
    return ContactProblem(hand, intent, parts, T_wo, q, np.eye(4), T_wo[:3, 3], options)


def test_contact_jacobian_matches_finite_differences(inspire):
    q = inspire.coupling.expand(0.3 * inspire.upper_independent + 0.7 * inspire.lower_independent)
    obj, T_wo = box_in_front(inspire, q)
    P = _problem(inspire, q, obj, T_wo, intent_for_grasp_type(inspire, "precision"))
    rng = np.random.default_rng(0)
    x = P.x0() + np.r_[0.02 * rng.standard_normal(P.n), 1e-3 * rng.standard_normal(6)]
    J = P.jacobian(x)
    eps = 1e-6
    J_fd = np.stack([(P.residuals(x + eps * e) - P.residuals(x - eps * e)) / (2 * eps) for e in np.eye(len(x))], 1)
    # hinge kinks and min-over-spheres switches are not differentiable: compare the rows that are smooth here
    smooth = np.all(np.abs(J_fd) < 1e3, axis=1)
    assert smooth.mean() > 0.9
    err = np.abs(J - J_fd)[smooth]
    assert err.max() < 1e-4 + 1e-3 * np.abs(J_fd[smooth]).max()


def test_kernel_rows_are_the_numpy_problem_and_their_jacobian_its_derivative(inspire):
    """The C++ kernel's rows (retarget.refinement.kernel) at a perturbed pose: penetration, self-collision,
    contact and force-closure rows equal ContactProblem's NumPy values before weighting; its Jacobian equals central
    differences of its own rows where they are smooth."""
    from retarget.refinement.kernel import KernelProblem, refinement_kernel

    q = inspire.coupling.expand(0.3 * inspire.upper_independent + 0.7 * inspire.lower_independent)
    obj, T_wo = box_in_front(inspire, q, half=0.03)
    tip, mcp = inspire.keypoints(q, ["index_tip", "index_mcp"])
    T_wo[:3, 3] -= 0.02 * (tip - mcp) / np.linalg.norm(tip - mcp)  # the box's face 5 mm behind the index tip
    P = _problem(inspire, q, obj, T_wo, intent_for_grasp_type(inspire, "power"))
    kernel = refinement_kernel(inspire, P.cover)
    if not kernel.available:
        pytest.skip(f"no compiled kernel: {kernel.compiled.fallback_reason}")
    K = KernelProblem(P, kernel)
    rng = np.random.default_rng(1)
    x = np.clip(np.asarray(K.core.anchor) + np.r_[0.1 * rng.standard_normal(P.n), 2e-3 * rng.standard_normal(3),
                                                   0.02 * rng.standard_normal(3)], K.core.lower, K.core.upper)
    r, J = K.evaluate(x)
    q_x, T_x = K.pose(x)
    _, _, c, sd, nrm, c_idx = P._at_pose(q_x, T_x)
    a, S = K.rows["penetration"]
    pen = np.maximum(P.opt.penetration_margin_m - sd, 0.0)
    assert (pen > 0).sum() >= 3  # the case exercises the penetration rows
    np.testing.assert_allclose(r[a:a + S], pen, rtol=0, atol=1e-12)
    a, n_pairs = K.rows["self_collision"]
    np.testing.assert_allclose(r[a:a + n_pairs], P._self_collision(q_x, T_x, c)[0], rtol=0, atol=1e-12)
    a, k = K.rows["contact"]
    np.testing.assert_allclose(r[a:a + k], sd[c_idx], rtol=0, atol=1e-12)
    a, _ = K.rows["force_closure"]
    np.testing.assert_allclose(r[a:a + 6], P._wrench(c, nrm, c_idx)[0], rtol=0, atol=1e-12)
    eps = 1e-7
    J_fd = np.stack([(K.evaluate(x + eps * e)[0] - K.evaluate(x - eps * e)[0]) / (2 * eps)
                     for e in np.eye(len(x))], 1)
    act = np.flatnonzero(r != 0)
    smooth = act[np.all(np.abs(J_fd[act]) < 1e3, axis=1)]  # hinge kinks and nearest-sphere switches are not
    assert len(smooth) > 0.9 * len(act)
    assert np.abs(J - J_fd)[smooth].max() < 1e-5 * max(1.0, np.abs(J_fd[smooth]).max())


def test_without_a_compiled_kernel_the_refinement_runs_in_numpy_and_says_so(inspire, monkeypatch):
    import types

    import retarget.refinement.kernel as kernel_module

    q = inspire.coupling.expand(0.3 * inspire.upper_independent + 0.7 * inspire.lower_independent)
    obj, T_wo = box_in_front(inspire, q)
    P = _problem(inspire, q, obj, T_wo, intent_for_grasp_type(inspire, "precision"), OptimiseOptions(max_evaluations=3))
    missing = types.SimpleNamespace(available=False, compiled=types.SimpleNamespace(fallback_reason="no gcc here"))
    monkeypatch.setattr(kernel_module, "refinement_kernel", lambda hand, spheres: missing)
    assert P.solve().backend == "numpy"
    with pytest.raises(RefinementInputError, match="no gcc here.*valid backends: numpy, auto"):
        P.solve("core")
    with pytest.raises(RefinementInputError, match="valid: auto, core, numpy"):
        P.solve("fortran")


@pytest.mark.parametrize("backend", ["core", "numpy"])
def test_refinement_closes_the_gap_without_penetration(inspire, backend):
    q = inspire.coupling.expand(0.3 * inspire.upper_independent + 0.7 * inspire.lower_independent)
    obj, T_wo = box_in_front(inspire, q)
    intent = intent_for_grasp_type(inspire, "precision")
    # the three tips on one face of a box cannot surround its centre: without the force-closure surrogate the
    # contact term alone decides
    no_fc = OptimiseOptions(fc_weight=0.0)
    P = _problem(inspire, q, obj, T_wo, intent, no_fc)
    r0 = P.result(P.x0(), 0.0, 0, 0.0, 0, "start")
    # move the box so that the index tip's collision spheres start 10 mm off its face
    tip, mcp = inspire.keypoints(q, ["index_tip", "index_mcp"])
    T_wo[:3, 3] += (tip - mcp) / np.linalg.norm(tip - mcp) * (0.01 - r0.contact_gaps_m[1])
    P = _problem(inspire, q, obj, T_wo, intent, no_fc)
    r0 = P.result(P.x0(), 0.0, 0, 0.0, 0, "start")
    assert 0.006 < r0.contact_gaps_m[1] < 0.013
    r = P.solve(backend)
    assert r.backend == backend
    assert r.iterations >= 1 and r.solver_message in ("converged_gradient", "converged_cost", "converged_step",
                                                      "max_iterations")
    assert r.contact_gaps_m[1] < r0.contact_gaps_m[1] - 0.003  # the index tip moved onto the box
    assert r.contact_gaps_m[1:].max() < 0.004  # index and middle tips within 4 mm (the execution closes the rest)
    assert r.contact_gaps_m[0] < r0.contact_gaps_m[0]  # the thumb closer than it started
    assert r.max_penetration_m < 0.001
    assert r.q.flags.writeable is False


# ------------------------------------------------------------------------------------------------ bad input
def test_every_bad_grasp_gets_a_status_and_a_reason(inspire):
    q0 = inspire.coupling.expand(0.3 * inspire.upper_independent + 0.7 * inspire.lower_independent)
    obj, T_wo = box_in_front(inspire, q0)
    far = T_wo.copy()
    far[:3, 3] += [1.0, 0.0, 0.0]  # a metre away: out of reach
    mapped = {"q": np.stack([q0, q0, q0]), "T_world_wrist": np.stack([np.eye(4)] * 3),
              "converged": np.array([True, True, False])}
    opts = RefineOptions(mujoco=False, progress=False, refine_unconverged=False)
    res = refine_grasps(inspire, mapped, obj, np.stack([T_wo, far, T_wo]), options=opts)
    st = [g.status for g in res.grasps]
    assert st[0] in ("refined", "not_held") and st[1] == "no_contact" and st[2] == "mapping_not_converged"
    assert "out of reach" in res.grasps[1].reason and "did not converge" in res.grasps[2].reason
    # by default the flagged frame is refined too, and says so
    res = refine_grasps(inspire, mapped, obj, np.stack([T_wo, far, T_wo]), options=RefineOptions(mujoco=False,
                                                                                               progress=False))
    g = res.grasps[2]
    assert g.status in ("refined", "not_held") and not g.mapping_converged and res.grasps[0].mapping_converged
    assert g.reason.startswith("mapping did not converge") and res.summary()["per_frame"][2]["mapping_converged"] is False
    with pytest.raises(RefinementInputError, match="max_reseats"):
        RefineOptions(max_reseats=-1)
    # with MuJoCo (re-seating on), an object a metre away is still out of reach: no seat travels that far
    res = refine_grasps(inspire, {k: v[1:2] for k, v in mapped.items()}, obj, far, options=RefineOptions(progress=False))
    assert res.grasps[0].status == "no_contact" and res.grasps[0].attempts == 1
    flat = (np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0.05, 0.05, 0.0]]), np.array([[0, 1, 2], [1, 3, 2]]))
    res = refine_grasps(inspire, mapped, flat, T_wo, options=opts)
    assert [g.status for g in res.grasps] == ["invalid_object"] * 3  # nothing dropped
    assert "flat" in res.grasps[0].reason or "volume" in res.grasps[0].reason
    s = res.summary()
    assert s["frames"] == 3 and s["refined_fraction"] == 0.0 and s["statuses"] == {"invalid_object": 3}
    with pytest.raises(RefinementInputError, match="frames"):
        refine_grasps(inspire, mapped, obj, T_wo, frames=[5], options=opts)


# ------------------------------------------------------------------------------------------------ execution
@pytest.fixture(scope="module")
def gripper_box(tmp_path_factory):
    p = tmp_path_factory.mktemp("gripper") / "test_gripper.urdf"
    p.write_text(GRIPPER_URDF)
    hand = load_urdf(p)
    box = trimesh.creation.box(extents=[2 * BOX_HALF] * 3)
    return hand, build_scene(hand, [(box.vertices, box.faces)])


def test_closed_loop_closes_short_fingers_onto_the_box_and_holds(gripper_box):
    hand, scene = gripper_box
    T_ww, T_wo = gripper_poses()
    q_short = np.full(2, Q_CONTACT - 0.005)  # 5 mm short of the faces on each side: open-loop would not touch
    out = execute_refined(scene, q_short, T_ww, T_wo, ("left_finger", "right_finger"),
                          ExecuteOptions(checks=CheckConfig.quick()))
    assert out.frozen.all()  # force feedback stopped the actuator
    assert out.passed, out.report.to_dict()
    assert set(out.link_forces_n) == {"left_finger", "right_finger"}
    # the settled fingers rest on the faces (squeezed a little into the soft contact)
    np.testing.assert_allclose(out.settled_q, Q_CONTACT, atol=0.002)
    assert out.phase_contacts["hold"] > 0


def test_closed_loop_without_intended_links_stays_short_and_drops(gripper_box):
    hand, scene = gripper_box
    T_ww, T_wo = gripper_poses()
    out = execute_refined(scene, np.full(2, Q_CONTACT - 0.005), T_ww, T_wo, (),
                          ExecuteOptions(checks=CheckConfig.quick(), close_all_fingers=False))
    assert not out.frozen.any() and not out.passed
    assert not out.report.gravity.passed


def test_closed_loop_closes_every_finger_by_default(gripper_box):
    """Without intended links every flexion actuator still closes on towards its limit until it presses (a finger
    the refinement left short is not left in the air)."""
    hand, scene = gripper_box
    T_ww, T_wo = gripper_poses()
    out = execute_refined(scene, np.full(2, Q_CONTACT - 0.005), T_ww, T_wo, (),
                          ExecuteOptions(checks=CheckConfig.quick()))
    assert out.frozen.all() and out.passed, out.report.to_dict()
    np.testing.assert_allclose(out.settled_q, Q_CONTACT, atol=0.002)


# ------------------------------------------------------------------------------------------------ re-seating
def test_reseat_candidates_face_the_object_at_the_standoff(inspire):
    from retarget.refinement.optimise import hand_model
    from retarget.refinement.reseat import _palm_frame, reseat_candidates

    q0 = inspire.coupling.expand(0.3 * inspire.upper_independent + 0.7 * inspire.lower_independent)
    box = trimesh.creation.box(extents=[0.06, 0.06, 0.18])  # a tall box: long axis z
    obj = object_from_mesh(box, name="tall_box")
    p, n, _ = _palm_frame(inspire, q0, np.eye(4))
    T_wo = np.eye(4)
    T_wo[:3, 3] = p - 0.12 * n + [0.0, 0.0, 0.02]  # 12 cm behind the palm: the back of the hand faces it
    parts = ConvexParts.from_meshes([obj.mesh], max_faces=64)
    cands = reseat_candidates(inspire, q0, np.eye(4), obj, parts, T_wo, standoff_m=0.004)
    assert 3 <= len(cands) <= 6
    costs = [c.turn_deg + 1000 * c.shift_m for c in cands]
    assert costs == sorted(costs)
    spheres, _ = hand_model(inspire)
    for c in cands:
        p_c, n_c, _ = _palm_frame(inspire, c.q, c.T_world_wrist)
        sd, grad = obj.signed_distance_and_gradient(p_c[None], T_wo)
        assert sd[0] > 0 and n_c @ grad[0] < -0.7, c.label  # the palm faces the object
        F = inspire.fk(c.q, [s.frame for s in spheres], c.T_world_wrist)
        pts = np.array([f[:3, :3] @ s.offset + f[:3, 3] for f, s in zip(F, spheres)])
        gap = np.min(obj.signed_distance(pts, T_wo) - [s.radius for s in spheres])
        assert 0.0 < gap < 0.012, (c.label, gap)  # at the standoff (the sphere cover against the exact mesh)
    assert cands[0].turn_deg > 90  # the palm turned round from facing away
    # the rolled round: the nearest side only, the hand turned ±90° about its palm normal
    rolled = reseat_candidates(inspire, q0, np.eye(4), obj, parts, T_wo, rolls_deg=(90.0, -90.0), axis_seats=False)
    assert sorted(c.label for c in rolled) == ["nearest side roll +90°", "nearest side roll -90°"]
    flat = next(c for c in cands if c.label.startswith("nearest side"))
    _, n0, l0 = _palm_frame(inspire, flat.q, flat.T_world_wrist)
    for c in rolled:
        _, n_r, l_r = _palm_frame(inspire, c.q, c.T_world_wrist)
        assert n_r @ n0 > 0.99 and abs(l_r @ l0) < 0.05, c.label


@pytest.mark.parametrize("name", ["inspire", "shadow", "allegro"])
def test_opposed_preshape_turns_the_thumb_across_the_palm_and_keeps_the_fingers_open(name):
    from hands.robot.hand import closing_directions
    from retarget.refinement.reseat import (
        OPPOSITION_DEPTH_M,
        _palm_frame,
        opposed_preshape,
        preshape,
        reseat_candidates,
    )

    hand = load_hand(name)
    q_side = hand.coupling.expand(hand.lower_independent.copy())  # every joint at its lower limit: the thumb beside
    open_q, opp = preshape(hand, q_side), opposed_preshape(hand, q_side)
    p, n, _ = _palm_frame(hand, open_q, np.eye(4))
    goal = p + OPPOSITION_DEPTH_M * n

    def tip(q):
        return hand.keypoints(q, ["thumb_tip"], np.eye(4))[0]

    assert np.linalg.norm(tip(opp) - goal) < np.linalg.norm(tip(open_q) - goal) - 0.01
    assert (tip(opp) - p) @ n > 0.01  # in front of the palm
    d = hand.description
    ind_open, ind_opp = hand.coupling.reduce(open_q)[0], hand.coupling.reduce(opp)[0]
    others = [i for i, j in enumerate(hand.independent_names) if d.finger_of_joint(j) != "thumb"]
    assert np.array_equal(ind_open[others], ind_opp[others])  # only the thumb moves
    flex = closing_directions(hand) != 0
    assert np.all(ind_opp[others][flex[others]] == np.clip(0.0, hand.lower_independent, hand.upper_independent)[
        others][flex[others]])
    assert np.all(opp >= hand.lower - 1e-12) and np.all(opp <= hand.upper + 1e-12)
    with pytest.raises(RefinementInputError, match="valid: open, opposed"):
        reseat_candidates(hand, q_side, np.eye(4), None, None, np.eye(4), thumb="folded")


# ------------------------------------------------------------------------------------------------ command line
def test_refine_command_json_and_npz(tmp_path, inspire, capsys):
    from retarget.cli import main

    q0 = inspire.coupling.expand(0.3 * inspire.upper_independent + 0.7 * inspire.lower_independent)
    obj, T_wo = box_in_front(inspire, q0)
    mesh = tmp_path / "box.stl"
    obj.mesh.export(mesh)
    np.save(tmp_path / "pose.npy", T_wo)
    np.savez(tmp_path / "mapped.npz", q=np.stack([q0, q0]), T_world_wrist=np.stack([np.eye(4)] * 2),
             converged=np.array([True, False]))
    out = tmp_path / "refined.npz"
    rc = main(["refine", str(tmp_path / "mapped.npz"), "--hand", "inspire", "--object", str(mesh), "--object-pose",
               str(tmp_path / "pose.npy"), "--grasp-type", "precision", "--no-mujoco", "--json", "--out", str(out)])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    for k in ("frames", "refined_fraction", "hold_fraction", "mean_fc_margin", "max_penetration_mm",
              "mean_tip_displacement_mm", "ms_per_grasp"):
        assert k in d
    assert d["frames"] == 2 and d["per_frame"][1]["status"] in ("refined", "not_held")
    assert d["per_frame"][1]["reason"].startswith("mapping did not converge")
    z = np.load(out)
    assert z["q"].shape == (2, inspire.n_joints) and list(z["joint_names"]) == list(inspire.joint_names)
    assert z["T_world_wrist"].shape == (2, 4, 4) and z["checks"].shape == (2, 4)
    for new, old in NPZ_KEY_ALIASES.items():  # the 0.1 names, for one release
        np.testing.assert_array_equal(z[old], z[new])
    assert list(z["status"]) == [d["per_frame"][0]["status"], d["per_frame"][1]["status"]]
    assert list(z["mapping_converged"]) == [True, False] and z["strategy"].shape == (2,)
    assert np.isnan(z["hold_margin"]).all()  # --no-mujoco: nothing executed
    assert ContactIntent  # the intent type is part of the public API


@pytest.fixture(scope="module")
def shadow_dexmv_mapped(shadow_dexmv):
    """Shadow mapped onto DexMV frames 42 and 46 (object-aware, as bench/bench_refinement.py), camera frame."""
    from retarget.mapping import Retargeter

    hand, kp, T_wo, bottle = shadow_dexmv
    frames = [42, 46]
    parts = ConvexParts.from_meshes([bottle.mesh])
    seq = Retargeter(hand, "C", wrist="free", object_parts=parts).map_sequence(kp[frames], T_wo[frames])
    return hand, kp[frames], T_wo[frames], bottle, seq


@pytest.mark.slow
def test_reseat_makes_dexmv_grasps_hold_that_the_refined_pose_drops(shadow_dexmv_mapped):
    """The DexMV capture's hand is beside the bottle (thumb 55 mm off): refined in place, Shadow drops it on both
    frames; re-seated (palm on the bottle) at least one holds, passing every check, with the settled state
    re-checked and every attempt logged."""
    from retarget.refinement.dexmv import dexmv_gravity_dir

    hand, kp, T_wo, bottle, seq = shadow_dexmv_mapped
    g = dexmv_gravity_dir(shared_path("data", "human", "dexmv_relocate_mustard.npz"))
    # without re-seats (the last frame: the run repeats what the full one's first attempt does, so once is enough)
    plain = refine_grasps(hand, seq, bottle, T_wo, keypoints=kp, frames=[len(kp) - 1], gravity_dir=g,
                          options=RefineOptions(progress=False, max_reseats=0))
    assert not any(x.held for x in plain.grasps)
    assert all(x.attempts == 1 and x.strategy == "refined" for x in plain.grasps)
    res = refine_grasps(hand, seq, bottle, T_wo, keypoints=kp, gravity_dir=g, options=RefineOptions(progress=False))
    # refined in place, both frames drop the bottle (each grasp's first attempt, the plain refinement)
    assert all(x.attempt_log[0][:2] == ("refined", "not_held") for x in res.grasps), [x.attempt_log for x in res.grasps]
    assert plain.grasps[0].reason == res.grasps[-1].attempt_log[0][2]
    held = [x for x in res.grasps if x.held]
    assert held, [x.attempt_log for x in res.grasps]
    for x in held:
        assert x.strategy != "refined" and x.attempts >= 2 and len(x.attempt_log) == x.attempts
        assert x.attempt_log[-1][1] == "held" and x.attempt_log[0][0] == "refined"
        assert all(x.checks[k] for k in ("gravity", "disturbance", "lift"))
        assert x.max_penetration_m <= 0.001 and not x.self_collision
        assert np.isfinite(x.settled_fc_margin) and x.settled_max_penetration_m < 0.005
        assert np.isfinite(x.tip_displacement_m) and x.wrist_turn_deg > 0
        # the hold margin: the object used less than its limits in every check, and it is the report's numbers
        r, lim = x.execution.report, x.execution.report.check_config.max_motion
        assert 0 < x.hold_margin <= 1 - r.gravity.displacement_m / lim.translation_m + 1e-12
        assert x.hold_margin <= 1 - r.disturbance.worst_rotation_deg / lim.rotation_deg + 1e-12
    for x in res.grasps:
        if not x.held:
            assert "re-seats tried, none held" in x.reason
            assert not x.hold_margin > 0  # failed (≤ 0) or a check not run (NaN)
