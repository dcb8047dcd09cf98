"""hands.fileio: atomic writes (the old file survives every failure), streamed .npz, output-path checks."""
from __future__ import annotations

import os

import numpy as np
import pytest

from _fs_support import tiny_tmpfs
from hands.errors import HandsError, InputError
from hands.fileio import (
    NpzStream,
    OutputPathError,
    atomic_write,
    check_output_path,
    read_npy,
    read_npz,
    read_toml,
    save_npz,
    write_text,
)


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".part") or ".part" in p.name)


def test_save_npz_writes_exactly_the_path_given(tmp_path):
    save_npz(tmp_path / "res.data", {"a": np.arange(3)})  # no ".npz" appended
    assert (tmp_path / "res.data").is_file() and not (tmp_path / "res.data.npz").exists()
    with np.load(tmp_path / "res.data") as z:
        np.testing.assert_array_equal(z["a"], np.arange(3))


def test_failed_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "out.json"
    write_text(p, "old\n")
    for exc in (RuntimeError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with atomic_write(p, "w") as f:
                f.write("half of the new con")
                raise exc
        assert p.read_text() == "old\n"
        assert _leftovers(tmp_path) == []
    write_text(p, "new\n")
    assert p.read_text() == "new\n"
    assert oct(p.stat().st_mode & 0o777) != oct(0o600)  # the umask's mode, not mkstemp's private one


def test_npz_stream_reads_back_like_savez(tmp_path):
    rng = np.random.default_rng(0)
    q = rng.normal(size=(1003, 7))
    W = rng.normal(size=(1003, 4, 4))
    with NpzStream(tmp_path / "s.npz") as w:
        for a in range(0, 1003, 100):
            w.append(q=q[a:a + 100], T_world_wrist=W[a:a + 100], converged=q[a:a + 100, 0] > 0)
        w.put(hand=np.array("allegro"), joint_names=np.array(["j0", "j1"]))
    with np.load(tmp_path / "s.npz", allow_pickle=False) as z:
        np.testing.assert_array_equal(z["q"], q)
        np.testing.assert_array_equal(z["T_world_wrist"], W)
        np.testing.assert_array_equal(z["converged"], q[:, 0] > 0)
        assert str(z["hand"]) == "allegro" and list(z["joint_names"]) == ["j0", "j1"]
    assert _leftovers(tmp_path) == []


def test_npz_stream_interrupted_leaves_the_old_file(tmp_path):
    p = tmp_path / "s.npz"
    save_npz(p, {"q": np.ones(2)})
    with pytest.raises(KeyboardInterrupt):
        with NpzStream(p) as w:
            w.append(q=np.zeros((10, 3)))
            raise KeyboardInterrupt
    with np.load(p) as z:
        np.testing.assert_array_equal(z["q"], np.ones(2))
    assert _leftovers(tmp_path) == []
    with pytest.raises(ValueError, match="does not continue"):
        with NpzStream(p) as w:
            w.append(q=np.zeros((10, 3)))
            w.append(q=np.zeros((10, 4)))


def test_output_path_checks(tmp_path):
    (tmp_path / "in.npz").write_bytes(b"x")
    ok = check_output_path(tmp_path / "r.npz", (".npz",))
    assert ok == tmp_path / "r.npz"
    cases = {
        tmp_path / "res.txt": "must end in .npz",
        tmp_path: "is a folder",
        tmp_path / "in.npz": "is the input file",
        tmp_path / "no" / "such" / "r.npz": "does not exist; create it first",
        tmp_path / "in.npz" / "r.npz": "does not exist",  # a file where a folder should be
    }
    for path, msg in cases.items():
        with pytest.raises(OutputPathError, match=msg) as e:
            check_output_path(path, (".npz",), inputs=[tmp_path / "in.npz"])
        assert isinstance(e.value, HandsError) and "--out" in str(e.value)


def test_full_disk_leaves_the_previous_file_intact(tmp_path):
    """A 64 kB tmpfs: the new result does not fit; the previous result must survive byte for byte."""
    with tiny_tmpfs(tmp_path / "tiny") as mnt:
        p = mnt / "res.npz"
        save_npz(p, {"q": np.arange(1000.0)})  # 8 kB: fits
        before = p.read_bytes()
        with pytest.raises(OSError) as e:
            save_npz(p, {"q": np.zeros(20000)})  # 160 kB: does not
        assert e.value.errno == 28  # ENOSPC
        assert p.read_bytes() == before
        assert _leftovers(mnt) == []
        with pytest.raises(OSError):
            with NpzStream(p) as w:
                for _ in range(30):
                    w.append(q=np.zeros((100, 10)))
        assert p.read_bytes() == before and sorted(os.listdir(mnt)) == ["res.npz"]


def test_readers_name_the_file(tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.arange(1000.0))
    bad.write_bytes(bad.read_bytes()[:200])  # truncated
    with pytest.raises(InputError, match="bad.npy.*truncated"):
        read_npy(bad)
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(InputError, match="Python objects"):
        read_npy(tmp_path / "obj.npy")
    (tmp_path / "x.npz").write_bytes(b"not a zip at all")
    with pytest.raises(InputError, match="x.npz: not readable as a NumPy .npz"):
        read_npz(tmp_path / "x.npz")
    with pytest.raises(InputError, match="is a folder"):
        read_npz(tmp_path)
    (tmp_path / "deep.toml").write_text("a = " + "[" * 3000 + "]" * 3000 + "\n")
    with pytest.raises(InputError, match="deep.toml"):
        read_toml(tmp_path / "deep.toml")
    (tmp_path / "bin.toml").write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError, match="not a text file"):
        read_toml(tmp_path / "bin.toml")
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.truncate(10 << 20)
    with pytest.raises(InputError, match="10.0 MB"):
        read_toml(big)


