"""The compact parameter table of a built-in hand: reading, writing (TOML) and mirroring to the left hand.

A table holds numbers only: per link its collision primitives and (optionally) its inertia, per joint its type,
parent, child, origin (xyz, rpy), axis, limits and mimic relation, in the vendor's order and with the vendor's
names. Every float is written with ``repr`` so a table read back gives bit-identical values.

Left hands (:func:`mirror_table`): with S = I − 2 n nᵀ the reflection across the plane through the root origin
normal to the table's ``lateral_axis`` n, every joint origin becomes S·T·S, revolute axes −S·a and prismatic axes
S·a, so the same q gives the mirror image: FK_left(q) = S · FK_right(q) · S. Names follow ``left_rename``.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from hands.fileio import write_text

from ...errors import ModelError, UnknownNameError
from .primitives import _FLIP_X, Primitive, Vec3, _vec3, from_table, matrix_to_rpy, rpy_to_matrix, to_table

JOINT_TYPES = ("revolute", "prismatic", "fixed")
TABLE_VERSION = 1


@dataclass(frozen=True)
class Inertial:
    """A link's mass (kg), centre of mass ``xyz`` and inertia frame ``rpy`` in the link frame, and its inertia
    tensor (kg·m²) as URDF's <inertial>."""

    mass: float
    xyz: Vec3
    rpy: Vec3
    inertia: tuple[float, float, float, float, float, float]  # ixx ixy ixz iyy iyz izz in the rpy frame


@dataclass(frozen=True)
class LinkSpec:
    """A link: its collision primitives (link frame) and, when the vendor gives them, its mass properties."""

    name: str
    collision: tuple[Primitive, ...] = ()
    inertial: Inertial | None = None


@dataclass(frozen=True)
class Limit:
    """A joint's URDF <limit>: position range (rad, or m for a prismatic joint), effort (N·m or N), velocity."""

    lower: float
    upper: float
    effort: float
    velocity: float


@dataclass(frozen=True)
class Mimic:
    """q = multiplier · q[joint] + offset (URDF <mimic>): a joint that follows another."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class JointSpec:
    """A URDF joint: its type (JOINT_TYPES), parent and child links, origin (m, rad) in the parent link, axis,
    limits, mimic relation and damping, each None where the vendor gives none."""

    name: str
    type: str
    parent: str
    child: str
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    axis: Vec3 | None = None
    limit: Limit | None = None
    mimic: Mimic | None = None
    damping: float | None = None


@dataclass(frozen=True)
class HandTable:
    """One hand (right unless mirrored), in the vendor's link and joint order: ``lateral_axis`` the normal of the
    mirror plane (:func:`mirror_table`), ``left_rename`` the name changes of the mirrored hand, ``source`` where the
    numbers come from, ``header`` the file's comment lines (written back first, not compared)."""

    name: str
    robot_name: str
    side: str
    root_link: str
    lateral_axis: Vec3
    links: tuple[LinkSpec, ...]
    joints: tuple[JointSpec, ...]
    left_rename: tuple[tuple[str, str], ...] = ()
    source: str = ""
    header: str = field(default="", compare=False)

    @property
    def link_names(self) -> tuple[str, ...]:
        return tuple(l.name for l in self.links)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def movable_joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints if j.type != "fixed")

    @property
    def n_primitives(self) -> int:
        return sum(len(l.collision) for l in self.links)

    def reflection(self) -> np.ndarray:
        """S = I − 2 n nᵀ, the reflection across the plane normal to the lateral (thumb-side) axis n."""
        return reflection_matrix(self.lateral_axis)


def reflection_matrix(n) -> np.ndarray:
    """S = I − 2 n̂ n̂ᵀ: the mirror across the plane through the origin with normal n."""
    n = np.asarray(n, float)
    n = n / np.linalg.norm(n)
    return np.eye(3) - 2.0 * np.outer(n, n)


