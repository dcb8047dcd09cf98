"""Vendor URDF -> compact parameter table (the tool that produced ``tables/*.toml``).

    python -m hands.robot.builtin.extract URDF --name NAME --lateral-axis 0 1 0 --out tables/NAME.toml

Kinematics (joint origins, axes, limits, mimic tags, damping) and inertias are copied exactly (full float
precision); links and joints keep the vendor's names and order, fixed tip frames included. Collision geometry:
vendor primitives (box, cylinder, sphere, capsule) are carried over as they are; each collision mesh becomes one
fitted primitive (:func:`~hands.robot.builtin.fit.fit_primitive`) in the link frame; a link with no collision
element but visual meshes gets primitives fitted to those. The table holds numbers, never meshes.
"""
from __future__ import annotations

import argparse
import hashlib
import shlex
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from tqdm import tqdm

from ...errors import ModelError
from ..urdf import resolve_mesh_path
from .fit import FitResult, fit_primitive
from .primitives import Box, Capsule, Cylinder, Primitive, Sphere, _vec3, rpy_to_matrix
from .table import HandTable, Inertial, JointSpec, Limit, LinkSpec, Mimic, check_table, write_table

# Vendor parts are hand-sized: a scaled mesh wider than this is in the wrong unit (millimetres without scale).
MAX_MESH_EXTENT_M = 0.5


@dataclass(frozen=True)
class FitReport:
    link: str
    source: str  # "collision" or "visual"
    mesh: str
    fit: FitResult


def _floats(text: str | None, n: int, default: tuple[float, ...], what: str) -> tuple[float, ...]:
    if text is None:
        return default
    try:
        v = tuple(float(x) for x in text.split())
    except ValueError:
        raise ModelError(f"{what}: {text!r} is not {n} numbers") from None
    if len(v) != n:
        raise ModelError(f"{what}: {text!r} is not {n} numbers")
    return v


