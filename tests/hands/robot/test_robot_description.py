"""Hand descriptions (TOML): parsing, binding to a hand, mirroring, and one clear error per bad input.

Synthetic 3-finger hand for the unit tests (no ../shared needed); the shipped descriptions parse on their own.
"""
from __future__ import annotations

import numpy as np
import pytest

from _robot_support import THREE_FINGER_TOML, three_finger_urdf, write_three_finger
from hands.errors import CouplingError, DescriptionError, HandsError, UnknownNameError
from hands.keypoints import KEYPOINT_NAMES, PIP_KEYPOINTS, TIP_KEYPOINTS
from hands.robot import (
    Coupling,
    MimicRelation,
    description_names,
    load_description,
    load_hand,
    load_urdf,
    registered_names,
)
from hands.robot.description import S_HUMAN
from hands.robot.description_io import parse_description
from hands.robot.wrist_estimate import estimate_wrist_pose


def _edit(toml: str, old: str, new: str) -> str:
    assert old in toml, old
    return toml.replace(old, new)


@pytest.fixture
def three(tmp_path):
    return load_hand(write_three_finger(tmp_path))


# ------------------------------------------------------------------------------------------- loading
def test_three_finger_description_loads_and_binds(three):
    d = three.description
    assert three.name == d.name == "three" and d.bound_to == three.name  # a hand is named by its description
    assert d.finger_names == ("thumb", "index", "middle")
    assert d.keypoint_names == tuple(k for k in KEYPOINT_NAMES if k in d.keypoints)
    assert d.keypoints["wrist"].frame == "palm"
    # the URDF mimic tag is the coupling: 6 joints, 5 independent
    assert three.n_joints == 6 and three.independent_names == tuple(j for j in three.joint_names if j != "middle_j2")
    # C over the hand's joints in hand order: index_flex = q[index_j1] + 0.5 q[index_j2]; default actuators none
    assert d.joint_names == three.joint_names and d.actuators_from == "description"
    C = np.zeros((1, 6))
    C[0, three.joint_index("index_j1")], C[0, three.joint_index("index_j2")] = 1.0, 0.5
    np.testing.assert_array_equal(d.C, C)
    # range derived from the joint limits by interval arithmetic: [-0.2 + 0, 1.6 + 0.85]
    np.testing.assert_allclose(d.actuator_range, [[-0.2, 1.6 + 0.5 * 1.7]], atol=1e-15)
    r = d.rules["pinch"]
    assert r.keypoints == ("thumb_tip", "index_tip") and list(r.weights) == [1.0, 2.0]
    for a in (d.C, d.R_humanwrist_root, d.p_humanwrist_root, d.keypoints["index_tip"].offset, r.weights):
        assert not a.flags.writeable


def test_translation_defaults_to_wrist_keypoint_at_origin(three):
    d = three.description
    p_root_wrist = three.positions(three.neutral_q(), ["palm"])[0]
    np.testing.assert_allclose(d.R_humanwrist_root @ p_root_wrist + d.p_humanwrist_root, 0, atol=1e-15)


def test_rotation_estimated_from_the_model_when_omitted(tmp_path):
    from scipy.spatial.transform import Rotation

    toml = _edit(THREE_FINGER_TOML, "rotation_wxyz = [1.0, 0.0, 0.0, 0.0]\n", "")
    hand = load_hand(write_three_finger(tmp_path, toml))
    assert hand.description.rotation_estimated
    # the synthetic palm is built along its root axes: z distal, y towards the index (radial), x palmar
    np.testing.assert_allclose(hand.description.R_humanwrist_root, np.eye(3), atol=1e-12)
    # mount the palm on a rotated root link: the estimate (unsnapped) is exactly the inverse mount rotation
    rpy = (0.3, -0.2, 0.5)
    xml = three_finger_urdf().replace(
        '<link name="palm">',
        f'<link name="base"/><joint name="mount" type="fixed"><parent link="base"/><child link="palm"/>'
        f'<origin xyz="0.01 0.02 0.03" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/></joint><link name="palm">', 1)
    rotated = load_urdf(xml=xml).with_description(parse_description(__import__("tomllib").loads(toml)))
    R_base_palm = Rotation.from_euler("xyz", rpy).as_matrix()
    R, p = estimate_wrist_pose(rotated, rotated.description, snap_deg=0.0)
    np.testing.assert_allclose(R, R_base_palm.T, atol=1e-9)
    np.testing.assert_allclose(p, -R_base_palm.T @ [0.01, 0.02, 0.03], atol=1e-12)
    np.testing.assert_allclose(rotated.description.R_humanwrist_root, R_base_palm.T, atol=1e-9)  # 30° > snap


