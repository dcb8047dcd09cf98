"""The five vendor URDFs compile in MuJoCo (balanceinertia, no warnings printed) and MuJoCo's FK equals ours."""
from __future__ import annotations

import numpy as np
import pytest

from _robot_support import VENDOR_URDFS
from conftest import shared_path
from hands.errors import ModelError
from hands.robot import load_hand
from hands.robot.mujoco_compile import compile_hand, compile_urdf, strip_obj_texture

mujoco = pytest.importorskip("mujoco")


def _vendor(name):
    return load_hand(name, model="vendor", vendor_dir=shared_path("data", "hands"))


@pytest.mark.parametrize("name", list(VENDOR_URDFS))
def test_vendor_urdf_compiles_silently_and_fk_matches(name, capfd):
    hand = _vendor(name)
    capfd.readouterr()
    mh = compile_hand(hand)
    out, err = capfd.readouterr()
    assert "WARNING" not in err + out and err == "", err  # Shadow's OBJ texture warnings are gone
    m, d = mh.model, mujoco.MjData(mh.model)
    assert mh.joint_names == hand.joint_names and set(hand.link_names) <= set(mh.body_ids)
    links = list(hand.link_names)
    for q in hand.random_q(np.random.default_rng(0), 30):
        d.qpos[:] = mh.qpos(q)
        mujoco.mj_kinematics(m, d)
        T = hand.fk(q, links)
        for k, link in enumerate(links):
            b = mh.body_ids[link]
            np.testing.assert_allclose(T[k, :3, 3], d.xpos[b], atol=1e-6, err_msg=link)
            np.testing.assert_allclose(T[k, :3, :3], d.xmat[b].reshape(3, 3), atol=1e-6, err_msg=link)


@pytest.mark.parametrize("name", ["schunk_svh", "inspire"])
def test_mujoco_mimic_equalities_are_our_coupling(name):
    hand = _vendor(name)
    mh = compile_hand(hand)
    m = mh.model
    assert m.neq == hand.n_joints - hand.n_independent
    for q in hand.random_q(np.random.default_rng(1), 10):
        d = mujoco.MjData(m)
        d.qpos[:] = mh.qpos(q)
        mujoco.mj_forward(m, d)
        eq = d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        assert eq.sum() == m.neq and np.abs(d.efc_pos[: d.nefc][eq]).max() < 1e-12


@pytest.mark.parametrize("name", ["schunk_svh", "allegro"])
def test_balanceinertia_is_what_makes_svh_and_allegro_compile(name):
    with pytest.raises(ModelError, match=r"(?s)inertia must satisfy A \+ B >= C.*balanceinertia=True"):
        compile_urdf(shared_path("data", "hands", VENDOR_URDFS[name]), balanceinertia=False)


def test_builtin_and_mjcf_hands_compile():
    b = pytest.importorskip("hands.robot.builtin", reason="built-in hands not available")
    hand = load_hand("allegro", "left")
    mh = compile_hand(hand)
    d = mujoco.MjData(mh.model)
    q = hand.random_q(np.random.default_rng(2))
    d.qpos[:] = mh.qpos(q)
    mujoco.mj_kinematics(mh.model, d)
    for link in ("link_3.0_tip", "link_15.0_tip"):
        np.testing.assert_allclose(hand.positions(q, [link])[0], d.xpos[mh.body_ids[link]], atol=1e-6)
    assert b.BUILTIN_NAMES
    hm = load_hand("menagerie_allegro", model="vendor", vendor_dir=shared_path("data", "hands_mjcf"))
    assert compile_hand(hm).model.nu == 16


def test_strip_obj_texture():
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1\nf 1//1 2//1 3//1\nf 1/2 2/2 3/2\n"
    want = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf 1//1 2//1 3//1\nf 1 2 3\n"
    assert strip_obj_texture(text) == want
