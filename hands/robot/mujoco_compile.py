"""MuJoCo models of hands: a URDF (vendor or built-in) compiled by MuJoCo's own URDF importer.

:func:`compile_urdf` injects ``<mujoco><compiler balanceinertia="true" discardvisual="true" fusestatic="false"
.../></mujoco>`` into the URDF and hands it to ``mujoco.MjModel.from_xml_string`` with every collision mesh
passed as an in-memory asset:

- ``balanceinertia``: the SVH and Allegro URDFs have inertias that violate A + B ≥ C, which MuJoCo refuses;
- ``fusestatic="false"``: every URDF link stays a MuJoCo body, so each link has a body to compare and attach to;
- visual elements are dropped and OBJ collision meshes are passed without texture coordinates, which MuJoCo
  only warns about (Shadow's OBJs have ``vt`` lines their faces do not use) — the compile prints nothing;
- mesh references (``package://``, relative, absolute) are resolved like the Pinocchio loader resolves them,
  and a missing mesh is one ModelError listing all of them;
- MuJoCo turns URDF ``<mimic>`` tags into joint equality constraints itself.

The result, :class:`MujocoHand`, carries the MjModel and the name maps (hand joint order -> qpos/dof address,
link -> body id) that scene builders need.
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from ..errors import InputError, ModelError
from .mjcf import compile_mjcf
from .urdf import check_meshes, parse_urdf, read_urdf_source, resolve_mesh_path

MUJOCO_MESH_FORMATS = (".stl", ".obj", ".msh")


@dataclass(frozen=True, eq=False)
class MujocoHand:
    """A MuJoCo model of a hand with the maps from the toolkit's names to MuJoCo's indices."""

    model: object  # mujoco.MjModel
    joint_names: tuple[str, ...]  # the Hand's joint order
    qpos_adr: np.ndarray  # (n_joints,) read-only: qpos address of each joint
    dof_adr: np.ndarray  # (n_joints,) read-only: dof address of each joint
    body_ids: Mapping[str, int]  # link (body) name -> MuJoCo body id
    xml: str  # the XML MuJoCo compiled (mesh files named by their asset keys)
    assets: Mapping[str, bytes]  # mesh asset key -> bytes, as passed to MuJoCo
    source: str

    def qpos(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo qpos (nq,) holding the hand joint vector q (n_joints,) in joint_names order."""
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self.joint_names),):
            raise InputError(f"q must have shape ({len(self.joint_names)},) ({', '.join(self.joint_names)}), "
                             f"got {q.shape}")
        out = np.array(self.model.qpos0, dtype=float)
        out[self.qpos_adr] = q
        return out


def strip_obj_texture(text: str) -> str:
    """OBJ text without texture coordinates: drop ``vt`` lines, keep only vertex (and normal) face indices."""
    out = []
    for line in text.splitlines():
        if line.startswith("vt ") or line.startswith("vt\t"):
            continue
        if line.startswith("f ") or line.startswith("f\t"):
            toks = []
            for tok in line.split()[1:]:
                parts = tok.split("/")
                toks.append(parts[0] if len(parts) == 1 or len(parts) == 2 else f"{parts[0]}//{parts[2]}")
            line = "f " + " ".join(toks)
        out.append(line)
    return "\n".join(out) + "\n"


def _mesh_bytes(p: Path) -> tuple[bytes, str]:
    ext = p.suffix.lower()
    if ext == ".obj":
        return strip_obj_texture(p.read_text(errors="replace")).encode(), ".obj"
    if ext in MUJOCO_MESH_FORMATS:
        return p.read_bytes(), ext
    import trimesh  # deferred: trimesh (formats MuJoCo cannot read, DAE, GLB ...: converted to STL)

    mesh = trimesh.load(str(p), force="mesh", process=False)
    return mesh.export(file_type="stl"), ".stl"


