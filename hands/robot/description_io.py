"""Hand descriptions from TOML: the shipped ones by name, any file by path, each key checked
(``docs/adding_a_hand.md`` documents every key). The data model is :mod:`hands.robot.description`.

Each problem raises one :class:`~hands.errors.DescriptionError` (or UnknownNameError) that names the key and lists
the valid choices.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from hands.fileio import read_toml

from ..arrays import read_only
from ..errors import DescriptionError, UnknownNameError
from ..keypoints import FINGERS, KEYPOINT_NAMES, PIP_KEYPOINTS, TIP_KEYPOINTS
from ..transforms import matrix_from_quat_wxyz
from .coupling import MimicRelation
from .description import Actuator, CorrespondenceRule, HandDescription, KeypointFrame, ModelRef

DESCRIPTION_DIR = Path(__file__).resolve().parent / "descriptions"
TOP_KEYS = ("name", "side", "urdf", "mjcf", "builtin", "package_dirs", "vendor", "notes", "joint_mapping", "wrist",
            "keypoints", "fingers", "coupling", "actuators", "rules", "flexion", "joint_ranges")
WRIST_KEYS = ("frame", "offset", "rotation_wxyz", "rotation_matrix", "translation", "joints")
MAX_OFFSET_M = 0.3  # no keypoint is 30 cm from its frame: larger values are millimetres
MAX_TRANSLATION_M = 0.6


def description_names() -> tuple[str, ...]:
    """Names of the descriptions shipped in hands/robot/descriptions/."""
    return tuple(sorted(p.stem for p in DESCRIPTION_DIR.glob("*.toml")))


def description_path(name: str) -> Path:
    p = DESCRIPTION_DIR / f"{name}.toml"
    if not p.is_file():
        raise UnknownNameError("hand description", name, description_names(), "hands/robot/descriptions")
    return p


def as_description(d) -> HandDescription:
    """A HandDescription from a HandDescription, a shipped name or a TOML path."""
    return d if isinstance(d, HandDescription) else load_description(d)


def load_description(path_or_name: str | Path) -> HandDescription:
    """Load a description from a TOML file, or a shipped one by name (see :func:`description_names`)."""
    p = Path(path_or_name)
    if isinstance(path_or_name, str) and p.suffix != ".toml" and "/" not in path_or_name:
        p = description_path(path_or_name)
    data = read_toml(p, DescriptionError, "hand description")  # missing, binary, huge, nested: one error
    return parse_description(data, source=p.resolve())


def parse_description(data: Mapping[str, Any], source: Path | None = None) -> HandDescription:
    """Build a HandDescription from parsed TOML data (paths resolve against ``source``'s folder)."""
    where = f"hand description {str(source) if source else '<data>'}"

    def fail(msg: str) -> DescriptionError:
        return DescriptionError(f"{where}: {msg}")

    _reject_unknown_keys(data, "top-level key", TOP_KEYS, where)
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise fail("needs name = \"...\" (a non-empty string)")
    side = data.get("side", "right")
    if side not in ("right", "left"):
        raise UnknownNameError("side", side, ("right", "left"), where)
    model = _parse_model(data, source, fail)

    # [wrist]
    wrist = data.get("wrist")
    if not isinstance(wrist, Mapping) or "frame" not in wrist:
        raise fail("needs a [wrist] table with frame = \"<robot frame at the human wrist keypoint>\"")
    _reject_unknown_keys(wrist, "[wrist] key", WRIST_KEYS, where)
    wrist_frame = _str(wrist["frame"], "[wrist] frame", fail)
    wrist_offset = _vec(wrist.get("offset", [0, 0, 0]), 3, "[wrist] offset", fail, MAX_OFFSET_M)
    R = _parse_rotation(wrist, fail)
    p = None if "translation" not in wrist else _vec(wrist["translation"], 3, "[wrist] translation", fail,
                                                      MAX_TRANSLATION_M)
    wrist_joints = tuple(_str_list(wrist.get("joints", []), "[wrist] joints", fail, allow_empty=True))

    # [keypoints]
    kp_data = data.get("keypoints", {})
    if not isinstance(kp_data, Mapping):
        raise fail("[keypoints] must be a table: keypoint = \"frame\" or { frame = \"...\", offset = [x, y, z] }")
    kps: dict[str, KeypointFrame] = {}
    for k, v in kp_data.items():
        if k not in KEYPOINT_NAMES:
            raise UnknownNameError("keypoint", k, KEYPOINT_NAMES, f"{where} [keypoints]")
        if isinstance(v, str):
            kps[k] = KeypointFrame(k, v, read_only([0.0, 0.0, 0.0]))
        elif isinstance(v, Mapping):
            extra = [x for x in v if x not in ("frame", "offset")]
            if extra or "frame" not in v:
                raise fail(f"keypoint {k!r} must be {{ frame = \"...\", offset = [x, y, z] }}, got keys {list(v)}")
            kps[k] = KeypointFrame(k, _str(v["frame"], f"keypoint {k!r} frame", fail),
                                   _vec(v.get("offset", [0, 0, 0]), 3, f"keypoint {k!r} offset", fail, MAX_OFFSET_M))
        else:
            raise fail(f"keypoint {k!r} must be a frame name or {{ frame, offset }}, got {v!r}")
    if "wrist" in kps:
        w = kps["wrist"]
        if w.frame != wrist_frame or not np.allclose(w.offset, wrist_offset):
            raise fail(
                f"keypoint 'wrist' ({w.frame!r}, offset {list(w.offset)}) differs from [wrist] frame "
                f"{wrist_frame!r} (offset {list(wrist_offset)}); give it once, in [wrist]"
            )
    kps["wrist"] = KeypointFrame("wrist", wrist_frame, wrist_offset)
    kps = {k: kps[k] for k in KEYPOINT_NAMES if k in kps}

    # [fingers]
    f_data = data.get("fingers")
    if not isinstance(f_data, Mapping) or not f_data:
        raise fail("needs a [fingers] table: finger = [joint names base to tip], fingers among " + ", ".join(FINGERS))
    fingers: dict[str, tuple[str, ...]] = {}
    owner: dict[str, str] = {j: "[wrist] joints" for j in wrist_joints}
    for f, js in f_data.items():
        if f not in FINGERS:
            raise UnknownNameError("finger", f, FINGERS, f"{where} [fingers]")
        js = _str_list(js, f"finger {f!r}", fail)
        for j in js:
            if j in owner:
                raise fail(f"joint {j!r} is listed twice (finger {f!r} and {owner[j]}); a joint belongs to at most "
                           "one finger")
            owner[j] = f"finger {f!r}"
        fingers[f] = tuple(js)
    fingers = {f: fingers[f] for f in FINGERS if f in fingers}
    for f in fingers:
        need = [TIP_KEYPOINTS[f], PIP_KEYPOINTS[f]]
        miss = [k for k in need if k not in kps]
        if miss:
            raise fail(f"finger {f!r} needs keypoints {', '.join(need)} (tip and PIP role); missing {', '.join(miss)}")
    for k in kps:
        f = k.split("_")[0]
        if f in FINGERS and f not in fingers:
            raise fail(f"keypoint {k!r} belongs to finger {f!r}, which [fingers] does not list "
                       f"(listed: {', '.join(fingers)})")

    couplings = tuple(_parse_coupling(c, i, fail) for i, c in enumerate(_table_list(data, "coupling", fail)))
    seen = set()
    for c in couplings:
        if c.joint in seen:
            raise fail(f"[[coupling]] lists joint {c.joint!r} twice")
        seen.add(c.joint)
    actuators = tuple(_parse_actuator(a, i, fail) for i, a in enumerate(_table_list(data, "actuators", fail)))
    names = [a.name for a in actuators]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise fail(f"actuator name {dup[0]!r} is used twice")

    rules = {}
    r_data = data.get("rules", {})
    if not isinstance(r_data, Mapping):
        raise fail("[rules.NAME] tables hold keypoints = [...] and optional weights = [...]")
    for rname, r in r_data.items():
        rules[rname] = _parse_rule(rname, r, kps, fail, where)

    flexion, joint_ranges = _parse_joint_tables(data, fail)
    mentioned = list(wrist_joints) + [j for js in fingers.values() for j in js]
    for rel in couplings:
        mentioned += [rel.joint, rel.source]
    for a in actuators:
        mentioned += list(a.joints)
    joint_names = tuple(dict.fromkeys(mentioned))
    notes = data.get("notes", "")
    jm = data.get("joint_mapping")
    if jm is not None and not isinstance(jm, str):
        raise fail("joint_mapping is the path of a mapping TOML (relative to this file)")
    joint_mapping = None if jm is None else ((source.parent if source else Path.cwd()) / jm).resolve()
    return HandDescription(
        name=name, side=side, model=model, wrist_frame=wrist_frame, wrist_offset=wrist_offset,
        wrist_joints=wrist_joints, R_humanwrist_root=R, p_humanwrist_root=p,
        keypoints=MappingProxyType(kps), fingers=MappingProxyType(fingers), couplings=couplings,
        actuators=actuators, rules=MappingProxyType(rules), joint_names=joint_names, source=source,
        notes=str(notes), joint_mapping=joint_mapping, flexion=MappingProxyType(flexion),
        joint_ranges=MappingProxyType(joint_ranges),
    )


def _parse_joint_tables(data, fail) -> tuple[dict[str, int], dict[str, tuple[float, float]]]:
    """``[flexion]`` joint = 1 | -1 and ``[joint_ranges]`` joint = [lower, upper]."""
    flex, ranges = {}, {}
    f_data, r_data = data.get("flexion", {}), data.get("joint_ranges", {})
    if not isinstance(f_data, Mapping):
        raise fail("[flexion] must be a table: joint = 1 or -1 (the sign of the angle that closes the finger)")
    for j, v in f_data.items():
        if isinstance(v, bool) or v not in (1, -1):
            raise fail(f"[flexion] {j} = {v!r}: must be 1 (positive angles close the finger) or -1")
        flex[j] = int(v)
    if not isinstance(r_data, Mapping):
        raise fail("[joint_ranges] must be a table: joint = [lower, upper] (radians, or metres for prismatic)")
    for j, v in r_data.items():
        r = _vec(v, 2, f"[joint_ranges] {j}", fail, None)
        if not r[0] < r[1]:
            raise fail(f"[joint_ranges] {j} must be [lower, upper] with lower < upper, got {list(r)}")
        ranges[j] = (float(r[0]), float(r[1]))
    return flex, ranges


def _parse_model(data, source, fail) -> ModelRef:
    base = source.parent if source else Path.cwd()

    def path(key: str) -> Path | None:
        if key not in data:
            return None
        p = Path(_str(data[key], key, fail))
        return p if p.is_absolute() else (base / p).resolve()

    urdf, mjcf = path("urdf"), path("mjcf")
    builtin = data.get("builtin")
    if builtin is not None:
        builtin = _str(builtin, "builtin", fail)
    vendor = data.get("vendor", {})
    if not isinstance(vendor, Mapping) or any(k not in ("urdf", "mjcf") for k in vendor):
        raise fail("[vendor] holds urdf = \"...\" or mjcf = \"...\" (paths relative to a vendor directory)")
    v_urdf = vendor.get("urdf")
    v_mjcf = vendor.get("mjcf")
    if urdf is not None and mjcf is not None:
        raise fail("give one of urdf = \"...\" or mjcf = \"...\", not both")
    if sum(x is not None for x in (urdf, mjcf, builtin)) > 1:
        raise fail("give one model: urdf = \"...\", mjcf = \"...\" or builtin = \"...\"")
    # No model is fine for a description paired with a model file (load_hand(URDF, description=TOML));
    # load_hand(TOML) alone then says what is missing.
    pkg = tuple((base / _str(d, "package_dirs", fail)).resolve()
                for d in _str_list(data.get("package_dirs", []), "package_dirs", fail, allow_empty=True))
    return ModelRef(urdf=urdf, mjcf=mjcf, builtin=builtin, vendor_urdf=v_urdf, vendor_mjcf=v_mjcf, package_dirs=pkg)


def _parse_rotation(wrist, fail) -> np.ndarray | None:
    if "rotation_wxyz" in wrist and "rotation_matrix" in wrist:
        raise fail("[wrist] gives both rotation_wxyz and rotation_matrix; keep one")
    if "rotation_wxyz" in wrist:
        q = _vec(wrist["rotation_wxyz"], 4, "[wrist] rotation_wxyz", fail, None)
        n = float(np.linalg.norm(q))
        if abs(n - 1.0) > 1e-3:
            raise fail(f"[wrist] rotation_wxyz must be a unit quaternion [w, x, y, z]; its norm is {n:.6g}")
        return read_only(matrix_from_quat_wxyz(q / n))
    if "rotation_matrix" in wrist:
        try:
            M = np.array(wrist["rotation_matrix"], dtype=float)
        except (TypeError, ValueError):
            raise fail("[wrist] rotation_matrix must be 3 rows of 3 numbers") from None
        if M.shape != (3, 3) or not np.all(np.isfinite(M)):
            raise fail(f"[wrist] rotation_matrix must be 3 rows of 3 finite numbers, got shape {M.shape}")
        err = np.abs(M.T @ M - np.eye(3)).max()
        if err > 1e-3 or np.linalg.det(M) <= 0:
            raise fail(f"[wrist] rotation_matrix is not a rotation (|RᵀR − I| = {err:.3g}, det = "
                       f"{np.linalg.det(M):.3g}); rows are the human x, y, z axes in root coordinates")
        U, _, Vt = np.linalg.svd(M)
        return read_only(U @ Vt)
    return None


def _parse_coupling(c, i, fail) -> MimicRelation:
    if not isinstance(c, Mapping) or "joint" not in c or "source" not in c:
        raise fail(f"[[coupling]] #{i + 1} needs joint, source (and optional multiplier, offset), got {c!r}")
    _reject_unknown_keys(c, "[[coupling]] key", ("joint", "source", "multiplier", "offset"))
    m, o = c.get("multiplier", 1.0), c.get("offset", 0.0)
    if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in (m, o)):
        raise fail(f"[[coupling]] of joint {c['joint']!r}: multiplier and offset must be finite numbers")
    r = MimicRelation(_str(c["joint"], "coupling joint", fail), _str(c["source"], "coupling source", fail),
                      float(m), float(o))
    if r.joint == r.source:
        raise fail(f"[[coupling]]: joint {r.joint!r} is coupled to itself")
    return r