def test_decomposition_cache_heals_a_corrupt_entry(tmp_path, monkeypatch):
    import sys
    import types

    import trimesh

    from transfer.parts import coacd_parts

    monkeypatch.setenv("RETARGET_CACHE_DIR", str(tmp_path / "cache"))  # only the decomposition cache is used here
    m = trimesh.creation.box(extents=(0.04, 0.03, 0.02))
    # The cache is under test, not CoACD: a stand-in module. (Importing the real coacd before Pinocchio's first
    # URDF load breaks that load in the same process: "The XML stream does not contain a valid URDF model".)
    runs = []
    fake = types.SimpleNamespace(set_log_level=lambda level: None, Mesh=lambda V, F: (V, F),
                                 run_coacd=lambda mesh, **kw: runs.append(1) or [(m.vertices, m.faces)])
    monkeypatch.setitem(sys.modules, "coacd", fake)
    first = coacd_parts(m.vertices, m.faces)
    (entry,) = (tmp_path / "cache" / "coacd").iterdir()
    entry.write_bytes(entry.read_bytes()[:100])  # a torn write from an older version, a full disk...
    with pytest.warns(RuntimeWarning, match="corrupt.*rebuilding"):
        again = coacd_parts(m.vertices, m.faces)
    assert len(runs) == 2  # rebuilt once
    assert len(again) == len(first)
    for (v1, f1), (v2, f2) in zip(first, again):
        np.testing.assert_allclose(v1, v2, atol=1e-9)
    assert [p.name for p in (tmp_path / "cache" / "coacd").iterdir()] == [entry.name]
    with np.load(entry) as z:  # rebuilt: a readable entry again
        assert int(z["n"]) == len(first)
    # an unwritable cache costs the decomposition next time, says so, and leaves nothing behind
    monkeypatch.setenv("RETARGET_CACHE_DIR", str(entry))  # a file where the folder should be
    with pytest.warns(RuntimeWarning, match="could not cache"):
        coacd_parts(m.vertices + 0.001, m.faces)
