"""The mapping against an object's real shape (its convex decomposition), not its convex hull (issue 11).

The YCB mug (025_mug) ships a V-HACD decomposition (65 parts); its handle's opening has room for a sphere of
9.5 mm radius about 15 mm inside the convex hull. A robot fingertip aimed there reaches it with the
decomposition and cannot with the hull. Penetration is measured on the real shape: the hand's collision
surface samples (retarget.validation.hand_geometry) against every part's exact planes (depth = max over the
parts containing a sample of its depth in that part). The cases are built in tests/_nonconvex_support.py, which
``bench/bench_mapping_object.py --parts nonconvex`` reports on every built-in hand.
"""
from __future__ import annotations

import numpy as np
import pytest

from _nonconvex_support import (
    HammerParts,
    MugParts,
    hammer_sequence,
    map_and_measure,
    robot_hammer_case,
    robot_mug_case,
    solve_robot_hammer,
    solve_robot_mug,
)
from conftest import shared_path
from hands.robot import load_hand
from retarget.mapping import ConvexParts


def _ycb(name):
    return shared_path("data", "objects", "ycb", name, "textured.obj")


@pytest.fixture(scope="module")
def mug():
    return MugParts.load(_ycb("025_mug"))


@pytest.fixture(scope="module")
def hammer():
    return HammerParts.load(_ycb("048_hammer"))


@pytest.fixture(scope="module")
def mug_case(mug):
    """Inspire with the index straight through the mug handle's opening, the other fingers curled: a pose whose
    fingertip target is in the opening and which is clear of the real shape (searched over placements)."""
    assert mug.opening.clearance > 0.0085 and mug.opening.hull_depth > 0.012  # 9 mm free round its centre
    case = robot_mug_case(load_hand("inspire"), mug)
    assert case.depth < 1e-4, f"no clear placement of the pose through the handle (deepest {case.depth * 1e3:.1f} mm)"
    return case


@pytest.mark.parametrize("shape", ["decomposition", "hull"])
def test_fingertip_enters_the_mug_handle_with_the_real_shape(mug, mug_case, shape):
    out = solve_robot_mug(mug_case, mug.dec if shape == "decomposition" else mug.hull, mug)
    assert out["backend"] == "compiled"
    if shape == "decomposition":
        assert out["status"] <= 2
        assert out["tip_error"] < 2e-3, out  # the fingertip gets into the opening ...
        assert out["tip_hull_sd"] < -0.01, out  # ... which is deep inside the hull
        assert out["depth"] <= 1e-3, out  # without entering the real shape
    else:
        # the hull fills the opening: the fingertip is held out of it, centimetres from its target
        assert out["tip_error"] > 0.01, out


def test_hammer_handle_grasp_maps_as_without_the_object(hammer):
    """Shadow holding the YCB hammer (048_hammer) by its handle, robot pose (10 frames of small finger motion
    about a partly closed hand, placed clear of the real shape within 4 mm): with the real shape the mapping is
    within 5 mm of its object-free error, >= 95 % converged, <= 1 mm into the real shape."""
    case = robot_hammer_case(load_hand("shadow"), hammer)
    assert case.gap < 0.004, case.gap
    free = solve_robot_hammer(case, None, hammer.exact)
    conv, err, depth = solve_robot_hammer(case, hammer.dec, hammer.exact)
    assert conv >= 0.95, (free, conv, err, depth)
    assert err <= free[1] + 0.005, (free, conv, err, depth)
    assert depth <= 1e-3, (free, conv, err, depth)


def test_human_hammer_grasp_maps_as_without_the_object(hammer):
    """A human power grasp on the hammer made with the human hand model (synthesize_grasp, seed 0: on the handle)
    and 10 frames of its fingers opening and closing, mapped on Shadow with the real shape and the contact
    correction off: within 5 mm of the object-free error, >= 95 % converged, <= 1 mm into the real shape (the
    default correction: the next test)."""
    from transfer.objects import load_object

    seq = hammer_sequence(load_object(_ycb("048_hammer")), hammer, seed=0, frames=10)
    assert seq.on_handle and seq.grasp_penetration <= 1e-3, seq
    hand = load_hand("shadow")
    _, free, _ = map_and_measure(hand, seq.keypoints, None, hammer.exact)
    _, obj, depth = map_and_measure(hand, seq.keypoints, hammer.dec, hammer.exact, contact_targets=False)
    out = (np.mean(obj.converged), np.mean(free.keypoint_error), np.mean(obj.keypoint_error), np.max(depth))
    assert out[0] >= 0.95, out
    assert out[2] <= out[1] + 0.005, out
    assert out[3] <= 1e-3, out


@pytest.mark.parametrize("name", ["shadow", "allegro"])
def test_human_hammer_grasp_maps_as_without_the_object_with_the_contact_correction(hammer, name):
    """The same grasp with the retargeter's default contact correction: the capture's skin is clear of the
    handle, so neither the hand nor its wrist target is shifted as a whole (retarget.mapping.contact.misregistered);
    the capture error (against the human keypoints) within 5 mm of the object-free error, >= 95 % converged,
    <= 1 mm into the real shape. Measured on seed 0, 10 frames: Shadow 1.00, +2.1 mm, Allegro 1.00, +0.4 mm,
    0.0 mm deep; the other hands and seeds are in bench/RESULTS.md (here SVH 0.90, +5.0 mm, LEAP +6.9 mm)."""
    from transfer.objects import load_object

    seq = hammer_sequence(load_object(_ycb("048_hammer")), hammer, seed=0, frames=10)
    hand = load_hand(name)
    _, free, _ = map_and_measure(hand, seq.keypoints, None, hammer.exact)
    _, obj, depth = map_and_measure(hand, seq.keypoints, hammer.dec, hammer.exact)
    out = (np.mean(obj.converged), np.mean(free.keypoint_error), np.mean(obj.capture_error), np.max(depth))
    assert out[0] >= 0.95, out
    assert out[2] <= out[1] + 0.005, out
    assert out[3] <= 1e-3, out


def test_convex_distance_in_the_core_matches_numpy():
    """ConvexParts.distance_and_normal (C++ core) against its NumPy reference on a three-part union, points
    inside, between and far outside the parts: the same distances to 1e-12 and the same attaining normals."""
    import trimesh

    rng = np.random.default_rng(3)
    meshes = [trimesh.creation.icosphere(subdivisions=2, radius=0.03 + 0.01 * k).apply_translation([0.05 * k, 0, 0])
              for k in range(3)]
    parts = ConvexParts.from_meshes(meshes, max_faces=64)
    p = rng.uniform(-0.1, 0.2, size=(2000, 3)) * [1, 0.6, 0.6]
    sd, n = parts.distance_and_normal(p)
    sd0, n0 = parts.distance_and_normal_numpy(p)
    np.testing.assert_allclose(sd, sd0, atol=1e-12)
    np.testing.assert_allclose(n, n0, atol=1e-12)
    assert (sd < 0).any() and (sd > 0.05).any()  # both sides covered
    sd2, n2 = parts.distance_and_normal(p.reshape(40, 50, 3))  # any leading shape
    assert sd2.shape == (40, 50) and n2.shape == (40, 50, 3)
    np.testing.assert_allclose(sd2.ravel(), sd0, atol=1e-12)
