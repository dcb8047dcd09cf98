"""Keypoints in: reading, ordering, units, missing joints and handedness of 21 human hand keypoints.

Accepted files: ``.npy`` (an array), ``.npz`` (the array under ``key``, default "keypoints") and
``.json`` (nested lists of numbers, MediaPipe-style landmark objects {"x", "y", "z"}, or an object with
the array under ``key``). Arrays are (21, 3) or (T, 21, 3).

Joint orders (``order``)
    "mediapipe" / "openpose": the canonical order of :mod:`hands.keypoints`;
    "mano": MANO-21, the 16 joints of MANO's J_regressor (wrist; index 1-3; middle 1-3; pinky 1-3;
            ring 1-3; thumb 1-3) then the five tips (thumb, index, middle, ring, pinky), as smplx and
            mmhuman3d emit them; reordered to the canonical order on reading.

Units: ``units`` ("m", "cm", "mm") converts to metres; the result must then look like a human hand (the
median wrist-to-MCP distance within 40-200 mm), otherwise an InputError names the size found and the
units that would make it a hand (a hand 1000x too big is in millimetres).

Handedness: ``side="left"`` mirrors the keypoints onto the right-hand model with S = diag(-1, 1, 1) in
the input frame (p_right = S p_input) and records S; :meth:`HumanKeypoints.to_input` and
:meth:`HumanKeypoints.pose_to_input` map right-hand results back. A hand whose chirality contradicts
``side`` (the thumb's base behind the palm's plane instead of in front of it, judged on the median
frame) is an InputError, since mirrored data passed as a right hand would otherwise be silently wrong.

Outliers: a keypoint farther from its frame's wrist than OUTLIER_FACTOR times the hand's size (the median
wrist-to-MCP distance of the sequence; a fingertip is about 2.3 times that) is a tracking glitch, not a hand.
``outliers="raise"`` (default) refuses them naming the frames; ``outliers="drop"`` marks them missing (NaN, so
those frames are skipped and reported per frame) and records them in ``HumanKeypoints.outliers``.

Bad files (empty, truncated, not a zip, object arrays, malformed or deeply nested JSON, headers that promise
more data than the file holds) raise InputError naming the file; no reader error escapes as another type.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hands.errors import InputError, UnknownNameError
from hands.keypoints import KEYPOINT_NAMES, keypoint_index

# canonical[i] = input[ORDER[i]]
MANO_TO_MEDIAPIPE: tuple[int, ...] = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)
JOINT_ORDERS: dict[str, tuple[int, ...]] = {
    "mediapipe": tuple(range(21)),
    "openpose": tuple(range(21)),
    "mano": MANO_TO_MEDIAPIPE,
}
UNITS: dict[str, float] = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
SIDES: tuple[str, ...] = ("right", "left")
MISSING: tuple[str, ...] = ("raise", "keep")
OUTLIERS: tuple[str, ...] = ("raise", "drop")
OUTLIER_FACTOR = 4.0  # x the median wrist-to-MCP distance (a fingertip is ~2.3x)
MIRROR: np.ndarray = np.diag([-1.0, 1.0, 1.0])
MIRROR.setflags(write=False)
HAND_SIZE_RANGE_M: tuple[float, float] = (0.04, 0.20)  # median wrist-to-MCP distance of a human hand
_FILE_FORMATS = (".npy", ".npz", ".json")


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class HumanKeypoints:
    """Validated human keypoints: canonical (MediaPipe) order, metres, on the right-hand model.

    positions (T, 21, 3) read-only, in the input frame (mirrored by ``mirror`` when ``side`` is "left");
    valid (T, 21) False where a keypoint is missing (NaN, kept with missing="keep"); ``side`` of the
    input hand; ``mirror`` (3, 3) the reflection applied (identity for a right hand); ``order`` and
    ``units`` of the input; ``single`` True when the input was one (21, 3) frame; ``source``.
    """

    positions: np.ndarray
    valid: np.ndarray
    side: str
    mirror: np.ndarray
    order: str = "mediapipe"
    units: str = "m"
    single: bool = False
    source: str = "array"
    outliers: np.ndarray | None = None  # (T, 21) True where an outlier was dropped (outliers="drop")

    names = KEYPOINT_NAMES

    def __len__(self) -> int:
        return self.positions.shape[0]

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def mirrored(self) -> bool:
        return self.side == "left"

    def frame(self, i: int) -> np.ndarray:
        """(21, 3) keypoints of frame i."""
        return self.positions[i]

    def keypoint(self, name: str) -> np.ndarray:
        """(T, 3) trajectory of one keypoint by name (UnknownNameError lists the names)."""
        return self.positions[:, keypoint_index(name)]

    def to_input(self, points) -> np.ndarray:
        """Points (..., 3) from the right-hand (mirrored) frame back to the user's input frame."""
        return np.asarray(points, dtype=float) @ self.mirror.T

    def pose_to_input(self, T) -> np.ndarray:
        """A pose (..., 4, 4) of the right-hand model as the pose of the user's hand in the input frame.

        For a left hand this is S T S: a proper rigid transform (det +1) whose frame is the mirror image
        of the right-hand model's frame (x palmar, y radial, z distal of the left hand, left-handed in
        anatomical terms).
        """
        T = np.array(T, dtype=float)
        S = np.eye(4)
        S[:3, :3] = self.mirror
        return S @ T @ S

    def wrist_frame(self) -> np.ndarray:
        from .frames import wrist_frame

        return wrist_frame(self)

    def to_wrist_frame(self):
        from .frames import to_wrist_frame

        return to_wrist_frame(self)