def test_keypoints_include_offsets_and_jacobians_match_finite_differences(three):
    rng = np.random.default_rng(3)
    q = three.random_q(rng)
    T_ww = np.eye(4)
    T_ww[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * np.array([1, 1, 1])
    if np.linalg.det(T_ww[:3, :3]) < 0:
        T_ww[:3, 0] *= -1
    T_ww[:3, 3] = [0.1, -0.2, 0.3]
    names = ["thumb_tip", "index_tip", "middle_pip"]
    P = three.keypoints(q, names, T_ww)
    T = three.fk(q, ["thumb_tip", "index_tip", "middle_distal"], T_ww)
    np.testing.assert_allclose(P[0], T[0, :3, :3] @ [0, 0, 0.004] + T[0, :3, 3], atol=1e-15)
    np.testing.assert_allclose(P[2], T[2, :3, 3], atol=1e-15)
    J = three.keypoint_jacobians(q, names, T_ww)
    h = 1e-6
    for i in range(three.n_joints):
        dq = np.zeros(three.n_joints)
        dq[i] = h
        fd = (three.keypoints(q + dq, names, T_ww) - three.keypoints(q - dq, names, T_ww)) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], fd, atol=1e-8)
    Ji = three.keypoint_jacobians(q, names, T_ww, independent=True)
    qi, res = three.coupling.reduce(q)
    assert np.abs(res).max() < 1e-12
    for i in range(three.n_independent):
        dq = np.zeros(three.n_independent)
        dq[i] = h
        fd = (three.keypoints(three.coupling.expand(qi + dq), names, T_ww)
              - three.keypoints(three.coupling.expand(qi - dq), names, T_ww)) / (2 * h)
        np.testing.assert_allclose(Ji[:, :, i], fd, atol=1e-8)


def test_shipped_descriptions_parse_and_cover_tips_and_pips():
    names = description_names()
    assert {"schunk_svh", "shadow", "inspire", "allegro", "leap", "menagerie_shadow", "menagerie_allegro"} <= set(names)
    for n in names:
        d = load_description(n)
        assert d.name == n and d.side == "right"
        assert d.model.vendor_urdf or d.model.vendor_mjcf, n  # no hard-coded path to vendor files
        for f in d.fingers:
            assert TIP_KEYPOINTS[f] in d.keypoints and PIP_KEYPOINTS[f] in d.keypoints, (n, f)
            assert f"{f}_mcp" in d.keypoints, (n, f)
        np.testing.assert_allclose(d.R_humanwrist_root @ d.R_humanwrist_root.T, np.eye(3), atol=1e-12)


def test_shadow_tendon_actuators_in_C():
    d = load_description("shadow")
    assert len(d.actuators) == 20
    row = d.C[d.actuator_names.index("FFJ0")]
    assert row[d.joint_names.index("FFJ1")] == 1.0 and row[d.joint_names.index("FFJ2")] == 1.0 and row.sum() == 2.0


