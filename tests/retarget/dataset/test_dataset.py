"""Annotation datasets: schema rows, split by object, failed grasps as rows, resume after SIGINT equal to an
uninterrupted build, the Ray engine on a local instance giving the same rows, and the reader commands.

The grasps are the human hand model's power grasps on fitted handles (no ../shared); the mapping runs without
the object term (no per-object compile) and without MuJoCo, to keep the builds to seconds.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _dataset_support import handle_manifest
from retarget.dataset import DatasetError, build_dataset, info, read_annotations, split_objects
from retarget.refinement.dexmv import dexmv_manifest_entry
from retarget.study import PipelineOptions
from retarget.study.grasps import manifest_toml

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


def _rows(folder) -> list[dict]:
    return read_annotations(folder).to_pylist()


def assert_same_rows(a: list[dict], b: list[dict]) -> None:
    """Same annotations (ids, strings, flags exactly; numbers to 1e-6 relative, NaN where NaN); wall times aside."""
    assert [r["annotation_id"] for r in a] == [r["annotation_id"] for r in b]
    for ra, rb in zip(a, b):
        for k, va in ra.items():
            vb = rb[k]
            if k == "seconds":
                continue
            if isinstance(va, float) or isinstance(vb, float):
                assert (math.isnan(va) and math.isnan(vb)) or va == pytest.approx(vb, rel=1e-6, abs=1e-9), (k, ra["annotation_id"])
            elif isinstance(va, list) and va and isinstance(va[0], float):
                np.testing.assert_allclose(va, vb, rtol=1e-6, atol=1e-9, err_msg=f"{k} {ra['annotation_id']}")
            else:
                assert va == vb, (k, ra["annotation_id"], va, vb)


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
    rows = _rows(root / "full")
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


def _interrupt_after_shards(cmd, env, out, shards: int, timeout: float) -> tuple[int, str]:
    """Run a ``dataset build`` command, send SIGINT once ``shards`` shards are logged done; (exit code, stderr).

    The build starts with SIGINT's default action whatever this process inherited: a suite launched as a
    background job of a non-interactive shell (``cmd &``) ignores SIGINT, and its children would too."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    log = out / "done.log"
    deadline = time.time() + timeout
    while time.time() < deadline and not (log.exists() and log.read_text().count("\n") >= shards):
        time.sleep(0.2)
    assert proc.poll() is None, "the build ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=timeout)
    return proc.returncode, stderr


