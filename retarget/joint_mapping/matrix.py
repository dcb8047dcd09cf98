"""The mapping matrix M of UniFucGrasp's joint-space map, its block structure and its TOML file.

    q_R = M · θ_H + b                                    (one row per independent robot joint)

θ_H are the 21 human joint angles of K2J (:data:`hands.human.angles.K2J_ANGLE_NAMES`, radians); q_R are the hand's
*independent* joints (``hand.independent_names``: the robot's DoF, one per actuator on the coupled hands), from
which the coupling gives every joint, q = A q_R + b_c. M is fingerwise block-sparse: a robot finger's rows read
the angles of the human finger it plays; a block is square where the DoF match (Shadow: one human angle per
joint, a diagonal scaling) and rectangular where they do not (Inspire: the index's one independent joint reads
the human MCP, PIP and DIP flexion through one row). :attr:`JointMapping.pattern` marks the entries calibration may
change; the others stay exactly zero.

File format (``hands/robot/mappings/<hand>.toml`` ships the defaults; ``retarget calibrate`` writes others)::

    hand = "inspire"
    angles = "k2j"                       # the columns: K2J_ANGLE_NAMES
    [[rows]]
    joint = "index_proximal_joint"       # any joint of the hand, independent or coupled
    inputs = ["index_mcp_flexion"]       # human angles this row reads (the block structure)
    coefficients = [1.0]
    bias = 0.0                           # rad
    [calibration]                        # optional metadata (written by calibration), kept as is

Rows may name coupled (mimic) joints: a default then says "this robot joint follows that human angle" joint by
joint, and :func:`resolve_rows` turns the rows into the independent-joint M by least squares through the coupling,
M = A_R⁺ M_R, b = A_R⁺ (b_R − b_c,R) (A_R: the coupling rows of the named joints). For rows that are exactly the
independent joints this is the identity, so a calibrated file reads back bit for bit.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

import hands.robot
from hands.arrays import read_only
from hands.errors import UnknownNameError
from hands.fileio import read_toml, write_text
from hands.human.angles import K2J_ANGLE_NAMES

from .errors import MappingFileError, MappingShapeError
from .toml_writer import dumps

ANGLE_NAMES: tuple[str, ...] = tuple(K2J_ANGLE_NAMES)
N_ANGLES = len(ANGLE_NAMES)
MAPPING_DIR = Path(hands.robot.__file__).resolve().parent / "mappings"  # shipped default M per hand
TOP_KEYS = ("hand", "angles", "notes", "rows", "calibration")
ROW_KEYS = ("joint", "inputs", "coefficients", "bias")
MAX_BIAS_RAD = 2 * math.pi  # a larger bias is degrees


def hand_key(hand) -> str:
    """The name a mapping file gives its hand: the description's name (e.g. "shadow"), else the hand's."""
    d = getattr(hand, "description", None)
    return d.name if d is not None else hand.name


def angle_finger(angle: str) -> str:
    """The human finger an angle belongs to ("index_pip_flexion" -> "index")."""
    return angle.split("_", 1)[0]


@dataclass(frozen=True)
class Row:
    """One row as written in a file: ``joint`` follows Σ coefficients[k] · θ[inputs[k]] + bias."""

    joint: str
    inputs: tuple[str, ...]
    coefficients: tuple[float, ...]
    bias: float = 0.0


@dataclass(frozen=True, eq=False)
class JointMapping:
    """M and b of one hand over its independent joints (rows) and the K2J angles (columns); arrays read-only."""

    hand: str
    joint_names: tuple[str, ...]  # rows: hand.independent_names order
    M: np.ndarray  # (m, 21)
    b: np.ndarray  # (m,) rad
    pattern: np.ndarray  # (m, 21) bool: entries calibration may change (the block structure)
    angle_names: tuple[str, ...] = ANGLE_NAMES
    source: Path | None = None
    notes: str = ""
    calibration: Mapping = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        m = len(self.joint_names)
        for name, shape in (("M", (m, N_ANGLES)), ("b", (m,)), ("pattern", (m, N_ANGLES))):
            a = getattr(self, name)
            if np.shape(a) != shape:
                raise MappingShapeError(
                    f"mapping of {self.hand!r}: {name} must have shape {shape} (rows: the {m} independent joints "
                    f"{', '.join(self.joint_names)}; columns: the {N_ANGLES} K2J angles), got {np.shape(a)}"
                )
        object.__setattr__(self, "M", read_only(self.M))
        object.__setattr__(self, "b", read_only(self.b))
        object.__setattr__(self, "pattern", read_only(self.pattern, bool))
        if not (np.all(np.isfinite(self.M)) and np.all(np.isfinite(self.b))):
            raise MappingShapeError(f"mapping of {self.hand!r}: M and b must be finite")
        outside = np.argwhere((self.M != 0) & ~self.pattern)
        if outside.size:
            i, k = outside[0]
            raise MappingShapeError(
                f"mapping of {self.hand!r}: M[{self.joint_names[i]}, {self.angle_names[k]}] = {self.M[i, k]:g} lies "
                "outside the block structure (pattern is False there)"
            )
        if not isinstance(self.calibration, MappingProxyType):
            object.__setattr__(self, "calibration", MappingProxyType(dict(self.calibration)))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(cls, hand, M, b=None, pattern=None, *, notes: str = "", calibration=None) -> "JointMapping":
        """A mapping for ``hand`` from M (m, 21) over ``hand.independent_names`` and b (m,) (default 0).

        ``pattern`` defaults to the nonzero entries of M. Wrong shapes raise one MappingShapeError that says
        what the rows and columns are.
        """
        m = hand.n_independent
        M = np.asarray(M, dtype=float)
        if M.shape != (m, N_ANGLES):
            hint = ""
            if M.shape == (hand.n_joints, N_ANGLES) and hand.n_joints != m:
                hint = (f"; it has one row per joint ({hand.n_joints}), but M maps onto the {m} independent joints "
                        "(write joint rows to a mapping file: resolve_rows reduces them through the coupling)")
            elif M.shape == (N_ANGLES, m):
                hint = "; it looks transposed (M is joints × angles)"
            raise MappingShapeError(
                f"M for hand {hand.name!r} must have shape ({m}, {N_ANGLES}): rows are the independent joints "
                f"{', '.join(hand.independent_names)}, columns the K2J angles {', '.join(ANGLE_NAMES)}; "
                f"got {M.shape}{hint}"
            )
        b = np.zeros(m) if b is None else np.asarray(b, dtype=float)
        if b.shape != (m,):
            raise MappingShapeError(f"b for hand {hand.name!r} must have shape ({m},), got {b.shape}")
        P = (M != 0) if pattern is None else np.asarray(pattern, dtype=bool)
        return cls(hand_key(hand), tuple(hand.independent_names), M, b, P, notes=notes,
                   calibration=calibration or {})

    def replace(self, **changes) -> "JointMapping":
        kw = dict(hand=self.hand, joint_names=self.joint_names, M=self.M, b=self.b, pattern=self.pattern,
                  angle_names=self.angle_names, source=self.source, notes=self.notes, calibration=self.calibration)
        kw.update(changes)
        return JointMapping(**kw)

    # ------------------------------------------------------------------ inspection
    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def check_hand(self, hand) -> None:
        """Raise MappingFileError unless this mapping's rows are exactly ``hand``'s independent joints."""
        if self.hand != hand_key(hand):
            raise MappingFileError(
                f"the mapping{f' {self.source}' if self.source else ''} is for hand {self.hand!r}, not "
                f"{hand_key(hand)!r}; calibrate one for it with `retarget calibrate --hand {hand_key(hand)} ...`"
            )
        if tuple(self.joint_names) != tuple(hand.independent_names):
            raise MappingFileError(
                f"mapping rows {', '.join(self.joint_names)} are not the independent joints of {hand.name!r}: "
                + ", ".join(hand.independent_names)
            )

    def blocks(self) -> dict[str, tuple[tuple[str, ...], tuple[str, ...], np.ndarray]]:
        """Fingerwise view: robot joint row group -> (joint names, angle names, sub-matrix) per human finger.

        Keys are the human fingers whose angles are read; each block has the rows that read that finger.
        """
        out = {}
        for f in dict.fromkeys(angle_finger(a) for a in self.angle_names):
            cols = [k for k, a in enumerate(self.angle_names) if angle_finger(a) == f]
            rows = [i for i in range(self.n_joints) if self.pattern[i, cols].any()]
            if rows:
                out[f] = (tuple(self.joint_names[i] for i in rows), tuple(self.angle_names[k] for k in cols),
                          read_only(self.M[np.ix_(rows, cols)]))
        return out

    def describe(self) -> str:
        lines = [f"JointMapping for {self.hand}: {self.n_joints} joints x {N_ANGLES} angles, "
                 f"{int(self.pattern.sum())} structural entries"]
        for i, j in enumerate(self.joint_names):
            terms = [f"{self.M[i, k]:+.3f}·{a}" for k, a in enumerate(self.angle_names) if self.pattern[i, k]]
            lines.append(f"  {j} = {' '.join(terms) or '0'} {self.b[i]:+.3f}")
        return "\n".join(lines)

    # ------------------------------------------------------------------ files
    def rows(self) -> list[Row]:
        return [
            Row(j, tuple(self.angle_names[k] for k in np.flatnonzero(self.pattern[i])),
                tuple(float(self.M[i, k]) for k in np.flatnonzero(self.pattern[i])), float(self.b[i]))
            for i, j in enumerate(self.joint_names)
        ]

    def to_dict(self) -> dict:
        data = {"hand": self.hand, "angles": "k2j"}
        if self.notes:
            data["notes"] = self.notes
        data["rows"] = [{"joint": r.joint, "inputs": list(r.inputs), "coefficients": list(r.coefficients),
                         "bias": r.bias} for r in self.rows()]
        if self.calibration:
            data["calibration"] = _plain(self.calibration)
        return data

    def save(self, path, header: str = "") -> Path:
        """Write the mapping as TOML (rows over the independent joints; floats exact)."""
        return write_text(path, dumps(self.to_dict(), header or f"Joint-space mapping q = M·θ + b for {self.hand} "
                                                                "(retarget.joint_mapping)"))


def _plain(d):
    if isinstance(d, Mapping):
        return {str(k): _plain(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_plain(x) for x in d]
    if isinstance(d, np.generic):
        return d.item()
    return d


# ---------------------------------------------------------------------------------------------- rows -> M
def resolve_rows(hand, rows: Sequence[Row], where: str = "mapping") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, b, pattern) over ``hand.independent_names`` from rows over any of the hand's joints.

    Least squares through the coupling q = A q_ind + b_c: M = A_R⁺ M_R and b = A_R⁺ (b_R − b_c,R), with A_R, b_c,R
    the coupling rows of the named joints. The pattern of an independent joint is the union of the inputs of
    the rows that depend on it. Every independent joint must be determined by some row.
    """
    index = {j: i for i, j in enumerate(hand.joint_names)}
    col = {a: k for k, a in enumerate(ANGLE_NAMES)}
    seen: set[str] = set()
    R = len(rows)
    M_R, b_R, P_R = np.zeros((R, N_ANGLES)), np.zeros(R), np.zeros((R, N_ANGLES), bool)
    idx = []
    for r, row in enumerate(rows):
        if row.joint not in index:
            raise UnknownNameError("joint", row.joint, hand.joint_names, f"{where} (hand {hand.name!r})")
        if row.joint in seen:
            raise MappingFileError(f"{where}: joint {row.joint!r} has two rows")
        seen.add(row.joint)
        idx.append(index[row.joint])
        for a, c in zip(row.inputs, row.coefficients):
            if a not in col:
                raise UnknownNameError("human angle", a, ANGLE_NAMES, f"{where} (row of {row.joint!r})")
            if P_R[r, col[a]]:
                raise MappingFileError(f"{where}: row of {row.joint!r} lists input {a!r} twice")
            M_R[r, col[a]], P_R[r, col[a]] = c, True
        b_R[r] = row.bias
    A = np.asarray(hand.coupling.A, float)[idx]
    b_c = np.asarray(hand.coupling.b, float)[idx]
    m = hand.n_independent
    if R == 0 or np.linalg.matrix_rank(A) < m:
        covered = np.abs(A).sum(axis=0) > 0 if R else np.zeros(m, bool)
        missing = [j for j, c in zip(hand.independent_names, covered) if not c] or list(hand.independent_names)
        raise MappingFileError(
            f"{where}: the rows do not determine the independent joint(s) {', '.join(missing)} of {hand.name!r}; "
            f"give a row (inputs may be empty: bias only) for each of {', '.join(hand.independent_names)} or a "
            "joint coupled to it"
        )
    A_pinv = np.linalg.pinv(A)
    M = A_pinv @ M_R
    b = A_pinv @ (b_R - b_c)
    depends = np.abs(A) > 1e-12  # (R, m)
    pattern = (depends.T.astype(int) @ P_R.astype(int)) > 0
    # LS through the coupling can leave round-off outside the structure; the structure is exact zeros there
    M[~pattern] = 0.0
    M[np.abs(M) < 1e-15] = 0.0
    return M, b, pattern


