"""MuJoCo grasp execution and checks on a synthetic case whose outcome is known: a 4 cm box (32 g) between the
two prismatic fingers of a test gripper (mimic-coupled, one actuator). Closed on the box it must hold against
every disturbance, lift and gravity; opened, the box falls and every check fails."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from _validation_grasp_fit import BOX_HALF, GRIPPER_URDF, Q_CONTACT, gripper_hand, gripper_poses  # noqa: F401
from retarget.validation.mujoco_checks import (
    DIRECTION_LABELS,
    CheckConfig,
    disturbance_test,
    execute_grasp,
    open_configuration,
    run_mujoco_checks,
    squeeze_targets,
)
from retarget.validation.mujoco_scene import SceneConfig, SceneInputError, build_scene


@pytest.fixture(scope="module")
def box_scene(tmp_path_factory):
    hand = gripper_hand(tmp_path_factory.mktemp("gripper"))
    box = trimesh.creation.box(extents=[2 * BOX_HALF] * 3)
    return hand, build_scene(hand, [(box.vertices, box.faces)])


QUICK = CheckConfig.quick()


def test_box_mass_and_scene_setup(box_scene):
    hand, scene = box_scene
    assert scene.object_mass == pytest.approx(500.0 * 0.04**3, rel=1e-9)  # density × volume
    # one actuator; the mimic equality, the wrist weld and the (inactive) object hold
    assert scene.model.nu == 1 and scene.model.neq == 3
    assert list(scene.model.eq_active0) == [1, 1, 0]
    assert scene.compile_warnings == ()


def test_closed_gripper_holds_the_box(box_scene, tmp_path):
    hand, scene = box_scene
    T_ww, T_wo = gripper_poses()
    q = np.array([Q_CONTACT, Q_CONTACT])
    r = run_mujoco_checks(hand, q, T_ww, None, T_wo, scene=scene, config=QUICK, render_dir=tmp_path)
    assert r.stable and r.sim_warnings == {}
    assert r.execution.open_fraction == 1.0  # the fully open hand approaches without touching
    c = r.execution.contacts
    assert set(c.touching_links) == {"left_finger", "right_finger"}
    # Normals point from the hand into the object: the left finger (world −y side) pushes along +y.
    for link, sign in (("left_finger", 1.0), ("right_finger", -1.0)):
        n = c.normals[[k for k, l in enumerate(c.links) if l == link]]
        np.testing.assert_allclose(n, np.tile([0.0, sign, 0.0], (len(n), 1)), atol=1e-2)  # box tilts < 0.6°
    assert np.all(np.abs(c.points[:, 1]) == pytest.approx(BOX_HALF, abs=1e-3))  # on the box's faces
    # Squeeze 5 mm at kp 500 N/m: about 2.5 N, split between the two fingers by the coupling.
    assert 1.5 < r.execution.contacts.normal_forces.sum() < 3.5
    assert r.disturbance.passed and r.lift.passed and r.gravity.passed and r.passed
    assert r.disturbance.force_n == pytest.approx(scene.object_mass * 9.81)
    assert r.disturbance.labels == DIRECTION_LABELS
    assert r.disturbance.worst_translation_m < 0.002  # fingers deflect ~F/kp ≈ 0.6 mm
    assert r.lift.object_lift_m == pytest.approx(0.10, abs=0.005) and r.lift.slip_m < 0.003
    assert r.gravity.displacement_m < 0.001
    assert r.gravity.wrist_deviation_m < 1e-4  # the box's weight does not push the welded wrist
    assert len(r.renders) == 3 and all(p.endswith(".png") for p in r.renders)
    d = r.to_dict()
    assert d["mujoco_passed"] and d["lift_passed"] and d["disturbance_passed"]
    assert not d["disturbance_translation_m"]["+x"] > 0.02


def test_opened_gripper_drops_the_box(box_scene):
    hand, scene = box_scene
    T_ww, T_wo = gripper_poses()
    q = open_configuration(scene)
    np.testing.assert_array_equal(q, [0.0, 0.0])
    # every check its whole time (no fail-fast stop): the physics below is exact
    r = run_mujoco_checks(None, q, T_ww, None, T_wo, scene=scene, config=replace(QUICK, fail_fast_factor=0.0))
    assert r.stable and not r.passed
    assert not r.disturbance.passed and not r.lift.passed and not r.gravity.passed
    assert r.execution.contacts.count == 0
    # Free fall for 0.4 s: ½ g t² = 0.78 m.
    assert r.gravity.displacement_m == pytest.approx(0.5 * 9.81 * QUICK.gravity_s**2, rel=0.02)
    assert r.lift.object_lift_m < 0
    # A force m·g for 0.25 s moves the free box ½ g t² = 0.31 m along ±x and away from the palm (−z, world); along
    # ±y it stops on an opened finger after the 2.5 cm gap, along +z on the palm after 4 cm: all beyond 2 cm.
    t = QUICK.disturbance_s
    tr = dict(zip(r.disturbance.labels, r.disturbance.translation_m))
    for lab in ("+x", "-x", "-z"):
        assert tr[lab] == pytest.approx(0.5 * 9.81 * t**2, rel=0.03), lab
    assert tr["+y"] == pytest.approx(0.025, abs=0.002) and tr["-y"] == pytest.approx(0.025, abs=0.002)
    assert tr["+z"] == pytest.approx(0.04, abs=0.002)
    assert not r.disturbance.passed_each.any()
    # The default stops each check once the object is twice its limit away: the same verdicts, in free fall the
    # same ½ g t² at the time it stopped, less simulated time.
    fast = run_mujoco_checks(None, q, T_ww, None, T_wo, scene=scene, config=QUICK)
    assert fast.passed == r.passed and fast.gravity.passed == r.gravity.passed
    np.testing.assert_array_equal(fast.disturbance.passed_each, r.disturbance.passed_each)
    assert 0.04 < fast.gravity.displacement_m < 0.06 and fast.gravity.simulated_s < 0.5 * QUICK.gravity_s
    assert fast.gravity.displacement_m == pytest.approx(0.5 * 9.81 * fast.gravity.simulated_s**2, rel=0.02)
    assert np.all(fast.disturbance.translation_m > 0.02) and fast.sim_time_s < r.sim_time_s - 0.5
    # stop_at_failure: the directions after the first failed one are recorded failed, not simulated
    one = disturbance_test(scene, scene.save_state(), QUICK, stop_at_failure=True)
    assert not one.passed and not one.passed_each.any() and np.isfinite(one.translation_m[0])
    assert np.isinf(one.translation_m[1:]).all() and one.simulated_s <= QUICK.disturbance_s


def test_squeeze_goes_beyond_the_grasp_along_the_closing_direction(box_scene):
    hand, scene = box_scene
    cfg = CheckConfig()
    ctrl_open = scene.actuator_targets(np.zeros(2))
    ctrl_grasp = scene.actuator_targets(np.array([Q_CONTACT, Q_CONTACT]))
    np.testing.assert_allclose(ctrl_grasp, [Q_CONTACT], atol=1e-12)
    np.testing.assert_allclose(squeeze_targets(scene, ctrl_open, ctrl_grasp, cfg), [Q_CONTACT + cfg.squeeze.m])
    # An actuator that does not move between open and grasp gets no squeeze.
    np.testing.assert_allclose(squeeze_targets(scene, ctrl_open, ctrl_open, cfg), ctrl_open)


def test_weak_grip_slips_with_numbers(tmp_path):
    """kp 20 N/m squeezes 0.1 N: μ·N = 0.1 N < m·g = 0.31 N, so the box slides out under gravity."""
    hand = gripper_hand(tmp_path)
    box = trimesh.creation.box(extents=[2 * BOX_HALF] * 3)
    scene = build_scene(hand, [(box.vertices, box.faces)], SceneConfig(kp_slide=20.0))
    T_ww, T_wo = gripper_poses()
    r = run_mujoco_checks(None, np.array([Q_CONTACT] * 2), T_ww, None, T_wo, scene=scene, config=QUICK)
    assert r.execution.contacts.count > 0
    assert not r.gravity.passed and r.gravity.displacement_m > 0.02
    assert not r.lift.passed


def test_bad_inputs_raise_clear_errors(box_scene):
    hand, scene = box_scene
    T_ww, T_wo = gripper_poses()
    with pytest.raises(SceneInputError, match="shape \\(2,\\)"):
        execute_grasp(scene, np.zeros(3), T_ww, T_wo)
    with pytest.raises(SceneInputError, match="NaN"):
        execute_grasp(scene, np.array([np.nan, 0.0]), T_ww, T_wo)
    with pytest.raises(SceneInputError, match="outside the joint limits.*left_slide=0.0600"):
        execute_grasp(scene, np.array([0.06, 0.06]), T_ww, T_wo)
    T_mm = T_ww.copy()
    T_mm[:3, 3] *= 1000
    with pytest.raises(SceneInputError, match="millimetres"):
        execute_grasp(scene, np.zeros(2), T_mm, T_wo)
    bad_R = T_ww.copy()
    bad_R[:3, :3] *= 2
    with pytest.raises(SceneInputError, match="proper rotation"):
        execute_grasp(scene, np.zeros(2), bad_R, T_wo)
    with pytest.raises(SceneInputError, match="T_world_object must be a \\(4,4\\)"):
        execute_grasp(scene, np.zeros(2), T_ww, np.eye(3))
    with pytest.raises(SceneInputError, match="lift_success_m"):
        CheckConfig(lift_height_m=0.05, lift_success_m=0.08)
    with pytest.raises(SceneInputError, match="give hand and obj_mesh_path_or_parts"):
        run_mujoco_checks(None, np.zeros(2), T_ww, None, T_wo)


def test_render_shows_the_hand_and_the_object(box_scene):
    from retarget.validation.render import render_image

    hand, scene = box_scene
    T_ww, T_wo = gripper_poses()
    scene.reset(np.array([Q_CONTACT] * 2), T_ww, T_wo)
    img = render_image(scene, width=320, height=240)
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    r, g, b = (img[..., k].astype(int) for k in range(3))
    yellow = (r > 120) & (g > 90) & (b < 60)  # the object's rgba (0.85, 0.65, 0.1)
    grey = (abs(r - g) < 12) & (abs(g - b) < 12) & (r > 50)  # the hand's default grey
    assert yellow.mean() > 0.02 and grey.mean() > 0.05


def test_report_dict_is_strict_json(box_scene):
    import json

    hand, scene = box_scene
    T_ww, T_wo = gripper_poses()
    r = run_mujoco_checks(None, np.zeros(2), T_ww, None, T_wo, scene=scene, config=QUICK)
    text = json.dumps(r.to_dict(), allow_nan=False)  # no NaN/Infinity tokens
    d = json.loads(text)
    for key in ("mujoco_passed", "disturbance_passed", "disturbance_worst_translation_m", "lift_passed",
                "gravity_displacement_m", "disturbance_translation_m", "execution_contacts"):
        assert key in d
    assert d["pregrasp_open_fraction"] == 1.0