def _json_to_array(obj):
    if isinstance(obj, dict):
        if {"x", "y", "z"} <= set(obj):
            return [obj["x"], obj["y"], obj["z"]]
        raise InputError(f"JSON object where a keypoint was expected has keys {sorted(obj)[:8]}; a keypoint is "
                         "[x, y, z] or {\"x\": .., \"y\": .., \"z\": ..}")
    if isinstance(obj, list):
        return [_json_to_array(o) for o in obj]
    return obj


def _read(path: Path, key: str) -> np.ndarray:
    from hands.fileio import check_input_file, reading, npz_names, read_npy, read_npz

    ext = path.suffix.lower()
    if ext not in _FILE_FORMATS:
        raise UnknownNameError("keypoint file format", ext or path.name, _FILE_FORMATS, where=str(path))
    check_input_file(path, "keypoint file", InputError)
    if ext == ".npy":
        return read_npy(path)
    if ext == ".npz":
        names = npz_names(path)
        if key not in names:
            raise UnknownNameError("array", key, names, where=str(path))
        return read_npz(path, [key])[key]
    with reading(path, "JSON", InputError), open(path, encoding="utf-8") as f:
        data = json.load(f)
    if isinstance(data, dict):
        if key not in data:
            raise UnknownNameError("key", key, list(data), where=str(path))
        data = data[key]
    with reading(path, "a rectangular numeric array", InputError):
        return np.asarray(_json_to_array(data), dtype=float)


def _check_shape(a: np.ndarray) -> np.ndarray:
    if a.dtype.kind not in "fiub":
        raise InputError(f"keypoints must be numeric, got dtype {a.dtype}")
    if a.ndim == 2 and a.shape == (21, 3):
        return a[None]
    if a.ndim == 3 and a.shape[1:] == (21, 3) and a.shape[0] > 0:
        return a
    hint = ""
    if a.shape[-1:] == (2,) and a.shape[-2:-1] == (21,):
        hint = " (these look like 2-D pixel keypoints: use backproject_keypoints with a depth image)"
    elif a.shape[-1:] == (63,):
        hint = " (reshape (..., 63) to (..., 21, 3))"
    elif a.ndim in (2, 3) and a.shape[-1] == 3 and a.shape[-2] != 21:
        hint = f" ({a.shape[-2]} joints: the toolkit needs all 21; put NaN for missing ones)"
    raise InputError(f"keypoints must have shape (21, 3) or (T, 21, 3), got {a.shape}{hint}")


