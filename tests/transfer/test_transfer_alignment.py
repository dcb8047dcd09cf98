"""PCA/SVD alignment: known rotations/translations of the YCB scans recovered, symmetric tools, bad targets."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import shared_path
from transfer.alignment import AlignmentWarning, align, principal_frame, surface_samples
from transfer.errors import TransferError
from transfer.objects import load_object, object_from_mesh


def _ycb(name):
    return load_object(shared_path("data", "objects", "ycb", name, "textured.obj"))


def _moved(obj, R, t):
    m = obj.mesh.copy()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    m.apply_transform(T)
    return object_from_mesh(m, name=obj.name + "_moved")


def _angle_deg(Ra, Rb):
    return np.degrees(np.linalg.norm(Rotation.from_matrix(Ra.T @ Rb).as_rotvec()))


@pytest.mark.shared
@pytest.mark.parametrize("name", ["048_hammer", "035_power_drill"])
def test_known_rotations_recovered_for_all_four_sign_choices(name):
    obj = _ycb(name)
    _, V, _ = principal_frame(surface_samples(obj, 3000, 0))
    rng = np.random.default_rng(1)
    for d in ([1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]):
        # a rotation whose PCA sign pattern relative to the base is d, composed with a small random turn
        R_true = Rotation.from_rotvec(rng.normal(0, 0.2, 3)).as_matrix() @ V @ np.diag(d) @ V.T
        t_true = rng.uniform(-0.2, 0.2, 3)
        al = align(obj, _moved(obj, R_true, t_true))
        c = obj.center_of_mass
        assert _angle_deg(al.R, R_true) < 1.0
        # the object's points land within 1 mm of where the known transform puts them
        err = np.linalg.norm(al.apply(obj.vertices) - (obj.vertices @ R_true.T + t_true), axis=1)
        assert err.max() < 1e-3, (d, err.max())
        assert np.linalg.norm(al.apply(c) - (R_true @ c + t_true)) < 1e-3
        # Chamfer between two independent 3000-point samplings of one surface: ~2 mm is the sampling floor
        assert al.plausible and al.residual < 3e-3


@pytest.mark.shared
def test_symmetric_cup_keeps_its_axis_and_does_not_flip():
    obj = _ycb("065-a_cups")
    R_true = Rotation.from_euler("zyx", [40, 8, -5], degrees=True).as_matrix()
    t_true = np.array([0.05, -0.02, 0.1])
    al = align(obj, _moved(obj, R_true, t_true))
    assert al.symmetric_axes  # near-equal variances detected
    # the cup's axis (its opening direction, mesh z) maps onto the moved cup's: not upside down
    up = al.apply_directions(np.array([0.0, 0.0, 1.0]))
    assert np.degrees(np.arccos(np.clip(up @ (R_true @ [0, 0, 1.0]), -1, 1))) < 1.0
    assert al.residual < 3e-3


@pytest.mark.shared
def test_intra_class_pairs_align_and_another_class_warns():
    al = align(_ycb("043_phillips_screwdriver"), _ycb("044_flat_screwdriver"))
    assert al.plausible, al.residual_mm
    with pytest.warns(AlignmentWarning, match="residual"):
        bad = align(_ycb("065-a_cups"), _ycb("048_hammer"))
    assert not bad.plausible and bad.residual > bad.threshold


def test_scale_is_recovered_with_scale_on():
    import trimesh

    box = object_from_mesh(trimesh.creation.box((0.04, 0.07, 0.15)), name="box")
    big = box.mesh.copy()
    big.apply_scale(1.3)
    big.apply_translation([0.1, 0.0, 0.0])
    al = align(box, object_from_mesh(big, name="big"), scale=True)
    assert abs(al.scale - 1.3) < 0.01
    np.testing.assert_allclose(al.t, [0.1, 0, 0], atol=1e-3)
    assert al.residual < 3e-3


def test_bad_points_named():
    with pytest.raises(TransferError, match="finite"):
        align(np.zeros((3, 3)), np.zeros((50, 3)))
    with pytest.raises(TransferError, match="ToolObjects"):
        align("a.obj", np.zeros((50, 3)))
