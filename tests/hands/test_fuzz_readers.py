"""Fuzz of the file readers and the CLI: >= 1,000 generated bad files per reader (a seeded corpus: truncations,
byte flips, random bytes, wrong dtypes and shapes, object arrays, lying headers, deep nesting) must each end
in the package's own error (or a valid result), never another exception; a few real CLI runs on bad files
must print one line and leave no output file."""
from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from hands.errors import HandsError
from retarget.errors import RetargetError
from transfer.errors import TransferError

N_FILES = 1000
PACKAGE_ERRORS = (HandsError, RetargetError, TransferError)


def _npy_bytes(a, allow_pickle=False) -> bytes:
    b = io.BytesIO()
    np.save(b, a, allow_pickle=allow_pickle)
    return b.getvalue()


def _npz_bytes(**arrays) -> bytes:
    b = io.BytesIO()
    np.savez(b, **arrays)
    return b.getvalue()


def _random_array(rng):
    kind = rng.integers(8)
    shape = tuple(int(s) for s in rng.integers(0, 25, size=rng.integers(0, 4)))
    if kind == 0:
        return np.array([{"a": 1}, None], dtype=object)
    if kind == 1:
        return np.array(["x"] * max(1, int(np.prod(shape))))
    if kind == 2:
        return (rng.normal(size=shape) + 1j).astype(complex)
    if kind == 3:
        return rng.choice([np.nan, np.inf, -np.inf, 1e300, 0.0], size=(int(rng.integers(1, 4)), 21, 3))
    if kind == 4:
        return rng.normal(size=(int(rng.integers(0, 3)), 21, 3)) * 10.0 ** rng.integers(-6, 7)
    if kind == 5:
        return rng.integers(-5, 5, size=shape).astype(np.int8)
    if kind == 6:
        return np.zeros((0, 4, 4))
    return rng.normal(size=shape)


def _mutate(rng, data: bytes) -> bytes:
    b = bytearray(data)
    op = rng.integers(6)
    if op == 0 or not b:  # truncate
        return bytes(b[: int(rng.integers(0, max(len(b), 1)))])
    if op == 1:  # flip bytes
        for i in rng.integers(0, len(b), size=int(rng.integers(1, 9))):
            b[i] = int(rng.integers(256))
        return bytes(b)
    if op == 2:  # random bytes
        return rng.bytes(int(rng.integers(0, 400)))
    if op == 3:  # insert junk
        i = int(rng.integers(0, len(b)))
        return bytes(b[:i] + rng.bytes(int(rng.integers(1, 50))) + b[i:])
    if op == 4:  # lie in the .npy header about the shape (a header promising terabytes)
        return bytes(b).replace(b"'shape': (", b"'shape': (99999999999, ", 1)
    return b""


def _corpus(rng, valid: list[bytes], structured, n=N_FILES):
    for i in range(n):
        if i % 3 == 0 and structured is not None:
            yield structured(rng)
        else:
            yield _mutate(rng, valid[i % len(valid)])


def _fuzz(tmp_path, name: str, files, read, minimum: int = N_FILES) -> dict:
    """Write each corpus entry to tmp_path/name and read it; return counts of outcomes."""
    path = tmp_path / name
    outcomes = {"ok": 0, "error": 0}
    for data in files:
        # unlink first: rewriting a file in place makes ext4 flush it (auto_da_alloc), 50x slower
        path.unlink(missing_ok=True)
        path.write_bytes(data)
        try:
            read(path)
            outcomes["ok"] += 1
        except PACKAGE_ERRORS as exc:
            assert str(exc).strip(), "an error without a message"
            outcomes["error"] += 1
        except Exception as exc:  # noqa: BLE001 - the point of the fuzz: show the input that escaped
            pytest.fail(f"{name}: {type(exc).__name__}: {exc} on input {data[:120]!r} ({len(data)} bytes)")
    assert sum(outcomes.values()) >= minimum
    return outcomes


@pytest.fixture(scope="module")
def hand_kp():
    from hands.human.poses import closing_motion as synthetic_grasp

    return synthetic_grasp(3)


