"""Facts of the DexMV mustard capture (../shared/data/human/dexmv_relocate_mustard.npz) used by tests, benchmarks
and notebooks: object poses, the gravity direction of its camera frame, the frames of interest, and the
rule-based fit of one frame (:func:`fit_dexmv_grasp`, the validation's reference grasps).

Gravity of the DexMV data (:func:`dexmv_gravity_dir`): the data is in the camera frame, whose −z is not down.
The bottle stands upright on the table in frames 0–39 (before the hand reaches it), so its mesh's long axis
(mesh z, 191 mm; the cap, 23 mm wide, is at +z, the 97 × 67 mm base at −z) is the table normal: up =
normalise(Σ_f R_f e_z) over those frames (the mean damps the ~5° frame-to-frame noise of the pose estimate),
gravity = −up. Check against the motion: the hand lifts the bottle by ~12 cm along this up between frames 70
and 85 and sets it down again by frame 115 (tests/retarget/refinement/test_mujoco_fit.py asserts the lift).

Grasp frames (:data:`DEXMV_GRASP_FRAMES`): the frames where a finger part (tip, DIP or PIP keypoint) of at least
three fingers is within 20 mm of the bottle (inside counts): 41–52 (index..little on the bottle, thumb 55–84 mm
off) and 80 (thumb, index, middle, ring 34–38 mm off); frames 76–88 otherwise touch with at most two fingers.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from transfer.objects import read_poses

from .baseline import HUMAN_INDICES, back_off, close_fingers, config_links, finger_joints, fit_keypoints, open_fingers
from .baseline import expand_clipped as _expand

DEXMV_GRASP_FRAMES = tuple(range(41, 53)) + (80,)
DEXMV_STANDING_FRAMES = range(0, 40)  # the bottle on the table, untouched
DEXMV_LIFT_FRAMES = (70, 85)  # the bottle before and at the top of the lift


def dexmv_manifest_entry(human_dir: Path, frames: str) -> dict:
    """The capture as a study / dataset manifest entry (:mod:`retarget.study.grasps`) of the frames ``frames``
    ("START:STOP"): camera-frame keypoints, the bottle at its captured pose, gravity along its −z."""
    npz = Path(human_dir) / "dexmv_relocate_mustard.npz"
    return {"name": "dexmv_mustard", "keypoints": str(npz), "key": "keypoints_cam", "frames": frames,
            "object": str(Path(human_dir) / "dexmv_mustard_bottle_centered.obj"),
            "T_world_object": f"{npz}:mustard_pose_cam", "gravity_dir": "-object_z", "category": "bottle",
            "intent": "hold"}


def dexmv_object_poses(npz: Path) -> np.ndarray:
    """T_cam_object (123,4,4) of the DexMV bottle, rotations projected onto SO(3)."""
    return read_poses(npz, "mustard_pose_cam")


def dexmv_gravity_dir(npz: Path) -> np.ndarray:
    """Gravity's unit direction in the DexMV camera frame: g = −normalise(Σ_{f in 0..39} R_f e_z) (module doc)."""
    T = dexmv_object_poses(npz)
    up = T[list(DEXMV_STANDING_FRAMES), :3, 2].sum(0)
    return -up / np.linalg.norm(up)


def fit_dexmv_grasp(hand, yml: Path, npz: Path, obj, frame: int):
    """The grasp of ``frame`` of the DexMV sequence on ``hand``: (q, T_world_wrist, T_world_object, info)."""
    keypoints = np.load(npz)["keypoints_cam"][frame]
    T_world_object = read_poses(npz, "mustard_pose_cam")[frame]
    links = config_links(yml)
    targets = keypoints[list(HUMAN_INDICES)]
    q, q_ind, T, rms = fit_keypoints(hand, links, targets, weights=[1.0] * 5 + [0.5] * 5)
    tips = links[:5]
    # open the fingers' own joints (rest), back the open hand out of the object, close each finger until it touches
    own = finger_joints(hand, q, tips)
    q_open = open_fingers(hand, q_ind, own)
    T = back_off(hand, q_open, T, obj, T_world_object)
    q_ind, gaps = close_fingers(hand, q_open, q_ind, T, obj, T_world_object, tips)
    return _expand(hand, q_ind), T, T_world_object, {"fit_rms_m": rms, "gaps_m": gaps, "tips": tips}
