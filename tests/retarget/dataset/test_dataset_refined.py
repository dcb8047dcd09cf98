"""Annotation datasets of refined grasps (``--refine``: the settled configuration and the closed-loop MuJoCo
verdict as the row): the rows' refine_* columns, and a resumed build (a shard removed; SIGINT on the real DexMV
and YCB grasps) giving the rows of an uninterrupted one. Apart from tests/retarget/dataset/test_dataset.py (the
builds without refinement) so that the two files' minutes run on two workers (``--dist loadfile``).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from _dataset_support import assert_same_rows, handle_manifest, interrupt_after_shards, read_rows
from retarget.dataset import build_dataset, read_annotations
from retarget.refinement.dexmv import dexmv_manifest_entry
from retarget.study import PipelineOptions
from retarget.study.grasps import manifest_toml


@pytest.mark.slow
def test_refined_build_rows_carry_the_settled_annotation_and_resume_the_same(tmp_path):
    """``refine=True``: each row is the refined grasp (settled configuration, the closed-loop MuJoCo verdict,
    refine_* columns); a rebuild from a half-finished folder gives the same rows."""
    manifest = handle_manifest(tmp_path / "in", closures=(0.6, 0.7), frames=1)
    opts = PipelineOptions(object_term=False, mujoco=True, refine=True)
    rep = build_dataset(manifest, ["allegro"], tmp_path / "ref", rules=["C"], workers=1, options=opts, shard_size=1,
                        progress=False)
    assert rep.complete and rep.annotations == 2
    rows = read_rows(tmp_path / "ref")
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
    assert_same_rows(rows, read_rows(tmp_path / "ref"))


# the suite's longest test (every row refined twice, three CLI processes): its file starts first (tests/conftest.py)
@pytest.mark.slow(weight=150)
@pytest.mark.shared
def test_refined_real_grasps_interrupted_and_resumed_give_the_uninterrupted_rows(tmp_path):
    """The issue's set in small: DexMV frames (the bottle at its captured pose) and a human grasp the refinement
    stage makes with the hand model on a YCB scan, refined (closed-loop MuJoCo) on a built-in hand. SIGINT after
    the first of five shards, then the same command again: the rows of an uninterrupted build.

    Every row is refined twice, in two processes (the uninterrupted build, and the interrupted one or its
    resumption), so each costs twice: frames 40, 41 and 80 hold as refined on Allegro (a few seconds each) and
    frame 52 only after re-seats (~13 s), so the re-seat search is among what must come out the same."""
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
    dexmv = {**dexmv_manifest_entry(human, "40:41"), "frames": [40, 41, 52, 80]}
    manifest.write_text(manifest_toml([dexmv, mug_power]))
    base = [sys.executable, "-m", "retarget.cli", "dataset", "build", str(manifest), "--hands", "allegro", "--rules",
            "C", "--workers", "1", "--shard-size", "1", "--refine"]
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    full = subprocess.run(base + ["--out", str(tmp_path / "full"), "--json"], env=env, capture_output=True,
                          text=True, timeout=900)
    assert full.returncode == 0, full.stderr[-2000:]
    rows = read_rows(tmp_path / "full")
    assert len(rows) == 5 and all(r["refined"] for r in rows)
    assert {r["object"] for r in rows} == {"dexmv_mustard_bottle_centered", "025_mug"}
    assert sum(r["status"] == "ok" for r in rows) >= 4, [r["reason"] for r in rows]
    out = tmp_path / "interrupted"
    returncode, stderr = interrupt_after_shards(base + ["--out", str(out)], env, out, shards=1, timeout=600)
    assert returncode == 130 and "Traceback" not in stderr, stderr[-2000:]
    assert 0 < read_annotations(out).num_rows < 5  # the running shard and the two queued (one worker) finish
    resumed = subprocess.run(base + ["--out", str(out), "--json"], env=env, capture_output=True, text=True,
                             timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert json.loads(resumed.stdout.strip().splitlines()[-1])["complete"]
    assert_same_rows(read_rows(out), rows)
