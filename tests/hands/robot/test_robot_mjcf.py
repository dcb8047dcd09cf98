"""MJCF hands: both MuJoCo Menagerie hands load, their FK equals MuJoCo's own FK (1e-9), their collision
geometry is MuJoCo's, tendons become actuator couplings, and joint equalities become the coupling."""
from __future__ import annotations

import numpy as np
import pytest

from _robot_support import VENDOR_MJCFS
from conftest import shared_path
from hands.errors import CouplingError, ModelError
from hands.robot import load_hand, load_mjcf

mujoco = pytest.importorskip("mujoco")


def _mj_pose(d, b):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = d.xmat[b].reshape(3, 3), d.xpos[b]
    return T


@pytest.fixture(scope="module", params=list(VENDOR_MJCFS))
def menagerie(request):
    path = shared_path("data", "hands_mjcf", VENDOR_MJCFS[request.param])
    hand = load_hand(request.param, model="vendor", vendor_dir=shared_path("data", "hands_mjcf"))
    m = mujoco.MjModel.from_xml_path(str(path))
    return hand, m


def test_fk_equals_mujoco_kinematics(menagerie):
    hand, m = menagerie
    d = mujoco.MjData(m)
    adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in hand.joint_names]
    bodies = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, m.nbody)]
    assert hand.root_link == bodies[0]
    rng = np.random.default_rng(0)
    for q in hand.random_q(rng, 50):
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        # the hand's world is its root body; MuJoCo places that body at a fixed pose in its world
        T_world_root = _mj_pose(d, 1)
        T = hand.fk(q, bodies, T_world_root)
        for k, b in enumerate(range(1, m.nbody)):
            np.testing.assert_allclose(T[k], _mj_pose(d, b), rtol=0, atol=1e-9, err_msg=bodies[k])


def test_collision_geometry_is_mujocos(menagerie):
    hand, m = menagerie
    d = mujoco.MjData(m)
    q = hand.random_q(np.random.default_rng(1))
    d.qpos[[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in hand.joint_names]] = q
    mujoco.mj_kinematics(m, d)
    colliding = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
    poses = hand.collision_poses(q, _mj_pose(d, 1))
    assert len(poses) == len(colliding) > 15
    for (name, link, T), g in zip(poses, colliding):
        assert link == mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g])
        np.testing.assert_allclose(T[:3, 3], d.geom_xpos[g], atol=1e-9, err_msg=name)
        np.testing.assert_allclose(T[:3, :3], d.geom_xmat[g].reshape(3, 3), atol=1e-9, err_msg=name)
    # sizes: the Menagerie Shadow's meshes are millimetre files scaled by a <default> class (pin's own MJCF
    # geometry parser loses that scale); ours are metres
    for obj in hand.collision_model.geometryObjects:
        if hasattr(obj.geometry, "vertices"):
            assert np.abs(np.asarray(obj.geometry.vertices())).max() < 0.1, obj.name


def test_actuators_and_tendons(menagerie):
    hand, m = menagerie
    desc = hand.description
    assert desc.actuators_from == "model" and len(desc.actuators) == m.nu
    d = mujoco.MjData(m)
    adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in hand.joint_names]
    for q in hand.random_q(np.random.default_rng(2), 10):
        d.qpos[adr] = q
        mujoco.mj_forward(m, d)
        # u = C q is MuJoCo's actuator length (gear · joint or fixed-tendon length)
        np.testing.assert_allclose(desc.C @ q, d.actuator_length, atol=1e-12)
    np.testing.assert_allclose(desc.actuator_range, m.actuator_ctrlrange, atol=0)
    if hand.name == "menagerie_shadow":
        row = desc.C[desc.actuator_names.index("rh_A_FFJ0")]
        assert row[hand.joint_index("rh_FFJ1")] == row[hand.joint_index("rh_FFJ2")] == 1.0 and row.sum() == 2.0
        assert len(desc.actuators) == 20 and hand.n_joints == 24


EQUALITY_MJCF = """
<mujoco model="two_link_{tag}">
  <worldbody>
    <body name="base">
      <geom type="box" size="0.01 0.01 0.01"/>
      <body name="l1" pos="0 0 0.02">
        <joint name="a" axis="0 1 0" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.005"/>
        <body name="l2" pos="0 0 0.04">
          <joint name="b" axis="0 1 0" range="-1 1"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.03" size="0.005"/>
        </body>
      </body>
    </body>
  </worldbody>
  <equality><joint joint1="b" joint2="a" polycoef="{poly}"/></equality>
</mujoco>
"""


def test_joint_equality_becomes_the_coupling(tmp_path):
    p = tmp_path / "eq.xml"
    p.write_text(EQUALITY_MJCF.format(tag="lin", poly="0.1 0.5 0 0 0"))
    hand = load_mjcf(p)
    assert hand.independent_names == ("a",) and hand.coupling.coupled_names == ("b",)
    m = mujoco.MjModel.from_xml_path(str(p))
    d = mujoco.MjData(m)
    for a in np.linspace(-1, 1, 7):
        q = hand.coupling.expand([a])
        np.testing.assert_allclose(q, [a, 0.5 * a + 0.1], atol=1e-15)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        eq_rows = d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        assert eq_rows.sum() == 1 and abs(d.efc_pos[: d.nefc][eq_rows][0]) < 1e-12  # MuJoCo sees it satisfied


def test_nonlinear_equality_and_bad_models_are_clear_errors(tmp_path):
    p = tmp_path / "eq2.xml"
    p.write_text(EQUALITY_MJCF.format(tag="quad", poly="0 0.5 0.2 0 0"))
    with pytest.raises(CouplingError, match="only linear couplings"):
        load_mjcf(p)
    with pytest.raises(ModelError, match="MJCF file not found"):
        load_mjcf(tmp_path / "missing.xml")
    free = tmp_path / "free.xml"
    free.write_text('<mujoco><worldbody><body name="b"><freejoint name="f"/><geom size="0.01"/></body>'
                    "</worldbody></mujoco>")
    with pytest.raises(ModelError, match="only hinge/slide joints"):
        load_mjcf(free)
