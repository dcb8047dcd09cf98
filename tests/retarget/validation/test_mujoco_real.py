"""MuJoCo checks on real data: the DexMV mustard bottle (its scan, decomposed by CoACD: it ships no V-HACD),
held by the test gripper. The DexMV human grasps on the vendor SVH and Shadow URDFs are in
tests/retarget/validation/test_mujoco_dexmv.py. Numbers are printed (pytest -s)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from _validation_grasp_fit import gripper_hand, settle_on_object
from conftest import shared_path
from retarget.validation.mujoco_checks import CheckConfig, run_mujoco_checks
from retarget.validation.mujoco_scene import SceneConfig, build_scene
from transfer.parts import convex_decomposition

QUICK = CheckConfig.quick()


@pytest.fixture(scope="module")
def bottle():
    return convex_decomposition(shared_path("data", "human", "dexmv_mustard_bottle_centered.obj"))


def _summary(r) -> dict:
    d = r.to_dict()
    keep = ("mujoco_passed", "disturbance_passed", "disturbance_worst_translation_m", "disturbance_worst_rotation_deg",
            "disturbance_worst_direction", "lift_passed", "lift_object_m", "gravity_displacement_m",
            "gravity_passed", "execution_contacts", "execution_touching_links", "execution_object_displacement_m",
            "pregrasp_open_fraction", "object_mass_kg", "stable", "sim_warnings")
    return {k: d[k] for k in keep}


def _fails_everything(r):
    return not (r.disturbance.passed or r.lift.passed or r.gravity.passed or r.passed)


def test_bottle_is_decomposed_with_a_stated_method(bottle):
    assert bottle.method in ("coacd", "convex-hull")
    if bottle.method == "convex-hull":
        assert bottle.warnings  # no coacd: the approximation is said
    # Mustard bottle: 97 × 67 × 191 mm; its parts hold 0.6-0.75 L.
    assert 6e-4 < bottle.volume_m3 < 7.5e-4


def test_gripper_pinch_on_the_real_bottle(tmp_path, bottle):
    """A two-finger pinch across the bottle's 67 mm side at mid-height, squeezing 10 N (kp 2000 N/m × 5 mm,
    split over both fingers): it lifts the 0.34 kg bottle and holds it under gravity; the disturbance test
    reports how it turns about the pinch axis (point contacts resist torque only by torsional friction)."""
    hand = gripper_hand(tmp_path)
    scene = build_scene(hand, bottle, SceneConfig(kp_slide=2000.0))
    T_wo = np.eye(4)
    T_wo[2, 3] = 0.2
    T_ww = np.eye(4)
    T_ww[:3, :3] = np.column_stack([(0, 0, -1), (0, 1, 0), (1, 0, 0)])  # fingers along world +x, closing along y
    T_ww[:3, 3] = [-0.06, 0.0, 0.2]
    q, T_ww, _ = settle_on_object(scene, hand, np.zeros(2), T_ww, T_wo)
    assert 0.005 < q[0] < 0.02  # closed until the fingers touch the 33 mm half-width
    r = run_mujoco_checks(None, q, T_ww, None, T_wo, scene=scene, config=QUICK, render_dir=tmp_path)
    s = _summary(r)
    print("gripper pinch on the DexMV bottle:", json.dumps(s))
    assert r.stable and set(r.execution.contacts.touching_links) == {"left_finger", "right_finger"}
    assert r.lift.passed and r.lift.object_lift_m > 0.09
    assert r.gravity.passed and r.gravity.displacement_m < 0.005
    tr = dict(zip(r.disturbance.labels, r.disturbance.translation_m))
    assert max(tr["+y"], tr["-y"]) < 0.02  # pushing into a finger: the finger stiffness holds it
    opened = run_mujoco_checks(None, np.zeros(2), T_ww, None, T_wo, scene=scene, config=QUICK)
    print("opened gripper:", json.dumps(_summary(opened)))
    assert _fails_everything(opened)
