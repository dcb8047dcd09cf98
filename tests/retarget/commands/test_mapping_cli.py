"""`retarget map`: the CLI contract (JSON summary keys, OUT.npz contents), on real and synthetic data."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import shared_path


def _run(*args):
    return subprocess.run([sys.executable, "-m", "retarget.cli", "map", *args], capture_output=True, text=True,
                          timeout=600)


def test_map_dexmv_with_object_writes_npz_and_json(tmp_path):
    k = shared_path("data", "human", "dexmv_relocate_mustard.npz")
    mesh = shared_path("data", "human", "dexmv_mustard_bottle_centered.obj")
    z = np.load(k)
    frames = slice(50, 56)
    np.savez(tmp_path / "kp.npz", keypoints=z["keypoints_cam"][frames])
    np.save(tmp_path / "pose.npy", z["mustard_pose_cam"][frames])
    out = tmp_path / "out.npz"
    r = _run(str(tmp_path / "kp.npz"), "--hand", "schunk_svh", "--rule", "C", "--wrist", "free", "--object", str(mesh),
             "--object-pose", str(tmp_path / "pose.npy"), "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for key in ("frames", "converged_fraction", "mean_keypoint_error_mm", "max_keypoint_error_mm", "ms_per_frame",
                "mean_max_penetration_mm", "mean_target_shift_mm", "mean_capture_error_mm"):
        assert key in s, key
    assert s["frames"] == 6
    assert s["mean_target_shift_mm"] > 5  # these frames are deep in the bottle: the targets were corrected
    with np.load(out) as o:
        assert o["q"].shape == (6, 20)
        assert o["T_world_wrist"].shape == (6, 4, 4)
        np.testing.assert_array_equal(o["wrist_pose"], o["T_world_wrist"])  # the 0.1 name, for one release
        assert o["keypoint_error"].shape[0] == 6 and o["converged"].shape == (6,)
        assert str(o["rule"]) == "C" and str(o["hand"]) == "schunk_svh"
        assert len(o["joint_names"]) == 20
        assert o["target_shift"].shape == o["keypoint_error"].shape == o["capture_error"].shape


@pytest.mark.slow
def test_map_rejects_millimetres_and_mismatched_poses(tmp_path):
    k = np.zeros((3, 21, 3))
    k[:, :, 2] = np.linspace(0, 180.0, 21)  # a 180 mm hand given as metres
    np.save(tmp_path / "mm.npy", k)
    r = _run(str(tmp_path / "mm.npy"), "--hand", "allegro")
    assert r.returncode == 1 and "'mm'" in r.stderr
    np.save(tmp_path / "mm_ok.npy", np.load(shared_path("data", "human", "mediapipe_right_621.npz"))["keypoints"][:3] * 1e3)
    r = _run(str(tmp_path / "mm_ok.npy"), "--hand", "allegro", "--units", "mm", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["frames"] == 3
    z = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))
    np.savez(tmp_path / "kp.npz", keypoints=z["keypoints_cam"][:4])
    np.save(tmp_path / "pose.npy", z["mustard_pose_cam"][:5])
    mesh = shared_path("data", "human", "dexmv_mustard_bottle_centered.obj")
    r = _run(str(tmp_path / "kp.npz"), "--hand", "allegro", "--object", str(mesh), "--object-pose",
             str(tmp_path / "pose.npy"))
    assert r.returncode == 1 and "5 poses for 4 keypoint frames" in r.stderr
    r = _run(str(tmp_path / "kp.npz"), "--hand", "robotiq")
    assert r.returncode == 1 and "schunk_svh" in r.stderr  # lists the valid hands


def test_map_object_mesh_that_is_open_or_flat(tmp_path):
    """An open scan maps through its convex hull (the model the penetration term uses); a flat one is refused."""
    import trimesh

    from retarget.mapping import ConvexParts

    box = trimesh.creation.box((0.08, 0.06, 0.2))
    top = np.flatnonzero(box.face_normals[:, 2] > 0.9)
    open_box = trimesh.Trimesh(box.vertices, np.delete(box.faces, top, axis=0), process=False)
    assert not open_box.is_watertight
    a, b = ConvexParts.from_meshes([open_box]), ConvexParts.from_meshes([box])
    p = np.random.default_rng(0).uniform(-0.15, 0.15, (500, 3))
    np.testing.assert_allclose(a.signed_distance(p), b.signed_distance(p), atol=1e-12)
    flat = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]])
    flat.export(tmp_path / "flat.obj")
    k = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))["keypoints_cam"][:2]
    np.save(tmp_path / "kp.npy", k)
    np.save(tmp_path / "pose.npy", np.eye(4))
    r = _run(str(tmp_path / "kp.npy"), "--hand", "allegro", "--object", str(tmp_path / "flat.obj"),
             "--object-pose", str(tmp_path / "pose.npy"))
    assert r.returncode == 1 and "no volume" in r.stderr, r.stderr
