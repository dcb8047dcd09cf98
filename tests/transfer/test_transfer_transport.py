"""Shape interpolation, interaction maps, contact transport, the grasp library and `retarget transfer`."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from conftest import shared_path
from transfer.alignment import align
from transfer.errors import TransferError
from transfer.grasp_synthesis import synthesize_grasp
from transfer.interaction_maps import interaction_map
from transfer.interpolation import shape_sequence
from transfer.library import FORMAT, load_library, save_library, select
from transfer.objects import load_object, nearest_rotation, object_from_mesh
from transfer.transport import BaseHand, TransferOptions, transfer_grasp


@pytest.fixture(scope="module")
def boxes():
    base = object_from_mesh(trimesh.creation.box((0.05, 0.065, 0.16)), name="box_a")
    target = object_from_mesh(trimesh.creation.box((0.06, 0.075, 0.17)), name="box_b")
    grasp = synthesize_grasp(base, "power", seed=0, n_starts=2)
    assert grasp.success, grasp.summary()
    return base, target, grasp


def test_shape_sequence_goes_from_the_aligned_base_to_the_target(boxes):
    base, target, _ = boxes
    al = align(base, target)
    seq = shape_sequence(base, target, al, steps=3, spacing=0.003)
    assert len(seq) == 4
    pb = al.apply(base.vertices)
    # the first field is zero on the aligned base's surface, the last on the target's (within the grid spacing)
    assert np.abs(seq.field(0)(pb)).max() < 0.003
    assert np.abs(seq.field(3)(target.vertices)).max() < 0.003
    V, F = seq.surface(3)
    assert len(F) > 100 and np.abs(target.signed_distance(V)).max() < 0.003
    # the middle shape lies between the two
    V1, _ = seq.surface(1)
    assert np.abs(target.signed_distance(V1)).max() < 0.012
    with pytest.raises(TransferError, match="valid 0..3"):
        seq.field(7)


def test_interaction_map_marks_the_touched_points(boxes):
    base, _, grasp = boxes
    m = interaction_map(grasp.keypoints, base, n_points=1500)
    assert m.O_c.shape == (1500,) and m.O_p.shape == (1500,) and m.O_d.shape == (1500, 3)
    assert 0.01 < m.contact_mask.mean() < 0.6
    # object points at the grasp's contact points are in contact; the ones farthest from the hand are not
    near = np.min(np.linalg.norm(m.points[:, None] - grasp.contact_points[None], axis=-1), axis=1) < 0.002
    assert np.all(m.O_c[near] > 0.5)
    far = np.linalg.norm(m.points - grasp.keypoints[9], axis=1) > 0.15
    assert np.all(m.O_c[far] < 0.01)
    np.testing.assert_allclose(np.linalg.norm(m.O_d, axis=1), 1.0, atol=1e-9)


def test_transfer_to_a_larger_box_beats_the_copy(boxes):
    base, target, grasp = boxes
    bh = BaseHand.from_grasp(grasp)
    al = align(base, target)
    seq = shape_sequence(base, target, al, steps=3)
    res = {v: transfer_grasp(base, target, bh, TransferOptions(variant=v, steps=3), alignment=al, sequence=seq)
           for v in ("copy", "transfer+self")}
    copy, full = res["copy"], res["transfer+self"]
    # the copied hand sits inside the larger box; the transferred one rests on it, touching where the base did
    assert copy.max_penetration > 0.003
    assert full.max_penetration < 0.0015 and full.penetration_volume < copy.penetration_volume
    assert full.contact_agreement > 0.5
    assert full.sequence_keypoints.shape == (4, 21, 3)
    assert not full.self_collides


@pytest.mark.shared
def test_dexmv_bottle_transfer_removes_the_capture_penetration():
    H = shared_path("data", "human")
    base = load_object(H / "dexmv_mustard_bottle_centered.obj")
    target = load_object(shared_path("data", "objects", "ycb", "021_bleach_cleanser", "textured.obj"))
    z = np.load(H / "dexmv_relocate_mustard.npz")
    T = np.eye(4)
    T[:3, :] = z["mustard_pose_cam"][46]
    T[:3, :3] = nearest_rotation(T[:3, :3])
    bh = BaseHand.from_keypoints(z["keypoints_cam"][46], T)
    assert bh.fit_residual < 0.005
    al = align(base, target)
    seq = shape_sequence(base, target, al)
    copy = transfer_grasp(base, target, bh, TransferOptions(variant="copy"), alignment=al, sequence=seq)
    full = transfer_grasp(base, target, bh, alignment=al, sequence=seq)
    assert copy.penetration_volume > 1e-6  # the capture is inside the bottle (README of ../shared)
    assert full.penetration_volume < 0.17e-6  # the paper's full-pipeline figure, cm³
    assert full.max_penetration < 0.002 and not full.self_collides
    assert full.contact_agreement > 0.3


def test_library_round_trip_and_errors(tmp_path, boxes):
    _, _, grasp = boxes
    path = save_library(tmp_path / "lib.json", [grasp])
    lib = load_library(path)
    g = select(lib, "box_a", "use")
    np.testing.assert_allclose(g.keypoints, grasp.keypoints)
    assert g.has_model
    np.testing.assert_allclose(g.base_hand().angles, grasp.angles)
    with pytest.raises(TransferError, match="its intents: use"):
        select(lib, "box_a", "hand_over")
    with pytest.raises(TransferError, match="holds: box_a"):
        select(lib, "mug", "use")
    doc = json.loads(path.read_text())
    doc["version"] = 7
    (tmp_path / "v7.json").write_text(json.dumps(doc))
    with pytest.raises(TransferError, match="version 7 is not supported; supported versions: 1"):
        load_library(tmp_path / "v7.json")
    (tmp_path / "other.json").write_text(json.dumps({"format": "something", "version": 1}))
    with pytest.raises(TransferError, match=FORMAT):
        load_library(tmp_path / "other.json")


def test_cli_transfer_from_a_library(tmp_path, boxes, capsys):
    from retarget.cli import main

    base, target, grasp = boxes
    save_library(tmp_path / "lib.json", [grasp])
    base.mesh.export(tmp_path / "box_a.stl")
    target.mesh.export(tmp_path / "box_b.stl")
    out = tmp_path / "out.npz"
    rc = main(["transfer", "-", "--library", str(tmp_path / "lib.json"), "--base", str(tmp_path / "box_a.stl"),
               "--target", str(tmp_path / "box_b.stl"), "--steps", "2", "--out", str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    for k in ("alignment_residual_mm", "penetration_volume_cm3", "max_penetration_mm", "self_collision",
              "contact_agreement", "seconds"):
        assert k in summary
    with np.load(out) as z:
        assert z["keypoints"].shape == (21, 3) and z["contact_O_c"].ndim == 1 and z["sequence_keypoints"].shape[0] == 3
    # an intent the library lacks, and a wrong-version library: one clear line, exit 1
    rc = main(["transfer", "-", "--library", str(tmp_path / "lib.json"), "--base", str(tmp_path / "box_a.stl"),
               "--target", str(tmp_path / "box_b.stl"), "--intent", "hand_over"])
    assert rc == 1 and "its intents: use" in capsys.readouterr().err
    # a target mesh with a hole (one box side removed): transferred, with a warning naming the file
    holed = target.mesh.copy()
    side = np.flatnonzero(holed.face_normals[:, 0] > 0.9)
    holed.update_faces(np.setdiff1d(np.arange(len(holed.faces)), side))
    holed.export(tmp_path / "holed.stl")
    rc = main(["transfer", "-", "--library", str(tmp_path / "lib.json"), "--base", str(tmp_path / "box_a.stl"),
               "--target", str(tmp_path / "holed.stl"), "--steps", "2", "--json"])
    captured = capsys.readouterr()
    assert rc == 0 and "holed.stl is not watertight" in captured.err
    assert json.loads(captured.out)["max_penetration_mm"] < 2.0


@pytest.mark.shared
@pytest.mark.slow
def test_cli_warns_for_another_class(tmp_path, capsys):
    from retarget.cli import main

    Y = shared_path("data", "objects", "ycb")
    grasp = synthesize_grasp(load_object(Y / "065-a_cups" / "textured.obj"), "power", seed=0)
    save_library(tmp_path / "lib.json", [grasp])
    rc = main(["transfer", "-", "--library", str(tmp_path / "lib.json"), "--base", str(Y / "065-a_cups" / "textured.obj"),
               "--target", str(Y / "048_hammer" / "textured.obj"), "--steps", "1", "--json"])
    err = capsys.readouterr()
    assert rc == 0
    assert "alignment residual" in err.err and "another class" in err.err
    assert json.loads(err.out)["alignment_plausible"] is False
