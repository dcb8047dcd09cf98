"""Contacts, penetration depth/volume, self-collision and the grasp report on a probe hand with analytic answers."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from _validation_support import PROBE_URDF, R_TIP
from conftest import shared_path
from hands.robot import load_urdf
from retarget.validation.contacts import find_contacts
from retarget.validation.errors import ValidationInputError
from retarget.validation.penetration import penetration
from retarget.validation.report import validate_grasp
from retarget.validation.self_collision import SelfCollisionChecker, self_collision
from transfer.objects import object_from_mesh


@pytest.fixture(scope="module")
def probe():
    return load_urdf(xml=PROBE_URDF, name="probe")


def box_above_tip(gap: float, size=(0.04, 0.04, 0.04)):
    """A box object whose bottom face is ``gap`` above the top of the tip sphere (tip at z = 0.05)."""
    obj = object_from_mesh(trimesh.creation.box(size), name="box")
    T = np.eye(4)
    T[2, 3] = 0.05 + R_TIP + gap + size[2] / 2
    return obj, T


def cap_volume(r, h):
    return np.pi * h * h * (3 * r - h) / 3


# ------------------------------------------------------------------------------------------------ contacts
@pytest.mark.parametrize("gap", [0.001, 0.003, -0.002])
def test_a_near_sphere_gives_one_contact_on_the_face_with_the_inward_normal(probe, gap):
    obj, T = box_above_tip(gap)
    c = find_contacts(probe, np.zeros(2), None, obj, T)
    assert c.links == ("tip",) and len(c) == 1
    np.testing.assert_allclose(c.normals[0], [0, 0, 1], atol=1e-9)  # into the object (upwards)
    assert c.points[0, 2] == pytest.approx(0.05 + R_TIP + gap, abs=1e-9)
    assert np.hypot(*c.points[0, :2]) < 0.003  # under the sphere's apex, to the sample spacing
    assert c.distances[0] == pytest.approx(gap, abs=2e-4)  # 2 mm samples: apex missed by < 0.2 mm
    assert not c.points.flags.writeable


def test_beyond_the_threshold_there_is_no_contact(probe):
    obj, T = box_above_tip(0.008)
    c = find_contacts(probe, np.zeros(2), None, obj, T)
    assert len(c) == 0  # (the tip is not even tested: its bounding sphere is beyond the threshold)
    c10 = find_contacts(probe, np.zeros(2), None, obj, T, threshold=0.01)
    assert len(c10) == 1 and c10.min_distance_per_link["tip"] == pytest.approx(0.008, abs=2e-4)
    with pytest.raises(ValidationInputError, match="threshold"):
        find_contacts(probe, np.zeros(2), None, obj, T, threshold=5.0)  # millimetres for metres


# ------------------------------------------------------------------------------------------------ penetration
@pytest.mark.parametrize("depth", [0.002, 0.005])
def test_penetration_depth_and_volume_of_a_sphere_cap(probe, depth):
    obj, T = box_above_tip(-depth)
    res = penetration(probe, np.zeros(2), None, obj, T, voxel=0.0005)
    assert res.max_depth_m == pytest.approx(depth, abs=2e-4) and res.deepest_link == "tip"
    exact = cap_volume(R_TIP, depth)
    assert res.volume_m3 == pytest.approx(exact, rel=0.08)
    assert res.volume_per_link_m3["tip"] == pytest.approx(res.volume_m3)
    assert res.to_dict()["max_penetration_mm"] == pytest.approx(depth * 1000, abs=0.2)


def test_penetration_volume_converges_with_the_voxel_size(probe):
    obj, T = box_above_tip(-0.006)
    exact = cap_volume(R_TIP, 0.006)
    errs = [abs(penetration(probe, np.zeros(2), None, obj, T, voxel=h).volume_m3 - exact) / exact
            for h in (0.002, 0.001, 0.0005)]
    assert errs[2] < 0.05 and errs[1] < 0.15
    assert errs[2] <= errs[0]


def test_a_buried_link_counts_its_whole_volume_and_its_depth(probe):
    # the tip sphere fully inside a big box: its centre is 2.5 cm deep, deeper than any surface sample
    obj = object_from_mesh(trimesh.creation.box((0.2, 0.2, 0.1)), name="slab")
    T = np.eye(4)
    T[2, 3] = 0.075  # slab from z = 2.5 cm to 12.5 cm: both spheres (centres at z = 5 cm) inside, base outside
    res = penetration(probe, np.zeros(2), None, obj, T, voxel=0.001)
    assert res.max_depth_m == pytest.approx(0.025 + R_TIP, abs=5e-4)  # the sphere's top point, not its surface
    assert res.volume_m3 == pytest.approx(2 * 4 / 3 * np.pi * R_TIP**3, rel=0.03)


@pytest.mark.parametrize("depth", [-0.004, 0.003])
def test_the_report_shares_one_set_of_samples_between_contacts_and_penetration(probe, depth):
    """validate_grasp computes the samples and distances once (contacts.near_samples) for both checks: each gives
    what it gives computed on its own."""
    from retarget.validation.report import validate_grasp

    obj, T = box_above_tip(-depth)
    rep = validate_grasp(probe, np.zeros(2), None, obj, T)
    alone = penetration(probe, np.zeros(2), None, obj, T)
    assert rep.penetration.to_dict() == alone.to_dict() and (alone.max_depth_m > 0) == (depth > 0)
    c = find_contacts(probe, np.zeros(2), None, obj, T)
    assert rep.contacts.links == c.links and len(c) == 1
    np.testing.assert_array_equal(rep.contacts.distances, c.distances)
    np.testing.assert_array_equal(rep.contacts.points, c.points)


def test_no_penetration_is_zero(probe):
    obj, T = box_above_tip(0.004)
    res = penetration(probe, np.zeros(2), None, obj, T)
    assert res.max_depth_m == 0.0 and res.volume_m3 == 0.0 and res.deepest_link is None


# ------------------------------------------------------------------------------------------------ self-collision
def test_sibling_links_collide_and_adjacent_pairs_are_excluded(probe):
    chk = SelfCollisionChecker(probe)
    assert ("base", "tip") in chk.excluded_adjacent and ("base", "tip2") in chk.excluded_adjacent
    assert chk.n_pairs == 1 and chk.excluded_at_rest == ()
    assert not chk.check(np.array([0.0, 0.0])).in_collision
    # tip2 slides 4 cm towards the tip: centres 1 cm apart, radii 1 cm each -> 1 cm overlap
    res = chk.check(np.array([0.0, 0.04]))
    assert res.in_collision and res.pairs == (("tip", "tip2"),)
    assert res.depths_m[0] == pytest.approx(0.01, abs=1e-6)
    assert not chk.check(np.array([0.0, 0.025])).in_collision  # 5 mm apart


@pytest.mark.shared
@pytest.mark.parametrize("folder,urdf", [("schunk_svh", "schunk_svh_hand_right.urdf"),
                                         ("shadow", "shadow_hand_right.urdf")])
def test_vendor_hands_at_rest_do_not_self_collide_and_list_their_exclusions(folder, urdf):
    hand = load_urdf(shared_path("data", "hands", folder, urdf))
    chk = SelfCollisionChecker(hand)
    from retarget.validation.self_collision import rest_configuration

    assert not chk.check(rest_configuration(hand)).in_collision
    assert chk.n_pairs > 50 and len(chk.excluded_adjacent) > 10
    rng = np.random.default_rng(0)
    rates = np.mean([self_collision(hand, q).in_collision for q in hand.random_q(rng, 30)])
    assert 0.0 < rates < 1.0  # random poses: some curl fingers into each other, some do not


# ------------------------------------------------------------------------------------------------ report
def test_report_runs_every_check_and_fails_without_closure(probe):
    obj, T = box_above_tip(-0.003)
    rep = validate_grasp(probe, np.zeros(2), None, obj, T)
    d = rep.to_dict()
    for key in ("force_closure", "fc_margin", "max_penetration_mm", "penetration_volume_cm3", "self_collision",
                "mujoco"):
        assert key in d
    assert d["force_closure"] is False and d["n_contacts"] == 1 and not rep.passed
    assert d["max_penetration_mm"] == pytest.approx(3.0, abs=0.2)
    assert d["penetration_volume_cm3"] == pytest.approx(cap_volume(R_TIP, 0.003) * 1e6, rel=0.15)
    assert d["mujoco"] is None and "not requested" in d["mujoco_skipped"]
    far, T2 = box_above_tip(0.02)
    d2 = validate_grasp(probe, np.zeros(2), None, far, T2).to_dict()
    assert d2["fc_verdict"] == "no_contacts" and d2["fc_margin"] is None and d2["force_closure"] is False


def test_hand_pose_outside_its_limits_and_nan_are_clear_errors(probe):
    obj, T = box_above_tip(0.0)
    with pytest.raises(ValidationInputError, match=r"outside the joint limits.*lift = 0.1000 not in \[-0.0200, 0.0400\]"):
        validate_grasp(probe, np.array([0.1, 0.0]), None, obj, T)
    from hands.errors import InputError

    with pytest.raises(InputError, match="NaN"):
        validate_grasp(probe, np.array([np.nan, 0.0]), None, obj, T)
    with pytest.raises(InputError, match="must end in dimension 2"):
        validate_grasp(probe, np.zeros(3), None, obj, T)


def test_validation_options_are_checked_when_made():
    from retarget.validation import ValidationOptions

    with pytest.raises(ValidationInputError, match="mu must be a finite number >= 0, got nan"):
        ValidationOptions(mu=float("nan"))