def test_fuzz_keypoint_readers(tmp_path, hand_kp):
    from hands.human import load_keypoints

    rng = np.random.default_rng(12)
    valid_npy = [_npy_bytes(hand_kp), _npy_bytes(hand_kp[0]), _npy_bytes(hand_kp.astype(np.float32))]
    o = _fuzz(tmp_path, "k.npy", _corpus(rng, valid_npy, lambda r: _npy_bytes(_random_array(r), True)),
              load_keypoints)
    assert o["ok"] > 0 and o["error"] > N_FILES // 2
    valid_npz = [_npz_bytes(keypoints=hand_kp), _npz_bytes(keypoints=hand_kp, other=np.zeros(3))]

    def npz(r):
        b = io.BytesIO()
        with zipfile.ZipFile(b, "w") as z:
            z.writestr("keypoints.npy", _npy_bytes(_random_array(r), True) if r.random() < 0.7 else r.bytes(30))
        return b.getvalue()

    _fuzz(tmp_path, "k.npz", _corpus(rng, valid_npz, npz), load_keypoints)
    valid_json = [json.dumps(hand_kp.tolist()).encode(),
                  json.dumps({"keypoints": [[{"x": p[0], "y": p[1], "z": p[2]} for p in hand_kp[0]]]}).encode()]

    def js(r):
        k = int(r.integers(5))
        if k == 0:
            return b"[" * int(r.integers(500, 5000)) + b"]" * int(r.integers(0, 5000))
        if k == 1:
            return json.dumps({"keypoints": [[{"x": "a", "y": None}]]}).encode()
        if k == 2:
            return json.dumps([[1, 2], [3]]).encode()
        if k == 3:
            return r.bytes(int(r.integers(0, 100)))
        a = _random_array(r)
        return json.dumps(np.real(a).tolist() if a.dtype.kind == "c" else a.tolist() if r.random() < 0.5
                          else {"x": 1}).encode()

    _fuzz(tmp_path, "k.json", _corpus(rng, valid_json, js), load_keypoints)


def test_fuzz_pose_and_grasp_readers(tmp_path):
    from retarget.validation.batch import load_grasp_file
    from transfer.objects import read_poses

    rng = np.random.default_rng(13)
    poses = np.tile(np.eye(4), (3, 1, 1))
    _fuzz(tmp_path, "p.npy", _corpus(rng, [_npy_bytes(poses), _npy_bytes(poses[0, :3])],
                                     lambda r: _npy_bytes(_random_array(r), True)), read_poses)
    _fuzz(tmp_path, "p.npz", _corpus(rng, [_npz_bytes(pose=poses)],
                                     lambda r: _npz_bytes(pose=_random_array(r))), read_poses)
    text = "\n".join(" ".join(map(str, row)) for row in np.eye(4)).encode()

    def txt(r):
        rows = r.integers(0, 6)
        return "\n".join(" ".join(str(v) for v in r.choice(["1", "0", "nan", "inf", "x", "1e999", "", ","],
                                                             size=int(r.integers(0, 17)))) for _ in range(rows)).encode()

    _fuzz(tmp_path, "p.txt", _corpus(rng, [text, text.replace(b" ", b",")], txt), read_poses)
    grasp = _npz_bytes(q=np.zeros((2, 16)), T_world_wrist=np.tile(np.eye(4), (2, 1, 1)), hand=np.array("allegro"))
    _fuzz(tmp_path, "g.npz", _corpus(rng, [grasp], lambda r: _npz_bytes(q=_random_array(r),
                                                                           T_world_wrist=_random_array(r))),
          load_grasp_file)


def test_fuzz_toml_readers(tmp_path):
    from hands.fileio import read_toml
    from hands.robot.description_io import description_path, load_description
    from retarget.joint_mapping.matrix import MAPPING_DIR

    rng = np.random.default_rng(14)
    desc = description_path("allegro").read_bytes()

    def toml(r):
        k = int(r.integers(4))
        if k == 0:
            return b"a = " + b"[" * int(r.integers(100, 3000)) + b"]" * int(r.integers(0, 3000))
        if k == 1:
            return b"".join(b"[%s]\n" % (b".".join([b"x"] * int(r.integers(1, 400)))) for _ in range(3))
        if k == 2:  # a valid TOML with a wrong value in the description
            lines = desc.split(b"\n")
            i = int(r.integers(len(lines)))
            lines[i] = lines[i].split(b"=")[0] + b"= " + r.choice([b"1", b"'x'", b"[]", b"{}", b"nan", b"-inf"])
            return b"\n".join(lines)
        return r.bytes(int(r.integers(0, 300)))

    _fuzz(tmp_path, "d.toml", _corpus(rng, [desc], toml), load_description)
    mapping = (MAPPING_DIR / "inspire.toml").read_bytes()
    from hands.robot import load_hand
    from retarget.joint_mapping.matrix import load_mapping

    inspire = load_hand("inspire")
    _fuzz(tmp_path, "m.toml", _corpus(rng, [mapping], toml), lambda p: load_mapping(p, inspire))
    _fuzz(tmp_path, "t.toml", _corpus(rng, [mapping, desc], toml), read_toml)