@pytest.mark.slow
def test_sigint_then_resume_gives_the_rows_of_an_uninterrupted_build(built):
    manifest, root, _ = built
    out = root / "interrupted"
    cmd = [sys.executable, "-m", "retarget.cli", "dataset", "build", str(manifest), "--hands", *HANDS, "--rules",
           *RULES, "--out", str(out), "--workers", "2", "--shard-size", "1", "--no-mujoco", "--no-object-term"]
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    returncode, stderr = _interrupt_after_shards(cmd, env, out, shards=2, timeout=300)
    assert returncode == 130, stderr[-2000:]
    assert "rerun the same command to resume" in stderr and "Traceback" not in stderr
    part = read_annotations(out).num_rows
    assert 0 < part < N_ROWS
    resumed = subprocess.run(cmd + ["--json"], env=env, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    rep = json.loads(resumed.stdout.strip().splitlines()[-1])
    assert rep["complete"] and rep["skipped"] >= 2 and rep["annotations"] == N_ROWS
    assert_same_rows(_rows(out), _rows(root / "full"))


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
    assert_same_rows(_rows(out), _rows(root / "full"))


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
    assert_same_rows(_rows(root / "ray"), _rows(root / "full"))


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


@pytest.mark.slow
def test_refined_build_rows_carry_the_settled_annotation_and_resume_the_same(tmp_path):
    """``refine=True``: each row is the refined grasp (settled configuration, the closed-loop MuJoCo verdict,
    refine_* columns); a rebuild from a half-finished folder gives the same rows."""
    manifest = handle_manifest(tmp_path / "in", closures=(0.6, 0.7), frames=1)
    opts = PipelineOptions(object_term=False, mujoco=True, refine=True)
    rep = build_dataset(manifest, ["allegro"], tmp_path / "ref", rules=["C"], workers=1, options=opts, shard_size=1,
                        progress=False)
    assert rep.complete and rep.annotations == 2
    rows = _rows(tmp_path / "ref")
    for r in rows:
        assert r["refined"] is True and r["refine_status"] in ("held", "not_held", "no_contact"), r["reason"]
        assert r["refine_held"] == (r["refine_status"] == "held") and r["refine_attempts"] >= 1
        assert r["mujoco_passed"] == r["refine_held"]  # the refinement's execution is the MuJoCo verdict
        # the row's status is the refinement's: ok when held (whatever the mapping's tolerance said)
        assert (r["status"] == "ok") == r["refine_held"], (r["status"], r["reason"])
        assert r["status"] == "ok" or r["reason"].startswith("refine: ")
        assert r["refine_strategy"] and np.isfinite(r["refine_tip_displacement_mm"])
        if r["refine_held"]:
            assert np.isfinite(r["refine_settled_fc_margin"]) and r["passed"] in (True, False)
    assert any(r["refine_held"] for r in rows), [r["reason"] for r in rows]
    # a half-finished folder (one shard removed) resumes to the same rows
    shards = sorted((tmp_path / "ref" / "shards").glob("*.parquet"))
    shards[-1].unlink()
    rep2 = build_dataset(manifest, ["allegro"], tmp_path / "ref", rules=["C"], workers=1, options=opts,
                         shard_size=1, progress=False)
    assert rep2.skipped == 1 and rep2.built == 1
    assert_same_rows(rows, _rows(tmp_path / "ref"))


@pytest.mark.slow
@pytest.mark.shared
def test_refined_real_grasps_interrupted_and_resumed_give_the_uninterrupted_rows(tmp_path):
    """The issue's set in small: DexMV contact frames (the bottle at its captured pose) and a human grasp the
    refinement stage makes with the hand model on a YCB scan, refined (closed-loop MuJoCo) on a built-in hand.
    SIGINT after the first of five shards, then the same command again: the rows of an uninterrupted build."""
    from conftest import shared_path

    human = shared_path("data", "human")
    mug = shared_path("data", "objects", "ycb", "025_mug", "textured.obj")
    from transfer.grasp_synthesis import synthesize_grasp
    from transfer.objects import load_object

    g = synthesize_grasp(load_object(mug), "power")
    np.save(tmp_path / "mug_kp.npy", np.asarray(g.keypoints)[None])
    np.save(tmp_path / "eye.npy", np.eye(4))
    manifest = tmp_path / "real.toml"
    mug_power = {"name": "mug_power", "keypoints": str(tmp_path / "mug_kp.npy"), "object": str(mug),
                 "T_world_object": str(tmp_path / "eye.npy"), "gravity_dir": [0.0, 0.0, -1.0], "category": "mug",
                 "intent": "use"}
    manifest.write_text(manifest_toml([dexmv_manifest_entry(human, "44:48"), mug_power]))
    base = [sys.executable, "-m", "retarget.cli", "dataset", "build", str(manifest), "--hands", "allegro", "--rules",
            "C", "--workers", "1", "--shard-size", "1", "--refine"]
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    full = subprocess.run(base + ["--out", str(tmp_path / "full"), "--json"], env=env, capture_output=True,
                          text=True, timeout=900)
    assert full.returncode == 0, full.stderr[-2000:]
    rows = _rows(tmp_path / "full")
    assert len(rows) == 5 and all(r["refined"] for r in rows)
    assert {r["object"] for r in rows} == {"dexmv_mustard_bottle_centered", "025_mug"}
    assert sum(r["status"] == "ok" for r in rows) >= 4, [r["reason"] for r in rows]
    out = tmp_path / "interrupted"
    returncode, stderr = _interrupt_after_shards(base + ["--out", str(out)], env, out, shards=1, timeout=600)
    assert returncode == 130 and "Traceback" not in stderr, stderr[-2000:]
    assert 0 < read_annotations(out).num_rows < 5  # the running shard and the two queued (one worker) finish
    resumed = subprocess.run(base + ["--out", str(out), "--json"], env=env, capture_output=True, text=True,
                             timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert json.loads(resumed.stdout.strip().splitlines()[-1])["complete"]
    assert_same_rows(_rows(out), rows)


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