def _parse_actuator(a, i, fail) -> Actuator:
    if not isinstance(a, Mapping) or "name" not in a or "joints" not in a:
        raise fail(f"[[actuators]] #{i + 1} needs name and joints (optional coefficients, range), got {a!r}")
    _reject_unknown_keys(a, "[[actuators]] key", ("name", "joints", "coefficients", "range"))
    name = _str(a["name"], "actuator name", fail)
    joints = tuple(_str_list(a["joints"], f"actuator {name!r} joints", fail))
    coef = _vec(a.get("coefficients", [1.0] * len(joints)), len(joints), f"actuator {name!r} coefficients", fail, None)
    if len(set(joints)) != len(joints):
        raise fail(f"actuator {name!r} lists a joint twice")
    rng = None
    if "range" in a:
        r = _vec(a["range"], 2, f"actuator {name!r} range", fail, None)
        if not r[0] < r[1]:
            raise fail(f"actuator {name!r} range must be [lower, upper] with lower < upper, got {list(r)}")
        rng = (float(r[0]), float(r[1]))
    return Actuator(name, joints, coef, rng)


def _parse_rule(rname, r, kps, fail, where) -> CorrespondenceRule:
    if not isinstance(r, Mapping) or "keypoints" not in r:
        raise fail(f"[rules.{rname}] needs keypoints = [...] (and optional weights = [...])")
    _reject_unknown_keys(r, f"[rules.{rname}] key", ("keypoints", "weights"))
    ks = tuple(_str_list(r["keypoints"], f"[rules.{rname}] keypoints", fail))
    for k in ks:
        if k not in KEYPOINT_NAMES:
            raise UnknownNameError("keypoint", k, KEYPOINT_NAMES, f"{where} [rules.{rname}]")
        if k not in kps:
            raise UnknownNameError("keypoint", k, list(kps), f"{where} [rules.{rname}] (described keypoints)")
    w = _vec(r.get("weights", [1.0] * len(ks)), len(ks), f"[rules.{rname}] weights", fail, None)
    if np.any(w <= 0):
        raise fail(f"[rules.{rname}] weights must be positive, got {list(w)}")
    return CorrespondenceRule(rname, ks, w)