# ---------------------------------------------------------------------------------------------- files
def _fail(where: str):
    def f(msg: str) -> MappingFileError:
        return MappingFileError(f"{where}: {msg}")
    return f


def parse_rows(data: Mapping, where: str) -> list[Row]:
    fail = _fail(where)
    rows_data = data.get("rows")
    if not isinstance(rows_data, list) or not all(isinstance(r, Mapping) for r in rows_data):
        raise fail("needs an array of [[rows]] tables (joint, inputs, coefficients, bias)")
    rows = []
    for i, r in enumerate(rows_data):
        extra = [k for k in r if k not in ROW_KEYS]
        if extra:
            raise UnknownNameError("[[rows]] key", extra[0], ROW_KEYS, where)
        joint = r.get("joint")
        if not isinstance(joint, str) or not joint:
            raise fail(f"[[rows]] #{i + 1} needs joint = \"<joint name>\"")
        inputs = r.get("inputs", [])
        if not isinstance(inputs, list) or not all(isinstance(x, str) for x in inputs):
            raise fail(f"row of {joint!r}: inputs must be a list of K2J angle names")
        coef = r.get("coefficients", [])
        if (not isinstance(coef, list) or len(coef) != len(inputs)
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in coef)):
            raise fail(f"row of {joint!r}: coefficients must be {len(inputs)} finite numbers (one per input), got "
                       f"{coef!r}")
        bias = r.get("bias", 0.0)
        if not isinstance(bias, (int, float)) or isinstance(bias, bool) or not math.isfinite(bias):
            raise fail(f"row of {joint!r}: bias must be a finite number (radians), got {bias!r}")
        if abs(bias) > MAX_BIAS_RAD:
            raise fail(f"row of {joint!r}: bias {bias:g} is larger than 2π: biases are radians (degrees given?)")
        rows.append(Row(joint, tuple(inputs), tuple(float(c) for c in coef), float(bias)))
    return rows


