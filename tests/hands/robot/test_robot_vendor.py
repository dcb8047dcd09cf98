"""The five vendor URDFs and two Menagerie MJCF hands load with their shipped descriptions (real data, ../shared).

Checks the couplings against the vendor's own mimic tags (and Pinocchio's mimic model where it loads), the wrist
convention of every shipped description, the fingertip offsets, and the missing-mesh error.
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from _robot_support import VENDOR_MJCFS, VENDOR_URDFS, tip_extent
from conftest import shared_path
from hands.errors import ModelError
from hands.keypoints import FINGERS, TIP_KEYPOINTS
from hands.robot import estimate_wrist_pose, load_hand, load_urdf

ALL = list(VENDOR_URDFS) + list(VENDOR_MJCFS)
# (movable joints, independent joints, actuators) from ../shared/README.md and the Menagerie models
COUNTS = {"schunk_svh": (20, 9, 9), "shadow": (24, 24, 20), "inspire": (12, 6, 6), "allegro": (16, 16, 16),
          "leap": (16, 16, 16), "menagerie_shadow": (24, 24, 20), "menagerie_allegro": (16, 16, 16)}


def vendor_dirs():
    return [shared_path("data", "hands"), shared_path("data", "hands_mjcf")]


_CACHE: dict = {}


def vendor(name):
    if name not in _CACHE:
        _CACHE[name] = load_hand(name, model="vendor", vendor_dir=vendor_dirs())
    return _CACHE[name]


@pytest.mark.parametrize("name", ALL)
def test_vendor_hand_loads_with_its_description(name):
    hand = vendor(name)
    d = hand.description
    assert d is not None and d.bound_to == hand.name == name
    assert (hand.n_joints, hand.n_independent, len(d.actuators)) == COUNTS[name]
    assert d.C.shape == (len(d.actuators), hand.n_joints)
    # every movable joint is in at most one finger or the wrist, and fingers follow the hand's chains
    owned = [j for js in d.fingers.values() for j in js] + list(d.wrist_joints)
    assert len(owned) == len(set(owned)) and set(owned) <= set(hand.joint_names)
    assert len(hand.chains()) == len(d.fingers)
    q = hand.random_q(np.random.default_rng(0), 5)
    assert hand.keypoints(q).shape == (5, len(d.keypoint_names), 3)


@pytest.mark.parametrize("name", list(VENDOR_URDFS))
def test_coupling_reproduces_every_vendor_mimic_tag(name):
    path = shared_path("data", "hands", VENDOR_URDFS[name])
    hand = vendor(name)
    tags = [(j.get("name"), j.find("mimic")) for j in ET.parse(path).getroot().iter("joint")
            if j.find("mimic") is not None]
    assert len(tags) == hand.n_joints - hand.n_independent  # README: SVH 11, Inspire 6, others 0
    q = hand.coupling.expand(np.random.default_rng(1).uniform(-1, 1, (200, hand.n_independent)))
    for joint, m in tags:
        i, s = hand.joint_index(joint), hand.joint_index(m.get("joint"))
        mult, off = float(m.get("multiplier", 1)), float(m.get("offset", 0))
        np.testing.assert_allclose(q[:, i], mult * q[:, s] + off, rtol=0, atol=1e-15, err_msg=joint)
    # the vendor model itself (plain Pinocchio, mimic joints free) at the expanded q: identical frames
    plain = pin.buildModelFromUrdf(str(path))
    data = plain.createData()
    assert tuple(plain.names[1:]) == hand.joint_names
    for qt in q[:20]:
        pin.framesForwardKinematics(plain, data, qt)
        T = hand.fk(qt)
        for fid in range(plain.nframes):
            np.testing.assert_allclose(T[fid], data.oMf[fid].homogeneous, rtol=0, atol=1e-12)


def test_inspire_coupling_matches_pinocchio_mimic_model():
    """Where Pinocchio's own mimic=True works (Inspire; it raises on the SVH), its FK equals ours."""
    path = shared_path("data", "hands", VENDOR_URDFS["inspire"])
    hand = vendor("inspire")
    mm = pin.buildModelFromUrdf(str(path), mimic=True)
    md = mm.createData()
    order = [n for n in mm.names[1:] if n in hand.independent_names]
    assert sorted(order) == sorted(hand.independent_names) and mm.nq == hand.n_independent
    idx = [hand.independent_names.index(n) for n in order]
    for q_ind in np.random.default_rng(2).uniform(0, 1, (30, hand.n_independent)):
        pin.framesForwardKinematics(mm, md, q_ind[idx])
        T = hand.fk(hand.coupling.expand(q_ind), [f.name for f in mm.frames[1:]])
        for k, f in enumerate(mm.frames[1:], start=1):
            np.testing.assert_allclose(T[k - 1], md.oMf[k].homogeneous, atol=1e-12, err_msg=f.name)
    with pytest.raises(Exception, match="mimic"):
        pin.buildModelFromUrdf(str(shared_path("data", "hands", VENDOR_URDFS["schunk_svh"])), mimic=True)