def _check_missing(pos: np.ndarray, missing: str) -> np.ndarray:
    if np.isinf(pos).any():  # NaN marks a missing keypoint; an infinity is a broken value, never "missing"
        t, k, _ = np.argwhere(np.isinf(pos))[0]
        n = int(np.isinf(pos).any(axis=-1).any(axis=-1).sum())
        raise InputError(f"keypoints contain inf in {n} frame(s) (first: frame {t}, {KEYPOINT_NAMES[k]!r}); "
                         "only NaN marks a missing keypoint: fix the data or write NaN there")
    finite = np.isfinite(pos)
    partial = np.any(finite, axis=-1) & ~np.all(finite, axis=-1)
    if np.any(partial):
        t, k = np.argwhere(partial)[0]
        raise InputError(f"keypoint {KEYPOINT_NAMES[k]!r} has some but not all coordinates NaN (frame {t}); "
                         "a missing keypoint must be NaN in x, y and z")
    valid = np.all(finite, axis=-1)
    if missing == "raise" and not np.all(valid):
        bad_k = np.flatnonzero(~np.all(valid, axis=0))
        bad_t = np.flatnonzero(~np.all(valid, axis=1))
        names = ", ".join(KEYPOINT_NAMES[k] for k in bad_k[:6]) + (" ..." if bad_k.size > 6 else "")
        raise InputError(f"keypoints contain NaN (missing joints) in {bad_t.size} frame(s) (first: "
                         f"{bad_t[:5].tolist()}), joints: {names}; pass missing='keep' (command line: --missing keep) to map "
                         "the other frames and report these as skipped")
    if not np.any(valid):
        raise InputError("every keypoint is NaN")
    return valid


def _hand_size(pos: np.ndarray, valid: np.ndarray) -> float:
    d = []
    for k in (5, 9, 13, 17):
        ok = valid[:, 0] & valid[:, k]
        d.append(np.linalg.norm(pos[ok, k] - pos[ok, 0], axis=-1))
    d = np.concatenate(d)
    return float(np.median(d)) if d.size else float("nan")


def _check_units(pos: np.ndarray, valid: np.ndarray, units: str) -> None:
    size = _hand_size(pos, valid)
    lo, hi = HAND_SIZE_RANGE_M
    if not np.isfinite(size):
        return  # no wrist-MCP pair present: nothing to judge the scale by
    if lo <= size <= hi:
        return
    guesses = [u for u, f in UNITS.items() if lo <= size * f / UNITS[units] <= hi]
    if guesses:
        raise InputError(
            f"the hand is {size:.4g} m from wrist to MCPs with units={units!r}, not a human hand (expected "
            f"{lo}-{hi} m); the numbers look like {guesses[0]!r}: pass units={guesses[0]!r} (command line: "
            f"--units {guesses[0]})")
    raise InputError(f"the hand is {size:.4g} m from wrist to MCPs with units={units!r}, not a human hand "
                     f"(expected {lo}-{hi} m) in any of the units {tuple(UNITS)}; check the data")


def _chirality(pos: np.ndarray, valid: np.ndarray) -> float:
    """Median palmar offset (m) of the thumb CMC from the wrist-index-pinky plane, along the right-hand
    palmar normal x = (index - wrist) x (pinky - wrist): a pseudo-scalar, > 0 for a right hand (the
    thumb's base sits in front of the palm, 16 mm in both captured sequences), < 0 for a left one."""
    ok = np.flatnonzero(valid[:, [0, 1, 5, 17]].all(axis=1))
    if not ok.size:
        return float("nan")
    p = pos[ok[np.linspace(0, ok.size - 1, min(ok.size, 4096)).astype(int)]]  # a median: 4096 frames suffice
    w = p[:, 0]
    x = np.cross(p[:, 5] - w, p[:, 17] - w)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    return float(np.median(np.sum((p[:, 1] - w) * x, axis=-1)))


def find_outliers(pos: np.ndarray, valid: np.ndarray, factor: float = OUTLIER_FACTOR) -> np.ndarray:
    """(T, 21) True for keypoints farther than ``factor`` x the hand size from their frame's wrist (and, in a
    frame whose wrist is the glitch, for the wrist: every other keypoint of that frame is then far from it)."""
    size = _hand_size(pos, valid)
    far = np.zeros(valid.shape, bool)
    if not np.isfinite(size):
        return far
    for a in range(0, len(pos), 8192):  # in blocks: no full-size temporaries on long sequences
        p = pos[a:a + 8192]
        with np.errstate(invalid="ignore"):
            far[a:a + 8192] = np.linalg.norm(p - p[:, :1], axis=-1) > factor * size
    far &= valid & valid[:, :1]
    wrist_bad = far[:, 1:].sum(axis=1) > 10  # most of the hand "far" from the wrist: the wrist is the outlier
    far[wrist_bad] = False
    far[wrist_bad, 0] = True
    return far