def _to_side(hand, rows: list[Row]) -> list[Row]:
    """Rows written for a right built-in hand, renamed for its left mirror image (the SVH's right_hand_* joints).

    Mirroring keeps every joint's meaning (K2J reads a left hand mirrored onto the right-hand model), so the same
    M applies; only the names change.
    """
    d = getattr(hand, "description", None)
    if hand.side != "left" or d is None or not d.model.builtin or all(r.joint in hand.joint_names for r in rows):
        return rows
    try:
        from hands.robot.builtin import mirror_name_map

        rename = mirror_name_map(d.model.builtin)
    except (ImportError, KeyError, ValueError):
        return rows
    return [Row(rename.get(r.joint, r.joint), r.inputs, r.coefficients, r.bias) for r in rows]


def mapping_from_dict(data: Mapping, hand, *, source: Path | None = None, where: str = "mapping") -> JointMapping:
    """A JointMapping for ``hand`` from parsed TOML data (checked: names, shapes, units, the hand)."""
    fail = _fail(where)
    extra = [k for k in data if k not in TOP_KEYS]
    if extra:
        raise UnknownNameError("mapping key", extra[0], TOP_KEYS, where)
    name = data.get("hand")
    if not isinstance(name, str) or not name:
        raise fail("needs hand = \"<hand name>\"")
    if data.get("angles", "k2j") != "k2j":
        raise UnknownNameError("angle set", data.get("angles"), ("k2j",), where)
    if name != hand_key(hand):
        raise MappingFileError(
            f"{where} is for hand {name!r}, not {hand_key(hand)!r}; calibrate one for it with "
            f"`retarget calibrate --hand {hand_key(hand)} KEYPOINTS... --out M.toml`"
        )
    calibration = data.get("calibration", {})
    if not isinstance(calibration, Mapping):
        raise fail("calibration must be a table")
    M, b, pattern = resolve_rows(hand, _to_side(hand, parse_rows(data, where)), where)
    return JointMapping(name, tuple(hand.independent_names), M, b, pattern, source=source,
                        notes=str(data.get("notes", "")), calibration=calibration)


