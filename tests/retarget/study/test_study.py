"""The rule study and its inputs: manifests (errors name the entry and the valid choices), the paper's metrics
(hull penetration measured, not assumed), the aggregate table, the outputs and the `study`/`demo` commands."""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from _dataset_support import handle_manifest
from conftest import shared_path
from retarget.study import GraspInputError, PipelineOptions, aggregate, load_grasps, run_study
from retarget.study.handle import closed_hand, handle_for


def test_manifest_expands_frames_and_resolves_paths(tmp_path):
    grasps = load_grasps(handle_manifest(tmp_path, frames=3))
    assert [g.id for g in grasps[:3]] == ["handle0/0", "handle0/1", "handle0/2"] and len(grasps) == 9
    g = grasps[4]
    assert g.object_name == "handle1" and g.category == "grip" and g.intent == "hold"
    assert g.keypoints.shape == (21, 3) and not g.keypoints.flags.writeable
    assert g.T_world_object.shape == (4, 4) and g.gravity_dir == (0.0, 0.0, -1.0)


@pytest.mark.parametrize("extra, message", [
    ('colour = "red"', "unknown key.*colour.*valid keys"),
    ('frames = "5:9"', "frames .* not in the file's frames 0..1"),
    ('gravity_dir = "down"', "gravity_dir must be"),
])
def test_manifest_errors_name_the_entry_and_the_choices(tmp_path, extra, message):
    path = handle_manifest(tmp_path, closures=(0.6,))
    text = path.read_text()
    key = extra.split(" =")[0]
    lines = [line for line in text.splitlines() if not line.startswith(key + " =")]
    path.write_text("\n".join(lines) + "\n" + extra + "\n")
    with pytest.raises(GraspInputError, match=message):
        load_grasps(path)


def test_manifest_reads_the_old_object_pose_key_for_one_release(tmp_path):
    """0.1 manifests call T_world_object ``object_pose`` (MANIFEST_KEY_ALIASES): the same grasps; both at once fail."""
    path = handle_manifest(tmp_path, closures=(0.6,))
    new = load_grasps(path)
    text = path.read_text()
    assert "T_world_object = " in text
    path.write_text(text.replace("T_world_object = ", "object_pose = "))
    old = load_grasps(path)
    assert [g.id for g in old] == [g.id for g in new]
    assert all(np.array_equal(a.T_world_object, b.T_world_object) for a, b in zip(old, new))
    path.write_text(text.replace("T_world_object = ", 'object_pose = "h0/pose.npy"\nT_world_object = '))
    with pytest.raises(GraspInputError, match="not both"):
        load_grasps(path)


def test_manifest_toml_is_read_back(tmp_path):
    from retarget.study.grasps import manifest_toml, read_manifest

    entries = [{"name": "a \"b\"", "frames": "0:2", "gravity_dir": [0.0, 0.0, -1.0], "units": "m"},
               {"name": "c\\d", "frames": 3}]
    (tmp_path / "m.toml").write_text(manifest_toml(entries))
    assert read_manifest(tmp_path / "m.toml") == entries


def test_manifest_missing_mesh_and_format(tmp_path):
    path = handle_manifest(tmp_path, closures=(0.6,))
    path.write_text(path.read_text().replace("h0/handle0.obj", "h0/nothing.obj"))
    with pytest.raises(GraspInputError, match="object mesh not found"):
        load_grasps(path)
    (tmp_path / "m.yaml").write_text("x")
    with pytest.raises(GraspInputError, match="valid: .toml, .json"):
        load_grasps(tmp_path / "m.yaml")


def test_handle_touches_the_hand_and_nothing_is_inside():
    from hands.human.model import keypoint_radii

    k = closed_hand(0.6)
    radius, T = handle_for(k)
    d = k - T[:3, 3]
    axis = T[:3, 2]
    gap = np.linalg.norm(d - np.outer(d @ axis, axis), axis=1) - keypoint_radii() - radius
    idx = [6, 7, 8, 10, 11, 12, 14, 15, 16, 18, 19, 20, 0, 5, 9, 13, 17]
    assert gap[idx].min() > -1e-3  # nothing inside (grid step 0.5 mm)
    assert np.sum(gap[idx] < 2e-3) >= 2  # and it touches: the largest circle is held by 2+ keypoints
    assert 0.01 < radius < 0.05


def test_hull_penetration_is_zero_away_and_positive_inside():
    import trimesh

    from hands.robot import load_hand
    from retarget.study.metrics import max_hull_penetration
    from transfer.objects import object_from_mesh

    hand = load_hand("inspire")
    box = object_from_mesh(trimesh.creation.box((0.04, 0.04, 0.04)), name="box")
    q = hand.neutral_q()
    far = np.eye(4)
    far[:3, 3] = [1.0, 0.0, 0.0]
    assert max_hull_penetration(hand, q, np.eye(4), box, far) == 0.0
    # the box centred on the hand's palm geometry: buried at least a few mm
    palm = hand.collision_poses(q)[0][2][:3, 3]
    at = np.eye(4)
    at[:3, 3] = palm
    assert max_hull_penetration(hand, q, np.eye(4), box, at) > 0.005


