"""Keypoints in: files, joint orders, units, missing joints, handedness; one clear error per mistake."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import shared_path
from hands.errors import HandsError, InputError, UnknownNameError
from hands.human.frames import wrist_frame
from hands.human.k2j import k2j
from hands.human.keypoints_io import MANO_TO_MEDIAPIPE, MIRROR, as_keypoints, load_keypoints
from hands.human.model import HumanHandModel

MODEL = HumanHandModel()


@pytest.fixture
def seq():
    rng = np.random.default_rng(0)
    return np.array(MODEL.keypoints(MODEL.params(MODEL.random_angles(rng, 5) * 0.5)))


def test_npy_npz_json_read_the_same(tmp_path, seq):
    np.save(tmp_path / "a.npy", seq)
    np.savez(tmp_path / "b.npz", keypoints=seq, other=np.zeros(3))
    (tmp_path / "c.json").write_text(json.dumps(seq.tolist()))
    (tmp_path / "d.json").write_text(json.dumps({"keypoints": seq[0].tolist()}))
    (tmp_path / "e.json").write_text(json.dumps([[{"x": p[0], "y": p[1], "z": p[2]} for p in f] for f in seq]))
    for name in ("a.npy", "b.npz", "c.json", "e.json"):
        k = load_keypoints(tmp_path / name)
        np.testing.assert_allclose(k.positions, seq, atol=0)
        assert k.side == "right" and k.n_frames == 5 and not k.single and not k.positions.flags.writeable
    one = load_keypoints(tmp_path / "d.json")
    assert one.single and one.positions.shape == (1, 21, 3)


def test_mano_order_is_reordered(seq):
    mano = np.empty_like(seq)
    mano[:, list(MANO_TO_MEDIAPIPE)] = seq  # canonical[i] = mano[ORDER[i]]
    k = as_keypoints(mano, order="mano")
    np.testing.assert_array_equal(k.positions, seq)
    # In MANO-21 the index MCP is joint 1 and the thumb tip joint 16.
    np.testing.assert_array_equal(mano[:, 1], seq[:, 5])
    np.testing.assert_array_equal(mano[:, 16], seq[:, 4])


def test_units(seq):
    with pytest.raises(InputError, match="look like 'mm'.*units='mm'"):
        as_keypoints(seq * 1000)
    with pytest.raises(InputError, match="look like 'cm'"):
        as_keypoints(seq * 100)
    np.testing.assert_allclose(as_keypoints(seq * 1000, units="mm").positions, seq, atol=1e-15)
    np.testing.assert_allclose(as_keypoints(seq * 100, units="cm").positions, seq, atol=1e-15)
    with pytest.raises(InputError, match="not a human hand"):
        as_keypoints(seq * 1e-4)
    with pytest.raises(UnknownNameError, match="valid units: m, cm, mm"):
        as_keypoints(seq, units="inch")


def test_shapes(seq):
    with pytest.raises(InputError, match=r"got \(5, 20, 3\).*needs all 21"):
        as_keypoints(seq[:, :20])
    with pytest.raises(InputError, match="2-D pixel keypoints"):
        as_keypoints(seq[..., :2])
    with pytest.raises(InputError, match=r"reshape \(\.\.\., 63\)"):
        as_keypoints(seq.reshape(5, 63))
    with pytest.raises(InputError, match=r"\(21, 3\) or \(T, 21, 3\)"):
        as_keypoints(np.zeros((0, 21, 3)))


def test_nan_rows(seq):
    bad = seq.copy()
    bad[2, 8] = np.nan
    with pytest.raises(InputError, match=r"NaN \(missing joints\) in 1 frame\(s\) \(first: \[2\]\), joints: index_tip"):
        as_keypoints(bad)
    k = as_keypoints(bad, missing="keep")
    assert not k.valid[2, 8] and k.valid.sum() == 5 * 21 - 1 and np.isnan(k.positions[2, 8]).all()
    half = seq.copy()
    half[1, 3, 0] = np.nan
    with pytest.raises(InputError, match="some but not all coordinates NaN"):
        as_keypoints(half, missing="keep")


def test_unknown_names(tmp_path, seq):
    with pytest.raises(UnknownNameError,
                       match="unknown joint order 'coco'; valid joint orders: mediapipe, openpose, mano"):
        as_keypoints(seq, order="coco")
    with pytest.raises(UnknownNameError, match="valid joint orders"):
        load_keypoints(tmp_path / "missing.npy", order="coco")
    with pytest.raises(UnknownNameError, match="valid hand sides: right, left"):
        as_keypoints(seq, side="both")
    np.savez(tmp_path / "b.npz", kp=seq)
    with pytest.raises(UnknownNameError, match="unknown array 'keypoints'.*valid arrays: kp"):
        load_keypoints(tmp_path / "b.npz")
    (tmp_path / "x.csv").write_text("1,2,3")
    with pytest.raises(UnknownNameError, match="valid keypoint file formats: .npy, .npz, .json"):
        load_keypoints(tmp_path / "x.csv")
    with pytest.raises(InputError, match="not found"):
        load_keypoints(tmp_path / "nothing.npy")
    for exc in (UnknownNameError, InputError):
        assert issubclass(exc, HandsError)


def test_left_hand_is_mirrored_onto_the_right_model_and_back(seq):
    left = seq @ MIRROR.T  # a left hand: the mirror image of a right one
    with pytest.raises(InputError, match="are a left hand.*side='left'"):
        as_keypoints(left)
    k = as_keypoints(left, side="left")
    assert k.mirrored
    np.testing.assert_allclose(k.positions, seq, atol=1e-15)
    np.testing.assert_allclose(k.to_input(k.positions), left, atol=1e-15)
    # The right-model wrist frame, mapped back, is a proper pose of the left hand in the input frame.
    T = k.pose_to_input(wrist_frame(k))
    assert np.allclose(np.linalg.det(T[:, :3, :3]), 1.0)
    np.testing.assert_allclose(T[:, :3, 3], left[:, 0], atol=1e-15)
    # Joint angles are the same for the hand and its mirror image once mirrored back.
    np.testing.assert_allclose(k2j(k).angles, k2j(seq).angles, atol=1e-12)
    with pytest.raises(InputError, match="are a right hand.*side='right'"):
        as_keypoints(seq, side="left")


def test_real_files_load_in_metres():
    mp = load_keypoints(shared_path("data", "human", "mediapipe_right_621.npz"))
    assert mp.positions.shape == (621, 21, 3) and mp.valid.all()
    dex = load_keypoints(shared_path("data", "human", "dexmv_relocate_mustard.npz"), key="keypoints_cam")
    assert dex.positions.shape == (122, 21, 3)
    with pytest.raises(InputError, match="look like 'mm'"):
        as_keypoints(np.asarray(dex.positions) * 1000)
    with pytest.raises(UnknownNameError, match="valid arrays: keypoints_cam, mustard_pose_cam"):
        load_keypoints(shared_path("data", "human", "dexmv_relocate_mustard.npz"))
