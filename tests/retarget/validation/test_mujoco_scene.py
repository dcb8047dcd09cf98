"""MuJoCo scenes: the vendor hands of ../shared compile without warnings, kinematics agree with Pinocchio,
couplings become the right equalities, objects get the right mass properties, bad input is refused."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from conftest import shared_path
from hands.robot import load_urdf
from retarget.validation.mujoco_scene import (
    SceneConfig,
    SceneInputError,
    SceneModelError,
    build_scene,
    capture_mujoco_warnings,
    kp_for_hand,
)
from transfer.errors import ObjectError
from transfer.parts import convex_decomposition, mass_properties_per_density

VENDOR = {
    "allegro": "allegro_hand_right.urdf",
    "inspire": "inspire_hand_right.urdf",
    "leap": "leap_hand_right.urdf",
    "schunk_svh": "schunk_svh_hand_right.urdf",
    "shadow": "shadow_hand_right.urdf",
}


@pytest.fixture(scope="module")
def mug():
    return convex_decomposition(shared_path("data", "objects", "ycb", "025_mug", "textured.obj"))


def _l_prism(a=0.10, w=0.02, h=0.02) -> trimesh.Trimesh:
    """One closed, non-convex L-shaped prism (legs a long, w wide, h high)."""
    poly = np.array([[0, 0], [a, 0], [a, w], [w, w], [w, a], [0, a]], float)
    n = len(poly)
    V = np.vstack([np.c_[poly, np.zeros(n)], np.c_[poly, np.full(n, h)]])
    cap = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]]  # fan from the L's outer corner: all inside the L
    F = [[c[0], c[2], c[1]] for c in cap] + [[n + c[0], n + c[1], n + c[2]] for c in cap]
    for i in range(n):
        j = (i + 1) % n
        F += [[i, j, n + j], [i, n + j, n + i]]
    return trimesh.Trimesh(V, np.array(F), process=True)


def _box_parts(extents=(0.05, 0.04, 0.03)):
    b = trimesh.creation.box(extents=extents)
    return [(b.vertices, b.faces)]


@pytest.mark.parametrize("folder", sorted(VENDOR))
def test_vendor_urdf_scene_compiles_without_warnings_and_matches_pinocchio(folder, mug, capfd):
    hand = load_urdf(shared_path("data", "hands", folder, VENDOR[folder]))
    capfd.readouterr()
    scene = build_scene(hand, mug, SceneConfig(strict=False))
    out, err = capfd.readouterr()
    assert scene.compile_warnings == ()
    assert "WARNING" not in out + err and "warning" not in err.lower()
    assert scene.joint_names == hand.joint_names
    assert scene.model.nu == hand.n_independent
    # Forward kinematics of every link: MuJoCo's bodies vs Pinocchio's frames at a random q and wrist pose.
    rng = np.random.default_rng(7)
    q = hand.random_q(rng)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=3).as_matrix()
    T[:3, 3] = [0.1, -0.2, 0.3]
    scene.reset(q, T, np.eye(4))
    links = list(hand.link_names)
    np.testing.assert_allclose(scene.T_world_bodies(links), hand.fk(q, links, T), atol=1e-10)
    np.testing.assert_allclose(scene.T_world_wrist(), T, atol=1e-10)


@pytest.mark.parametrize("folder", ["schunk_svh", "inspire"])
def test_mimic_joints_become_equalities_from_the_coupling(folder, mug):
    hand = load_urdf(shared_path("data", "hands", folder, VENDOR[folder]))
    scene = build_scene(hand, mug)
    m = scene.model
    C = hand.coupling
    joint_eqs = [e for e in range(m.neq) if m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT]
    assert len(joint_eqs) == len(C.coupled_names)
    for e in joint_eqs:
        j1 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.eq_obj1id[e])
        j2 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.eq_obj2id[e])
        i, k = C.joint_names.index(j1), C.independent_names.index(j2)
        np.testing.assert_allclose(m.eq_data[e, :5], [C.b[i], C.A[i, k], 0, 0, 0], atol=1e-12)
    # MuJoCo's own URDF mimic parse (which the scene replaces) says the same for direct mimics.
    own = mujoco.MjSpec.from_file(str(hand.source))
    for e in own.equalities:
        i = C.joint_names.index(e.name1)
        k = C.independent_names.index(e.name2) if e.name2 in C.independent_names else None
        if k is not None:
            np.testing.assert_allclose(np.array(e.data)[:2], [C.b[i], C.A[i, k]], atol=1e-9)


def test_penetration_at_is_reset_and_penetration_now(mug):
    """The pregrasp search's kinematics-and-collision probe gives reset + forward's depth at poses that
    touch, sink into and miss the mug, with the hand's links colliding with each other too."""
    hand = load_urdf(shared_path("data", "hands", "schunk_svh", VENDOR["schunk_svh"]))
    scene = build_scene(hand, mug)
    rng = np.random.default_rng(4)
    depths = []
    for _ in range(12):
        q = np.clip(hand.coupling.expand(rng.uniform(hand.lower_independent, hand.upper_independent)), hand.lower,
                    hand.upper)
        T_ww, T_wo = np.eye(4), np.eye(4)
        T_wo[:3, 3] = rng.uniform(-0.06, 0.06, 3) + [0.0, 0.0, 0.12]
        probe = scene.penetration_at(q, T_ww, T_wo)
        scene.reset(q, T_ww, T_wo)
        assert probe == pytest.approx(scene.penetration_now(), abs=1e-12)
        depths.append(probe)
    assert max(depths) > 0.005 and min(depths) == 0.0  # some poses sink in, some miss