def _table_list(data, key, fail) -> list:
    v = data.get(key, [])
    if isinstance(v, Mapping) or not isinstance(v, list):
        raise fail(f"{key} must be an array of tables: [[{key}]]")
    return v


def _reject_unknown_keys(table: Mapping, kind: str, allowed: Sequence[str], where: str = "") -> None:
    # A misspelt key would otherwise be ignored silently and its default used.
    unknown = [k for k in table if k not in allowed]
    if unknown:
        raise UnknownNameError(kind, unknown[0], allowed, where)


def _str(v, what, fail) -> str:
    if not isinstance(v, str) or not v:
        raise fail(f"{what} must be a non-empty string, got {v!r}")
    return v


def _str_list(v, what, fail, allow_empty=False) -> list[str]:
    if not isinstance(v, list) or (not v and not allow_empty) or not all(isinstance(x, str) and x for x in v):
        raise fail(f"{what} must be a {'' if allow_empty else 'non-empty '}list of names, got {v!r}")
    return list(v)


def _vec(v, n, what, fail, max_norm) -> np.ndarray:
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise fail(f"{what} must be {n} numbers, got {v!r}") from None
    if a.shape != (n,):
        raise fail(f"{what} must be {n} numbers, got {v!r}")
    if not np.all(np.isfinite(a)):
        raise fail(f"{what} contains NaN or inf: {v!r}")
    if max_norm is not None and np.linalg.norm(a) > max_norm:
        raise fail(f"{what} = {v!r} is {np.linalg.norm(a):.3g} m long: descriptions are in metres (millimetres "
                   f"given?), the limit is {max_norm} m")
    return read_only(a)
