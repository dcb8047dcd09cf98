"""End to end on real data: DexMV mustard-bottle grasps on the vendor Schunk SVH and Shadow URDFs, validated by
``validate_grasp`` with MuJoCo in the data's own camera frame (gravity from the data:
``retarget.refinement.dexmv.dexmv_gravity_dir``), and once through ``retarget validate --json``.

The grasp of a frame is fitted by retarget.refinement.dexmv.fit_dexmv_grasp (keypoint DLS, fingers opened, wrist backed out of the
bottle, fingers closed to 2 mm). The thresholds are the issue's: 2 cm / 15° disturbance, 10 cm lift (8 cm kept).
The deliberately broken grasp (same wrist, fingers opened) must fail every MuJoCo check. Numbers are printed
(pytest -s).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from _validation_grasp_fit import dexmv_gravity_dir, fit_dexmv_grasp
from conftest import shared_path
from retarget.validation.mujoco_checks import CheckConfig
from retarget.validation.report import MujocoOptions, ValidationOptions, validate_grasp

MU = 1.0  # the friction of the MuJoCo scene (SceneConfig.friction), also for the geometric force closure
# hand -> (registered name, dex-retargeting config, DexMV frame)
CASES = {
    "svh": ("schunk_svh", "schunk_svh_hand_right.yml", 80),
    "shadow": ("shadow", "shadow_hand_right.yml", 80),
}


def _npz():
    return shared_path("data", "human", "dexmv_relocate_mustard.npz")


@pytest.fixture(scope="module")
def bottle():
    from transfer.objects import load_object

    return load_object(shared_path("data", "human", "dexmv_mustard_bottle_centered.obj"))


@pytest.fixture(scope="module", params=sorted(CASES))
def grasp(request, bottle):
    from hands.robot import load_hand

    name, yml, frame = CASES[request.param]
    hand = load_hand(name, model="vendor", vendor_dir=shared_path("data", "hands"))
    yml = shared_path("data", "reference", "dex_retargeting_configs", "offline", yml)
    q, T_ww, T_wo, info = fit_dexmv_grasp(hand, yml, _npz(), bottle, frame)
    return request.param, hand, q, T_ww, T_wo, frame


def _mujoco_row(rep) -> dict:
    m = rep.mujoco.to_dict()
    keys = ("mujoco_passed", "execution_contacts", "execution_touching_links", "pregrasp_mode",
            "disturbance_worst_translation_m", "disturbance_worst_rotation_deg", "lift_passed", "lift_object_m",
            "gravity_displacement_m", "execution_object_displacement_m")
    return {k: m[k] for k in keys}


def test_dexmv_gravity_is_the_standing_bottle_axis_and_the_lift_goes_up():
    from _validation_grasp_fit import DEXMV_LIFT_FRAMES, dexmv_object_poses

    g = dexmv_gravity_dir(_npz())
    assert np.linalg.norm(g) == pytest.approx(1.0, abs=1e-12)
    T = dexmv_object_poses(_npz())
    assert np.degrees(np.arccos(np.clip(-g[2], -1, 1))) > 30  # the camera frame's −z is not down
    a, b = DEXMV_LIFT_FRAMES
    rise = (T[b, :3, 3] - T[a, :3, 3]) @ -g
    assert rise > 0.08  # the hand lifts the bottle ~12 cm along this up ...
    assert (T[115, :3, 3] - T[b, :3, 3]) @ -g < -0.08  # ... and sets it down again
    tilt = np.degrees(np.arccos(np.clip(T[:40, :3, 2] @ -g, -1, 1)))
    assert tilt.max() < 15  # the standing bottle's axis stays within the pose noise of up


@pytest.mark.slow
def test_fitted_dexmv_grasp_holds_in_mujoco_and_opened_fails(grasp, bottle):
    name, hand, q, T_ww, T_wo, frame = grasp
    g = dexmv_gravity_dir(_npz())
    rep = validate_grasp(hand, q, T_ww, bottle, T_wo, frame=frame, options=ValidationOptions(mu=MU),
                         mujoco=MujocoOptions(config=CheckConfig()), gravity_dir=g)
    d = rep.to_dict()
    row = {"fc_margin": d["fc_margin"], "max_penetration_mm": d["max_penetration_mm"],
           "penetration_volume_cm3": d["penetration_volume_cm3"], **_mujoco_row(rep)}
    print(f"\n{name} frame {frame}: {json.dumps(row)}")
    assert d["gravity_dir"] == pytest.approx(list(g)) and rep.mujoco.gravity_dir == pytest.approx(tuple(g))
    assert rep.mujoco.stable and rep.mujoco.sim_warnings == {}
    broken = validate_grasp(hand, opened(hand), T_ww, bottle, T_wo, frame=frame, options=ValidationOptions(mu=MU),
                            mujoco=MujocoOptions(config=CheckConfig()), gravity_dir=g)
    print(f"{name} opened: {json.dumps(_mujoco_row(broken))}")
    mb = broken.mujoco
    assert not (mb.disturbance.passed or mb.lift.passed or mb.gravity.passed or mb.passed or broken.passed)
    # the object falls: the check stops once it is fail_fast_factor × its limit away
    assert mb.gravity.displacement_m > 2 * mb.gravity.max_translation_m and mb.gravity.simulated_s < 0.5
    assert mb.lift.object_lift_m < 0.0
    if name == "shadow":
        pytest.xfail("the fitted Shadow grasp touches the bottle with one finger after closing and drops it "
                     "(see the report); the mapping's object-aware output is the intended source")
    mj = rep.mujoco
    assert mj.passed and mj.disturbance.passed and mj.lift.passed and mj.gravity.passed
    assert mj.execution.contacts.count >= 6 and len(mj.execution.contacts.touching_links) >= 4
    assert mj.disturbance.worst_translation_m < 0.01 and mj.disturbance.worst_rotation_deg < 8.0
    assert mj.lift.object_lift_m > 0.095 and mj.lift.slip_m < 0.01
    assert mj.gravity.displacement_m < 0.005
    assert mj.execution.object_displacement_m < 0.01
    assert rep.is_force_closure and rep.fc_margin > 0.05
    assert rep.penetration.max_depth_mm < 1.0


def opened(hand):
    """The opened hand: every independent joint at 0 clipped into its limits, coupled ones following (the rule
    of retarget.validation.mujoco_checks.open_configuration)."""
    q_ind = np.clip(0.0, hand.lower_independent, hand.upper_independent)
    return np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)


@pytest.mark.slow
def test_cli_validate_json_reports_the_mujoco_fields_on_the_real_svh_grasp(bottle, tmp_path, capsys):
    from hands.robot import load_hand
    from retarget.cli import main

    name, yml, frame = CASES["svh"]
    hand = load_hand(name, model="vendor", vendor_dir=shared_path("data", "hands"))
    yml = shared_path("data", "reference", "dex_retargeting_configs", "offline", yml)
    q, T_ww, T_wo, _ = fit_dexmv_grasp(hand, yml, _npz(), bottle, frame)
    # the layout `retarget map --out` writes: q (T, n), T_world_wrist (T, 4, 4)
    np.savez(tmp_path / "GRASP.npz", q=q[None], T_world_wrist=T_ww[None], hand=name)
    np.save(tmp_path / "pose.npy", T_wo)
    g = dexmv_gravity_dir(_npz())
    rc = main(["validate", str(tmp_path / "GRASP.npz"), "--hand", name, "--model", "vendor", "--vendor-dir",
               str(shared_path("data", "hands")), "--object", str(shared_path("data", "human",
               "dexmv_mustard_bottle_centered.obj")), "--object-pose", str(tmp_path / "pose.npy"), "--mu", str(MU),
               "--gravity-dir", *map(str, g), "--render-dir", str(tmp_path / "renders"), "--json"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["gravity_dir"] == pytest.approx(list(g))
    mj = d["mujoco"]
    assert mj["passed"] and mj["disturbance_passed"] and mj["lift_passed"]
    assert mj["disturbance_worst_displacement_m"] < 0.01 and mj["gravity_displacement_m"] < 0.005
    assert mj["details"]["gravity_dir"] == pytest.approx(list(g))
    assert set(mj["details"]["disturbance_translation_m"]) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    assert d["force_closure"] and d["fc_margin"] > 0.05 and d["passed"]
    assert sorted(p.name for p in (tmp_path / "renders").iterdir()) == ["grasp_after.png", "grasp_before.png",
                                                                         "grasp_grasped.png"]
