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
median wrist-to-MCP distance, over at most 16384 evenly spaced frames, within 40-200 mm), otherwise an
InputError names the size found and the units that would make it a hand (a hand 1000x too big is in
millimetres).

Long sequences: :func:`open_keypoints` gives a :class:`KeypointStream` that validates the whole file but reads
it block by block (``.npy`` and np.savez archives are memory-mapped), for `retarget map`'s chunked mapping.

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
import mmap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hands.errors import InputError, UnknownNameError
from hands.fileio import check_input_file, npz_names, read_npy, read_npz, reading
from hands.keypoints import KEYPOINT_NAMES, keypoint_index

from ..arrays import read_only
from .frames import to_wrist_frame, wrist_frame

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
        return wrist_frame(self)

    def to_wrist_frame(self):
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


def _read(path: Path, key: str, mmap: bool = False) -> np.ndarray:
    ext = path.suffix.lower()
    if ext not in _FILE_FORMATS:
        raise UnknownNameError("keypoint file format", ext or path.name, _FILE_FORMATS, where=str(path))
    check_input_file(path, "keypoint file", InputError)
    if ext == ".npy":
        return read_npy(path, mmap=mmap)
    if ext == ".npz":
        arrays = read_npz(path, [key], mmap=mmap)
        if key not in arrays:  # the names are listed only then: the archive is opened once on the good path
            raise UnknownNameError("array", key, npz_names(path), where=str(path))
        return arrays[key]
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


BLOCK_FRAMES = 8192  # validation and reading go block by block: no full-size temporaries on long sequences
SIZE_SAMPLE = 16384  # frames the hand size (a median) is measured on; all of them in shorter sequences


def _units_error(size: float, units: str) -> InputError | None:
    lo, hi = HAND_SIZE_RANGE_M
    if not np.isfinite(size) or lo <= size <= hi:
        return None  # in range, or no wrist-MCP pair present: nothing to judge the scale by
    guesses = [u for u, f in UNITS.items() if lo <= size * f / UNITS[units] <= hi]
    if guesses:
        return InputError(
            f"the hand is {size:.4g} m from wrist to MCPs with units={units!r}, not a human hand (expected "
            f"{lo}-{hi} m); the numbers look like {guesses[0]!r}: pass units={guesses[0]!r} (command line: "
            f"--units {guesses[0]})")
    return InputError(f"the hand is {size:.4g} m from wrist to MCPs with units={units!r}, not a human hand "
                      f"(expected {lo}-{hi} m) in any of the units {tuple(UNITS)}; check the data")


def _chirality(p: np.ndarray) -> float:
    """Median palmar offset (m) of the thumb CMC from the wrist-index-pinky plane, along the right-hand
    palmar normal x = (index - wrist) x (pinky - wrist), over frames p (N, 21, 3): a pseudo-scalar, > 0 for
    a right hand (the thumb's base sits in front of the palm, 16 mm in both captured sequences), < 0 for a
    left one."""
    w = p[:, 0]
    x = np.cross(p[:, 5] - w, p[:, 17] - w)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    return float(np.median(np.sum((p[:, 1] - w) * x, axis=-1)))