def test_coupled_joints_follow_their_source_in_simulation(mug):
    hand = load_urdf(shared_path("data", "hands", "schunk_svh", VENDOR["schunk_svh"]))
    # mid-range q has the vendor SVH's fingers through each other (the geometric check says so too): no hand-hand
    # contacts here, only the couplings are under test
    scene = build_scene(hand, mug, SceneConfig(self_contacts=False))
    T_far = np.eye(4)
    T_far[:3, 3] = [1.0, 0.0, 0.0]  # the object out of reach
    q_ind = 0.5 * (hand.lower_independent + hand.upper_independent)
    q = np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)
    scene.reset(np.clip(hand.coupling.expand(hand.lower_independent), hand.lower, hand.upper), np.eye(4), T_far)
    scene.data.ctrl[:] = scene.actuator_targets(q)
    mujoco.mj_step(scene.model, scene.data, nstep=1000)
    q_sim = scene.hand_q()
    _, residual = hand.coupling.reduce(q_sim)
    assert np.abs(residual).max() < 2e-3  # equalities hold the couplings while the hand moves
    np.testing.assert_allclose(q_sim, q, atol=0.02)


def test_menagerie_shadow_mjcf_compiles_without_warnings_with_its_tendons(mug, capfd):
    path = shared_path("data", "hands_mjcf", "shadow_hand", "right_hand.xml")
    capfd.readouterr()
    scene = build_scene(path, mug)
    out, err = capfd.readouterr()
    assert scene.compile_warnings == () and "WARNING" not in out + err
    assert scene.kind == "mjcf" and len(scene.joint_names) == 24 and scene.model.nu == 20
    # The tendon actuator rh_A_FFJ0 targets J1 + J2 (coefficients 1, 1 in the Menagerie model).
    q = np.zeros(24)
    q[scene.joint_names.index("rh_FFJ1")] = 0.3
    q[scene.joint_names.index("rh_FFJ2")] = 0.5
    tgt = scene.actuator_targets(q)
    a = scene.actuator_names.index("rh_A_FFJ0")
    assert tgt[a] == pytest.approx(0.8, abs=1e-12)
    with pytest.raises(SceneModelError, match="one hand body"):
        build_scene(shared_path("data", "hands_mjcf", "shadow_hand", "scene_right.xml"), mug)


def test_compile_warnings_are_caught():
    """The vendor Shadow OBJ loaded by MuJoCo's own decoder warns about texture coordinates (the scenes avoid
    it by handing MuJoCo the vertex arrays): the capture sees that warning."""
    obj = shared_path("data", "hands", "shadow", "meshes", "collision", "th_proximal_E3M5.obj")
    spec = mujoco.MjSpec()
    spec.add_mesh(name="m", file=str(obj))
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="m")
    with capture_mujoco_warnings() as msgs:
        spec.compile()
    assert any("texture coordinate" in m for m in msgs), msgs


def test_kp_is_chosen_per_hand():
    assert kp_for_hand("shadow_right") == 4.0 and kp_for_hand("svh") == 5.0
    assert kp_for_hand("inspire_hand_right") == 3.0 and kp_for_hand("unknown_hand") == 4.0


# ------------------------------------------------------------------------------------------------ objects
def test_box_mass_properties_are_analytic():
    a, b, c = 0.05, 0.04, 0.03
    vol, com, I = mass_properties_per_density(_box_parts((a, b, c)))
    assert vol == pytest.approx(a * b * c, rel=1e-12)
    np.testing.assert_allclose(com, 0, atol=1e-15)
    np.testing.assert_allclose(np.diag(I), vol / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]), rtol=1e-10)


def test_two_parts_use_the_parallel_axis_theorem():
    b1, b2 = trimesh.creation.box(extents=[0.02] * 3), trimesh.creation.box(extents=[0.02] * 3)
    b2.apply_translation([0.1, 0, 0])
    vol, com, I = mass_properties_per_density([(b1.vertices, b1.faces), (b2.vertices, b2.faces)])
    v = 0.02**3
    assert vol == pytest.approx(2 * v)
    np.testing.assert_allclose(com, [0.05, 0, 0], atol=1e-15)
    i0 = v / 12 * 2 * 0.02**2
    np.testing.assert_allclose(np.diag(I), [2 * i0, 2 * (i0 + v * 0.05**2), 2 * (i0 + v * 0.05**2)], rtol=1e-10)


