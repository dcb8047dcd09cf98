"""Grasp validation: contacts, force closure, penetration, self-collision, reports, batches (MuJoCo checks in
:mod:`.mujoco_checks`, which loads MuJoCo; libigl loads on first use, for open meshes' winding numbers)."""
from .contacts import ContactSet, contacts_from_mujoco, find_contacts
from .force_closure import ForceClosureBatch, ForceClosureResult, force_closure, force_closure_batch
from .penetration import PenetrationResult, penetration
from .report import GraspReport, MujocoOptions, ValidationOptions, validate_grasp
from .self_collision import SelfCollisionChecker, SelfCollisionResult, self_collision

__all__ = [
    "force_closure", "force_closure_batch", "ForceClosureResult", "ForceClosureBatch",
    "find_contacts", "contacts_from_mujoco", "ContactSet", "penetration", "PenetrationResult",
    "self_collision", "SelfCollisionChecker", "SelfCollisionResult", "validate_grasp", "GraspReport",
    "ValidationOptions", "MujocoOptions",
]
