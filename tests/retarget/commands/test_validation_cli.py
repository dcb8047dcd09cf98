"""`retarget validate`: one frame, all frames with a process pool, JSON fields, clear errors."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from _validation_support import PROBE_URDF, R_TIP
from retarget.cli import main


@pytest.fixture
def files(tmp_path):
    urdf = tmp_path / "probe.urdf"
    urdf.write_text(PROBE_URDF)
    mesh = tmp_path / "box.stl"
    trimesh.creation.box((0.04, 0.04, 0.04)).export(mesh)
    # three frames: the object 3 mm into the tip, touching at 1 mm, 2 cm away
    gaps = [-0.003, 0.001, 0.02]
    poses = np.stack([np.eye(4)] * 3)
    poses[:, 2, 3] = [0.05 + R_TIP + g + 0.02 for g in gaps]
    np.save(tmp_path / "poses.npy", poses)
    np.savez(tmp_path / "grasp.npz", q=np.zeros((3, 2)), T_world_wrist=np.stack([np.eye(4)] * 3),
             keypoint_error=np.zeros((3, 10)), converged=np.ones(3, bool), rule="C", hand="probe")
    return tmp_path, urdf, mesh


def run(capsys, *argv):
    code = main(["validate", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_one_frame_json_has_the_issue_fields(files, capsys):
    d, urdf, mesh = files
    code, out, _ = run(capsys, d / "grasp.npz", "--hand", urdf, "--object", mesh, "--object-pose", d / "poses.npy",
                       "--frame", 0, "--json", "--no-mujoco")
    assert code == 0
    r = json.loads(out)
    assert r["frame"] == 0 and r["force_closure"] is False and r["self_collision"] is False
    assert r["max_penetration_mm"] == pytest.approx(3.0, abs=0.2)
    assert r["penetration_volume_cm3"] == pytest.approx(np.pi * 0.003**2 * (3 * R_TIP - 0.003) / 3 * 1e6, rel=0.15)
    assert r["mujoco"] is None and r["contact_links"] == ["tip"]
    assert "fc_margin" in r


@pytest.mark.slow
def test_all_frames_with_two_workers_and_a_summary(files, capsys):
    d, urdf, mesh = files
    code, out, _ = run(capsys, d / "grasp.npz", "--hand", urdf, "--object", mesh, "--object-pose", d / "poses.npy",
                       "--all-frames", "--workers", 2, "--json", "--no-mujoco", "--out", d / "res.json")
    assert code == 0
    r = json.loads(out)
    assert [f["frame"] for f in r["frames"]] == [0, 1, 2]
    assert [f["n_contacts"] for f in r["frames"]] == [1, 1, 0]
    assert r["frames"][1]["max_penetration_mm"] == 0.0
    assert r["summary"]["frames"] == 3 and r["summary"]["errors"] == 0
    assert json.loads((d / "res.json").read_text()) == r


def test_text_output_and_clear_errors(files, capsys):
    d, urdf, mesh = files
    code, out, _ = run(capsys, d / "grasp.npz", "--hand", urdf, "--object", mesh, "--object-pose", d / "poses.npy",
                       "--frame", 1, "--no-mujoco")
    assert code == 0 and "force closure     False" in out and "mujoco            skipped" in out
    code, _, err = run(capsys, d / "grasp.npz", "--hand", urdf, "--object", mesh, "--no-mujoco")
    assert code == 1 and "holds 3 grasps: pass --frame I (0..2) or --all-frames" in err
    code, _, err = run(capsys, d / "grasp.npz", "--hand", urdf, "--object", mesh, "--frame", 7, "--no-mujoco")
    assert code == 1 and "out of range" in err
    big = d / "big.stl"
    trimesh.creation.box((100.0, 60.0, 180.0)).export(big)  # a bottle in millimetres
    code, _, err = run(capsys, d / "grasp.npz", "--hand", urdf, "--object", big, "--frame", 0, "--no-mujoco")
    assert code == 1 and "millimetres" in err
    np.savez(d / "bad.npz", q=np.zeros((1, 5)), T_world_wrist=np.eye(4)[None])
    code, _, err = run(capsys, d / "bad.npz", "--hand", urdf, "--object", mesh, "--no-mujoco")
    assert code == 1 and "q has 5 joints per frame but hand probe has 2" in err
    np.savez(d / "nokeys.npz", x=np.zeros(3))
    code, _, err = run(capsys, d / "nokeys.npz", "--hand", urdf, "--object", mesh, "--no-mujoco")
    assert code == 1 and "missing q, T_world_wrist" in err
    np.savez(d / "far.npz", q=np.array([[0.5, 0.0]]), T_world_wrist=np.eye(4)[None])
    code, _, err = run(capsys, d / "far.npz", "--hand", urdf, "--object", mesh, "--no-mujoco")
    assert code == 1 and "outside the joint limits" in err
