"""Reading URDF files: mimic tags, mesh references, and the Pinocchio models (kinematics + Coal geometry).

Mimic joints are read here and kept out of Pinocchio (``mimic=True`` raises on the vendor SVH URDF): Pinocchio
sees every movable joint as independent and :class:`~hands.robot.coupling.Coupling` ties them together.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError, ModelError
from .coupling import MimicRelation

MOVABLE_TYPES = ("revolute", "prismatic")


@dataclass(frozen=True)
class UrdfInfo:
    """What the XML says beyond what Pinocchio keeps."""

    robot_name: str
    root_link: str
    mimic: tuple[MimicRelation, ...]
    meshes: tuple[tuple[str, str, Path], ...]  # (link, "collision"|"visual", resolved path)
    joint_types: dict[str, str]


def resolve_mesh_path(filename: str, urdf_dir: Path, package_dirs: Sequence[Path]) -> list[Path]:
    """Candidate paths of a mesh reference (``package://``, ``file://`` or relative to the URDF)."""
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, sub = rest.partition("/")
        cands = []
        for d in package_dirs:
            cands += [Path(d) / pkg / sub, Path(d) / sub]
        return cands + [urdf_dir / sub, urdf_dir / rest]
    if filename.startswith("file://"):
        return [Path(filename[len("file://"):])]
    p = Path(filename)
    return [p if p.is_absolute() else urdf_dir / p]


def read_urdf_source(path, xml) -> tuple[str, Path, "Path | None"]:
    """(xml text, folder relative paths resolve against, path) from exactly one of a file path or an XML string."""
    if (path is None) == (xml is None):
        raise InputError("give exactly one of path= or xml=")
    if path is None:
        return xml, Path.cwd(), None
    path = Path(path)
    if path.is_dir():
        raise ModelError(f"URDF {path} is a folder, not a file")
    if not path.is_file():
        raise ModelError(f"URDF file not found: {path}")
    try:  # parsed here too so that an XML error names the file (parse_urdf only sees the text)
        text = path.read_text(encoding="utf-8")
        ET.fromstring(text)
    except UnicodeDecodeError:
        raise ModelError(f"URDF {path} is not a text (XML) file; check the path") from None
    except ET.ParseError as exc:
        raise ModelError(f"URDF {path} is not valid XML: {exc}") from None
    return text, path.parent, path


def parse_urdf(xml: str, urdf_dir: Path, package_dirs: Sequence[Path] = ()) -> UrdfInfo:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise ModelError(f"URDF is not valid XML: {exc}") from None
    if root.tag != "robot":
        raise ModelError(f"URDF root element must be <robot>, got <{root.tag}>")
    links = [l.get("name") for l in root.findall("link")]
    children = {j.find("child").get("link") for j in root.findall("joint") if j.find("child") is not None}
    roots = [l for l in links if l not in children]
    if len(roots) != 1:
        raise ModelError(f"URDF must have exactly one root link, found {roots or 'none'}")
    mimic, types = [], {}
    for j in root.findall("joint"):
        name, jtype = j.get("name"), j.get("type")
        types[name] = jtype
        m = j.find("mimic")
        if m is not None and jtype in MOVABLE_TYPES:
            mimic.append(MimicRelation(name, m.get("joint"), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0))))
    meshes = []
    for link in root.findall("link"):
        for kind in ("collision", "visual"):
            for el in link.findall(f"{kind}/geometry/mesh"):
                fn = el.get("filename", "")
                cands = resolve_mesh_path(fn, urdf_dir, package_dirs)
                found = next((c for c in cands if c.is_file()), cands[0])
                meshes.append((link.get("name"), kind, found))
    return UrdfInfo(root.get("name", ""), roots[0], tuple(mimic), tuple(meshes), types)


def check_meshes(info: UrdfInfo, source: str, kinds: Sequence[str] = ("collision", "visual")) -> None:
    """One error naming every missing mesh file (and its link) instead of a crash deep in Pinocchio."""
    missing = [(link, kind, p) for link, kind, p in info.meshes if kind in kinds and not p.is_file()]
    if missing:
        lines = "\n".join(f"  {kind} mesh of link {link!r}: {p}" for link, kind, p in missing[:20])
        more = f"\n  ... and {len(missing) - 20} more" if len(missing) > 20 else ""
        raise ModelError(
            f"{source}: {len(missing)} mesh file(s) not found:\n{lines}{more}\n"
            "Pass package_dirs=[...] for package:// paths, keep the meshes at their relative paths, "
            "or use the built-in hand of the same name (no vendor files needed)."
        )