# ---------------------------------------------------------------------------------------------- validation
def check_table(t: HandTable, where: str) -> HandTable:
    """One clear error for a table that would not give a tree-shaped hand with its coupling."""
    links = t.link_names
    if len(set(links)) != len(links):
        dup = sorted({l for l in links if links.count(l) > 1})
        raise ModelError(f"{where}: duplicate link names {dup}")
    names = t.joint_names
    if len(set(names)) != len(names):
        dup = sorted({j for j in names if names.count(j) > 1})
        raise ModelError(f"{where}: duplicate joint names {dup}")
    if t.root_link not in links:
        raise UnknownNameError("link", t.root_link, links, f"{where} (root_link)")
    children = set()
    for j in t.joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise UnknownNameError("link", end, links, f"{where} (joint {j.name!r})")
        if j.child in children:
            raise ModelError(f"{where}: link {j.child!r} is the child of two joints")
        children.add(j.child)
        if j.type not in JOINT_TYPES:
            raise ModelError(f"{where}: joint {j.name!r} has type {j.type!r}; supported: {', '.join(JOINT_TYPES)}")
        if j.type != "fixed":
            if j.axis is None or np.linalg.norm(j.axis) == 0 or j.limit is None:
                raise ModelError(f"{where}: movable joint {j.name!r} needs a non-zero axis and a limit")
            if not j.limit.lower <= j.limit.upper:
                raise ModelError(f"{where}: joint {j.name!r} has lower limit {j.limit.lower} > upper {j.limit.upper}")
        if j.mimic is not None and j.mimic.joint not in t.movable_joint_names:
            raise UnknownNameError("joint", j.mimic.joint, t.movable_joint_names, f"{where} (mimic of {j.name!r})")
    roots = [l for l in links if l not in children]
    if roots != [t.root_link]:
        raise ModelError(f"{where}: the links must form one tree rooted at {t.root_link!r}; roots found: {roots}")
    if t.side not in ("right", "left"):
        raise ModelError(f"{where}: side must be 'right' or 'left', got {t.side!r}")
    if np.linalg.norm(t.lateral_axis) == 0:
        raise ModelError(f"{where}: lateral_axis must be a non-zero vector")
    return t


# ---------------------------------------------------------------------------------------------- reading
def _get(d: dict, key: str, where: str):
    if key not in d:
        raise ModelError(f"{where}: missing field {key!r} (has: {', '.join(d) or 'nothing'})")
    return d[key]


def table_from_dict(d: dict, where: str) -> HandTable:
    hand = _get(d, "hand", where)
    version = hand.get("table_version", TABLE_VERSION)
    if version != TABLE_VERSION:
        raise ModelError(f"{where}: table_version {version} is not supported (this code reads {TABLE_VERSION})")
    links = []
    for i, l in enumerate(d.get("link", [])):
        lw = f"{where} link #{i} ({l.get('name', '?')})"
        prims = tuple(from_table(p, f"{lw} collision #{k}") for k, p in enumerate(l.get("collision", [])))
        inertial = None
        if "inertial" in l:
            m = l["inertial"]
            inertia = tuple(float(x) for x in _get(m, "inertia", lw))
            if len(inertia) != 6:
                raise ModelError(f"{lw}: inertia must be [ixx, ixy, ixz, iyy, iyz, izz]")
            inertial = Inertial(float(_get(m, "mass", lw)), _vec3(_get(m, "xyz", lw), f"{lw} inertial xyz"),
                                _vec3(_get(m, "rpy", lw), f"{lw} inertial rpy"), inertia)
        links.append(LinkSpec(str(_get(l, "name", lw)), prims, inertial))
    joints = []
    for i, j in enumerate(d.get("joint", [])):
        jw = f"{where} joint #{i} ({j.get('name', '?')})"
        limit = mimic = None
        if "limit" in j:
            lim = j["limit"]
            limit = Limit(*(float(_get(lim, k, jw)) for k in ("lower", "upper", "effort", "velocity")))
        if "mimic" in j:
            m = j["mimic"]
            mimic = Mimic(str(_get(m, "joint", jw)), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0)))
        joints.append(JointSpec(
            str(_get(j, "name", jw)), str(_get(j, "type", jw)), str(_get(j, "parent", jw)), str(_get(j, "child", jw)),
            _vec3(j.get("xyz", (0, 0, 0)), f"{jw} xyz"), _vec3(j.get("rpy", (0, 0, 0)), f"{jw} rpy"),
            _vec3(j["axis"], f"{jw} axis") if "axis" in j else None, limit, mimic,
            float(j["damping"]) if "damping" in j else None,
        ))
    t = HandTable(
        name=str(_get(hand, "name", where)), robot_name=str(hand.get("robot_name", hand.get("name"))),
        side=str(hand.get("side", "right")), root_link=str(_get(hand, "root_link", where)),
        lateral_axis=_vec3(_get(hand, "lateral_axis", where), f"{where} lateral_axis"),
        links=tuple(links), joints=tuple(joints),
        left_rename=tuple((str(a), str(b)) for a, b in hand.get("left_rename", [])),
        source=str(hand.get("source", "")),
    )
    return check_table(t, where)


def read_table(path: str | Path) -> HandTable:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ModelError(f"cannot read hand table {path}: {exc}") from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"hand table {path} is not valid TOML: {exc}") from None
    header = "\n".join(line for line in text.splitlines() if line.startswith("#"))
    return replace(table_from_dict(d, str(path)), header=header)


