"""Gravity direction of the MuJoCo checks: the same physical grasp expressed in a rotated world (as DexMV's camera
frame is) with gravity rotated alike must give the same numbers as in the z-up world; lift and disturbance follow
gravity, not world z. Synthetic: the test gripper on a 4 cm box (tests/retarget/validation/test_mujoco_checks.py)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from _validation_grasp_fit import BOX_HALF, Q_CONTACT, gripper_hand, gripper_poses
from hands.errors import InputError
from hands.transforms import check_transform
from retarget.validation.mujoco_checks import CheckConfig, disturbance_directions, run_mujoco_checks
from retarget.validation.mujoco_scene import SceneConfig, SceneInputError, gravity_frame

QUICK = CheckConfig.quick()
R_TILT = Rotation.from_rotvec([0.7, -1.9, 0.4]).as_matrix()  # a camera-like world: z is nowhere near up


def test_gravity_frame_is_a_rotation_with_z_up():
    np.testing.assert_allclose(gravity_frame((0, 0, -1)), np.eye(3), atol=1e-15)
    for g in ([0.3, -2.0, 0.1], [1, 0, 0], [0, 0, 5], R_TILT @ [0, 0, -1]):
        R = gravity_frame(g)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(R[:, 2], -np.asarray(g, float) / np.linalg.norm(g), atol=1e-12)
    D = disturbance_directions(R_TILT @ [0, 0, -1])
    np.testing.assert_allclose(D[4], R_TILT @ [0, 0, 1], atol=1e-12)  # "+z" is up
    np.testing.assert_allclose(D[::2], -D[1::2], atol=1e-15)


def test_bad_gravity_directions_raise_clear_errors():
    for bad, match in (((0, 0, 0), "non-zero"), ((0, np.nan, -1), "NaN"), ((0, -1), "3-vector")):
        with pytest.raises(SceneInputError, match=match):
            SceneConfig(gravity_dir=bad)
    assert SceneConfig(gravity_dir=(0, 0, -9.81)).gravity_dir == (0.0, 0.0, -1.0)


def _rotated(T, R):
    out = np.eye(4)
    out[:3, :3] = R
    return out @ T


@pytest.fixture(scope="module")
def gripper(tmp_path_factory):
    hand = gripper_hand(tmp_path_factory.mktemp("gripper"))
    box = trimesh.creation.box(extents=[2 * BOX_HALF] * 3)
    return hand, [(box.vertices, box.faces)]


def test_rotated_world_with_rotated_gravity_gives_the_same_numbers(gripper):
    hand, box = gripper
    T_ww, T_wo = gripper_poses()
    q = np.full(2, Q_CONTACT)
    up = run_mujoco_checks(hand, q, T_ww, box, T_wo, config=QUICK)
    g_cam = R_TILT @ [0.0, 0.0, -1.0]
    cam = run_mujoco_checks(hand, q, _rotated(T_ww, R_TILT), box, _rotated(T_wo, R_TILT), config=QUICK,
                            scene_config=SceneConfig(gravity_dir=tuple(g_cam)))
    assert up.passed and cam.passed
    assert cam.gravity_dir == pytest.approx(tuple(g_cam))
    assert cam.lift.object_lift_m == pytest.approx(up.lift.object_lift_m, abs=2e-3)
    assert cam.lift.object_lift_m > 0.09
    assert cam.gravity.displacement_m == pytest.approx(up.gravity.displacement_m, abs=5e-4)
    # ±z of the disturbance are along gravity in both worlds: same response; x, y are horizontal axes
    # chosen differently in the two worlds (gravity_frame), so only their worst case is compared.
    np.testing.assert_allclose(cam.disturbance.translation_m[4:], up.disturbance.translation_m[4:], atol=5e-4)
    assert cam.disturbance.worst_translation_m < 0.02
    np.testing.assert_allclose(cam.disturbance.directions[5], g_cam, atol=1e-12)


def test_wrong_gravity_for_the_world_is_visible(gripper):
    """The gripper's fingers point down in the z-up world; telling the checks that gravity pulls along the
    fingers' opening axis (world y) makes gravity push the box between the fingers' faces instead: it is the
    same grasp, and the lift now goes along +y, which the report shows (lift measured along up)."""
    hand, box = gripper
    T_ww, T_wo = gripper_poses()
    r = run_mujoco_checks(hand, np.full(2, Q_CONTACT), T_ww, box, T_wo, config=QUICK,
                          scene_config=SceneConfig(gravity_dir=(0.0, -1.0, 0.0)))
    d = r.to_dict()
    assert d["gravity_dir"] == [0.0, -1.0, 0.0]
    np.testing.assert_allclose(d["disturbance_directions_world"]["+z"], [0.0, 1.0, 0.0], atol=1e-12)
    assert r.lift.wrist_lift_m == pytest.approx(0.10, abs=2e-3)


def test_one_transform_check_for_every_layer():
    from functools import partial

    from hands.robot.hand import check_pose
    from retarget.validation.mujoco_scene import MAX_TRANSLATION_M
    from transfer.errors import ObjectError, TransferError

    # each layer calls the one check with its own error class (transfer/objects.py, mujoco_scene.py)
    object_transform = partial(check_transform, error=ObjectError)
    scene_transform = partial(check_transform, error=SceneInputError, max_translation_m=MAX_TRANSLATION_M)

    T = np.eye(4)
    T[:3, :3] = R_TILT
    T[:3, 3] = [0.1, -0.2, 0.3]
    for f in (check_transform, object_transform, scene_transform, check_pose):
        np.testing.assert_array_equal(f(T, "T"), T)
    bad_row = T.copy()
    bad_row[3, 0] = 0.5
    reflect = T.copy()
    reflect[:3, 0] *= -1
    for bad, match in ((bad_row, "last row"), (reflect, "proper rotation"), (T[:3], "shape"), (T * np.nan, "NaN")):
        with pytest.raises(InputError, match=match):
            check_pose(bad, "T")
        if match != "shape":
            with pytest.raises(TransferError, match=match):
                object_transform(bad, "T")
            with pytest.raises(SceneInputError, match=match):
                scene_transform(bad, "T")
    np.testing.assert_array_equal(object_transform(T[:3]), T)  # (3,4) [R | t] where allowed
    mm = T.copy()
    mm[:3, 3] *= 1000
    with pytest.raises(SceneInputError, match="millimetres"):
        scene_transform(mm, "T_world_object")
