"""Annotation datasets: schema rows, split by object, failed grasps as rows, resume after SIGINT equal to an
uninterrupted build, the Ray engine on a local instance giving the same rows, and the reader commands (builds
with refinement: test_dataset_refined.py).

The grasps are the human hand model's power grasps on fitted handles (no ../shared); the mapping runs without
the object term (no per-object compile) and without MuJoCo, to keep the builds to seconds.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _dataset_support import assert_same_rows, handle_manifest, interrupt_after_shards, read_rows
from retarget.dataset import DatasetError, build_dataset, info, read_annotations, split_objects
from retarget.study import PipelineOptions

OPTS = PipelineOptions(object_term=False, mujoco=False)
HANDS, RULES = ["inspire"], ["A", "C"]
N_ROWS = (3 * 2 + 2) * 2  # (3 handles x 2 frames + the broken entry's 2 frames) x 2 rules


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    manifest = handle_manifest(root / "in", bad_mesh=True)
    rep = build_dataset(manifest, HANDS, root / "full", rules=RULES, workers=2, options=OPTS, shard_size=3,
                        progress=False)
    return manifest, root, rep


def test_split_is_by_object_8_5_to_1_5_and_independent_of_order():
    objs = [f"obj{i:02d}" for i in range(20)]
    s = split_objects(objs)
    assert sum(v == "test" for v in s.values()) == 3
    assert split_objects(objs[::-1]) == s
    assert split_objects(["only"]) == {"only": "train"}
    assert sum(v == "test" for v in split_objects(objs[:3]).values()) == 1
    with pytest.raises(Exception, match="test_fraction"):
        split_objects(objs, test_fraction=1.5)


def test_build_gives_one_row_per_grasp_hand_and_rule_with_the_schema(built):
    manifest, root, rep = built
    assert rep.complete and not rep.interrupted and rep.annotations == N_ROWS
    rows = read_rows(root / "full")
    assert len({r["annotation_id"] for r in rows}) == N_ROWS
    ok = [r for r in rows if r["status"] == "ok"]
    bad = [r for r in rows if r["object"] == "broken"]
    assert len(bad) == 4 and all(r["status"] == "failed" and r["reason"].startswith("validate:") for r in bad)
    assert ok, "no grasp of the handles mapped: " + "; ".join({r["reason"] for r in rows})
    for r in ok:
        assert len(r["q"]) == len(r["joint_names"]) and len(r["actuators"]) == 6  # inspire: 6 actuators
        assert np.linalg.norm(r["wrist_quat_wxyz"]) == pytest.approx(1.0) and r["wrist_quat_wxyz"][0] >= 0
        assert r["force_closure"] is not None and r["mujoco_passed"] is None  # validated; MuJoCo not asked
        assert np.isfinite(r["hull_penetration_mm"]) and r["keypoint_error_mm"] < 50
    # the pose in the object frame composes back to the world pose: T_world_object · T_object_wrist
    from scipy.spatial.transform import Rotation

    r = ok[0]
    pose = np.load(Path(manifest).parent / f"h{int(r['object'][-1])}" / "pose.npy").reshape(-1, 4, 4)[0]
    Rw = Rotation.from_quat(np.roll(r["wrist_quat_wxyz"], -1)).as_matrix()
    Ro = Rotation.from_quat(np.roll(r["object_wrist_quat_wxyz"], -1)).as_matrix()
    np.testing.assert_allclose(pose[:3, :3] @ Ro, Rw, atol=1e-9)
    np.testing.assert_allclose(pose[:3, :3] @ r["object_wrist_pos"] + pose[:3, 3], r["wrist_pos"], atol=1e-9)
    splits = {r["object"]: r["split"] for r in rows}
    assert splits == split_objects(splits)  # every row of an object in its object's split
    d = info(root / "full")
    assert d["annotations"] == N_ROWS and d["complete"] and d["by_status"]["failed"] >= 4


def test_rerun_skips_finished_shards_and_other_inputs_are_refused(built):
    manifest, root, rep = built
    again = build_dataset(manifest, HANDS, root / "full", rules=RULES, workers=1, options=OPTS, shard_size=3,
                          progress=False)
    assert again.built == 0 and again.skipped == rep.tasks and again.annotations == N_ROWS
    with pytest.raises(DatasetError, match="other inputs"):
        build_dataset(manifest, HANDS, root / "full", rules=["B"], options=OPTS, shard_size=3, progress=False)


@pytest.mark.slow
def test_sigint_then_resume_gives_the_rows_of_an_uninterrupted_build(built):
    manifest, root, _ = built
    out = root / "interrupted"
    cmd = [sys.executable, "-m", "retarget.cli", "dataset", "build", str(manifest), "--hands", *HANDS, "--rules",
           *RULES, "--out", str(out), "--workers", "2", "--shard-size", "1", "--no-mujoco", "--no-object-term"]
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    returncode, stderr = interrupt_after_shards(cmd, env, out, shards=2, timeout=300)
    assert returncode == 130, stderr[-2000:]
    assert "rerun the same command to resume" in stderr and "Traceback" not in stderr
    part = read_annotations(out).num_rows
    assert 0 < part < N_ROWS
    resumed = subprocess.run(cmd + ["--json"], env=env, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    rep = json.loads(resumed.stdout.strip().splitlines()[-1])
    assert rep["complete"] and rep["skipped"] >= 2 and rep["annotations"] == N_ROWS
    assert_same_rows(read_rows(out), read_rows(root / "full"))


def _descendants(pid: int) -> list[int]:
    out, stack = [], [pid]
    while stack:
        try:
            kids = [int(k) for k in Path(f"/proc/{stack.pop()}/task").glob("*/children") for k in k.read_text().split()]
        except OSError:
            kids = []
        out += kids
        stack += kids
    return out


@pytest.mark.slow
def test_a_killed_worker_loses_nothing(built):
    manifest, root, _ = built
    out = root / "killed"
    cmd = [sys.executable, "-m", "retarget.cli", "dataset", "build", str(manifest), "--hands", *HANDS, "--rules",
           *RULES, "--out", str(out), "--workers", "2", "--shard-size", "1", "--no-mujoco", "--no-object-term",
           "--json"]
    proc = subprocess.Popen(cmd, env={**os.environ, "MUJOCO_GL": "osmesa"}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    log = out / "done.log"
    deadline = time.time() + 300
    while time.time() < deadline and not (log.exists() and log.read_text().count("\n") >= 1):
        time.sleep(0.2)
    workers = [p for p in _descendants(proc.pid)
               if "spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")]
    assert workers and proc.poll() is None, "no worker to kill"
    os.kill(workers[0], signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr[-2000:]
    assert "a worker died" in stderr
    rep = json.loads(stdout.strip().splitlines()[-1])
    assert rep["complete"] and rep["annotations"] == N_ROWS
    assert_same_rows(read_rows(out), read_rows(root / "full"))


@pytest.mark.slow
def test_ray_engine_on_a_local_instance_gives_the_same_rows(built):
    ray = pytest.importorskip("ray", reason="Ray is the optional extra retarget[ray]")
    manifest, root, _ = built
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"MUJOCO_GL": "osmesa"}})
    try:
        rep = build_dataset(manifest, HANDS, root / "ray", rules=RULES, engine="ray", workers=2, options=OPTS,
                            shard_size=3, progress=False)
    finally:
        ray.shutdown()
    assert rep.complete and rep.annotations == N_ROWS
    assert_same_rows(read_rows(root / "ray"), read_rows(root / "full"))


def test_cli_info_show_and_bad_input(built, capsys):
    from retarget.cli import main

    _, root, _ = built
    assert main(["dataset", "info", str(root / "full"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["annotations"] == N_ROWS
    assert main(["dataset", "show", str(root / "full"), "--status", "failed", "--limit", "2"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 2 and all("failed" in line for line in out)
    assert main(["dataset", "info", str(root / "nothing")]) == 1
    assert "not a dataset folder" in capsys.readouterr().err


def test_shards_a_broken_pool_finished_but_never_returned_are_counted_once(tmp_path, monkeypatch):
    """A killed worker breaks the pool; a shard another worker wrote to disk in that moment has no result to
    collect. It is reported from its file, once, and not built again (otherwise the build reads incomplete)."""
    import concurrent.futures as cf
    from concurrent.futures.process import BrokenProcessPool
    from types import SimpleNamespace

    import pyarrow as pa
    import pyarrow.parquet as pq

    from retarget.dataset import build as build_mod

    (tmp_path / "shards").mkdir()

    def write_shard(task_id, statuses):
        pq.write_table(pa.table({"status": statuses}), tmp_path / "shards" / f"{task_id}.parquet")

    class Pool:
        made = 0

        def __init__(self, *args, **kwargs):
            Pool.made += 1
            self.broken = Pool.made == 1

        def submit(self, fn, out, task, options):
            fut = cf.Future()
            if self.broken:  # "a" reached the disk before the pool broke; "b" did not
                if task.id == "a":
                    write_shard("a", ["ok", "failed"])
                fut.set_exception(BrokenProcessPool("a worker died"))
            else:
                write_shard(task.id, ["ok"])
                fut.set_result((task.id, 1, 0, 0.1))
            return fut

        def shutdown(self, wait=True, cancel_futures=False):
            pass

    monkeypatch.setattr(cf, "ProcessPoolExecutor", Pool)
    reported = []
    build_mod._run_local(tmp_path, [SimpleNamespace(id="a"), SimpleNamespace(id="b")], None, 2,
                         lambda *r: reported.append(r))
    assert Pool.made == 2 and sorted(r[:3] for r in reported) == [("a", 2, 1), ("b", 1, 0)]