def test_scene_mass_is_density_times_volume_or_given(mug):
    s = build_scene(shared_path("data", "hands", "allegro", VENDOR["allegro"]), mug, SceneConfig(density=800.0))
    assert s.object_mass == pytest.approx(800.0 * mug.volume_m3, rel=1e-9)
    s2 = build_scene(shared_path("data", "hands", "allegro", VENDOR["allegro"]), mug, SceneConfig(object_mass=0.25))
    assert s2.object_mass == pytest.approx(0.25)


def test_ycb_object_uses_its_shipped_vhacd_parts(mug):
    assert mug.method == "sibling-vhacd" and len(mug.parts) > 20
    # V-HACD's parts lie up to 3.5 mm inside the scan: grown to contain it (transfer.parts.cover_surface)
    assert mug.visual is not None and len(mug.warnings) == 1 and "grown by up to" in mug.warnings[0]
    # The mug is hollow: its parts hold ~0.2 L of material, far below its ~0.9 L convex hull.
    hull = trimesh.Trimesh(*mug.visual, process=False).convex_hull.volume
    assert 1e-4 < mug.volume_m3 < 0.5 * hull
    assert not mug.parts[0][0].flags.writeable


def test_object_without_decomposition_is_decomposed_or_hulled(tmp_path):
    """A non-convex L-shape: CoACD splits it; decompose='hull' warns that it fills the concavity."""
    L = _l_prism()
    assert L.is_watertight and not L.is_convex
    path = tmp_path / "L.stl"
    L.export(path)
    hull = convex_decomposition(path, decompose="hull")
    assert hull.method == "convex-hull" and hull.warnings and "convex hull" in hull.warnings[0]
    pytest.importorskip("coacd")
    dec = convex_decomposition(path, decompose="coacd")
    assert dec.method in ("coacd", "mesh-parts") and len(dec.parts) >= 2
    assert dec.volume_m3 < 0.8 * hull.volume_m3  # the hull fills the L's inner corner


def test_bad_objects_raise_clear_errors(tmp_path):
    with pytest.raises(ObjectError, match="not found"):
        convex_decomposition(tmp_path / "missing.obj")
    big = trimesh.creation.box(extents=[50.0, 40.0, 190.0])  # millimetres
    with pytest.raises(ObjectError, match="millimetres"):
        convex_decomposition([(big.vertices, big.faces)])
    flat = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], float)
    with pytest.raises(ObjectError, match="no volume"):
        convex_decomposition([(flat, np.array([[0, 1, 2], [1, 3, 2]]))])
    with pytest.raises(ObjectError, match="decompose must be"):
        convex_decomposition(_box_parts(), decompose="vhacd")


def test_bad_hands_and_configs_raise_clear_errors(tmp_path):
    with pytest.raises(SceneInputError, match="not found"):
        build_scene(tmp_path / "nope.urdf", _box_parts())
    p = tmp_path / "hand.stl"
    p.write_text("solid x\nendsolid x\n")
    with pytest.raises(SceneInputError, match="valid: .urdf, .xml"):
        build_scene(p, _box_parts())
    hand = load_urdf(xml=open(shared_path("data", "hands", "allegro", VENDOR["allegro"])).read().replace(
        "meshes/", str(shared_path("data", "hands", "allegro")) + "/meshes/"))
    with pytest.raises(SceneInputError, match="not loaded from a URDF file"):
        build_scene(hand, _box_parts())
    with pytest.raises(SceneInputError, match="timestep"):
        SceneConfig(timestep=0.05)
    with pytest.raises(SceneInputError, match="friction"):
        SceneConfig(friction=-1.0)


def test_mjcf_hand_scene_matches_its_pinocchio_kinematics():
    from hands.robot.mjcf import load_mjcf

    hand = load_mjcf(shared_path("data", "hands_mjcf", "shadow_hand", "right_hand.xml"))
    scene = build_scene(hand, _box_parts())
    assert scene.compile_warnings == () and scene.joint_names == hand.joint_names and scene.model.nu == 20
    q = hand.random_q(np.random.default_rng(2))
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=5).as_matrix()
    T[:3, 3] = [0.2, 0.1, -0.3]
    scene.reset(q, T, np.eye(4))
    links = list(hand.link_names)
    np.testing.assert_allclose(scene.T_world_bodies(links), hand.fk(q, links, T), atol=1e-10)


@pytest.mark.parametrize("name", ["schunk_svh", "shadow", "inspire", "allegro", "leap"])
def test_builtin_hand_scene_compiles_and_matches(name):
    from hands.robot import builtin

    hand = builtin.build(name)
    scene = build_scene(hand, _box_parts())
    assert scene.compile_warnings == ()
    q = hand.random_q(np.random.default_rng(4))
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.1, 0.2]
    scene.reset(q, T, np.eye(4))
    links = list(hand.link_names)
    np.testing.assert_allclose(scene.T_world_bodies(links), hand.fk(q, links, T), atol=1e-10)