def _origin(el: ET.Element | None, what: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    o = el.find("origin") if el is not None else None
    if o is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return (_floats(o.get("xyz"), 3, (0.0, 0.0, 0.0), f"{what} origin xyz"),
            _floats(o.get("rpy"), 3, (0.0, 0.0, 0.0), f"{what} origin rpy"))


def mesh_vertices(path: Path, scale, xyz, rpy) -> np.ndarray:
    """Vertices (N,3) of a mesh file in the link frame: p_link = R(rpy) · (scale ⊙ v) + xyz."""
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ModelError(f"cannot read mesh {path}: {exc}") from None
    v = np.asarray(mesh.vertices, float) * np.asarray(scale)
    ext = float(np.ptp(v, axis=0).max()) if len(v) else 0.0
    if ext > MAX_MESH_EXTENT_M:
        raise ModelError(
            f"mesh {path} spans {ext:.3g} m after scale {scale}: hand parts are < {MAX_MESH_EXTENT_M} m "
            "(is it in millimetres without scale=\"0.001 0.001 0.001\"?)"
        )
    return v @ rpy_to_matrix(rpy).T + np.asarray(xyz)


def _vendor_primitive(g: ET.Element, xyz, rpy, what: str) -> Primitive:
    if g.tag == "box":
        return Box(_vec3(xyz, what), _vec3(_floats(g.get("size"), 3, None, f"{what} size"), what), _vec3(rpy, what),
                   "vendor")
    if g.tag == "sphere":
        return Sphere(_vec3(xyz, what), float(g.get("radius")), "vendor")
    if g.tag == "cylinder":
        return Cylinder(_vec3(xyz, what), float(g.get("radius")), float(g.get("length")), _vec3(rpy, what), "vendor")
    if g.tag == "capsule":
        half = 0.5 * float(g.get("length")) * rpy_to_matrix(rpy)[:, 2]
        c = np.asarray(xyz)
        return Capsule(_vec3(c - half, what), _vec3(c + half, what), float(g.get("radius")), "vendor")
    raise ModelError(f"{what}: unsupported geometry <{g.tag}>; supported: box, sphere, cylinder, capsule, mesh")


def _link_geometry(link: ET.Element, urdf_dir: Path, package_dirs, reports: list) -> tuple[Primitive, ...]:
    name = link.get("name")
    source = "collision" if link.findall("collision") else "visual"
    prims = []
    for k, el in enumerate(link.findall(source)):
        what = f"link {name!r} {source} #{k}"
        g = el.find("geometry")
        if g is None or len(g) == 0:
            raise ModelError(f"{what} has no geometry")
        g = g[0]
        xyz, rpy = _origin(el, what)
        if g.tag != "mesh":
            prims.append(_vendor_primitive(g, xyz, rpy, what))
            continue
        fn = g.get("filename", "")
        cands = resolve_mesh_path(fn, urdf_dir, package_dirs)
        path = next((c for c in cands if c.is_file()), None)
        if path is None:
            raise ModelError(f"{what}: mesh {fn!r} not found (tried {', '.join(map(str, cands))})")
        scale = _floats(g.get("scale"), 3, (1.0, 1.0, 1.0), f"{what} mesh scale")
        pts = mesh_vertices(path, scale, xyz, rpy)
        res = fit_primitive(pts, note=f"fit to {source} mesh {Path(fn).name}")
        reports.append(FitReport(name, source, Path(fn).name, res))
        prims.append(res.primitive)
    return tuple(prims)


def _inertial(link: ET.Element) -> Inertial | None:
    el = link.find("inertial")
    if el is None:
        return None
    xyz, rpy = _origin(el, f"link {link.get('name')!r} inertial")
    m, i = el.find("mass"), el.find("inertia")
    if m is None or i is None:
        return None
    return Inertial(float(m.get("value")), xyz, rpy,
                    tuple(float(i.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")))


def _joint(j: ET.Element) -> JointSpec:
    name, jtype = j.get("name"), j.get("type")
    what = f"joint {name!r}"
    if jtype not in ("revolute", "prismatic", "fixed"):
        raise ModelError(f"{what} has type {jtype!r}; built-in tables support revolute, prismatic, fixed")
    xyz, rpy = _origin(j, what)
    axis = limit = mimic = damping = None
    if jtype != "fixed":
        a = j.find("axis")
        axis = _floats(a.get("xyz") if a is not None else None, 3, (1.0, 0.0, 0.0), f"{what} axis")  # URDF default
        lim = j.find("limit")
        if lim is None:
            raise ModelError(f"{what} is {jtype} but has no <limit>")
        limit = Limit(float(lim.get("lower", 0.0)), float(lim.get("upper", 0.0)), float(lim.get("effort", 0.0)),
                      float(lim.get("velocity", 0.0)))
        m = j.find("mimic")
        if m is not None:
            mimic = Mimic(m.get("joint"), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0)))
        d = j.find("dynamics")
        if d is not None and d.get("damping") is not None:
            damping = float(d.get("damping"))
    return JointSpec(name, jtype, j.find("parent").get("link"), j.find("child").get("link"), _vec3(xyz, what),
                     _vec3(rpy, what), axis, limit, mimic, damping)


def extract_table(
    urdf: str | Path,
    name: str,
    lateral_axis,
    *,
    left_rename: tuple[tuple[str, str], ...] | None = None,
    package_dirs=(),
    header: str = "",
    progress: bool = True,
) -> tuple[HandTable, list[FitReport]]:
    """Read a vendor URDF into a table; also return one report per fitted mesh."""
    urdf = Path(urdf)
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ModelError(f"cannot read URDF {urdf}: {exc}") from None
    pkg = [Path(p) for p in package_dirs] + [urdf.parent, urdf.parent.parent]
    reports: list[FitReport] = []
    links = []
    for link in tqdm(root.findall("link"), desc=f"fitting {name}", disable=not progress, leave=False):
        links.append(LinkSpec(link.get("name"), _link_geometry(link, urdf.parent, pkg, reports), _inertial(link)))
    joints = tuple(_joint(j) for j in root.findall("joint"))
    children = {j.child for j in joints}
    roots = [l.name for l in links if l.name not in children]
    if len(roots) != 1:
        raise ModelError(f"{urdf}: expected one root link, found {roots}")
    names = [l.name for l in links] + [j.name for j in joints]
    if left_rename is None:  # vendor names that say "right" say "left" on the mirrored hand
        left_rename = (("right", "left"),) if any("right" in n for n in names) else ()
    t = HandTable(
        name=name, robot_name=root.get("name", name), side="right", root_link=roots[0],
        lateral_axis=_vec3(lateral_axis, "lateral_axis"), links=tuple(links), joints=joints,
        left_rename=tuple(left_rename), source=urdf.name, header=header,
    )
    return check_table(t, str(urdf)), reports


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hands.robot.builtin.extract", description=__doc__.split("\n\n")[0])
    p.add_argument("urdf", type=Path, help="vendor URDF of the right hand")
    p.add_argument("--name", required=True, help="built-in name, e.g. schunk_svh")
    p.add_argument("--out", type=Path, required=True, help="table to write (TOML)")
    p.add_argument("--lateral-axis", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"),
                   help="thumb-side axis in the root frame; the left hand mirrors across the plane normal to it")
    p.add_argument("--left-rename", action="append", default=None, metavar="OLD=NEW",
                   help="substring renaming for the left hand's names (default: right=left if any name has 'right')")
    p.add_argument("--package-dir", action="append", default=[], help="where package:// mesh paths resolve")
    p.add_argument("--note", action="append", default=[], help="extra header comment line (licence, origin)")
    args = p.parse_args(argv)
    rename = None
    if args.left_rename is not None:
        bad = [r for r in args.left_rename if "=" not in r]
        if bad:
            p.error(f"--left-rename takes OLD=NEW, got {bad}")
        rename = tuple(tuple(r.split("=", 1)) for r in args.left_rename)
    cmd = "python -m hands.robot.builtin.extract " + shlex.join(sys.argv[1:] if argv is None else argv)
    header = "\n".join([
        f"# Built-in hand table {args.name!r} (right hand): numbers only, no vendor meshes or URDF text.",
        "# Kinematics, limits, mimic couplings and inertias are copied exactly from the vendor URDF; collision",
        "# primitives marked 'vendor' are the vendor's own, the others are fitted to the vendor meshes (see note).",
        f"# Source: {args.urdf.name} (sha256 {_sha256(args.urdf)[:16]}...).",
        *(f"# {n}" for n in args.note),
        f"# Produced by: {cmd}",
        "# Do not edit by hand: re-run the command above.",
    ])
    table, reports = extract_table(args.urdf, args.name, args.lateral_axis, left_rename=rename,
                                   package_dirs=args.package_dir, header=header)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_table(table, args.out)
    print(f"{args.name}: {len(table.links)} links, {len(table.joints)} joints "
          f"({len(table.movable_joint_names)} movable), {table.n_primitives} primitives "
          f"({len(reports)} fitted to meshes) -> {args.out}")
    for r in reports:
        f = r.fit
        print(f"  {r.link:24s} {r.source:9s} {r.mesh:28s} -> {f.primitive.kind:7s} {f.n_points:6d} vertices, "
              f"{100 * f.covered_inside:5.1f}% inside, volume {f.volume_ratio:4.2f}x hull "
              f"(capsule {f.capsule_volume / f.hull_volume:4.2f}x, box {f.box_volume / f.hull_volume:4.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
