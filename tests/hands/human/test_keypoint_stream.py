"""KeypointStream: block-by-block validation and reading gives what whole-array validation gives."""
from __future__ import annotations

import numpy as np
import pytest

import hands.human.keypoints_io as kio
from hands.errors import InputError
from hands.human.poses import closing_motion as synthetic_grasp


@pytest.fixture(scope="module")
def seq():
    return synthetic_grasp(40)


def test_memory_mapped_blocks_equal_the_whole_array(tmp_path, seq, monkeypatch):
    monkeypatch.setattr(kio, "BLOCK_FRAMES", 7)  # many blocks, a partial last one
    np.save(tmp_path / "k.npy", seq * 1000)
    np.savez(tmp_path / "k.npz", keypoints=seq * 1000)
    whole = kio.as_keypoints(seq * 1000, units="mm", side="right")
    for name in ("k.npy", "k.npz"):
        s = kio.open_keypoints(tmp_path / name, units="mm")
        assert isinstance(s._raw, np.memmap)  # not read into memory
        np.testing.assert_allclose(s.frames(0, len(s)), whole.positions, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(s.frames(11, 23), whole.positions[11:23], rtol=1e-15, atol=1e-15)
        assert s.valid.all() and not s.outliers.any()


def test_errors_name_the_right_frame_across_blocks(seq, monkeypatch):
    monkeypatch.setattr(kio, "BLOCK_FRAMES", 6)
    bad = seq.copy()
    bad[17, 3, 1] = np.inf
    with pytest.raises(InputError, match="inf in 1 frame.*frame 17, 'thumb_ip'"):
        kio.as_keypoints(bad)
    bad = seq.copy()
    bad[[9, 25], 8] = np.nan
    with pytest.raises(InputError, match=r"2 frame\(s\) \(first: \[9, 25\]\)"):
        kio.as_keypoints(bad)
    k = kio.as_keypoints(bad, missing="keep")
    assert not k.valid[9, 8] and np.isnan(k.positions[25, 8]).all() and k.valid.sum() == 40 * 21 - 2
    bad = seq.copy()
    bad[31, 20] += [5.0, 0.0, 0.0]
    with pytest.raises(InputError, match="frame 31, 'pinky_tip'"):
        kio.as_keypoints(bad)
    k = kio.as_keypoints(bad, outliers="drop")
    assert k.outliers.sum() == 1 and k.outliers[31, 20] and np.isnan(k.positions[31, 20]).all()
    bad = seq.copy()
    bad[12, 0] += [3.0, 0.0, 0.0]  # the wrist itself is the glitch
    k = kio.as_keypoints(bad, outliers="drop")
    assert k.outliers[12].tolist() == [True] + [False] * 20