def test_aggregate_rates_and_means():
    base = {"hand": "h", "rule": "A", "status": "ok", "converged": True, "hull_penetration_mm": 2.0,
            "keypoint_error_mm": 4.0, "force_closure": True, "fc_margin": 0.1, "max_penetration_mm": 1.0,
            "mujoco_passed": None, "passed": True}
    rows = [base, {**base, "converged": False, "hull_penetration_mm": 4.0, "force_closure": False,
                   "status": "failed", "passed": False, "fc_margin": float("nan")},
            {**base, "rule": "C"}]
    t = {r["rule"]: r for r in aggregate(rows)}
    assert t["A"]["grasps"] == 2 and t["A"]["convergence_rate"] == 0.5 and t["A"]["failed"] == 1
    assert t["A"]["avg_max_hull_penetration_mm"] == 3.0 and t["A"]["force_closure_rate"] == 0.5
    assert t["A"]["fc_margin"] == pytest.approx(0.1) and math.isnan(t["A"]["mujoco_pass_rate"])
    assert t["C"]["grasps"] == 1


@pytest.mark.slow
def test_study_on_handles_writes_table_csv_and_plot(tmp_path):
    grasps = load_grasps(handle_manifest(tmp_path / "in", closures=(0.6,), frames=2))
    res = run_study(["inspire"], ["A", "C"], grasps, PipelineOptions(object_term=False, mujoco=False),
                    progress=False)
    assert len(res.rows) == 4 and [(r["hand"], r["rule"]) for r in res.table] == [("inspire", "A"), ("inspire", "C")]
    paths = res.write(tmp_path / "out")
    with open(paths["table"]) as f:
        table = list(csv.DictReader(f))
    assert len(table) == 2 and 0.0 <= float(table[0]["convergence_rate"]) <= 1.0
    assert "| inspire | C |" in paths["markdown"].read_text()
    assert paths["plot"].stat().st_size > 10_000
    for r in res.table:  # the numbers are the rows' own
        rs = [x for x in res.rows if x["rule"] == r["rule"]]
        assert r["avg_max_hull_penetration_mm"] == pytest.approx(np.mean([x["hull_penetration_mm"] for x in rs]))


@pytest.mark.slow
@pytest.mark.shared
def test_study_command_on_the_dexmv_grasp(tmp_path, capsys):
    from retarget.cli import main

    human = shared_path("data", "human")
    code = main(["study", "--hands", "schunk_svh", "--rules", "C", "--keypoints",
                 str(human / "dexmv_relocate_mustard.npz"), "--key", "keypoints_cam", "--frames", "45:47",
                 "--object", str(human / "dexmv_mustard_bottle_centered.obj"), "--object-pose",
                 f"{human / 'dexmv_relocate_mustard.npz'}:mustard_pose_cam", "--gravity-dir=-object_z",
                 "--no-object-term", "--no-mujoco", "--out", str(tmp_path), "--json"])
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    (row,) = d["table"]
    assert row["grasps"] == 2 and row["convergence_rate"] == 1.0
    # the keypoint-only mapping goes into the bottle (the capture is up to 30 mm inside it): a measured depth
    assert 1.0 < row["avg_max_hull_penetration_mm"] < 60.0
    assert (tmp_path / "study.png").exists()


def test_study_and_demo_bad_input_are_one_line(capsys):
    from retarget.cli import main

    assert main(["study"]) == 1
    assert "give a MANIFEST" in capsys.readouterr().err
    assert main(["demo", "--hands", "robotiq"]) == 1
    err = capsys.readouterr().err
    assert "unknown built-in hand" in err and "shadow" in err and "Traceback" not in err
    # a rule typo stops before any grasp runs (not a dataset of failed rows)
    assert main(["dataset", "build", "m.toml", "--hands", "shadow", "--rules", "Z", "--out", "x"]) == 1
    assert "unknown rule 'Z' for shadow; valid rules: A, B, C" in capsys.readouterr().err


@pytest.mark.slow
def test_demo_shows_and_names_its_pictures(tmp_path, capsys):
    from retarget.cli import main

    assert main(["demo", "--hands", "inspire", "--rules", "C", "--no-mujoco", "--out",
                 str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "inspire" in out and "pictures:" in out
    named = [line.strip() for line in out.splitlines() if line.startswith("  ")]
    assert named and all((tmp_path / p.split("/")[-1]).exists() for p in named)
    assert (tmp_path / "inspire.png").stat().st_size > 10_000 and (tmp_path / "inspire_C.html").exists()


@pytest.mark.slow
def test_demo_refines_each_grasp_onto_the_handle(tmp_path, capsys):
    """By default the demo refines the mapped grasp (closed-loop MuJoCo) and reports the settled grasp; the JSON
    rows carry the refinement's status, strategy and verdict."""
    import json

    from retarget.cli import main

    assert main(["demo", "--hands", "allegro", "--rules", "C", "--no-pictures", "--json", "--out",
                 str(tmp_path)]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert len(rows) == 1 and rows[0]["refined"] is True
    r = rows[0]
    assert r["refine_status"] in ("held", "not_held", "no_contact") and r["refine_reason"]
    assert r["mujoco_passed"] == r["refine_held"] and r["refine_attempts"] >= 1


def test_object_name_of_a_generic_mesh_file_is_its_folder():
    from retarget.study.grasps import GraspInput

    kp = np.zeros((21, 3))
    assert GraspInput("a", kp, "/data/ycb/025_mug/textured.obj").object_name == "025_mug"
    assert GraspInput("b", kp, "/data/bottle.obj").object_name == "bottle"
    assert GraspInput("c", kp).object_name == ""