def test_mirrored_description_follows_the_reflection():
    d = load_description("schunk_svh")
    R, t = d.R_humanwrist_root, d.p_humanwrist_root
    left = d.mirrored({"fftip": "left_fftip"})
    S_r = R.T @ S_HUMAN @ R
    assert left.side == "left" and left.mirrored_from == "right"
    np.testing.assert_allclose(left.R_humanwrist_root, S_HUMAN @ R @ S_r, atol=1e-15)
    np.testing.assert_allclose(left.R_humanwrist_root, R, atol=1e-15)  # S_h R S_r = R
    np.testing.assert_allclose(left.p_humanwrist_root, S_HUMAN @ t, atol=1e-15)
    np.testing.assert_allclose(left.keypoints["index_tip"].offset, S_r @ d.keypoints["index_tip"].offset)
    assert left.keypoints["index_tip"].frame == "left_fftip"
    assert left.fingers == d.fingers and left.actuator_names == d.actuator_names
    back = left.mirrored({"left_fftip": "fftip"})
    assert back.side == "right" and back.mirrored_from is None
    for k in d.keypoints:
        assert back.keypoints[k].frame == d.keypoints[k].frame
        np.testing.assert_allclose(back.keypoints[k].offset, d.keypoints[k].offset, atol=1e-15)


def test_mirrored_keypoints_are_the_mirror_image_in_the_human_frame(three):
    """With FK_left = S_r FK_right S_r, left keypoints in the (mirrored) human frame are S_h · right ones."""
    d = three.description
    left = d.mirrored()
    S_r = d.root_reflection()
    q = three.random_q(np.random.default_rng(0))
    frames, off_r = d.keypoint_frames()
    _, off_l = left.keypoint_frames()
    T = three.fk(q, frames)
    p_right = np.einsum("kij,kj->ki", T[:, :3, :3], off_r) + T[:, :3, 3]
    T_left = np.einsum("ij,kjl,lm->kim", _h(S_r), T, _h(S_r))
    p_left = np.einsum("kij,kj->ki", T_left[:, :3, :3], off_l) + T_left[:, :3, 3]
    hum_r = p_right @ d.R_humanwrist_root.T + d.p_humanwrist_root
    hum_l = p_left @ left.R_humanwrist_root.T + left.p_humanwrist_root
    np.testing.assert_allclose(hum_l, hum_r @ S_HUMAN, atol=1e-15)


def _h(S):
    H = np.eye(4)
    H[:3, :3] = S
    return H


def test_builtin_mirror_reflection_agrees_with_the_description():
    b = pytest.importorskip("hands.robot.builtin", reason="built-in hands not available")
    for n in b.BUILTIN_NAMES:
        S = np.asarray(b.table(n, "right").reflection())
        np.testing.assert_allclose(load_description(n).root_reflection(), S, atol=1e-12, err_msg=n)


def test_coupling_with_relations_equals_from_mimic():
    names = ("a", "b", "c", "d", "e")
    rels = [MimicRelation("b", "a", 2.0, 0.1), MimicRelation("c", "b", -0.5, 0.3), MimicRelation("e", "d", 1.5)]
    ref = Coupling.from_mimic(names, rels)
    # same relations merged one at a time, in another order, into the identity coupling
    got = Coupling.identity(names).with_relations(rels[::-1])
    assert got.independent_names == ref.independent_names
    np.testing.assert_allclose(got.A, ref.A, atol=1e-15)
    np.testing.assert_allclose(got.b, ref.b, atol=1e-15)
    # redundant relation: accepted; conflicting one: CouplingError
    assert ref.with_relations([MimicRelation("b", "a", 2.0, 0.1)]).n_independent == 2
    with pytest.raises(CouplingError, match="conflicts"):
        ref.with_relations([MimicRelation("b", "a", 3.0)])
    with pytest.raises(CouplingError, match="cycle"):
        ref.with_relations([MimicRelation("a", "c", 1.0)])


# ------------------------------------------------------------------------------------------- bad input
def _load(tmp_path, toml):
    return load_hand(write_three_finger(tmp_path, toml))