@pytest.mark.parametrize("name", ALL)
def test_wrist_convention_fingertips_at_plus_z_palm_facing_plus_x(name):
    hand = vendor(name)
    d = hand.description
    q0 = hand.neutral_q()
    T = d.T_humanwrist_root  # human wrist frame <- root
    to_h = lambda P: P @ T[:3, :3].T + T[:3, 3]  # noqa: E731
    P = dict(zip(d.keypoint_names, to_h(hand.keypoints(q0))))
    # the wrist keypoint is the human origin (1 µm: the TOML's translation is written to the µm, and the Shadow
    # URDF's 1.57079 rad root yaw puts its palm 0.06 µm off the axis)
    np.testing.assert_allclose(P["wrist"], 0, atol=1e-6)
    others = [f for f in FINGERS[1:] if f in d.fingers]
    dirs = []
    for f in others:
        tip, mcp = P[TIP_KEYPOINTS[f]], P[f"{f}_mcp"]
        assert tip[2] > 0.1, (f, tip)  # fingertips lie distal, 10+ cm along +z
        dirs.append((tip - mcp) / np.linalg.norm(tip - mcp))
        assert np.degrees(np.arccos(dirs[-1][2])) < 15, (f, dirs[-1])
    assert np.degrees(np.arccos(np.mean(dirs, axis=0)[2] / np.linalg.norm(np.mean(dirs, axis=0)))) < 7
    # radial +y: the index is on the +y side of the most ulnar finger, the thumb tip too
    assert P["index_mcp"][1] > P[f"{others[-1]}_mcp"][1] + 0.02 and P["thumb_tip"][1] > 0.02
    # palmar +x: starting to flex the fingers (each joint 0.2 rad towards its farther limit, the flexion side
    # on every one of these hands) moves the tips to +x, more than sideways
    q_flex = np.array(q0)
    for f in others:
        for j in d.fingers[f]:
            i = hand.joint_index(j)
            q_flex[i] = np.clip(q0[i] + (0.2 if abs(hand.upper[i]) >= abs(hand.lower[i]) else -0.2),
                                hand.lower[i], hand.upper[i])
    P1 = to_h(hand.keypoints(q_flex, [TIP_KEYPOINTS[f] for f in others]))
    for f, p0, p1 in zip(others, [P[TIP_KEYPOINTS[f]] for f in others], P1):
        assert p1[0] - p0[0] > 0.02 and p1[0] - p0[0] > abs(p1[1] - p0[1]), (f, p1 - p0)
    # the shipped numbers are what the model gives
    R, p = estimate_wrist_pose(hand, d)
    np.testing.assert_allclose(d.R_humanwrist_root, R, atol=1e-12)
    np.testing.assert_allclose(d.p_humanwrist_root, p, atol=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_tip_keypoints_at_the_end_of_the_fingertip(name):
    """Each tip keypoint is within 1 mm of the distal end of its link's collision geometry (along the finger)."""
    hand = vendor(name)
    d = hand.description
    q = hand.neutral_q()
    for f in d.fingers:
        kp = d.keypoints[TIP_KEYPOINTS[f]]
        ext, along, _ = tip_extent(hand, q, kp.frame, kp.offset)
        assert abs(ext - along) < 1e-3, (f, kp.frame, (ext - along) * 1e3)


def test_urdf_with_a_missing_mesh_is_one_clear_error(tmp_path):
    src = shared_path("data", "hands", VENDOR_URDFS["schunk_svh"])
    text = src.read_text()
    # absolute mesh paths so the copy in tmp_path finds them, then break one collision mesh
    text = re.sub(r'filename="(?!/)([^"]+)"', lambda m: f'filename="{src.parent / m.group(1)}"', text)
    meshes = [m.get("filename") for c in ET.fromstring(text).iter("collision") for m in c.iter("mesh")]
    broken = meshes[3]
    text = text.replace(broken, broken.replace(".obj", "_missing.obj"), 1)
    p = tmp_path / "svh_broken.urdf"
    p.write_text(text)
    with pytest.raises(ModelError) as e:
        load_urdf(p)
    msg = str(e.value)
    assert "1 mesh file(s) not found" in msg and "_missing.obj" in msg and "collision mesh of link" in msg
    ok = tmp_path / "svh_ok.urdf"
    ok.write_text(text.replace("_missing.obj", ".obj"))
    assert load_urdf(ok).n_joints == 20  # the same file with the path restored loads
