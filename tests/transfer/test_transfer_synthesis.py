"""Human grasp synthesis on YCB scans: contacts made, no penetration, deterministic, clear errors."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_path
from hands.human import HumanHandModel
from transfer.errors import TransferError
from transfer.grasp_synthesis import CONTACT_SAMPLES, HumanGrasp, check_intent, synthesize_grasp
from transfer.metrics import capsule_penetration_volume, simulation_displacement
from transfer.objects import load_object, object_from_mesh


def _ycb(name):
    return load_object(shared_path("data", "objects", "ycb", name, "textured.obj"))


@pytest.mark.shared
@pytest.mark.parametrize("name,grasp_type", [("065-a_cups", "power"), ("043_phillips_screwdriver", "power"),
                                             ("021_bleach_cleanser", "precision")])
def test_synthesised_grasp_touches_without_penetrating(name, grasp_type):
    obj = _ycb(name)
    g = synthesize_grasp(obj, grasp_type, intent="use", seed=0)
    assert isinstance(g, HumanGrasp) and g.grasp_type == grasp_type and g.intent == "use"
    assert g.success, g.summary()
    # most of the grasp type's contact samples touch (within 4 mm), and every capsule stays out (exact distance)
    assert g.n_contacts >= 0.6 * len(CONTACT_SAMPLES[grasp_type]), g.summary()
    assert g.max_penetration < 0.002, g.summary()
    assert g.penetration_volume < 0.2e-6, g.summary()
    assert g.self_collision_depth < 0.002, g.summary()
    # the keypoints are the model's forward kinematics at the reported pose and angles
    model = HumanHandModel()
    kp = model.keypoints(model.params(g.angles, g.T_object_wrist))
    np.testing.assert_allclose(kp, g.keypoints, atol=1e-9)
    # contact points lie on the surface
    assert len(g.contact_points) == len(g.contact_parts) == g.n_contacts
    _, d, _, _ = obj.closest_points(g.contact_points)
    assert np.all(d < 1e-6)
    assert not g.keypoints.flags.writeable


@pytest.mark.shared
def test_synthesis_is_deterministic_for_a_seed():
    obj = _ycb("065-a_cups")
    a = synthesize_grasp(obj, "power", seed=3)
    b = synthesize_grasp(obj, "power", seed=3)
    np.testing.assert_allclose(a.keypoints, b.keypoints, atol=1e-9)


@pytest.mark.shared
def test_simulation_displacement_of_a_grasp_that_holds_a_hand_away_and_a_hand_sunk_in():
    """The human power grasp on the mug keeps it (mm); the same hand half a metre away lets it fall freely for the
    second (½ g t² = 4.905 m, to the integrator's step); the hand pushed 2 cm into it moves it by centimetres."""
    mug = _ycb("025_mug")
    kp = np.asarray(synthesize_grasp(mug, "power").keypoints)
    held = simulation_displacement(kp, mug)
    assert held < 0.005
    assert abs(simulation_displacement(kp + [0.5, 0.0, 0.0], mug) - 0.5 * 9.81) < 0.02
    inward = mug.center_of_mass - kp[0]
    sunk = simulation_displacement(kp + 0.02 * inward / np.linalg.norm(inward), mug)
    assert sunk > 0.01 and sunk > 3 * held


def test_penetration_volume_against_monte_carlo():
    from hands.human.model import CAPSULES

    model = HumanHandModel()
    kp = np.asarray(model.keypoints(model.params(np.full(21, 0.3))))
    # Monte Carlo estimate of the capsule union's volume on the side x < c of a plane through the hand
    rng = np.random.default_rng(0)
    lo, hi = kp.min(axis=0) - 0.015, kp.max(axis=0) + 0.015
    P = rng.uniform(lo, hi, (400_000, 3))
    inside = np.zeros(len(P), bool)
    for (_, a, b, r) in CAPSULES:
        ab = kp[b] - kp[a]
        u = np.clip((P - kp[a]) @ ab / (ab @ ab), 0, 1)
        inside |= np.linalg.norm(P - (kp[a] + u[:, None] * ab), axis=1) <= r
    c = float(np.median(kp[:, 0]))
    box = float(np.prod(hi - lo))
    mc_cut = box * np.mean(inside & (P[:, 0] < c))
    mc_all = box * np.mean(inside)
    cut = capsule_penetration_volume(kp, lambda p: p[:, 0] - c, model)
    whole = capsule_penetration_volume(kp, lambda p: -np.ones(len(p)), model)
    assert whole > 50e-6  # a hand is some 100 cm³ of capsules
    assert abs(whole - mc_all) < 0.03 * mc_all
    assert abs(cut - mc_cut) < 0.03 * mc_all
    assert capsule_penetration_volume(kp, lambda p: np.ones(len(p)), model) == 0.0


def test_bad_inputs_are_named():
    import trimesh

    obj = object_from_mesh(trimesh.creation.box((0.06, 0.06, 0.12)), name="box")
    with pytest.raises(TransferError, match="grasp type"):
        synthesize_grasp(obj, "hook")
    with pytest.raises(TransferError, match="intent"):
        synthesize_grasp(obj, intent="")
    with pytest.raises(TransferError, match="ToolObject"):
        synthesize_grasp("mesh.obj")
    with pytest.raises(TransferError, match="hand_scale"):
        synthesize_grasp(obj, hand_scale=0.0)
    assert check_intent("pour") == "pour"


def test_power_grasp_on_a_box():
    import trimesh

    obj = object_from_mesh(trimesh.creation.box((0.05, 0.07, 0.15)), name="box")
    g = synthesize_grasp(obj, "power", seed=0, n_starts=2)
    assert g.max_penetration < 0.002 and g.n_contacts >= 6, g.summary()


@pytest.mark.shared
def test_a_grasp_made_with_a_larger_hand_is_that_hand_on_the_surface():
    """hand_scale: the template's bone lengths and capsule radii scaled (a hand the size of a robot's)."""
    obj = _ycb("048_hammer")
    g = synthesize_grasp(obj, "power", seed=0, hand_scale=1.25)
    model = HumanHandModel()
    np.testing.assert_allclose(g.bone_lengths, 1.25 * model.template_bone_lengths, rtol=1e-12)
    assert g.success and g.max_penetration < 0.002, g.summary()
    assert g.n_contacts >= 0.6 * len(CONTACT_SAMPLES["power"]), g.summary()
    kp = model.keypoints_base(g.angles, g.bone_lengths, g.palm_angles)
    T = np.asarray(g.T_object_wrist)
    np.testing.assert_allclose(kp @ T[:3, :3].T + T[:3, 3], g.keypoints, atol=1e-9)
