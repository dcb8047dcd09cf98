"""Human grasps as inputs of studies and datasets: keypoints, object mesh, object pose, category, intent.

A manifest (TOML or JSON) lists grasp groups; each group is one keypoints file and, optionally, the object it
touches, and expands to one :class:`GraspInput` per selected frame::

    [[grasp]]
    name = "dexmv_mustard"                  # grasp ids are "<name>/<frame>"
    keypoints = "human/dexmv_relocate_mustard.npz"   # relative to the manifest's folder
    key = "keypoints_cam"                   # array inside an .npz (default "keypoints")
    frames = "40:53"                        # START:STOP, a list of frames, or one int (default: every frame)
    object = "human/dexmv_mustard_bottle_centered.obj"
    T_world_object = "human/dexmv_relocate_mustard.npz:mustard_pose_cam"   # one pose, or one per keypoint frame
    gravity_dir = "-object_z"               # or [gx, gy, gz] in the keypoints' frame (default [0, 0, -1])
    category = "bottle"
    intent = "hold"
    # optional: order ("mediapipe"), units ("m"), side ("right"), object_units ("m")

``gravity_dir = "-object_z"`` says gravity points along the object's −z axis in each frame's pose (an object
standing upright in its own frame, such as the DexMV bottle in a camera frame). ``T_world_object`` is the object's
pose in the keypoints' frame ("world"); manifests of 0.1 call it ``object_pose``, still read for one release
(:data:`MANIFEST_KEY_ALIASES`). :func:`manifest_toml` writes entries back as TOML.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hands.fileio import check_input_file, read_json, read_toml

from ..errors import RetargetError

GROUP_KEYS = ("name", "keypoints", "key", "frames", "object", "T_world_object", "gravity_dir", "category", "intent",
              "order", "units", "side", "object_units")


MANIFEST_KEY_ALIASES = {"object_pose": "T_world_object"}  # 0.1 name -> current name; read for one release


class GraspInputError(RetargetError):
    """A manifest or grasp input that cannot be used (names the file, the entry and the valid choices)."""


@dataclass(frozen=True)
class GraspInput:
    """One human grasp: (21,3) keypoints (metres, MediaPipe order, right hand) in a world frame, the object mesh
    and its pose ``T_world_object`` in that frame (None: no object), gravity's direction there."""

    id: str
    keypoints: np.ndarray
    object_path: str | None = None
    T_world_object: np.ndarray | None = None
    object_units: str = "m"
    category: str = ""
    intent: str = ""
    gravity_dir: tuple[float, float, float] = (0.0, 0.0, -1.0)

    def __post_init__(self) -> None:
        for name in ("keypoints", "T_world_object"):
            v = getattr(self, name)
            if v is not None:
                v = np.array(v, dtype=float)
                v.setflags(write=False)
                object.__setattr__(self, name, v)

    @property
    def object_name(self) -> str:
        """The mesh's name: its stem, or its folder's name for a dataset's generic file name (YCB's
        ``<id>/textured.obj``), so the split by object and the tables tell objects apart."""
        from transfer.objects import mesh_name  # deferred: trimesh (not at the manifest reader's import)

        return mesh_name(self.object_path) if self.object_path else ""


def _frames(spec, n: int, where: str) -> list[int]:
    if spec is None:
        return list(range(n))
    if isinstance(spec, int):
        out = [spec]
    elif isinstance(spec, str) and ":" in spec:
        a, _, b = spec.partition(":")
        try:
            out = list(range(n))[slice(int(a) if a else None, int(b) if b else None)]
        except ValueError:
            raise GraspInputError(f"{where}: frames {spec!r} is not START:STOP") from None
    elif isinstance(spec, list) and all(isinstance(f, int) for f in spec):
        out = list(spec)
    else:
        raise GraspInputError(f"{where}: frames must be START:STOP, a list of ints or an int, got {spec!r}")
    bad = [f for f in out if not 0 <= f < n]
    if bad or not out:
        raise GraspInputError(f"{where}: frames {bad or spec!r} not in the file's frames 0..{n - 1}")
    return out


def _path(base: Path, p: str) -> str:
    q = Path(p).expanduser()
    return str(q if q.is_absolute() else base / q)