def compile_urdf(
    path: str | Path | None = None,
    *,
    xml: str | None = None,
    package_dirs: Sequence[str | Path] = (),
    balanceinertia: bool = True,
    joint_names: Sequence[str] | None = None,
) -> MujocoHand:
    """Compile a URDF (file or string) into a :class:`MujocoHand` without printing MuJoCo warnings.

    ``joint_names`` orders the maps (default: the URDF's movable joints as MuJoCo orders them; pass
    ``hand.joint_names`` to index with a Hand's q).
    """
    import mujoco  # deferred: mujoco

    xml, base, path = read_urdf_source(path, xml)
    source = str(path or "<xml>")
    pkg = [Path(p) for p in package_dirs] + [base, base.parent]
    info = parse_urdf(xml, base, pkg)
    check_meshes(info, source, ("collision",))
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise ModelError(f"{source}: URDF is not valid XML: {exc}") from None
    for link in root.iter("link"):
        for vis in link.findall("visual"):
            link.remove(vis)
    assets: dict[str, bytes] = {}
    keys: dict[Path, str] = {}
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename", "")
        p = next(c for c in resolve_mesh_path(fn, base, pkg) if c.is_file())
        if p not in keys:
            data, ext = _mesh_bytes(p)
            keys[p] = f"mesh{len(keys):03d}_{re.sub(r'[^A-Za-z0-9_.-]', '_', p.stem)}{ext}"
            assets[keys[p]] = data
        mesh.set("filename", keys[p])
    ext = ET.Element("mujoco")
    ET.SubElement(ext, "compiler", angle="radian", balanceinertia=str(balanceinertia).lower(), discardvisual="true",
                  fusestatic="false", strippath="false")
    root.insert(0, ext)
    text = ET.tostring(root, encoding="unicode")
    try:
        m = mujoco.MjModel.from_xml_string(text, assets=assets)
    except ValueError as exc:
        hint = "" if balanceinertia else " (balanceinertia=True fixes 'inertia must satisfy A + B >= C')"
        raise ModelError(f"MuJoCo could not compile {source}: {exc}{hint}") from None
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    joint_names = tuple(names if joint_names is None else joint_names)
    missing = [j for j in joint_names if j not in names]
    if missing:
        raise ModelError(f"{source}: MuJoCo model lacks joints {missing}; it has {names}")
    ids = [names.index(j) for j in joint_names]
    qadr = np.array([m.jnt_qposadr[i] for i in ids], dtype=int)
    dadr = np.array([m.jnt_dofadr[i] for i in ids], dtype=int)
    qadr.setflags(write=False)
    dadr.setflags(write=False)
    bodies = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b): b for b in range(1, m.nbody)}
    bodies.setdefault(info.root_link, 0)  # a root link named "world" is MuJoCo's world body
    return MujocoHand(m, joint_names, qadr, dadr, MappingProxyType(bodies), text, MappingProxyType(assets), source)


def compile_hand(hand) -> MujocoHand:
    """MuJoCo model of a loaded :class:`~hands.robot.hand.Hand` (vendor URDF, built-in hand or MJCF)."""
    import mujoco  # deferred: mujoco

    if hand.source_format == "urdf" and hand.source not in ("", "<xml>"):
        return compile_urdf(hand.source, package_dirs=hand.package_dirs, joint_names=hand.joint_names)
    if hand.source_format in ("urdf", "builtin"):
        try:
            from . import builtin
        except ImportError:
            builtin = None
        if builtin is not None and hand.name in builtin.BUILTIN_NAMES:
            return compile_urdf(xml=builtin.urdf_xml(hand.name, hand.side), joint_names=hand.joint_names)
        raise ModelError(f"hand {hand.name!r} was loaded from a URDF string: use compile_urdf(xml=...)")
    if hand.source_format == "mjcf":
        m = compile_mjcf(hand.source)
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
        ids = [names.index(j) for j in hand.joint_names]
        qadr = np.array([m.jnt_qposadr[i] for i in ids], dtype=int)
        dadr = np.array([m.jnt_dofadr[i] for i in ids], dtype=int)
        qadr.setflags(write=False)
        dadr.setflags(write=False)
        bodies = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b): b for b in range(1, m.nbody)}
        return MujocoHand(m, tuple(hand.joint_names), qadr, dadr, MappingProxyType(bodies),
                          Path(hand.source).read_text(), MappingProxyType({}), hand.source)
    raise ModelError(f"hand {hand.name!r}: no model file to compile (source format {hand.source_format!r})")
