"""The human hand: keypoints in, the parametric hand model, joint angles (K2J), RGB-D capture.

Public API (details in each module):
    load_keypoints, as_keypoints, HumanKeypoints         keypoints_io  files, orders, units, handedness
    wrist_frame, to_wrist_frame, palm_frame_np           frames        canonical wrist frame, palm frame
    HumanHandModel, HandParams                           model         kinematic tree + capsules
    fit_hand_model, HandFitResult                        fit           bone lengths + angles from keypoints
    k2j, JointAngles, K2J_ANGLE_NAMES                    k2j / angles  theta_H, documented angle by angle
    self_collision_loss, SelfCollisionLoss               self_collision  L_self and its gradient
    backproject_keypoints, RGBDKeypoints, read_depth     rgbd          2-D keypoints + depth -> 3-D
    render_depth, project_points                         render        depth images of capsules
"""
from .angles import ANGLE_LIMITS, ANGLE_LIMITS_DEG, K2J_ANGLE_NAMES
from .fit import HandFitResult, fit_hand_model
from .frames import palm_frame_np, to_wrist_frame, wrist_frame
from .k2j import JointAngles, k2j
from .keypoints_io import JOINT_ORDERS, HumanKeypoints, as_keypoints, load_keypoints
from .model import BONE_NAMES, CAPSULE_NAMES, PALM_ANGLE_NAMES, HandParams, HumanHandModel
from .render import project_points, render_depth
from .rgbd import RGBDKeypoints, backproject_keypoints, read_depth
from .self_collision import SelfCollisionLoss, default_pair_weights, default_thresholds, self_collision_loss

__all__ = [
    "ANGLE_LIMITS", "ANGLE_LIMITS_DEG", "K2J_ANGLE_NAMES", "HandFitResult", "fit_hand_model", "palm_frame_np",
    "to_wrist_frame", "wrist_frame", "JointAngles", "k2j", "JOINT_ORDERS", "HumanKeypoints", "as_keypoints",
    "load_keypoints", "BONE_NAMES", "CAPSULE_NAMES", "PALM_ANGLE_NAMES", "HandParams", "HumanHandModel",
    "project_points", "render_depth", "RGBDKeypoints", "backproject_keypoints", "read_depth",
    "SelfCollisionLoss", "default_pair_weights", "default_thresholds", "self_collision_loss",
]