def expand_group(entry: dict, base: Path, where: str) -> list[GraspInput]:
    """The grasps of one manifest entry (paths relative to ``base``)."""
    from hands.human import load_keypoints  # deferred: casadi, scipy, tqdm

    entry = resolve_manifest_aliases(entry, where)
    unknown = sorted(set(entry) - set(GROUP_KEYS))
    if unknown:
        raise GraspInputError(f"{where}: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(GROUP_KEYS)}")
    if "keypoints" not in entry:
        raise GraspInputError(f"{where}: needs 'keypoints' (a keypoints file)")
    kp_path = _path(base, entry["keypoints"])
    kp = load_keypoints(kp_path, order=entry.get("order", "mediapipe"), key=entry.get("key", "keypoints"),
                        side=entry.get("side", "right"), units=entry.get("units", "m"))
    K = np.asarray(kp.positions)
    K = K[None] if K.ndim == 2 else K
    frames = _frames(entry.get("frames"), len(K), where)
    name = str(entry.get("name") or Path(kp_path).stem)
    obj = entry.get("object")
    poses = None
    if obj is not None:
        obj = _path(base, obj)
        if not Path(obj).is_file():
            raise GraspInputError(f"{where}: object mesh not found: {obj}")
        if "T_world_object" not in entry:
            raise GraspInputError(f"{where}: 'object' needs 'T_world_object' (its pose in the keypoints' frame)")

        from transfer.objects import read_pose_spec  # deferred: trimesh

        poses = read_pose_spec(_path(base, str(entry["T_world_object"])))  # FILE[:KEY]
        if len(poses) != 1 and len(poses) < len(K):
            raise GraspInputError(f"{where}: {len(poses)} object poses for {len(K)} keypoint frames; "
                                  "give one pose or one per frame")
    g_spec = entry.get("gravity_dir", [0.0, 0.0, -1.0])
    if g_spec != "-object_z":
        g = np.asarray(g_spec, dtype=float) if not isinstance(g_spec, str) else np.zeros(0)
        if g.shape != (3,) or not np.all(np.isfinite(g)) or np.linalg.norm(g) < 1e-9:
            raise GraspInputError(f"{where}: gravity_dir must be [gx, gy, gz] or \"-object_z\", got {g_spec!r}")
    elif poses is None:
        raise GraspInputError(f"{where}: gravity_dir \"-object_z\" needs an object and its pose")
    out = []
    for f in frames:
        T = None if poses is None else np.asarray(poses[0] if len(poses) == 1 else poses[f])
        g = -T[:3, 2] if g_spec == "-object_z" else np.asarray(g_spec, float) / np.linalg.norm(g_spec)
        out.append(GraspInput(f"{name}/{f}", K[f], obj, T, entry.get("object_units", "m"),
                              str(entry.get("category", "")), str(entry.get("intent", "")),
                              tuple(float(v) for v in g)))
    return out


def resolve_manifest_aliases(entry: dict, where: str) -> dict:
    """A manifest entry under the current key names: a 0.1 name (:data:`MANIFEST_KEY_ALIASES`) becomes its new one;
    both at once is an error."""
    out = dict(entry)
    for old, new in MANIFEST_KEY_ALIASES.items():
        if old in out:
            if new in out:
                raise GraspInputError(f"{where}: give {new!r} or its old name {old!r}, not both")
            out[new] = out.pop(old)
    return out


def manifest_toml(entries: list[dict]) -> str:
    """TOML text of manifest entries (one ``[[grasp]]`` table each; values strings, numbers or lists of numbers),
    which :func:`read_manifest` reads back."""
    lines = []
    for e in entries:
        # a JSON string, number or list of numbers is the same value in TOML (basic strings share JSON's escapes)
        lines += ["[[grasp]]", *(f"{k} = {json.dumps(v)}" for k, v in e.items()), ""]
    return "\n".join(lines)


def read_manifest(path) -> list[dict]:
    """The grasp entries of a TOML (``[[grasp]]`` tables) or JSON (``{"grasp": [...]}`` or a list) manifest."""
    path = Path(path)
    check_input_file(path, "manifest", GraspInputError)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        data = read_toml(path, GraspInputError, "manifest", max_bytes=None)
    elif suffix == ".json":
        data = read_json(path, GraspInputError, "manifest")
    else:
        raise GraspInputError(f"manifest {path}: unknown format {path.suffix!r}; valid: .toml, .json")
    entries = data if isinstance(data, list) else data.get("grasp") if isinstance(data, dict) else None
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        raise GraspInputError(f"manifest {path}: expected a non-empty list of grasp tables under 'grasp'")
    return entries


def load_grasps(path) -> list[GraspInput]:
    """Every grasp of a manifest, in manifest then frame order; ids must be unique."""
    path = Path(path)
    out: list[GraspInput] = []
    for i, entry in enumerate(read_manifest(path)):
        out += expand_group(entry, path.parent, f"{path} grasp[{i}]")
    ids = [g.id for g in out]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise GraspInputError(f"manifest {path}: duplicate grasp ids {dup[:5]}: give each entry its own 'name'")
    return out
