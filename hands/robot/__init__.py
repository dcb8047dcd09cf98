"""Robot hands: loading (URDF/MJCF), couplings, descriptions, the registry, MuJoCo compilation, built-in hands.

Start with :func:`load_hand` (a built-in name, a description TOML, or a URDF/MJCF file -> a :class:`Hand` with
its :class:`HandDescription`); :func:`load_urdf` / :func:`load_mjcf` read model files directly.
"""
from .coupling import Coupling, MimicRelation
from .description import Actuator, CorrespondenceRule, HandDescription, KeypointFrame
from .description_io import description_names, load_description
from .hand import Hand, load_urdf
from .mjcf import load_mjcf
from .mujoco_compile import MujocoHand, compile_hand, compile_urdf
from .registry import load_hand, registered_names
from .wrist_estimate import estimate_wrist_pose

__all__ = [
    "Hand", "load_urdf", "load_mjcf", "load_hand", "registered_names", "Coupling", "MimicRelation",
    "HandDescription", "KeypointFrame", "Actuator", "CorrespondenceRule", "load_description", "description_names",
    "estimate_wrist_pose", "MujocoHand", "compile_hand", "compile_urdf",
]
