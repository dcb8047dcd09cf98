"""Primitive collision shapes of the built-in hands, in their link's frame: shape, distance, mirror image, URDF.

Each shape is a frozen dataclass in the coordinates of the link it belongs to (metres, radians, URDF ``rpy`` =
fixed-axis roll-pitch-yaw, R = Rz(y)·Ry(p)·Rx(r)). The table format (``to_table``/``from_table``) is a plain dict
of lists of floats, so the TOML tables hold numbers only.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np
import pinocchio as pin

from ...errors import ModelError

Vec3 = tuple[float, float, float]

# Flipping one local axis that every primitive is symmetric about turns the improper S·R into a rotation
# without changing the shape (boxes, cylinders and capsules are symmetric about their local yz plane).
_FLIP_X = np.diag([-1.0, 1.0, 1.0])


def _vec3(v, what: str) -> Vec3:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ModelError(f"{what} must be 3 finite numbers, got {v!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


def _positive(x, what: str) -> float:
    x = float(x)
    if not np.isfinite(x) or x <= 0:
        raise ModelError(f"{what} must be a positive length in metres, got {x!r}")
    return x


def rpy_to_matrix(rpy) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention (Pinocchio's, so built-ins parse identically)."""
    return np.array(pin.rpy.rpyToMatrix(*map(float, rpy)))


def matrix_to_rpy(R: np.ndarray) -> Vec3:
    return _vec3(pin.rpy.matrixToRpy(np.asarray(R, dtype=float)), "rpy")


