"""Intent-labelled base grasps per tool: the grasp library file (JSON, versioned).

Format (version 1), one JSON object::

    {"format": "retarget.grasp_library", "version": 1,
     "grasps": [{"tool": "065-a_cups",              # the tool's name (ToolObject.name: the YCB id)
                 "intent": "use",                   # "use", "hand_over" or a user-defined identifier
                 "grasp_type": "power",             # free text ("power", "precision", "captured", ...)
                 "keypoints": [[x, y, z], ...],     # 21 keypoints, MediaPipe order, metres, tool frame
                 "T_object_wrist": [[...4x4...]],   # optional: the hand model's pose (with angles/shape below)
                 "angles": [...21...], "bone_lengths": [...20...], "palm_angles": [...7...],
                 "source": "synthesize_grasp seed 0"}]}

A grasp with the model fields transfers without refitting; one with keypoints only is fitted first
(:meth:`transfer.transport.BaseHand.from_keypoints`). :func:`select` picks by tool and intent; errors name the
tools and intents the library holds.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hands.fileio import read_json, write_json

from .errors import TransferError
from .grasp_synthesis import check_intent
from .transport import BaseHand

FORMAT = "retarget.grasp_library"
VERSION = 1


@dataclass(frozen=True)
class LibraryGrasp:
    tool: str
    intent: str
    grasp_type: str
    keypoints: np.ndarray
    T_object_wrist: np.ndarray | None = None
    angles: np.ndarray | None = None
    bone_lengths: np.ndarray | None = None
    palm_angles: np.ndarray | None = None
    source: str = ""

    @property
    def has_model(self) -> bool:
        return all(v is not None for v in (self.T_object_wrist, self.angles, self.bone_lengths, self.palm_angles))

    def base_hand(self):
        if self.has_model:
            return BaseHand(self.T_object_wrist, self.angles, self.bone_lengths, self.palm_angles, self.keypoints)
        return BaseHand.from_keypoints(self.keypoints)

    def to_json(self) -> dict:
        d = {"tool": self.tool, "intent": self.intent, "grasp_type": self.grasp_type,
             "keypoints": np.asarray(self.keypoints).tolist(), "source": self.source}
        for k in ("T_object_wrist", "angles", "bone_lengths", "palm_angles"):
            if getattr(self, k) is not None:
                d[k] = np.asarray(getattr(self, k)).tolist()
        return d


def from_human_grasp(grasp, source: str = "") -> LibraryGrasp:
    """A library entry from a :class:`transfer.grasp_synthesis.HumanGrasp`."""
    return LibraryGrasp(grasp.object_name, grasp.intent, grasp.grasp_type, np.asarray(grasp.keypoints),
                        np.asarray(grasp.T_object_wrist), np.asarray(grasp.angles), np.asarray(grasp.bone_lengths),
                        np.asarray(grasp.palm_angles), source or f"synthesize_grasp seed {grasp.seed}")


def _array(entry: dict, key: str, shape: tuple, where: str, required: bool = False):
    if key not in entry:
        if required:
            raise TransferError(f"{where}: missing {key!r}")
        return None
    a = np.asarray(entry[key], dtype=float)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise TransferError(f"{where}: {key!r} must be {shape} finite numbers, got shape {a.shape}")
    return a


def load_library(path) -> list[LibraryGrasp]:
    """Read and check a grasp library file (module docstring)."""
    path = Path(path)
    doc = read_json(path, TransferError, "grasp library")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise TransferError(f"{path}: not a grasp library (expected \"format\": \"{FORMAT}\")")
    if doc.get("version") != VERSION:
        raise TransferError(f"{path}: grasp library version {doc.get('version')!r} is not supported; "
                            f"supported versions: {VERSION}")
    out = []
    for i, e in enumerate(doc.get("grasps", [])):
        where = f"{path}: grasps[{i}]"
        if not isinstance(e, dict) or not isinstance(e.get("tool"), str):
            raise TransferError(f"{where}: each grasp needs a \"tool\" name")
        out.append(LibraryGrasp(
            tool=e["tool"], intent=check_intent(e.get("intent", "use")), grasp_type=str(e.get("grasp_type", "")),
            keypoints=_array(e, "keypoints", (21, 3), where, required=True),
            T_object_wrist=_array(e, "T_object_wrist", (4, 4), where), angles=_array(e, "angles", (21,), where),
            bone_lengths=_array(e, "bone_lengths", (20,), where), palm_angles=_array(e, "palm_angles", (7,), where),
            source=str(e.get("source", ""))))
    return out


def save_library(path, grasps) -> Path:
    """Write grasps (LibraryGrasp or HumanGrasp) as a library file (atomically: temp file, then rename)."""
    path = Path(path)
    entries = [g if isinstance(g, LibraryGrasp) else from_human_grasp(g) for g in grasps]
    return write_json(path, {"format": FORMAT, "version": VERSION, "grasps": [g.to_json() for g in entries]},
                      indent=1)


def select(grasps, tool: str, intent: str = "use") -> LibraryGrasp:
    """The first grasp for ``tool`` with ``intent``; errors list what the library holds."""
    for g in grasps:
        if g.tool == tool and g.intent == intent:
            return g
    tools = sorted({g.tool for g in grasps})
    if tool not in tools:
        raise TransferError(f"no base grasp for tool {tool!r}; the library holds: {', '.join(tools) or 'nothing'}")
    intents = sorted({g.intent for g in grasps if g.tool == tool})
    raise TransferError(f"no {intent!r} grasp for {tool}; its intents: {', '.join(intents)}")