# ---------------------------------------------------------------------------------------------- writing
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not np.isfinite(v):
            raise ModelError(f"tables hold finite numbers only, got {v}")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_table(t: HandTable) -> str:
    """The table as TOML text (header comment lines first); ``tomllib`` reads it back exactly."""
    out = [t.header.rstrip()] if t.header else []
    out += ["", "[hand]", f"table_version = {TABLE_VERSION}"]
    for k in ("name", "robot_name", "side", "root_link"):
        out.append(f"{k} = {_toml_value(getattr(t, k))}")
    out.append(f"lateral_axis = {_toml_value(list(t.lateral_axis))}")
    out.append(f"left_rename = {_toml_value([list(p) for p in t.left_rename])}")
    if t.source:
        out.append(f"source = {_toml_value(t.source)}")
    for l in t.links:
        out += ["", "[[link]]", f"name = {_toml_value(l.name)}"]
        if l.inertial is not None:
            m = l.inertial
            out.append("inertial = " + _toml_value(
                {"mass": m.mass, "xyz": list(m.xyz), "rpy": list(m.rpy), "inertia": list(m.inertia)}))
        if l.collision:
            out.append("collision = [")
            out += [f"  {_toml_value(to_table(p))}," for p in l.collision]
            out.append("]")
    for j in t.joints:
        out += ["", "[[joint]]"]
        out += [f"{k} = {_toml_value(getattr(j, k))}" for k in ("name", "type", "parent", "child")]
        out += [f"xyz = {_toml_value(list(j.xyz))}", f"rpy = {_toml_value(list(j.rpy))}"]
        if j.axis is not None:
            out.append(f"axis = {_toml_value(list(j.axis))}")
        if j.limit is not None:
            out.append("limit = " + _toml_value(j.limit.__dict__))
        if j.mimic is not None:
            out.append("mimic = " + _toml_value(j.mimic.__dict__))
        if j.damping is not None:
            out.append(f"damping = {_toml_value(j.damping)}")
    return "\n".join(out) + "\n"


def write_table(t: HandTable, path: str | Path) -> None:
    text = dump_table(t)
    back = table_from_dict(tomllib.loads(text), str(path))
    if back != replace(t, header=""):  # the format must round-trip exactly before it is committed
        raise ModelError(f"table for {t.name} does not read back identically; not writing {path}")
    write_text(path, text)


# ---------------------------------------------------------------------------------------------- mirroring
def left_name(name: str, rename: tuple[tuple[str, str], ...]) -> str:
    for old, new in rename:
        name = name.replace(old, new)
    return name


def mirror_name_map(t: HandTable) -> dict[str, str]:
    """Right-hand link and joint name -> the left hand's name (identity unless the table renames)."""
    return {n: left_name(n, t.left_rename) for n in t.link_names + t.joint_names}


def _mirror_pose(xyz: Vec3, rpy: Vec3, S: np.ndarray) -> tuple[Vec3, Vec3]:
    """T' = S T S: p' = S p, R' = S R S (a proper rotation again, since det S² = 1)."""
    R = rpy_to_matrix(rpy)
    return _vec3(S @ np.asarray(xyz), "xyz"), matrix_to_rpy(S @ R @ S)


def _mirror_inertial(m: Inertial, S: np.ndarray) -> Inertial:
    # the body's inertia frame R becomes S R D (D flips local x); in it the tensor is D I D: ixy, ixz change sign
    R = S @ rpy_to_matrix(m.rpy) @ _FLIP_X
    ixx, ixy, ixz, iyy, iyz, izz = m.inertia
    return Inertial(m.mass, _vec3(S @ np.asarray(m.xyz), "xyz"), matrix_to_rpy(R), (ixx, -ixy, -ixz, iyy, iyz, izz))


def mirror_table(t: HandTable) -> HandTable:
    """The left hand of a right-hand table (see the module docstring for S and the axis rules)."""
    if t.side != "right":
        raise ModelError(f"mirror_table takes a right-hand table, got side {t.side!r} for {t.name}")
    S = t.reflection()
    ln = lambda n: left_name(n, t.left_rename)  # noqa: E731
    links = tuple(
        LinkSpec(ln(l.name), tuple(p.mirrored(S) for p in l.collision),
                 None if l.inertial is None else _mirror_inertial(l.inertial, S))
        for l in t.links
    )
    joints = []
    for j in t.joints:
        xyz, rpy = _mirror_pose(j.xyz, j.rpy, S)
        axis = None
        if j.axis is not None:
            a = S @ np.asarray(j.axis)
            axis = _vec3(-a if j.type == "revolute" else a, "axis")
        mimic = None if j.mimic is None else replace(j.mimic, joint=ln(j.mimic.joint))
        joints.append(replace(j, name=ln(j.name), parent=ln(j.parent), child=ln(j.child), xyz=xyz, rpy=rpy,
                              axis=axis, mimic=mimic))
    robot = t.robot_name.replace("right", "left") if "right" in t.robot_name else t.robot_name + "_left"
    out = replace(t, robot_name=robot, side="left", root_link=ln(t.root_link), links=links, joints=tuple(joints))
    return check_table(out, f"left {t.name}")