def rotation_z_to(d: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is the unit vector d (URDF capsules and cylinders lie along local z)."""
    z = np.asarray(d, float) / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _local(points: np.ndarray, center: Vec3, rpy: Vec3) -> np.ndarray:
    R = rpy_to_matrix(rpy)
    return (np.asarray(points, float) - np.asarray(center)) @ R


@dataclass(frozen=True)
class Sphere:
    center: Vec3
    radius: float
    note: str = ""

    kind = "sphere"

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.asarray(points, float) - np.asarray(self.center), axis=-1) - self.radius

    @property
    def volume(self) -> float:
        return 4.0 / 3.0 * np.pi * self.radius**3

    def mirrored(self, S: np.ndarray) -> "Sphere":
        return Sphere(_vec3(S @ np.asarray(self.center), "center"), self.radius, self.note)

    def urdf_origin(self) -> tuple[Vec3, Vec3]:
        return self.center, (0.0, 0.0, 0.0)

    def urdf_geometry(self) -> tuple[str, dict[str, str]]:
        return "sphere", {"radius": repr(self.radius)}


@dataclass(frozen=True)
class Capsule:
    """The points within ``radius`` of the segment p0–p1."""

    p0: Vec3
    p1: Vec3
    radius: float
    note: str = ""

    kind = "capsule"

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.subtract(self.p1, self.p0)))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, float)
        a, b = np.asarray(self.p0), np.asarray(self.p1)
        d = b - a
        dd = float(d @ d)
        t = np.zeros(p.shape[:-1]) if dd == 0 else np.clip((p - a) @ d / dd, 0.0, 1.0)
        return np.linalg.norm(p - (a + t[..., None] * d), axis=-1) - self.radius

    @property
    def volume(self) -> float:
        return np.pi * self.radius**2 * self.length + 4.0 / 3.0 * np.pi * self.radius**3

    def mirrored(self, S: np.ndarray) -> "Capsule":
        return Capsule(_vec3(S @ np.asarray(self.p0), "p0"), _vec3(S @ np.asarray(self.p1), "p1"), self.radius, self.note)

    def urdf_origin(self) -> tuple[Vec3, Vec3]:
        a, b = np.asarray(self.p0), np.asarray(self.p1)
        R = np.eye(3) if self.length == 0 else rotation_z_to(b - a)
        return _vec3((a + b) / 2, "center"), matrix_to_rpy(R)

    def urdf_geometry(self) -> tuple[str, dict[str, str]]:
        return "capsule", {"radius": repr(self.radius), "length": repr(self.length)}


@dataclass(frozen=True)
class Box:
    center: Vec3
    size: Vec3  # full edge lengths along the local axes
    rpy: Vec3 = (0.0, 0.0, 0.0)
    note: str = ""

    kind = "box"

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        q = np.abs(_local(points, self.center, self.rpy)) - np.asarray(self.size) / 2
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        return outside + np.minimum(q.max(axis=-1), 0.0)

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    def mirrored(self, S: np.ndarray) -> "Box":
        R = S @ rpy_to_matrix(self.rpy) @ _FLIP_X
        return Box(_vec3(S @ np.asarray(self.center), "center"), self.size, matrix_to_rpy(R), self.note)

    def urdf_origin(self) -> tuple[Vec3, Vec3]:
        return self.center, self.rpy

    def urdf_geometry(self) -> tuple[str, dict[str, str]]:
        return "box", {"size": " ".join(map(repr, self.size))}


@dataclass(frozen=True)
class Cylinder:
    """A URDF cylinder: axis along local z, centred on ``center``; kept as the vendor gave it."""

    center: Vec3
    radius: float
    length: float
    rpy: Vec3 = (0.0, 0.0, 0.0)
    note: str = ""

    kind = "cylinder"

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        p = _local(points, self.center, self.rpy)
        d = np.stack([np.linalg.norm(p[..., :2], axis=-1) - self.radius, np.abs(p[..., 2]) - self.length / 2], -1)
        return np.minimum(d.max(axis=-1), 0.0) + np.linalg.norm(np.maximum(d, 0.0), axis=-1)

    @property
    def volume(self) -> float:
        return np.pi * self.radius**2 * self.length

    def mirrored(self, S: np.ndarray) -> "Cylinder":
        R = S @ rpy_to_matrix(self.rpy) @ _FLIP_X
        return Cylinder(_vec3(S @ np.asarray(self.center), "center"), self.radius, self.length, matrix_to_rpy(R), self.note)

    def urdf_origin(self) -> tuple[Vec3, Vec3]:
        return self.center, self.rpy

    def urdf_geometry(self) -> tuple[str, dict[str, str]]:
        return "cylinder", {"radius": repr(self.radius), "length": repr(self.length)}


Primitive = Union[Sphere, Capsule, Box, Cylinder]
PRIMITIVE_TYPES = ("capsule", "box", "sphere", "cylinder")


def to_table(p: Primitive) -> dict:
    """The primitive as a plain dict (one inline TOML table)."""
    if isinstance(p, Capsule):
        d = {"type": "capsule", "p0": list(p.p0), "p1": list(p.p1), "radius": p.radius}
    elif isinstance(p, Box):
        d = {"type": "box", "center": list(p.center), "size": list(p.size), "rpy": list(p.rpy)}
    elif isinstance(p, Sphere):
        d = {"type": "sphere", "center": list(p.center), "radius": p.radius}
    elif isinstance(p, Cylinder):
        d = {"type": "cylinder", "center": list(p.center), "rpy": list(p.rpy), "radius": p.radius, "length": p.length}
    else:
        raise TypeError(f"not a primitive: {p!r}")
    if p.note:
        d["note"] = p.note
    return d


def from_table(d: dict, where: str) -> Primitive:
    """Parse one primitive entry; one clear error names the entry and the valid types and fields."""
    kind = d.get("type")
    fields = {
        "capsule": ("p0", "p1", "radius"),
        "box": ("center", "size", "rpy"),
        "sphere": ("center", "radius"),
        "cylinder": ("center", "rpy", "radius", "length"),
    }
    if kind not in fields:
        raise ModelError(f"{where}: collision type {kind!r} is not one of {', '.join(PRIMITIVE_TYPES)}")
    missing = [f for f in fields[kind] if f not in d]
    extra = sorted(set(d) - set(fields[kind]) - {"type", "note"})
    if missing or extra:
        raise ModelError(
            f"{where}: {kind} needs fields {', '.join(fields[kind])} (and optional note); "
            f"missing {missing or 'none'}, unknown {extra or 'none'}"
        )
    note = str(d.get("note", ""))
    if kind == "capsule":
        return Capsule(_vec3(d["p0"], f"{where} p0"), _vec3(d["p1"], f"{where} p1"),
                       _positive(d["radius"], f"{where} radius"), note)
    if kind == "box":
        size = _vec3(d["size"], f"{where} size")
        if min(size) <= 0:
            raise ModelError(f"{where}: box size must be positive edge lengths in metres, got {size}")
        return Box(_vec3(d["center"], f"{where} center"), size, _vec3(d["rpy"], f"{where} rpy"), note)
    if kind == "sphere":
        return Sphere(_vec3(d["center"], f"{where} center"), _positive(d["radius"], f"{where} radius"), note)
    return Cylinder(_vec3(d["center"], f"{where} center"), _positive(d["radius"], f"{where} radius"),
                    _positive(d["length"], f"{where} length"), _vec3(d["rpy"], f"{where} rpy"), note)


def signed_distance(points: np.ndarray, primitives: list[Primitive]) -> np.ndarray:
    """Distance of each point (N,3) to the union of the primitives (negative inside); +inf with none."""
    points = np.asarray(points, float)
    if not primitives:
        return np.full(points.shape[:-1], np.inf)
    return np.min([p.signed_distance(points) for p in primitives], axis=0)
