"""The DexMV grasp-fitting helper for tests: bench/_grasp_fit.py (one copy, shared with the benchmarks).

Loaded from its file (bench/ is a folder of scripts, not a package) and registered as the module ``_grasp_fit``,
so ``from _validation_grasp_fit import fit_dexmv_grasp`` and the benchmarks' ``import _grasp_fit`` are the same
code.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_PATH = Path(__file__).resolve().parents[1] / "bench" / "_grasp_fit.py"
if "_grasp_fit" not in sys.modules:
    _spec = importlib.util.spec_from_file_location("_grasp_fit", _PATH)
    _module = importlib.util.module_from_spec(_spec)
    sys.modules["_grasp_fit"] = _module
    _spec.loader.exec_module(_module)
_gf = sys.modules["_grasp_fit"]

HUMAN_INDICES = _gf.HUMAN_INDICES
BOX_HALF = _gf.BOX_HALF
GRIPPER_URDF = _gf.GRIPPER_URDF
Q_CONTACT = _gf.Q_CONTACT
gripper_poses = _gf.gripper_poses
DEXMV_LIFT_FRAMES = _gf.DEXMV_LIFT_FRAMES
back_off = _gf.back_off
close_fingers = _gf.close_fingers
closing_directions = _gf.closing_directions
config_links = _gf.config_links
dexmv_gravity_dir = _gf.dexmv_gravity_dir
dexmv_object_poses = _gf.dexmv_object_poses
finger_joints = _gf.finger_joints
fit_dexmv_grasp = _gf.fit_dexmv_grasp
fit_keypoints = _gf.fit_keypoints
kabsch = _gf.kabsch
load_mapped_grasp = _gf.load_mapped_grasp
open_fingers = _gf.open_fingers
settle_on_object = _gf.settle_on_object
