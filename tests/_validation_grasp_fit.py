"""The grasp-fitting helpers of the tests, from the library (retarget.refinement.baseline / .dexmv / .gripper), and
the test gripper as a Hand."""
from __future__ import annotations

from hands.robot import load_urdf
from retarget.refinement.baseline import (  # noqa: F401
    HUMAN_INDICES,
    back_off,
    close_fingers,
    closing_directions,
    config_links,
    finger_joints,
    fit_keypoints,
    kabsch,
    load_mapped_grasp,
    open_fingers,
    settle_on_object,
)
from retarget.refinement.dexmv import (  # noqa: F401
    DEXMV_LIFT_FRAMES,
    dexmv_gravity_dir,
    dexmv_object_poses,
    fit_dexmv_grasp,
)
from retarget.refinement.gripper import BOX_HALF, GRIPPER_URDF, Q_CONTACT, gripper_poses  # noqa: F401


def gripper_hand(tmp_path):
    p = tmp_path / "test_gripper.urdf"
    p.write_text(GRIPPER_URDF)
    return load_urdf(p)