def _check_outliers(pos: np.ndarray, valid: np.ndarray, outliers: str, source: str) -> np.ndarray:
    far = find_outliers(pos, valid)
    if outliers == "raise" and far.any():
        frames = np.flatnonzero(far.any(axis=1))
        t, k = np.argwhere(far)[0]
        d = float(np.linalg.norm(pos[t, k] - pos[t, 0])) if k else float("nan")
        what = f"{KEYPOINT_NAMES[k]!r} {d:.3g} m from the wrist" if k else "the wrist, far from the rest of the hand"
        raise InputError(
            f"{source}: outlier keypoints in {frames.size} frame(s) (first: frame {t}, {what}; more than "
            f"{OUTLIER_FACTOR:g}x the hand's size); pass outliers='drop' (command line: --outliers drop) to treat "
            "them as missing and skip those frames, or fix the data")
    return far


def as_keypoints(array, order: str = "mediapipe", side: str = "right", units: str = "m",
                 missing: str = "raise", check_side: bool = True, source: str = "array",
                 outliers: str = "raise") -> HumanKeypoints:
    """Validate an in-memory (21, 3) / (T, 21, 3) array into :class:`HumanKeypoints` (module docstring)."""
    if order not in JOINT_ORDERS:
        raise UnknownNameError("joint order", order, JOINT_ORDERS)
    if side not in SIDES:
        raise UnknownNameError("hand side", side, SIDES)
    if units not in UNITS:
        raise UnknownNameError("unit", units, UNITS)
    if missing not in MISSING:
        raise UnknownNameError("missing-keypoint policy", missing, MISSING)
    if outliers not in OUTLIERS:
        raise UnknownNameError("outlier policy", outliers, OUTLIERS)
    raw = np.asarray(array)
    single = raw.ndim == 2
    pos = _check_shape(raw).astype(float)  # the one copy (the caller's array is never modified)
    # each step below copies only when it changes something: long sequences are hundreds of MB
    if JOINT_ORDERS[order] != tuple(range(21)):
        pos = pos[:, list(JOINT_ORDERS[order])]
    if UNITS[units] != 1.0:
        pos *= UNITS[units]
    valid = _check_missing(pos, missing)
    _check_units(pos, valid, units)
    far = _check_outliers(pos, valid, outliers, source)
    # outliers="drop" (asked for explicitly, so not refused by missing="raise"): they become missing keypoints
    valid = valid & ~far
    mirror = MIRROR if side == "left" else np.eye(3)
    if side == "left":
        pos = pos @ mirror.T
    if check_side:
        c = _chirality(pos, valid)
        if np.isfinite(c) and c < -0.003:  # within 3 mm of the plane the cue is too weak to judge
            other = "left" if side == "right" else "right"
            raise InputError(f"side={side!r} but the keypoints are a {other} hand (the thumb's base is "
                             f"{-c * 1e3:.0f} mm behind the palm's plane instead of in front of it); pass "
                             f"side={other!r} (command line: --input-side {other})")
    if not valid.all():
        pos[~valid] = np.nan
    m = np.array(mirror)
    return HumanKeypoints(_ro(pos), _ro(valid), side, _ro(m), order, units, single, source,
                          _ro(far) if far.any() else None)


def load_keypoints(path, order: str = "mediapipe", key: str = "keypoints", side: str = "right",
                   units: str = "m", missing: str = "raise", check_side: bool = True,
                   outliers: str = "raise") -> HumanKeypoints:
    """Read keypoints from .npy / .npz / .json and validate them (module docstring).

    Raises UnknownNameError for an unknown order, side, unit, file format or key (listing the valid
    ones) and InputError for a missing file, a wrong shape, NaN, implausible units or the wrong side.
    """
    if order not in JOINT_ORDERS:  # before reading: the error is about the call, not the file
        raise UnknownNameError("joint order", order, JOINT_ORDERS)
    p = Path(path)
    return as_keypoints(_read(p, key), order, side, units, missing, check_side, source=str(p), outliers=outliers)
