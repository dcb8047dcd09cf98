"""The planner's calls, one per pipeline stage, with defaults that work (re-exported lazily by ``import retarget``).

    hand = load_hand("shadow")                       hands.robot.load_hand
    keypoints = load_keypoints(path)                 hands.human.load_keypoints
    obj = load_object(mesh)                          transfer.objects.load_object
    mapped = map_keypoints(hand, keypoints, obj, T_world_object)    retarget.mapping.Retargeter
    refined = refine(hand, mapped, obj, T_world_object)             retarget.refinement.refine_grasps
    report = validate(hand, q, T_world_wrist, obj, T_world_object)  retarget.validation.validate_grasp
    moved = transfer(base, target, base_hand)        transfer.transport.transfer_grasp

Each call takes what the function it wraps takes (keyword arguments pass through), so a planner can start here and
reach for the module when it needs more.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hands.human import HumanKeypoints
from hands.human import load_keypoints as _load_keypoints
from hands.robot import Hand
from hands.robot import load_hand as _load_hand
from transfer.objects import ToolObject, read_poses
from transfer.objects import load_object as _load_object
from transfer.transport import BaseHand, TransferOptions, TransferResult, transfer_grasp

from .mapping import ConvexParts, Retargeter, SequenceResult
from .refinement import RefinementResult, refine_grasps
from .validation import GraspReport, validate_grasp

__all__ = ["load_hand", "load_keypoints", "load_object", "read_poses", "map_keypoints", "refine", "validate",
           "transfer"]


def load_hand(name_or_path: str | Path, side: str | None = None, **options) -> Hand:
    """A robot hand: a built-in name (``retarget hands`` lists them), a description TOML, or a URDF / MJCF file
    (:func:`hands.robot.load_hand`; ``side`` "right" / "left")."""
    return _load_hand(name_or_path, side, **options)


def load_keypoints(path: str | Path, **options) -> HumanKeypoints:
    """Validated human keypoints (metres, canonical order, right-hand form) from .npy / .npz / .json
    (:func:`hands.human.load_keypoints`: ``key=`` the array of an .npz, ``order=``, ``side=``, ``units=``)."""
    return _load_keypoints(path, **options)


def load_object(path: str | Path, *, units: str = "m", name: str | None = None) -> ToolObject:
    """An object mesh with its units checked, signed distance and mass properties
    (:func:`transfer.objects.load_object`)."""
    return _load_object(path, units=units, name=name)


def _convex_parts(obj, decompose: str) -> ConvexParts:
    if isinstance(obj, ConvexParts):
        return obj
    tool = obj if isinstance(obj, ToolObject) else _load_object(obj)
    return ConvexParts.from_object(tool, decompose=decompose)


def map_keypoints(hand: Hand, keypoints, obj=None, T_world_object=None, *, rule: str = "C", wrist: str = "free",
                  decompose: str = "auto", **options) -> SequenceResult:
    """Map human keypoints onto ``hand``: (T,21,3) or HumanKeypoints, or one (21,3) frame (a sequence of one;
    ``.frame(0)`` is its :class:`~retarget.mapping.MappingResult`).

    With ``obj`` (a ToolObject, a mesh path or :class:`~retarget.mapping.ConvexParts`) at ``T_world_object``
    ((4,4) or (T,4,4), the keypoints' frame) the mapping keeps the hand out of the object: its convex
    decomposition (``decompose``, as ``retarget map --object``) enters the problem and captured keypoints inside
    it are corrected first. ``rule`` A/B/C or a custom rule, ``wrist`` "free" or "fixed"; other keyword arguments
    go to :class:`~retarget.mapping.Retargeter` (``contact=ContactOptions(self_collision=True)``,
    ``options=MappingOptions(...)``, ``scale=``).
    """
    parts = None if obj is None else _convex_parts(obj, decompose)
    if parts is not None and T_world_object is None:
        T_world_object = np.eye(4)
    rt = Retargeter(hand, rule, wrist=wrist, object_parts=parts, **options)
    if np.ndim(getattr(keypoints, "positions", keypoints)) == 2:
        keypoints = np.asarray(getattr(keypoints, "positions", keypoints))[None]
    return rt.map_sequence(keypoints, T_world_object)


def refine(hand: Hand, mapped, obj, T_world_object=None, **options) -> RefinementResult:
    """Close the mapped hand onto the object and execute the grasp in MuJoCo, per frame
    (:func:`retarget.refinement.refine_grasps`: ``keypoints=`` the capture for its contact intent, ``gravity_dir=``,
    ``frames=``, ``options=`` :class:`~retarget.refinement.RefineOptions`)."""
    return refine_grasps(hand, mapped, obj, T_world_object, **options)


def validate(hand: Hand, q, T_world_wrist, obj, T_world_object=None, **options) -> GraspReport:
    """Every check of one grasp: contacts, force closure, penetration, self-collision and, with ``mujoco=True``,
    the MuJoCo checks (:func:`retarget.validation.validate_grasp`: ``options=`` ValidationOptions, ``mujoco=``
    True or MujocoOptions, ``gravity_dir=``). ``obj`` a ToolObject or a mesh path."""
    if isinstance(obj, (str, Path)):
        obj = _load_object(obj)
    return validate_grasp(hand, q, T_world_wrist, obj, T_world_object, **options)


def transfer(base: ToolObject, target: ToolObject, base_hand: BaseHand, options: TransferOptions | None = None,
             **kwargs) -> TransferResult:
    """Carry a human grasp from the base tool onto a target tool of the same class (human side;
    :func:`transfer.transport.transfer_grasp`). ``base_hand``: :meth:`BaseHand.from_keypoints` of a captured frame
    or :meth:`BaseHand.from_grasp` of a synthesised one; map the result's keypoints with :func:`map_keypoints`."""
    return transfer_grasp(base, target, base_hand, options or TransferOptions(), **kwargs)


