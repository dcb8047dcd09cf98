"""What the grasp viewer draws: triangle meshes, points and line segments in one world frame, as plain arrays.

A :class:`Scene` holds the robot hand's collision geometry posed at q (``Hand.collision_poses``, meshes from
:mod:`retarget.validation.hand_geometry`), the object mesh at its pose, contact points, and the human keypoints
with their bones. :func:`grasp_scene` builds it from a mapped grasp; :mod:`.html` writes it as a page.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

HAND_RGB = (0.90, 0.50, 0.15)  # orange: the test finds the hand by this colour
OBJECT_RGB = (0.55, 0.65, 0.80)
CONTACT_RGB = (0.85, 0.10, 0.10)
HUMAN_RGB = (0.15, 0.65, 0.25)

# the human hand's bones (MediaPipe order): wrist to each finger base, then along each finger
BONES = tuple((0, b) for b in (1, 5, 9, 13, 17)) + tuple(
    (b + i, b + i + 1) for b in (1, 5, 9, 13, 17) for i in range(3)) + ((5, 9), (9, 13), (13, 17))


@dataclass(frozen=True)
class Layer:
    name: str
    kind: str  # "mesh" | "points" | "lines"
    rgb: tuple[float, float, float]
    vertices: np.ndarray  # (V,3) world, m
    faces: np.ndarray | None = None  # (F,3) for meshes; (S,2) segments for lines


@dataclass(frozen=True)
class Scene:
    title: str
    layers: tuple[Layer, ...] = field(default_factory=tuple)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        v = np.concatenate([l.vertices for l in self.layers if len(l.vertices)])
        return v.min(0), v.max(0)

    def to_json(self) -> dict:
        """Plain lists (coordinates rounded to 0.01 mm) for the page's script."""
        out = []
        for l in self.layers:
            d = {"name": l.name, "kind": l.kind, "rgb": [round(c, 3) for c in l.rgb],
                 "v": np.round(np.asarray(l.vertices, float), 5).ravel().tolist()}
            if l.faces is not None:
                d["f"] = np.asarray(l.faces, np.int64).ravel().tolist()
            out.append(d)
        return {"title": self.title, "layers": out}


def hand_layer(hand, q, T_world_wrist, name: str | None = None, rgb=HAND_RGB) -> Layer:
    """Every collision geometry of ``hand`` at full joints q as one mesh in the world frame."""
    from ..validation.hand_geometry import hand_geometry  # deferred: trimesh, pinocchio, scipy

    geo = hand_geometry(hand)
    poses = geo.poses(np.asarray(q, float), np.asarray(T_world_wrist, float))
    V, F, n = [], [], 0
    for s, T in zip(geo.shapes, poses):
        v = np.asarray(s.mesh.vertices, float) @ T[:3, :3].T + T[:3, 3]
        V.append(v)
        F.append(np.asarray(s.mesh.faces, np.int64) + n)
        n += len(v)
    return Layer(name or hand.name, "mesh", rgb, np.concatenate(V), np.concatenate(F))


def object_layer(obj, T_world_object=None, rgb=OBJECT_RGB, max_faces: int = 20000) -> Layer:
    """The object's mesh at its pose (simplified to about ``max_faces`` faces when larger, for the page's size)."""
    mesh = obj.mesh
    if len(mesh.faces) > max_faces:
        try:
            mesh = mesh.simplify_quadric_decimation(face_count=max_faces)
        except Exception:  # decimation needs an optional package; the full mesh is still right, only larger
            pass
    V = np.asarray(mesh.vertices, float)
    if T_world_object is not None:
        T = np.asarray(T_world_object, float)
        V = V @ T[:3, :3].T + T[:3, 3]
    return Layer(obj.name, "mesh", rgb, V, np.asarray(mesh.faces, np.int64))


def keypoint_layers(keypoints, rgb=HUMAN_RGB) -> tuple[Layer, Layer]:
    """The 21 human keypoints (points) and their bones (lines)."""
    k = np.asarray(keypoints, float).reshape(21, 3)
    return (Layer("human keypoints", "points", rgb, k),
            Layer("human bones", "lines", rgb, k, np.asarray(BONES, np.int64)))


def grasp_scene(hand, q, T_world_wrist, obj=None, T_world_object=None, keypoints=None, contacts=None,
                title: str = "") -> Scene:
    """The scene of one grasp. ``contacts``: (C,3) world points (e.g. ``ContactSet.points``); with an object
    and no contacts given, they are found (``retarget.validation.find_contacts``)."""
    layers = [hand_layer(hand, q, T_world_wrist)]
    if obj is not None:
        layers.append(object_layer(obj, T_world_object))
        if contacts is None:
            from ..validation import find_contacts  # deferred: trimesh, pinocchio, scipy

            contacts = find_contacts(hand, q, T_world_wrist, obj, T_world_object).points
    if contacts is not None and len(contacts):
        layers.append(Layer("contacts", "points", CONTACT_RGB, np.asarray(contacts, float).reshape(-1, 3)))
    if keypoints is not None:
        layers += keypoint_layers(keypoints)
    return Scene(title or f"{hand.name} grasp", tuple(layers))