def test_unknown_frame_lists_the_frames(tmp_path):
    toml = _edit(THREE_FINGER_TOML, 'index_pip = "index_distal"', 'index_pip = "index_middle"')
    with pytest.raises(UnknownNameError) as e:
        _load(tmp_path, toml)
    msg = str(e.value)
    assert "unknown frame 'index_middle'" in msg and "keypoint 'index_pip'" in msg
    assert "index_distal" in msg and "thumb_tip" in msg  # the valid frames are listed


def test_unknown_keypoint_name_lists_the_keypoints(tmp_path):
    toml = _edit(THREE_FINGER_TOML, "index_pip =", "index_pipp =")
    with pytest.raises(UnknownNameError) as e:
        _load(tmp_path, toml)
    assert "unknown keypoint 'index_pipp'" in str(e.value) and "index_pip, index_dip" in str(e.value)


def test_five_fingers_on_a_three_finger_hand(tmp_path):
    toml = THREE_FINGER_TOML + ""
    toml = _edit(toml, 'middle = ["middle_j1", "middle_j2"]',
                 'middle = ["middle_j1", "middle_j2"]\nring = ["ring_j1", "ring_j2"]\npinky = ["pinky_j1"]')
    toml = _edit(toml, 'middle_tip = "middle_tip"',
                 'middle_tip = "middle_tip"\nring_pip = "ring_distal"\nring_tip = "ring_tip"\n'
                 'pinky_pip = "pinky_distal"\npinky_tip = "pinky_tip"')
    with pytest.raises(DescriptionError) as e:
        _load(tmp_path, toml)
    msg = str(e.value)
    assert "lists 5 fingers" in msg and "has 3 finger chains" in msg
    assert "Fingers whose joints exist: thumb, index, middle" in msg and "'ring_j1'" in msg


def test_coupling_naming_a_missing_joint(tmp_path):
    toml = THREE_FINGER_TOML + '\n[[coupling]]\njoint = "index_j2"\nsource = "index_j0"\nmultiplier = 1.0\n'
    with pytest.raises(CouplingError) as e:
        _load(tmp_path, toml)
    assert "'index_j0'" in str(e.value) and "valid joints: " in str(e.value) and "index_j1" in str(e.value)


def test_description_coupling_merges_and_conflicts_with_mimic(tmp_path):
    ok = THREE_FINGER_TOML + '\n[[coupling]]\njoint = "index_j2"\nsource = "index_j1"\nmultiplier = 0.7\n'
    hand = _load(tmp_path, ok)
    assert hand.n_independent == 4 and "index_j2" in hand.coupling.coupled_names
    q = hand.coupling.expand(np.arange(4) * 0.1)
    assert abs(q[hand.joint_index("index_j2")] - 0.7 * q[hand.joint_index("index_j1")]) < 1e-15
    bad = THREE_FINGER_TOML + '\n[[coupling]]\njoint = "middle_j2"\nsource = "middle_j1"\nmultiplier = 0.5\n'
    with pytest.raises(CouplingError, match="already coupled"):
        _load(tmp_path, bad)


def test_actuator_naming_a_missing_joint(tmp_path):
    toml = _edit(THREE_FINGER_TOML, 'joints = ["index_j1", "index_j2"]', 'joints = ["index_j1", "index_j3"]')
    with pytest.raises(CouplingError, match="actuator 'index_flex' drives joint 'index_j3'"):
        _load(tmp_path, toml)


def test_bad_quaternion(tmp_path):
    toml = _edit(THREE_FINGER_TOML, "rotation_wxyz = [1.0, 0.0, 0.0, 0.0]", "rotation_wxyz = [1.0, 0.0, 0.5, 0.0]")
    with pytest.raises(DescriptionError, match=r"unit quaternion \[w, x, y, z\]; its norm is 1.118"):
        _load(tmp_path, toml)


