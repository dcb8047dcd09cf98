"""A left-hand URDF from a right-hand one (or back): every frame reflected in one plane of the root frame.

With S the reflection whose plane's normal is ``normal`` (root coordinates; for a hand whose root y axis is
radial, as the shipped descriptions' R = I hands, it is y), every placement T (joint, visual, collision and
inertial origins) becomes S·T·S, revolute/prismatic axes a become −S·a / S·a, and meshes are scaled by S in
their own frame (``scale`` multiplied; for a diagonal S the reflection is the same in every axis-aligned frame,
so this needs ``normal`` along a root axis). Then FK_left(q) = S·FK_right(q)·S with the same q and limits, the
relation :meth:`hands.robot.HandDescription.mirrored` assumes. Mesh paths are made absolute so the new file may
live anywhere (the vendor files are used in place).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import ModelError


def _reflection(normal) -> np.ndarray:
    n = np.asarray(normal, float)
    if n.shape != (3,) or np.count_nonzero(n) != 1:
        raise ModelError(f"mirror_urdf: the plane normal must be a root axis ([0,1,0] etc.), got {list(n)}")
    n = n / np.linalg.norm(n)
    return np.eye(3) - 2 * np.outer(n, n)


def _mirror_origin(el, S: np.ndarray) -> None:
    if el is None:
        return
    xyz = np.array([float(v) for v in el.get("xyz", "0 0 0").split()])
    rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
    R = S @ Rotation.from_euler("xyz", rpy).as_matrix() @ S
    el.set("xyz", " ".join(f"{v:.9g}" for v in S @ xyz))
    el.set("rpy", " ".join(f"{v:.9g}" for v in Rotation.from_matrix(R).as_euler("xyz")))


def mirror_urdf(path: str | Path, out: str | Path, *, normal=(0.0, 1.0, 0.0), rename=None,
                robot_name: str | None = None) -> Path:
    """Write the mirror image of the URDF ``path`` to ``out`` (see the module docstring); ``rename`` maps
    substrings of link/joint names (e.g. {"right": "left"}); returns ``out``."""
    path, out = Path(path), Path(out)
    S = _reflection(normal)
    try:
        tree = ET.parse(path)
    except (ET.ParseError, OSError) as exc:
        raise ModelError(f"mirror_urdf: cannot read {path}: {exc}") from None
    root = tree.getroot()
    if robot_name:
        root.set("name", robot_name)

    def rn(name):
        for a, b in (rename or {}).items():
            name = name.replace(a, b)
        return name

    for link in root.iter("link"):
        link.set("name", rn(link.get("name")))
        for kind in ("visual", "collision", "inertial"):
            for el in link.iter(kind):
                origin = el.find("origin")
                if origin is None:
                    origin = ET.SubElement(el, "origin")
                _mirror_origin(origin, S)
                for mesh in el.iter("mesh"):
                    sc = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
                    mesh.set("scale", " ".join(f"{v:.9g}" for v in sc * np.diag(S)))
                    f = mesh.get("filename")
                    if f and "://" not in f and not Path(f).is_absolute():
                        mesh.set("filename", str((path.parent / f).resolve()))
                inertia = el.find("inertia")
                if inertia is not None:  # I' = S I S: the products with one reflected axis change sign
                    for key in ("ixy", "ixz", "iyz"):
                        a, b = "xyz".index(key[1]), "xyz".index(key[2])
                        inertia.set(key, f"{float(inertia.get(key, 0)) * S[a, a] * S[b, b]:.9g}")
    for joint in root.iter("joint"):
        joint.set("name", rn(joint.get("name")))
        for tag in ("parent", "child"):
            el = joint.find(tag)
            el.set("link", rn(el.get("link")))
        m = joint.find("mimic")
        if m is not None:
            m.set("joint", rn(m.get("joint")))
        _mirror_origin(joint.find("origin"), S)
        ax = joint.find("axis")
        if ax is not None and joint.get("type") in ("revolute", "continuous", "prismatic"):
            a = np.array([float(v) for v in ax.get("xyz", "1 0 0").split()])
            # a rotation about a, mirrored, is a rotation about -S a (S is improper); a translation stays S a
            a = S @ a if joint.get("type") == "prismatic" else -(S @ a)
            ax.set("xyz", " ".join(f"{v:.9g}" for v in a))
    out.parent.mkdir(parents=True, exist_ok=True)
    tree.write(out, encoding="utf-8", xml_declaration=True)
    return out