@pytest.mark.slow
def test_fuzz_mesh_readers(tmp_path):
    import trimesh

    from transfer.objects import load_object
    from transfer.parts import convex_decomposition

    rng = np.random.default_rng(15)
    box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    valid = {ext: box.export(file_type=ext[1:]) for ext in (".obj", ".stl", ".ply")}
    valid = {k: v.encode() if isinstance(v, str) else v for k, v in valid.items()}

    def mesh(r):
        V = r.normal(size=(int(r.integers(0, 8)), 3)) * 10.0 ** r.integers(-4, 4)
        F = r.integers(-1, 9, size=(int(r.integers(0, 6)), 3))
        return ("\n".join(f"v {a} {b} {c}" for a, b, c in V) + "\n"
                + "\n".join(f"f {a} {b} {c}" for a, b, c in F)).encode()

    counts = {"ok": 0, "error": 0}  # one reader, three formats: N_FILES bad meshes in all
    for ext, data in valid.items():
        o = _fuzz(tmp_path, f"m{ext}", _corpus(rng, [data], mesh if ext == ".obj" else None, N_FILES // 3 + 1),
                  load_object, minimum=N_FILES // 3)
        counts = {k: counts[k] + o[k] for k in counts}
    assert sum(counts.values()) >= N_FILES and counts["error"] > N_FILES // 2
    _fuzz(tmp_path, "c.obj", _corpus(rng, [valid[".obj"]], mesh), lambda p: convex_decomposition(p, decompose="hull"))


@pytest.mark.parametrize("case", ["empty_npz", "not_zip", "object_npy", "deep_json", "binary_toml", "empty_pose",
                                  "deep_toml_mapping", "dir_keypoints"])
def test_cli_on_bad_files_prints_one_line(tmp_path, case, hand_kp, capsys):
    kp = tmp_path / "kp.npy"
    np.save(kp, hand_kp)
    out = tmp_path / "out.npz"
    args = {
        "empty_npz": lambda: ((tmp_path / "e.npz").write_bytes(b""), ["map", tmp_path / "e.npz"])[1],
        "not_zip": lambda: ((tmp_path / "n.npz").write_bytes(b"hello"), ["map", tmp_path / "n.npz"])[1],
        "object_npy": lambda: (np.save(tmp_path / "o.npy", np.array([None]), allow_pickle=True),
                               ["map", tmp_path / "o.npy"])[1],
        "deep_json": lambda: ((tmp_path / "d.json").write_text("[" * 100000), ["map", tmp_path / "d.json"])[1],
        "binary_toml": lambda: ((tmp_path / "h.toml").write_bytes(bytes(range(256)) * 40),
                                ["map", kp, "--hand", tmp_path / "h.toml"])[1],
        "empty_pose": lambda: ((tmp_path / "p.txt").write_text(""),
                               ["map", kp, "--object-pose", tmp_path / "p.txt"])[1],
        "deep_toml_mapping": lambda: ((tmp_path / "m.toml").write_text("a = " + "[" * 3000 + "]" * 3000),
                                      ["map", kp, "--hand", "inspire", "--method", "linear", "--mapping",
                                       tmp_path / "m.toml"])[1],
        "dir_keypoints": lambda: ((tmp_path / "dir.npy").mkdir(), ["map", tmp_path / "dir.npy"])[1],
    }[case]()
    if "--hand" not in args:
        args += ["--hand", "inspire"]
    argv = [*map(str, args), "--out", str(out)]
    if case in ("empty_npz", "binary_toml"):  # two as a user runs them (a process); the rest in-process (fast)
        r = subprocess.run([sys.executable, "-m", "retarget.cli", *argv], capture_output=True, text=True, timeout=300)
        code, stderr = r.returncode, r.stderr
    else:
        from retarget.cli import main

        code, stderr = main(argv), capsys.readouterr().err
    lines = [l for l in stderr.splitlines() if l.strip()]
    assert code == 1 and len(lines) == 1 and "Traceback" not in stderr, stderr
    assert lines[0].startswith("retarget map: error:")
    assert not out.exists()
