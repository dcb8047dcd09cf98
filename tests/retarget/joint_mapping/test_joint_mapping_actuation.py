"""The coupling matrix C: joints -> actuators and back, least squares off the coupling, ranges.

Built-in hands for the algebra; the vendor URDF mimic tags and the MuJoCo Menagerie Shadow model (../shared)
for the relations themselves: parsed here with ElementTree / evaluated by MuJoCo, independently of the loaders.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from conftest import shared_path
from hands.errors import UnknownNameError
from hands.robot import load_hand
from retarget.joint_mapping import Actuation, ActuatorRangeError, MappingShapeError

HANDS = ("schunk_svh", "shadow", "inspire", "allegro", "leap")


@pytest.fixture(scope="module")
def hands():
    return {n: load_hand(n) for n in HANDS}


def random_u(act: Actuation, rng, n: int) -> np.ndarray:
    lo, hi = act.range[:, 0], act.range[:, 1]
    return lo + rng.random((n, act.n_actuators)) * (hi - lo)


def test_actuator_counts_and_sparsity(hands):
    expect = {"schunk_svh": (9, 20), "shadow": (20, 24), "inspire": (6, 12), "allegro": (16, 16), "leap": (16, 16)}
    for name, hand in hands.items():
        act = Actuation(hand)
        assert act.C.shape == expect[name]
        assert act.exact == (name != "shadow")
        assert not act.C.flags.writeable and not act.A_u.flags.writeable
    for name in ("allegro", "leap"):  # one motor per joint, same order: C is the identity
        assert np.array_equal(Actuation(hands[name]).C, np.eye(16))
    shadow = Actuation(hands["shadow"])
    assert shadow.nullity == 4  # J1 − J2 of the four tendon-driven fingers
    i = shadow.actuator_index("FFJ0")
    assert {hands["shadow"].joint_names[j]: c for j, c in enumerate(shadow.C[i]) if c} == {"FFJ2": 1.0, "FFJ1": 1.0}


@pytest.mark.parametrize("name", HANDS)
def test_round_trip_actuators_joints_actuators_is_exact(hands, name):
    hand = hands[name]
    act = Actuation(hand)
    rng = np.random.default_rng(0)
    u = random_u(act, rng, 50)
    cmd = act.joints_from_actuators(u)
    np.testing.assert_allclose(cmd.q @ act.C.T, u, rtol=0, atol=1e-12)  # u = C q
    back = act.actuators_from_joints(cmd.q)
    np.testing.assert_allclose(back.u, u, rtol=0, atol=1e-12)
    assert back.consistent.all() and np.abs(back.residual).max() < 1e-12
    # the joint vector is on the hand's coupling
    q_ind, resid = hand.coupling.reduce(cmd.q)
    assert np.abs(resid).max() < 1e-12


@pytest.mark.parametrize("name", ["schunk_svh", "inspire", "allegro", "leap"])
def test_joints_actuators_joints_is_exact_on_the_coupling(hands, name):
    hand = hands[name]
    act = Actuation(hand)
    q = hand.random_q(np.random.default_rng(1), 50)
    q = hand.coupling.expand(hand.coupling.reduce(q)[0])  # exactly on the coupling
    cmd = act.actuators_from_joints(q, out_of_range="clip")
    np.testing.assert_allclose(cmd.u, q @ act.C.T, atol=1e-12)
    np.testing.assert_allclose(cmd.q, q, atol=1e-12)


def test_shadow_tendon_split_and_residual(hands):
    """Shadow: J0 = J1 + J2; the back map splits equally; an unequal pair leaves residual ±(J2 − J1)/2."""
    hand = hands["shadow"]
    act = Actuation(hand)
    q = np.array(hand.neutral_q())
    j1, j2 = hand.joint_index("FFJ1"), hand.joint_index("FFJ2")
    q[j1], q[j2] = 0.3, 0.9
    cmd = act.actuators_from_joints(q)
    assert cmd.u[act.actuator_index("FFJ0")] == pytest.approx(1.2, abs=1e-12)
    assert cmd.q[j1] == pytest.approx(0.6, abs=1e-12) and cmd.q[j2] == pytest.approx(0.6, abs=1e-12)
    assert cmd.residual[j1] == pytest.approx(-0.3, abs=1e-12) and cmd.residual[j2] == pytest.approx(0.3, abs=1e-12)
    others = np.delete(cmd.residual, [j1, j2])
    assert np.abs(others).max() < 1e-12 and not cmd.consistent
    q[j1] = q[j2] = 0.45
    assert act.actuators_from_joints(q).consistent


def test_least_squares_actuators_off_the_coupling(hands):
    """Inspire q violating a mimic relation: u = argmin ‖A_u u + b_u − q‖ (checked with lstsq), residual ≠ 0."""
    hand = hands["inspire"]
    act = Actuation(hand)
    q = hand.coupling.expand(np.array([0.5, 0.7, 0.6, 0.8, 0.4, 0.3]))
    q[hand.joint_index("index_intermediate_joint")] += 0.2
    cmd = act.actuators_from_joints(q)
    u_ref = np.linalg.lstsq(np.asarray(act.A_u), q - act.b_u, rcond=None)[0]
    np.testing.assert_allclose(cmd.u, u_ref, atol=1e-12)
    c = 1.06399  # index_intermediate = c·index_proximal − 0.04545: the LS shares the 0.2 between both
    i = act.actuator_index("index")
    assert cmd.u[i] == pytest.approx(0.5 + c * 0.2 / (1 + c * c), abs=1e-12)
    r = cmd.residual
    assert r[hand.joint_index("index_proximal_joint")] == pytest.approx(-c * 0.2 / (1 + c * c), abs=1e-12)
    assert r[hand.joint_index("index_intermediate_joint")] == pytest.approx(0.2 / (1 + c * c), abs=1e-12)
    assert not cmd.consistent and cmd.max_residual == pytest.approx(c * 0.2 / (1 + c * c), abs=1e-12)
    np.testing.assert_allclose(np.asarray(act.A_u).T @ cmd.residual, 0.0, atol=1e-12)  # LS optimality


def test_out_of_range_actuators(hands):
    hand = hands["inspire"]
    act = Actuation(hand)
    u = np.array([0.5, 0.5, 0.5, 1.6, 0.3, 0.2])  # index beyond its 1.47 upper limit
    with pytest.raises(ActuatorRangeError, match=r"index = 1\.6 outside \[0, 1\.47\]"):
        act.joints_from_actuators(u)
    cmd = act.joints_from_actuators(u, out_of_range="clip")
    assert cmd.clipped and cmd.out_of_range.tolist() == [False, False, False, True, False, False]
    assert cmd.u[3] == 1.47 and cmd.q[hand.joint_index("index_proximal_joint")] == pytest.approx(1.47)
    q = np.array(hand.coupling.expand(np.array([0.5, 0.5, 0.5, 0.5, 0.2, 0.9])))  # pitch 0.9 > 0.6
    with pytest.raises(ActuatorRangeError, match="thumb_bend = 0.9"):
        act.actuators_from_joints(q)
    assert act.actuators_from_joints(q, out_of_range="clip").out_of_range[act.actuator_index("thumb_bend")]
    with pytest.raises(UnknownNameError, match="unknown out_of_range mode 'wrap'"):
        act.joints_from_actuators(u, out_of_range="wrap")
    with pytest.raises(MappingShapeError, match=r"actuator commands must end in dimension 6 \(pinky, ring"):
        act.joints_from_actuators(np.zeros(5))
    with pytest.raises(MappingShapeError, match="NaN"):
        act.actuators_from_joints(np.full(12, np.nan))
    with pytest.raises(UnknownNameError, match="unknown actuator 'thumb'"):
        act.actuator_index("thumb")


# ---------------------------------------------------------------------------------------------- real models
def _urdf_mimics(path):
    out = []
    for j in ET.parse(path).getroot().iter("joint"):
        m = j.find("mimic")
        if m is not None:
            out.append((j.get("name"), m.get("joint"), float(m.get("multiplier", 1)), float(m.get("offset", 0))))
    return out


@pytest.mark.parametrize("name,urdf,n_mimic", [("schunk_svh", "schunk_svh_hand_right.urdf", 11),
                                               ("inspire", "inspire_hand_right.urdf", 6)])
@pytest.mark.parametrize("model", ["builtin", "vendor"])
def test_vendor_mimic_relations_are_reproduced(name, urdf, n_mimic, model):
    path = shared_path("data", "hands", name, urdf)
    mimics = _urdf_mimics(path)
    assert len(mimics) == n_mimic
    hand = load_hand(name, model=model, vendor_dir=path.parents[1])
    act = Actuation(hand)
    u = random_u(act, np.random.default_rng(2), 100)
    q = act.joints_from_actuators(u).q
    for joint, src, mult, off in mimics:
        err = q[:, hand.joint_index(joint)] - (mult * q[:, hand.joint_index(src)] + off)
        assert np.abs(err).max() < 1e-12, joint
    np.testing.assert_allclose(act.actuators_from_joints(q).u, u, atol=1e-12)


def test_shadow_tendons_match_mujoco_and_the_builtin():
    """u = C q equals MuJoCo's own actuator lengths (J0 tendons included) on the Menagerie model."""
    mujoco = pytest.importorskip("mujoco")
    xml = shared_path("data", "hands_mjcf", "shadow_hand", "right_hand.xml")
    hand = load_hand("menagerie_shadow", model="vendor", vendor_dir=xml.parents[1])
    act = Actuation(hand)
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    for q in hand.random_q(rng, 20):
        for j, v in zip(hand.joint_names, q):
            d.qpos[m.jnt_qposadr[m.joint(j).id]] = v
        mujoco.mj_forward(m, d)
        length = {m.actuator(a).name: d.actuator_length[a] for a in range(m.nu)}
        u = act.actuators_from_joints(q, out_of_range="clip").u
        for a, name in enumerate(act.actuator_names):
            assert u[a] == pytest.approx(length[name], abs=1e-12), name
    # the built-in Shadow's description says the same (Menagerie prefixes joints rh_ and actuators rh_A_)
    builtin = Actuation(load_hand("shadow"))

    def table(a, jp, ap):
        return {n[len(ap):]: {j[len(jp):]: c for j, c in zip(a.joint_names, row) if c}
                for n, row in zip(a.actuator_names, np.asarray(a.C))}

    assert table(act, "rh_", "rh_A_") == table(builtin, "", "")
    np.testing.assert_allclose(np.asarray(act.range), np.asarray(builtin.range), atol=1e-4)
