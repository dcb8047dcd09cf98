"""The command line under bad input and faults: one line naming the problem and the fix, documented exit codes
(1 user error, 2 usage, 3 internal, 130 interrupted), outputs checked first and written atomically, `validate`
refusing another hand's grasp, numeric options range-checked, per-frame NaN and outliers."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from _fs_support import tiny_tmpfs
from conftest import shared_path
from hands.human.poses import closing_motion as synthetic_grasp
from retarget.cli import EXIT_INTERRUPTED, EXIT_USAGE, EXIT_USER, main


@pytest.fixture(scope="module")
def grasp_kp(tmp_path_factory):
    d = tmp_path_factory.mktemp("kp")
    k = synthetic_grasp(12)
    np.save(d / "kp.npy", k)
    return d / "kp.npy", k


def _cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _one_line(err: str) -> str:
    lines = [l for l in err.strip().splitlines() if l.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_bad_out_paths_fail_before_the_work(tmp_path, capsys, grasp_kp, monkeypatch):
    kp, _ = grasp_kp
    import retarget.mapping

    # the output is checked first: building a retargeter here would be a failure of the check (patched where the
    # command looks it up when it runs: its run() imports it from retarget.mapping)
    monkeypatch.setattr(retarget.mapping, "Retargeter", None)
    (tmp_path / "d").mkdir()
    cases = {
        tmp_path / "res.txt": "must end in .npz",
        tmp_path / "d": "is a folder",
        kp: "is the input file",
        tmp_path / "missing" / "r.npz": "does not exist; create it first",
    }
    for out, msg in cases.items():
        code, _, err = _cli(capsys, "map", kp, "--hand", "allegro", "--out", out)
        assert code == EXIT_USER and msg in _one_line(err), err
    assert not (tmp_path / "res.txt.npz").exists() and not (tmp_path / "d.npz").exists()
    assert np.load(kp).shape == (12, 21, 3)  # the input is untouched


def test_map_writes_exactly_out_and_in_chunks(tmp_path, capsys, grasp_kp):
    kp, k = grasp_kp
    from hands.robot import load_hand
    from retarget.mapping import Retargeter

    out = tmp_path / "r.npz"
    code, stdout, err = _cli(capsys, "map", kp, "--hand", "allegro", "--out", out, "--json", "--chunk", 5)
    assert code == 0, err
    s = json.loads(stdout)
    assert s["frames"] == 12
    # the streamed file and summary are the per-chunk results at one scale for the whole sequence
    rt = Retargeter(load_hand("allegro"), "C")
    scale = rt.resolve_scale(k)
    parts = [rt.map_sequence(k[a:a + 5], scale=scale) for a in (0, 5, 10)]
    with np.load(out) as z:
        assert z["q"].shape == (12, 16) and z["converged"].shape == (12,) and str(z["hand"]) == "allegro"
        assert sorted(z.files) == sorted(parts[0].npz_arrays())
        for name in ("q", "keypoint_error", "T_world_wrist"):
            np.testing.assert_allclose(z[name], np.concatenate([getattr(p, name) for p in parts]), rtol=1e-9,
                                       atol=1e-12)
        np.testing.assert_array_equal(z["converged"], np.concatenate([p.converged for p in parts]))
        np.testing.assert_allclose(s["mean_keypoint_error_mm"], z["keypoint_error"].mean() * 1e3, rtol=1e-9)
        np.testing.assert_allclose(s["max_keypoint_error_mm"], z["keypoint_error"].max() * 1e3, rtol=1e-9)
        assert s["failed_frames"] == np.flatnonzero(~z["converged"]).tolist()
        assert s["converged_fraction"] == pytest.approx(z["converged"].mean())
    # one chunk gives what the library gives for the whole sequence (same summary keys)
    code, stdout, err = _cli(capsys, "map", kp, "--hand", "allegro", "--json")
    whole = rt.map_sequence(k).summary()
    one = json.loads(stdout)
    assert set(one) == set(whole)
    for key in ("frames", "converged_fraction", "failed_frames", "scale"):
        assert one[key] == whole[key]
    assert one["mean_keypoint_error_mm"] == pytest.approx(whole["mean_keypoint_error_mm"], rel=1e-9)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]


def test_ctrl_c_leaves_no_partial_file_and_says_how_far(tmp_path, capsys, grasp_kp, monkeypatch):
    kp, _ = grasp_kp
    from retarget.mapping import Retargeter

    out = tmp_path / "r.npz"
    out.write_bytes(b"previous result")
    calls = []
    real = Retargeter.map_sequence

    def interrupted(self, *a, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(self, *a, **kw)

    monkeypatch.setattr(Retargeter, "map_sequence", interrupted)
    code, _, err = _cli(capsys, "map", kp, "--hand", "allegro", "--out", out, "--chunk", 4)
    line = _one_line(err)
    assert code == EXIT_INTERRUPTED and "after 4 of 12 frames" in line and "not written" in line
    assert out.read_bytes() == b"previous result"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]


@pytest.mark.parametrize("args, msg", [
    (["--smoothness", "nan"], "not finite"),
    (["--smoothness", "-1"], "outside"),
    (["--scale", "1e9"], "outside"),
    (["--scale", "inf"], "not finite"),
    (["--frames", "abc"], "START:STOP"),
    (["--chunk", "0"], "outside"),
])
def test_numeric_options_are_usage_errors(capsys, grasp_kp, args, msg):
    kp, _ = grasp_kp
    with pytest.raises(SystemExit) as e:
        main(["map", str(kp), "--hand", "allegro", *args])
    assert e.value.code == EXIT_USAGE
    err = capsys.readouterr().err
    assert args[0] in err and msg in err and "Traceback" not in err


def test_empty_frame_range_is_named(capsys, grasp_kp):
    kp, _ = grasp_kp
    code, _, err = _cli(capsys, "map", kp, "--hand", "allegro", "--frames", "50:60")
    assert code == EXIT_USER and "--frames 50:60 selects no frame" in _one_line(err) and "12 frame(s)" in err


def test_missing_keep_and_outliers(tmp_path, capsys, grasp_kp):
    _, k = grasp_kp
    occluded = k.copy()
    occluded[3, 8] = np.nan
    np.save(tmp_path / "occ.npy", occluded)
    code, _, err = _cli(capsys, "map", tmp_path / "occ.npy", "--hand", "allegro")
    assert code == EXIT_USER and "--missing keep" in _one_line(err)  # the hint names a real flag
    code, stdout, err = _cli(capsys, "map", tmp_path / "occ.npy", "--hand", "allegro", "--missing", "keep",
                             "--json", "--out", tmp_path / "occ.npz")
    assert code == 0, err
    assert 3 in json.loads(stdout)["failed_frames"]
    from retarget.mapping.result import STATUS_NAMES

    with np.load(tmp_path / "occ.npz") as z:
        skipped = z["status"] == STATUS_NAMES.index("skipped_nonfinite_input")
        assert skipped.tolist() == [t == 3 for t in range(12)]  # only the occluded frame, reported per frame
    glitch = k.copy()
    glitch[5, 12] = [1e3, 0.0, 0.0]  # 1 km: the 1e6 mm outlier of the issue
    np.save(tmp_path / "glitch.npy", glitch)
    code, _, err = _cli(capsys, "map", tmp_path / "glitch.npy", "--hand", "allegro")
    line = _one_line(err)
    assert code == EXIT_USER and "outlier" in line and "frame 5" in line and "--outliers drop" in line
    code, stdout, err = _cli(capsys, "map", tmp_path / "glitch.npy", "--hand", "allegro", "--outliers", "drop",
                             "--json")
    assert code == 0, err
    s = json.loads(stdout)
    assert s["input_outlier_frames"] == [5] and 5 in s["failed_frames"]
    assert s["max_keypoint_error_mm"] is not None
    assert s["max_keypoint_error_mm"] < 100  # the glitch no longer reaches the summary (it was 10,632,169 mm)


def test_hints_name_real_flags(tmp_path, capsys, grasp_kp):
    _, k = grasp_kp
    left = k * np.array([-1.0, 1.0, 1.0])
    np.save(tmp_path / "left.npy", left)
    code, _, err = _cli(capsys, "map", tmp_path / "left.npy", "--hand", "allegro")
    assert code == EXIT_USER and "--input-side left" in _one_line(err)
    np.save(tmp_path / "mm.npy", k * 1000)
    code, _, err = _cli(capsys, "map", tmp_path / "mm.npy", "--hand", "allegro")
    assert code == EXIT_USER and "--units mm" in _one_line(err)
    inf = k.copy()
    inf[2, 4, 0] = np.inf
    np.save(tmp_path / "inf.npy", inf)
    code, _, err = _cli(capsys, "map", tmp_path / "inf.npy", "--hand", "allegro")
    assert code == EXIT_USER and "inf" in _one_line(err) and "NaN (missing" not in err


def test_debug_shows_the_traceback(tmp_path, capsys):
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 truncated")
    code, _, err = _cli(capsys, "map", tmp_path / "bad.npz", "--hand", "allegro")
    assert code == EXIT_USER and "bad.npz" in _one_line(err)
    code, _, err = _cli(capsys, "--debug", "map", tmp_path / "bad.npz", "--hand", "allegro")
    assert code == EXIT_USER and "Traceback" in err
    code, _, err = _cli(capsys, "map", tmp_path / "bad.npz", "--hand", "allegro", "--debug")
    assert code == EXIT_USER and "Traceback" in err


def test_os_errors_are_one_line(tmp_path, capsys, monkeypatch, grasp_kp):
    kp, _ = grasp_kp
    import errno

    import hands.fileio

    def full(*a, **kw):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "r.npz"))

    monkeypatch.setattr(hands.fileio.NpzStream, "_commit", full)
    code, _, err = _cli(capsys, "map", kp, "--hand", "allegro", "--out", tmp_path / "r.npz")
    line = _one_line(err)
    assert code == EXIT_USER and "No space left on device" in line and "r.npz" in line and "free space" in line
    assert list(tmp_path.iterdir()) == []


def test_unexpected_errors_are_one_line_exit_3(capsys, monkeypatch, grasp_kp):
    kp, _ = grasp_kp
    import retarget.commands.map as map_cmd

    def bug(*a, **kw):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(map_cmd, "select_frames", bug)
    code, _, err = _cli(capsys, "map", kp, "--hand", "allegro")
    assert code == 3 and "internal error (ZeroDivisionError: a bug)" in _one_line(err) and "--debug" in err


# ------------------------------------------------------------------------------------------------ validate
def _box_mesh(path):
    import trimesh

    trimesh.creation.box(extents=(0.06, 0.06, 0.06)).export(path)
    return path


def _mid_q(hand, t=0.3):
    lo, hi = hand.lower, hand.upper
    return (lo + t * (hi - lo))[None]


def _grasp_file(path, hand, q, names=None, hand_name=None):
    T = len(q)
    W = np.tile(np.eye(4), (T, 1, 1))
    W[:, 2, 3] = -0.15
    np.savez(path, q=q, T_world_wrist=W, joint_names=np.array(names or list(hand.joint_names)),
             hand=np.array(hand_name or hand.name))
    return path


def test_validate_refuses_another_hand_and_maps_by_name(tmp_path, capsys):
    from hands.robot import load_hand

    mesh = _box_mesh(tmp_path / "box.stl")
    shadow, allegro = load_hand("shadow"), load_hand("allegro")
    g = _grasp_file(tmp_path / "shadow.npz", shadow, _mid_q(shadow))
    code, _, err = _cli(capsys, "validate", g, "--hand", "inspire", "--object", mesh, "--no-mujoco")
    line = _one_line(err)
    assert code == EXIT_USER and "grasp of hand shadow" in line and "--hand shadow" in line
    g = _grasp_file(tmp_path / "allegro.npz", allegro, _mid_q(allegro))
    code, _, err = _cli(capsys, "validate", g, "--hand", "leap", "--object", mesh, "--no-mujoco")
    assert code == EXIT_USER and "--hand allegro" in _one_line(err)  # 16 joints each: the count alone passed
    q = _mid_q(allegro)
    names = list(allegro.joint_names)
    code, straight, err = _cli(capsys, "validate", _grasp_file(tmp_path / "a.npz", allegro, q), "--hand", "allegro",
                               "--object", mesh, "--no-mujoco", "--json")
    assert code == 0, err
    rev = _grasp_file(tmp_path / "rev.npz", allegro, q[:, ::-1], names=names[::-1])
    code, reordered, err = _cli(capsys, "validate", rev, "--hand", "allegro", "--object", mesh, "--no-mujoco", "--json")
    assert code == 0 and "mapped by name" in err
    a, b = json.loads(straight), json.loads(reordered)
    assert a["n_contacts"] == b["n_contacts"] and a["max_penetration_mm"] == pytest.approx(b["max_penetration_mm"])


def test_validate_refuses_nan_frames_one_by_one(tmp_path, capsys):
    from hands.robot import load_hand

    allegro = load_hand("allegro")
    mesh = _box_mesh(tmp_path / "box.stl")
    q = np.repeat(_mid_q(allegro), 3, axis=0)
    q[1] = np.nan
    g = _grasp_file(tmp_path / "g.npz", allegro, q)
    code, _, err = _cli(capsys, "validate", g, "--hand", "allegro", "--object", mesh, "--no-mujoco", "--frame", 1)
    line = _one_line(err)
    assert code == EXIT_USER and "frame 1 has NaN" in line and "0, 2" in line
    code, out, err = _cli(capsys, "validate", g, "--hand", "allegro", "--object", mesh, "--no-mujoco", "--frame", 2,
                          "--json", "--out", tmp_path / "v.json")
    assert code == 0, err
    assert json.loads((tmp_path / "v.json").read_text())["frame"] == 2
    code, out, err = _cli(capsys, "validate", g, "--hand", "allegro", "--object", mesh, "--no-mujoco",
                          "--all-frames", "--json")
    assert code == 0, err
    frames = json.loads(out)["frames"]
    assert "error" in frames[1] and "error" not in frames[0] and "error" not in frames[2]
    code, _, err = _cli(capsys, "validate", g, "--hand", "allegro", "--object", mesh, "--no-mujoco", "--frame", 0,
                        "--out", tmp_path / "v.txt")
    assert code == EXIT_USER and "must end in .json" in _one_line(err)


def test_validate_numeric_options(capsys, tmp_path):
    for args in (["--mu", "nan"], ["--mu", "0"], ["--voxel", "1e-9"], ["--cone-edges", "1"], ["--workers", "0"]):
        with pytest.raises(SystemExit) as e:
            main(["validate", str(tmp_path / "g.npz"), "--hand", "allegro", "--object", "x.stl", *args])
        assert e.value.code == EXIT_USAGE and args[0] in capsys.readouterr().err


def test_real_dexmv_object_in_mm_hint(tmp_path, capsys):
    """An object mesh in millimetres: the hint names --object-units, a flag `map` has."""
    import trimesh

    mesh = trimesh.load(shared_path("data", "human", "dexmv_mustard_bottle_centered.obj"), force="mesh")
    mesh.apply_scale(1000.0)
    mesh.export(tmp_path / "bottle_mm.stl")
    np.save(tmp_path / "kp.npy", synthetic_grasp(2))
    np.save(tmp_path / "pose.npy", np.eye(4))
    code, _, err = _cli(capsys, "map", tmp_path / "kp.npy", "--hand", "allegro", "--object", tmp_path / "bottle_mm.stl",
                        "--object-pose", tmp_path / "pose.npy")
    assert code == EXIT_USER and "--object-units mm" in _one_line(err)


def test_map_on_a_full_disk_keeps_the_previous_result(tmp_path, capsys, grasp_kp):
    """`retarget map --out` on a 64 kB tmpfs that is nearly full: one line, exit 1, the old result intact."""
    kp, _ = grasp_kp
    with tiny_tmpfs(tmp_path / "tiny") as mnt:
        out = mnt / "r.npz"
        out.write_bytes(b"previous result")
        fd = os.open(mnt / "filler", os.O_WRONLY | os.O_CREAT)  # fill the disk, unbuffered
        try:
            while os.write(fd, b"\0" * 1024):
                pass
        except OSError:
            pass
        os.ftruncate(fd, os.fstat(fd).st_size - 4096)  # leave 4 kB: the folder probe passes, the result does not fit
        os.close(fd)
        code, _, err = _cli(capsys, "map", kp, "--hand", "allegro", "--out", out)
        line = _one_line(err)
        assert code == EXIT_USER and "No space left on device" in line and "free space" in line
        assert out.read_bytes() == b"previous result"
        assert sorted(p.name for p in mnt.iterdir()) == ["filler", "r.npz"]
