"""A two-finger test gripper whose grasps have known outcomes (synthetic cases for tests and benchmarks of the
validation and the refinement)."""
from __future__ import annotations

import numpy as np

# A two-finger test gripper (prismatic fingers, the right one mimics the left) for synthetic cases whose outcome
# is known: closed on a 4 cm box it holds, opened it drops it.
GRIPPER_URDF = """<?xml version="1.0"?>
<robot name="test_gripper">
  <link name="palm">
    <inertial><mass value="0.2"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><box size="0.04 0.12 0.02"/></geometry></collision>
  </link>
  <link name="left_finger">
    <inertial><origin xyz="0 0 0.06"/><mass value="0.02"/>
      <inertia ixx="1e-5" iyy="1e-5" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.06"/><geometry><box size="0.02 0.01 0.08"/></geometry></collision>
  </link>
  <link name="right_finger">
    <inertial><origin xyz="0 0 0.06"/><mass value="0.02"/>
      <inertia ixx="1e-5" iyy="1e-5" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.06"/><geometry><box size="0.02 0.01 0.08"/></geometry></collision>
  </link>
  <joint name="left_slide" type="prismatic">
    <parent link="palm"/><child link="left_finger"/><origin xyz="0 0.05 0"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.045" effort="20" velocity="1"/>
  </joint>
  <joint name="right_slide" type="prismatic">
    <parent link="palm"/><child link="right_finger"/><origin xyz="0 -0.05 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.045" effort="20" velocity="1"/>
    <mimic joint="left_slide" multiplier="1" offset="0"/>
  </joint>
</robot>
"""
BOX_HALF = 0.02
# Inner finger faces at y = ±(0.05 − q − 0.005): touching the box at q = 0.025.
Q_CONTACT = 0.05 - 0.005 - BOX_HALF


def gripper_poses():
    """Fingers pointing down (world −z) from a wrist 0.3 m up; the box centred 7 cm along the fingers."""
    T_ww = np.eye(4)
    T_ww[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_ww[2, 3] = 0.3
    T_hand_obj = np.eye(4)
    T_hand_obj[2, 3] = 0.07
    return T_ww, T_ww @ T_hand_obj