class KeypointStream:
    """Keypoints validated as a whole but read block by block, from an array or a memory-mapped file.

    The checks of the module docstring (inf, partial NaN, missing, units, outliers, side) run on construction in
    blocks of BLOCK_FRAMES (the side on at most 4096 evenly spaced frames: the cue is a median); :meth:`frames`
    then gives validated positions (canonical order, metres, mirrored, NaN where invalid) of any range. Memory:
    the (T, 21) masks plus one block, whatever T (a memory-mapped file's pages are released after each block).
    :func:`as_keypoints` is ``KeypointStream(...).keypoints()``.
    """

    def __init__(self, raw: np.ndarray, order: str = "mediapipe", side: str = "right", units: str = "m",
                 missing: str = "raise", check_side: bool = True, outliers: str = "raise", source: str = "array"):
        for kind, value, valid_values in (("joint order", order, JOINT_ORDERS), ("hand side", side, SIDES),
                                          ("unit", units, UNITS), ("missing-keypoint policy", missing, MISSING),
                                          ("outlier policy", outliers, OUTLIERS)):
            if value not in valid_values:
                raise UnknownNameError(kind, value, valid_values)
        self.single = np.ndim(raw) == 2
        self._raw = _check_shape(raw)
        self.order, self.side, self.units, self.source = order, side, units, source
        self.mirror = MIRROR if side == "left" else np.eye(3)
        T = len(self._raw)
        self.valid = np.empty((T, 21), bool)
        dists, inf_frames, first_inf, first_partial = [], 0, None, None
        # the hand size is a median: 16384 evenly spaced frames measure it (and keep memory flat in T)
        stride = max(1, -(-T // SIZE_SAMPLE))
        for a, pos in self._blocks():
            inf = np.isinf(pos).any(axis=-1)
            if inf.any():  # NaN marks a missing keypoint; an infinity is a broken value, never "missing"
                inf_frames += int(inf.any(axis=1).sum())
                first_inf = first_inf or tuple(int(v) for v in np.argwhere(inf)[0] + (a, 0))
            finite = np.isfinite(pos)
            partial = finite.any(axis=-1) & ~finite.all(axis=-1)
            if partial.any() and first_partial is None:
                first_partial = tuple(int(v) for v in np.argwhere(partial)[0] + (a, 0))
            ok = finite.all(axis=-1)
            self.valid[a:a + len(pos)] = ok
            sample = np.arange(-a % stride, len(pos), stride)  # frames a + i with (a + i) % stride == 0
            for k in (5, 9, 13, 17):
                both = sample[ok[sample, 0] & ok[sample, k]]
                dists.append(np.linalg.norm(pos[both, k] - pos[both, 0], axis=-1))
        if first_inf:
            raise InputError(f"keypoints contain inf in {inf_frames} frame(s) (first: frame {first_inf[0]}, "
                             f"{KEYPOINT_NAMES[first_inf[1]]!r}); only NaN marks a missing keypoint: fix the data "
                             "or write NaN there")
        if first_partial:
            raise InputError(f"keypoint {KEYPOINT_NAMES[first_partial[1]]!r} has some but not all coordinates NaN "
                             f"(frame {first_partial[0]}); a missing keypoint must be NaN in x, y and z")
        if missing == "raise" and not self.valid.all():
            bad_k = np.flatnonzero(~self.valid.all(axis=0))
            bad_t = np.flatnonzero(~self.valid.all(axis=1))
            names = ", ".join(KEYPOINT_NAMES[k] for k in bad_k[:6]) + (" ..." if bad_k.size > 6 else "")
            raise InputError(f"keypoints contain NaN (missing joints) in {bad_t.size} frame(s) (first: "
                             f"{bad_t[:5].tolist()}), joints: {names}; pass missing='keep' (command line: "
                             "--missing keep) to map the other frames and report these as skipped")
        if not self.valid.any():
            raise InputError("every keypoint is NaN")
        d = np.concatenate(dists)
        self.hand_size = float(np.median(d)) if d.size else float("nan")
        err = _units_error(self.hand_size, units)
        if err:
            raise err
        self.outliers = self._find_outliers(outliers)
        # outliers="drop" (asked for explicitly, so not refused by missing="raise"): they become missing
        self.valid &= ~self.outliers
        if check_side:
            self._check_side()
        self.valid.setflags(write=False)
        self.outliers.setflags(write=False)

    def __len__(self) -> int:
        return len(self._raw)

    def _prepared(self, rows: slice | np.ndarray) -> np.ndarray:
        """Frames ``rows`` (a slice or an index array) in canonical order and metres, not yet mirrored."""
        pos = np.array(self._raw[rows], dtype=float)  # a copy: the caller's array (or the file) is never modified
        if JOINT_ORDERS[self.order] != tuple(range(21)):
            pos = pos[:, list(JOINT_ORDERS[self.order])]
        if UNITS[self.units] != 1.0:
            pos *= UNITS[self.units]
        self._release()
        return pos

    def _release(self) -> None:
        # pages of a memory-mapped file count in the process's memory until dropped: drop them after each read
        mm = getattr(self._raw, "_mmap", None) or getattr(getattr(self._raw, "base", None), "_mmap", None)
        if mm is not None and hasattr(mm, "madvise"):
            mm.madvise(mmap.MADV_DONTNEED)

    def _blocks(self):
        for a in range(0, len(self._raw), BLOCK_FRAMES):
            yield a, self._prepared(slice(a, a + BLOCK_FRAMES))

    def _find_outliers(self, policy: str) -> np.ndarray:
        """(T, 21) True for keypoints farther than OUTLIER_FACTOR x the hand size from their frame's wrist (and,
        in a frame whose wrist is the glitch, for the wrist: then most of the hand is far from it)."""
        far = np.zeros(self.valid.shape, bool)
        if not np.isfinite(self.hand_size):
            return far
        first = None
        for a, pos in self._blocks():
            with np.errstate(invalid="ignore"):
                dist = np.linalg.norm(pos - pos[:, :1], axis=-1)
            f = (dist > OUTLIER_FACTOR * self.hand_size) & self.valid[a:a + len(pos)] & self.valid[a:a + len(pos), :1]
            wrist_bad = f[:, 1:].sum(axis=1) > 10
            f[wrist_bad] = False
            f[wrist_bad, 0] = True
            far[a:a + len(pos)] = f
            if f.any() and first is None:
                t, k = np.argwhere(f)[0]
                first = (a + int(t), int(k), float(dist[t, k]))
        if policy == "raise" and first:
            t, k, d = first
            what = f"{KEYPOINT_NAMES[k]!r} {d:.3g} m from the wrist" if k else "the wrist, far from the rest of the hand"
            raise InputError(
                f"{self.source}: outlier keypoints in {int(far.any(axis=1).sum())} frame(s) (first: frame {t}, "
                f"{what}; more than {OUTLIER_FACTOR:g}x the hand's size); pass outliers='drop' (command line: "
                "--outliers drop) to treat them as missing and skip those frames, or fix the data")
        return far

    def _check_side(self) -> None:
        ok = np.flatnonzero(self.valid[:, [0, 1, 5, 17]].all(axis=1))
        if not ok.size:
            return
        idx = np.unique(ok[np.linspace(0, ok.size - 1, min(ok.size, 4096)).astype(int)])  # a median: enough
        c = _chirality(self._validated(idx))  # one fancy-indexed read (a memory map reads only those frames)
        if np.isfinite(c) and c < -0.003:  # within 3 mm of the plane the cue is too weak to judge
            other = "left" if self.side == "right" else "right"
            raise InputError(f"side={self.side!r} but the keypoints are a {other} hand (the thumb's base is "
                             f"{-c * 1e3:.0f} mm behind the palm's plane instead of in front of it); pass "
                             f"side={other!r} (command line: --input-side {other})")

    def frames(self, a: int, b: int) -> np.ndarray:
        """Validated positions (b-a, 21, 3) of frames a..b-1: canonical order, metres, mirrored, NaN if invalid."""
        return self._validated(slice(a, b))

    def _validated(self, rows: slice | np.ndarray) -> np.ndarray:
        pos = self._prepared(rows)
        if self.side == "left":
            pos = pos @ self.mirror.T
        pos[~self.valid[rows]] = np.nan
        return pos

    def keypoints(self) -> HumanKeypoints:
        far = self.outliers
        return HumanKeypoints(read_only(self.frames(0, len(self)), None, copy=False), self.valid, self.side, read_only(self.mirror, None),
                              self.order, self.units, self.single, self.source, far if far.any() else None)


def as_keypoints(array, order: str = "mediapipe", side: str = "right", units: str = "m",
                 missing: str = "raise", check_side: bool = True, source: str = "array",
                 outliers: str = "raise") -> HumanKeypoints:
    """Validate an in-memory (21, 3) / (T, 21, 3) array into :class:`HumanKeypoints` (module docstring)."""
    return KeypointStream(np.asarray(array), order, side, units, missing, check_side, outliers, source).keypoints()


def load_keypoints(path, order: str = "mediapipe", key: str = "keypoints", side: str = "right",
                   units: str = "m", missing: str = "raise", check_side: bool = True,
                   outliers: str = "raise") -> HumanKeypoints:
    """Read keypoints from .npy / .npz / .json and validate them (module docstring).

    Raises UnknownNameError for an unknown order, side, unit, file format or key (listing the valid
    ones) and InputError for a missing file, a wrong shape, NaN, implausible units or the wrong side.
    """
    return open_keypoints(path, order, key, side, units, missing, check_side, outliers).keypoints()


def open_keypoints(path, order: str = "mediapipe", key: str = "keypoints", side: str = "right",
                   units: str = "m", missing: str = "raise", check_side: bool = True,
                   outliers: str = "raise") -> KeypointStream:
    """:func:`load_keypoints` as a :class:`KeypointStream`: ``.npy`` files (and arrays stored uncompressed in an
    ``.npz``, as np.savez writes them) are memory-mapped, so a long sequence is never all in memory."""
    if order not in JOINT_ORDERS:  # before reading: the error is about the call, not the file
        raise UnknownNameError("joint order", order, JOINT_ORDERS)
    p = Path(path)
    return KeypointStream(_read(p, key, mmap=True), order, side, units, missing, check_side, outliers, str(p))