def mapping_names() -> tuple[str, ...]:
    """Hands with a shipped default mapping (hands/robot/mappings/*.toml)."""
    return tuple(sorted(p.stem for p in MAPPING_DIR.glob("*.toml")))


def load_mapping(spec, hand) -> JointMapping:
    """The mapping for ``hand`` from a TOML path, a shipped mapping name, or None (the hand's default)."""
    if spec is None:
        return default_mapping(hand)
    if isinstance(spec, JointMapping):
        spec.check_hand(hand)
        return spec
    p = Path(spec)
    if not p.suffix and not p.exists():
        if str(spec) not in mapping_names():
            raise UnknownNameError("mapping", str(spec), mapping_names() + ("<path to a mapping .toml>",))
        p = MAPPING_DIR / f"{spec}.toml"
    data = read_toml(p, MappingFileError, "mapping file")  # missing, binary, huge, nested: one error each
    return mapping_from_dict(data, hand, source=p.resolve(), where=f"mapping {p}")


def default_mapping(hand) -> JointMapping:
    """The hand's default M: the description's ``joint_mapping`` file, else hands/robot/mappings/<hand>.toml."""
    d = getattr(hand, "description", None)
    if d is not None and getattr(d, "joint_mapping", None) is not None:
        return load_mapping(d.joint_mapping, hand)
    key = hand_key(hand)
    if key not in mapping_names():
        raise UnknownNameError("default mapping", key, mapping_names(),
                               "hands/robot/mappings (calibrate one with `retarget calibrate`)")
    return load_mapping(MAPPING_DIR / f"{key}.toml", hand)