@pytest.mark.parametrize("edit, match", [
    (('offset = [0.0, 0.0, 0.004] }', 'offset = [0.0, 0.0, 4.0] }'), "millimetres"),
    (('rotation_wxyz = [1.0, 0.0, 0.0, 0.0]', 'rotation_wxyz = [1.0, 0.0, 0.0, 0.0]\ntranslation = [0, 0, 95]'),
     "millimetres"),
    (('thumb = ["thumb_j1", "thumb_j2"]', 'thumb = ["thumb_j1", "index_j1"]'), "listed twice"),
    (('index = ["index_j1", "index_j2"]', 'index = ["index_j2", "index_j1"]'), "base to tip along one chain"),
    (('index_tip = { frame = "index_tip"', 'index_tip = { frame = "middle_tip"'), "sit on the index's chain"),
    (('middle_pip = "middle_distal"\n', ''), "needs keypoints middle_tip, middle_pip"),
    (('[rules.pinch]', '[rules.pinch]\nkeypoints = ["thumb_tip", "index_dip"]\n[rules.other]'),
     "unknown keypoint 'index_dip'.*described"),
    (('weights = [1.0, 2.0]', 'weights = [1.0, -2.0]'), "weights must be positive"),
    (('side = "right"', 'side = "rigth"'), "unknown side 'rigth'"),
    (('[wrist]', 'wirst = 1\n[wrist]'), "unknown top-level key 'wirst'"),
    (('[fingers]', '[fingers]\nthumbb = ["x"]'), "unknown finger 'thumbb'"),
])
def test_bad_description_inputs(tmp_path, edit, match):
    with pytest.raises(HandsError, match=match):
        _load(tmp_path, _edit(THREE_FINGER_TOML, *edit))


def test_description_for_the_wrong_side(tmp_path):
    with pytest.raises(DescriptionError, match="for a left hand, the hand is right"):
        hand = load_urdf(xml=three_finger_urdf(), side="right")
        d = parse_description(__import__("tomllib").loads(_edit(THREE_FINGER_TOML, 'side = "right"', 'side = "left"')))
        d.validate(hand)


def test_unknown_hand_name_lists_the_registered_hands():
    with pytest.raises(UnknownNameError) as e:
        load_hand("schunk_svhh")
    msg = str(e.value)
    assert "unknown hand 'schunk_svhh'" in msg
    for n in registered_names():
        assert n in msg
    with pytest.raises(UnknownNameError, match="unknown model 'vendorr'"):
        load_hand("schunk_svh", model="vendorr")


def test_vendor_model_needs_a_vendor_dir():
    with pytest.raises(HandsError, match="needs vendor_dir"):
        load_hand("menagerie_shadow")


@pytest.mark.parametrize("name", ["schunk_svh", "shadow", "inspire", "allegro", "leap"])
def test_left_builtin_keypoints_mirror_the_right_ones(name):
    """Built-in left hand + mirrored description: at the same q, its keypoints in the human wrist frame are the
    right hand's reflected through the radial axis (S_h) — the kinematic mirror and the description agree."""
    pytest.importorskip("hands.robot.builtin", reason="built-in hands not available")
    right, left = load_hand(name, "right"), load_hand(name, "left")
    assert left.description.side == "left" and left.description.keypoint_names == right.description.keypoint_names
    q = right.random_q(np.random.default_rng(5), 3)
    hum = lambda h: h.keypoints(q, None, h.description.T_humanwrist_root)  # noqa: E731
    np.testing.assert_allclose(hum(left), hum(right) @ S_HUMAN, atol=1e-9)


def test_model_file_with_a_description(tmp_path):
    toml = write_three_finger(tmp_path)
    hand = load_hand(tmp_path / "three.urdf", description=toml)
    assert hand.description.name == "three" and hand.name == "three"
    with pytest.raises(DescriptionError, match="for a right hand, the hand is left"):
        load_hand(tmp_path / "three.urdf", side="left", description=toml)
