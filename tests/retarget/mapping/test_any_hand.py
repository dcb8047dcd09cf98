"""Any hand, either side (issue 13): left robot hands against their right twins on real data, the three-finger
test hands (tests/data/hands), the per-keypoint convergence criterion, and the CLI/loader fixes."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, TEST_DATA, shared_path
from hands.errors import DescriptionError, ModelError
from hands.human import as_keypoints, load_keypoints
from hands.robot import load_hand
from hands.robot.builtin import BUILTIN_NAMES
from hands.robot.mirror_urdf import mirror_urdf
from retarget.mapping import Retargeter
from retarget.mapping.morphology import PALM_EXCESS_MAX, palm_excess
from retarget.mapping.result import KEYPOINT_LIMIT, STATUS_NAMES, classify_frames

DATA = TEST_DATA / "hands"
THREE_FINGER = ("tri_centre", "claw3")


@pytest.fixture(scope="module")
def mediapipe() -> np.ndarray:
    return np.asarray(load_keypoints(shared_path("data", "human", "mediapipe_right_621.npz")).positions)


def _summary(hand, k, **kw):
    return Retargeter(hand, "C", **kw).map_sequence(k)


def _same(a, b, what: str) -> None:
    """Same convergence (±1 frame: floating-point paths may differ in the last bits) and mean error within 1 mm."""
    n = len(a)
    assert abs(int(a.converged.sum()) - int(b.converged.sum())) <= 1, what
    assert abs(int(a.converged_mean_only.sum()) - int(b.converged_mean_only.sum())) <= 1, what
    ea, eb = np.nanmean(a.keypoint_error), np.nanmean(b.keypoint_error)
    assert abs(ea - eb) < 1e-3, f"{what}: {ea * 1e3:.2f} vs {eb * 1e3:.2f} mm"
    # the same joint angles: the left hand is the mirror image of the right at the same q
    assert np.nanmedian(np.abs(a.q - b.q)) < 1e-3, what
    assert n == len(b)


# ------------------------------------------------------------------------------------------------ left hands
@pytest.mark.shared
@pytest.mark.parametrize("wrist", ["fixed", "free"])
@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_left_builtin_hands_map_as_their_right_twins(name, wrist, mediapipe):
    """Right input and mirrored left input (a left human hand, --input-side left) on the left hand, against the
    right hand on the right input: the whole MediaPipe sequence, warm-started."""
    right = _summary(load_hand(name, side="right"), mediapipe, wrist=wrist)
    left_hand = load_hand(name, side="left")
    _same(_summary(left_hand, mediapipe, wrist=wrist), right, f"{name} left, right input, {wrist} wrist")
    left_input = as_keypoints(mediapipe * np.array([-1.0, 1.0, 1.0]), side="left")
    from_left = Retargeter(left_hand, "C", wrist=wrist).map_sequence(left_input)
    _same(from_left, right, f"{name} left, left input, {wrist} wrist")
    # results are in the user's frame of the left input (the capture's wrist is at its origin)
    assert np.allclose(from_left.human_keypoints[:, 12] / from_left.scale, mediapipe[:, 12] * [-1, 1, 1])
    assert right.converged_mean_only.mean() > 0.1  # the comparison is of hands that map (Inspire: 13 %)


@pytest.mark.shared
def test_left_vendor_urdf_mirrored_from_the_right_maps_as_the_right(tmp_path, mediapipe):
    """A left vendor model made at test time by mirroring the shipped right Shadow URDF (its meshes used in place),
    with a left description that gives the wrist rotation and one that leaves it to the estimate."""
    src = shared_path("data", "hands", "shadow", "shadow_hand_right.urdf")
    urdf = mirror_urdf(src, tmp_path / "shadow_hand_left.urdf", robot_name="shadow_hand_left")
    toml = (REPO / "hands/robot/descriptions/shadow.toml").read_text()
    toml = toml.replace('side = "right"', 'side = "left"').replace('builtin = "shadow"', f'urdf = "{urdf}"')
    toml = re.sub(r"\[vendor\]\nurdf = .*\n", "", toml)
    (tmp_path / "given.toml").write_text(toml)
    (tmp_path / "estimated.toml").write_text(re.sub(r"rotation_wxyz = .*\n", "", toml))
    right = _summary(load_hand("shadow", model="vendor", vendor_dir=shared_path("data", "hands")), mediapipe)
    for which in ("given", "estimated"):
        hand = load_hand(tmp_path / f"{which}.toml")
        assert hand.side == "left" and hand.description.rotation_estimated == (which == "estimated")
        # the estimate uses the side: a left hand's frame is the right one mirrored, not turned by 180°
        assert np.allclose(hand.description.T_humanwrist_root[:3, :3], np.eye(3))
        _same(_summary(hand, mediapipe), right, f"vendor left Shadow ({which} rotation)")


def test_left_object_mapping_needs_left_input():
    hand = load_hand("shadow", side="left")
    rt = Retargeter(hand, "A")
    k = np.zeros((1, 21, 3))
    with pytest.raises(Exception, match="left hand and the keypoints a right hand"):
        rt.map_sequence(k, T_world_object=np.eye(4))


# ------------------------------------------------------------------------------------------------ three fingers
@pytest.mark.shared
@pytest.mark.parametrize("name", THREE_FINGER)
def test_three_finger_hands_map_with_the_automatic_free_wrist(name, mediapipe):
    hand = load_hand(DATA / f"{name}.toml")
    assert hand.description.rotation_estimated
    assert np.allclose(hand.description.T_humanwrist_root[:3, :3], np.eye(3))  # the estimate, axis-aligned
    rt = Retargeter(hand, "C", wrist="auto")
    assert rt.problem_options.wrist == "free" and "thumb" in rt.morphology.reason
    assert [c.keypoint for c in rt.correspondences] == ["wrist", "thumb_tip", "index_tip", "middle_tip"]
    seq = rt.map_sequence(mediapipe)
    assert seq.converged.mean() >= 0.95, seq.summary()
    flex = np.array([hand.description.flexion.get(j, 0) for j in hand.joint_names])
    assert np.all(seq.q * flex >= -1e-9), "a joint bent against its flexion direction"
    assert seq.summary()["wrist_reason"] == rt.morphology.reason
    # the fixed wrist places such a thumb badly (measured: 69 % and 9 % converged, bench/RESULTS.md)
    fixed = Retargeter(hand, "C", wrist="fixed").map_sequence(mediapipe[::5])
    assert fixed.converged.mean() < seq.converged.mean() - 0.2


@pytest.mark.shared
def test_without_flexion_keys_the_claw_bends_backwards(tmp_path, mediapipe):
    """The [flexion] keys are what keeps the fingers from bending backwards: the same claw without them does."""
    text = (DATA / "claw3.toml").read_text()
    text = text[: text.index("\n[flexion]")]
    text = text.replace('urdf = "claw3_right.urdf"', f'urdf = "{DATA / "claw3_right.urdf"}"')
    (tmp_path / "claw.toml").write_text(text)
    hand = load_hand(tmp_path / "claw.toml")
    seq = Retargeter(hand, "C", wrist="auto").map_sequence(mediapipe[::3])
    flexing = [i for i, j in enumerate(hand.joint_names) if not j.endswith("_j0")]
    assert np.mean(np.any(seq.q[:, flexing] < -0.05, axis=1)) > 0.05


def test_flexion_and_range_keys_narrow_the_joint_ranges(tmp_path):
    hand = load_hand(DATA / "tri_centre.toml")
    i = hand.joint_index("thumb_j1")
    assert hand.lower[i] == 0.0 and hand.upper[i] == pytest.approx(2.4)
    assert hand.lower[hand.joint_index("index_j0")] == pytest.approx(-0.35)  # no flexion key: model range
    text = (DATA / "tri_centre.toml").read_text().replace("thumb_j1 = [0.0, 2.4]", "thumb_j1 = [0.0, 3.5]")
    text = text.replace('urdf = "tri_centre_right.urdf"', f'urdf = "{DATA / "tri_centre_right.urdf"}"')
    (tmp_path / "wide.toml").write_text(text)
    with pytest.raises(DescriptionError, match=r"leaves the model's range \[-0.4, 2.8\]"):
        load_hand(tmp_path / "wide.toml")
    (tmp_path / "bad.toml").write_text(text.replace("thumb_j1 = [0.0, 3.5]", "").replace(
        "index_j1 = 1", "index_j1 = 2"))
    with pytest.raises(DescriptionError, match=r"\[flexion\] index_j1 = 2: must be 1"):
        load_hand(tmp_path / "bad.toml")


def test_wrist_estimate_refuses_without_a_common_finger_direction():
    from hands.robot import estimate_wrist_pose

    hand = load_hand(DATA / "claw3.toml")
    q = np.array(hand.neutral_q())
    q[hand.joint_index("index_j1")] = 1.2  # index bent 69° at its "open" pose, middle straight

    class BentOpenPose:  # the same hand with another open pose
        def __getattr__(self, k):
            return getattr(hand, k)

        def neutral_q(self):
            return q

    with pytest.raises(DescriptionError, match=r"point \d+° apart from their mean direction"):
        estimate_wrist_pose(BentOpenPose(), hand.description)


# ------------------------------------------------------------------------------------------------ convergence
def test_one_keypoint_far_off_is_not_converged():
    err = np.full((3, 6), 0.005)
    err[1, 2] = 0.070  # mean 13 mm < 20 mm, one keypoint 70 mm off
    v = classify_frames(np.zeros(3, int), err, np.ones(3, bool), mean_tolerance=0.02)
    assert v.converged.tolist() == [True, False, True]
    assert v.converged_mean_only.tolist() == [True, True, True]
    assert STATUS_NAMES[v.status[1]] == "keypoint_above_limit"
    assert KEYPOINT_LIMIT == 0.04


@pytest.mark.shared
def test_summary_counts_are_exact_and_reasons_complete(mediapipe):
    hand = load_hand("inspire")  # fixed wrist: most frames fail the per-keypoint limit
    seq = Retargeter(hand, "C").map_sequence(mediapipe)
    s = seq.summary()
    failed = np.flatnonzero(~seq.converged)
    assert len(failed) > 50 and s["failed_frames"] == failed.tolist()  # no cut at 50
    assert sum(s["failure_reasons"].values()) == len(failed)
    assert s["converged_frames"] == len(seq) - len(failed)
    assert s["converged_fraction_mean_only"] >= s["converged_fraction"]
    reasons = seq.frame_reasons()
    assert len(reasons) == len(seq)
    i = int(np.flatnonzero(np.array(seq.reasons) == "keypoint_above_limit")[0])
    assert re.match(r"keypoint_above_limit: \w+ \d+\.\d mm off > 40 mm", reasons[i])
    assert seq.frame(i).reason == reasons[i]


# ------------------------------------------------------------------------------------------------ CLI / loader
def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "retarget.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


def _left_tri_centre(tmp_path) -> Path:
    """A left three-finger hand: the URDF mirrored, a description with side = "left"."""
    urdf = mirror_urdf(DATA / "tri_centre_right.urdf", tmp_path / "tri_centre_left.urdf",
                       robot_name="tri_centre_left")
    text = (DATA / "tri_centre.toml").read_text().replace('side = "right"', 'side = "left"')
    (tmp_path / "left.toml").write_text(text.replace('urdf = "tri_centre_right.urdf"', f'urdf = "{urdf}"'))
    return tmp_path / "left.toml"


@pytest.mark.shared
@pytest.mark.slow
def test_map_takes_the_side_of_a_left_toml_and_names_the_fix(tmp_path):
    toml = _left_tri_centre(tmp_path)
    kp = shared_path("data", "human", "mediapipe_right_621.npz")
    r = _cli("map", kp, "--hand", toml, "--frames", "0:40", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["side"] == "left" and s["converged_fraction"] >= 0.95
    r = _cli("map", kp, "--hand", toml, "--side", "right", "--frames", "0:5")
    assert r.returncode == 1 and "--side left" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.shared
def test_map_reports_exact_failure_counts(tmp_path):
    kp = shared_path("data", "human", "mediapipe_right_621.npz")
    r = _cli("map", kp, "--hand", "inspire", "--wrist", "fixed", "--frames", "0:120")
    assert r.returncode == 0, r.stderr
    m = re.search(r"(\d+) of 120 frame\(s\) did not converge \((.*)\)", r.stderr)
    assert m, r.stderr
    n = int(m.group(1))
    assert 50 < n <= 120 and sum(int(x.split()[0]) for x in m.group(2).split(";")[0].split(", ")) == n


def test_description_without_a_model_pairs_with_a_urdf(tmp_path):
    text = (DATA / "claw3.toml").read_text().replace('urdf = "claw3_right.urdf"\n', "")
    (tmp_path / "claw.toml").write_text(text)
    hand = load_hand(DATA / "claw3_right.urdf", description=tmp_path / "claw.toml")
    assert hand.description.name == "claw3" and hand.n_joints == 12
    with pytest.raises(ModelError, match=r"names no model: add urdf = .*load_hand\(MODEL, description=TOML\)"):
        load_hand(tmp_path / "claw.toml")


@pytest.mark.shared
@pytest.mark.slow
def test_map_with_a_bare_urdf_asks_for_description_and_takes_it(tmp_path):
    kp = shared_path("data", "human", "mediapipe_right_621.npz")
    r = _cli("map", kp, "--hand", DATA / "claw3_right.urdf", "--frames", "0:3")
    assert r.returncode == 1 and "pass --description HAND.toml" in r.stderr
    r = _cli("map", kp, "--hand", DATA / "claw3_right.urdf", "--description", DATA / "claw3.toml", "--frames",
             "0:20", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["wrist"] == "free"


def test_print_hand_lists_joints_limits_and_couplings():
    text = str(load_hand("schunk_svh"))
    lines = text.splitlines()
    hand = load_hand("schunk_svh")
    for j, lo, hi in zip(hand.joint_names, hand.lower, hand.upper):
        line = next(x for x in lines if x.strip().startswith(j + " "))
        assert f"[{lo:+.4f}, {hi:+.4f}]" in line
    assert sum("coupled: =" in x for x in lines) == hand.n_joints - hand.n_independent
    assert "finger=thumb" in text and "chains:" in text
    assert "flexion=+1" in str(load_hand(DATA / "claw3.toml"))


@pytest.mark.shared
@pytest.mark.slow
def test_render_draws_a_mapped_frame(tmp_path):
    from PIL import Image

    kp = shared_path("data", "human", "mediapipe_right_621.npz")
    out = tmp_path / "out.npz"
    r = _cli("map", kp, "--hand", "shadow", "--side", "left", "--frames", "0:5", "--out", out)
    assert r.returncode == 0, r.stderr
    with np.load(out) as z:
        assert str(z["side"]) == "left" and z["targets"].shape == (5, 9, 3) and z["human_keypoints"].shape == (5, 21, 3)
    r = _cli("render", out, "--hand", "shadow", "--frame", "3", "--out", tmp_path / "f3.png")
    assert r.returncode == 0, r.stderr
    img = np.asarray(Image.open(tmp_path / "f3.png").convert("RGB")).astype(int)
    red = (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)  # the targets are drawn
    assert img.shape[0] > 500 and red.sum() > 50
    r = _cli("render", out, "--hand", "shadow", "--side", "right", "--frame", "3")
    assert r.returncode == 1 and "mapped onto a left hand" in r.stderr
    r = _cli("render", out, "--hand", "shadow", "--frame", "9")
    assert r.returncode == 1 and "out of range: " in r.stderr and "5 frames" in r.stderr


@pytest.mark.shared
def test_linear_map_places_a_left_hand_as_its_right_twin(mediapipe):
    from retarget.joint_mapping.sequence import map_sequence_linear

    right = map_sequence_linear(load_hand("shadow"), mediapipe[:150])
    left = map_sequence_linear(load_hand("shadow", side="left"), mediapipe[:150])
    assert np.allclose(left.q, right.q, atol=1e-9)  # the same joint angles (K2J is mirror invariant)
    assert abs(np.nanmean(left.keypoint_error) - np.nanmean(right.keypoint_error)) < 1e-6
    assert np.array_equal(left.converged, right.converged)


# ------------------------------------------------------------------------------------------------ wrist keypoint
@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_builtin_wrist_keypoints_are_not_proximal_of_a_human_proportioned_wrist(name):
    """A palm described longer than a human's (the Inspire's wrist point at its flange read +49 mm) leaves every
    human grasp's wrist keypoint that far from the robot's: 0/36 hammer frames converged, even object-free."""
    excess = palm_excess(load_hand(name))
    assert excess is not None and excess <= PALM_EXCESS_MAX, f"{name}: {excess * 1e3:+.1f} mm"
