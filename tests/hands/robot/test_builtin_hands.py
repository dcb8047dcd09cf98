"""Built-in hands: tables -> URDF -> Hand, against the vendor URDFs in ../shared and against their own mirror."""
from __future__ import annotations

import tomllib

import coal
import numpy as np
import pinocchio as pin
import pytest
import trimesh

from conftest import shared_path
from hands.errors import InputError, ModelError, UnknownNameError
from hands.robot import load_urdf
from hands.robot.builtin import BUILTIN_NAMES, TABLE_DIR, build, mirror_name_map, table, urdf_xml
from hands.robot.builtin.extract import extract_table, mesh_vertices
from hands.robot.builtin.fit import enclosing_capsule, fit_box, fit_capsule, fit_primitive
from hands.robot.builtin.primitives import Box, Capsule, Cylinder, Sphere, matrix_to_rpy, signed_distance
from hands.robot.builtin.table import dump_table, read_table, reflection_matrix, table_from_dict

SIDES = ("right", "left")
N_CONFIGS = 1000
VENDOR_FILE = {n: f"{n}_hand_right.urdf" for n in BUILTIN_NAMES}


def vendor_hand(name):
    path = shared_path("data", "hands", name, VENDOR_FILE[name])
    return load_urdf(path, check_visual=False)


def random_q(hand, rng, n):
    """Independent joints uniform in their limits, expanded through the coupling (not clipped: exact coupling)."""
    lo, hi = hand.lower_independent, hand.upper_independent
    return hand.coupling.expand(lo + rng.random((n, hand.n_independent)) * (hi - lo))


def coal_primitive(geom, T):
    """A Coal shape placed at T (4,4) as one of our primitives, so its distances can be evaluated."""
    R, p = T[:3, :3], T[:3, 3]
    if isinstance(geom, coal.Capsule):
        half = geom.halfLength * R[:, 2]
        return Capsule(tuple(p - half), tuple(p + half), geom.radius)
    if isinstance(geom, coal.Box):
        return Box(tuple(p), tuple(2 * geom.halfSide), matrix_to_rpy(R))
    if isinstance(geom, coal.Sphere):
        return Sphere(tuple(p), geom.radius)
    if isinstance(geom, coal.Cylinder):
        return Cylinder(tuple(p), geom.radius, 2 * geom.halfLength, matrix_to_rpy(R))
    raise AssertionError(f"unexpected collision geometry {type(geom).__name__}")


def placed_primitives(hand, q):
    """{link: [primitive in the world]} from the hand's actual Coal collision model at q."""
    out = {}
    for (gname, link, T), g in zip(hand.collision_poses(q), hand.collision_model.geometryObjects):
        out.setdefault(link, []).append((gname, coal_primitive(g.geometry, T)))
    return out


# ----------------------------------------------------------------------------------------------- no vendor files
@pytest.mark.parametrize("side", SIDES)
@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_builtin_loads_without_vendor_files(name, side):
    t = table(name, side)
    xml = urdf_xml(name, side)
    assert "<mesh" not in xml and "filename" not in xml  # self-contained: primitives only
    assert 'version="1.1"' in xml  # urdfdom keeps <capsule> only then
    hand = build(name, side)
    assert hand.side == side and hand.name == name
    assert set(hand.joint_names) == set(t.movable_joint_names)
    assert set(t.link_names) <= set(hand.link_names)
    assert set(j.name for j in t.joints) <= set(hand.frame_names)
    kinds = [g.geometry.__class__.__name__.lower() for g in hand.collision_model.geometryObjects]
    want = [p.kind for l in t.links for p in l.collision]
    assert sorted(kinds) == sorted(want)  # every primitive, capsules included, reached the Coal model
    assert hand.coupling.n_independent == sum(1 for j in t.joints if j.type != "fixed" and j.mimic is None)
    assert build(name, side) is not hand  # each call its own Hand (own pin.Data)


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_table_file_is_what_the_writer_writes(name):
    path = TABLE_DIR / f"{name}.toml"
    text = path.read_text()
    assert dump_table(read_table(path)) == text  # no hand edits, exact float round trip
    assert "Produced by: python -m hands.robot.builtin.extract" in text
    if name == "inspire":
        assert "never its meshes" in text  # its licence grants no redistribution: numbers only


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(UnknownNameError) as e:
        build("shadowhand")
    msg = str(e.value)
    assert all(n in msg for n in BUILTIN_NAMES) and "right, left" in msg
    with pytest.raises(UnknownNameError, match="valid sides: right, left"):
        build("allegro", "both")
    with pytest.raises(UnknownNameError):
        urdf_xml("leap", "Left")


def _table_dict(name):
    return tomllib.loads((TABLE_DIR / f"{name}.toml").read_text())


def test_bad_tables_raise_one_clear_error():
    d = _table_dict("inspire")
    j = next(j for j in d["joint"] if "mimic" in j)
    j["mimic"]["joint"] = "thumb_yaw"
    with pytest.raises(UnknownNameError, match="thumb_yaw.*valid joints: .*thumb_proximal_yaw_joint"):
        table_from_dict(d, "bad.toml")
    d = _table_dict("allegro")
    d["link"][0]["collision"][0]["type"] = "cone"
    with pytest.raises(ModelError, match="'cone' is not one of capsule, box, sphere, cylinder"):
        table_from_dict(d, "bad.toml")
    d = _table_dict("allegro")
    d["link"][0]["collision"][0]["size"] = [0.04, -0.1, 0.04]
    with pytest.raises(ModelError, match="box size must be positive"):
        table_from_dict(d, "bad.toml")
    d = _table_dict("leap")
    d["joint"][3]["parent"] = "palm"
    with pytest.raises(UnknownNameError, match="unknown link 'palm'"):
        table_from_dict(d, "bad.toml")
    d = _table_dict("leap")
    d["hand"]["table_version"] = 7
    with pytest.raises(ModelError, match="table_version 7"):
        table_from_dict(d, "bad.toml")


# ----------------------------------------------------------------------------------------------- left = mirror
@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_left_hand_is_the_mirror_image(name):
    right, left = build(name, "right"), build(name, "left")
    names = mirror_name_map(name)
    S = table(name).reflection()
    assert np.allclose(S @ S, np.eye(3)) and np.isclose(np.linalg.det(S), -1)
    # same q (mapped by name), same limits and coupling
    perm = np.array([left.joint_index(names[j]) for j in right.joint_names])
    assert np.array_equal(left.lower[perm], right.lower) and np.array_equal(left.upper[perm], right.upper)
    rng = np.random.default_rng(1)
    q_r = random_q(right, rng, 200)
    q_l = np.empty_like(q_r)
    q_l[:, perm] = q_r
    _, residual = left.coupling.reduce(q_l)
    assert np.abs(residual).max() < 1e-12  # the mirrored mimic tags hold for the mapped configuration
    frames = [f for f in right.frame_names if f != "universe"]
    F_r = right.fk(q_r, frames)
    F_l = left.fk(q_l, [names[f] for f in frames])
    S4 = np.eye(4)
    S4[:3, :3] = S
    assert np.abs(F_l - S4 @ F_r @ S4).max() < 1e-12  # FK_left(q) = S FK_right(q) S
    # bodies are mirrored too: in the mirrored joint frames, c' = S c and I' = S I S
    for i in range(1, right.model.njoints):
        I_r = right.model.inertias[i]
        I_l = left.model.inertias[left.model.getJointId(names[right.model.names[i]])]
        assert I_l.mass == I_r.mass and np.abs(I_l.lever - S @ I_r.lever).max() < 1e-15
        assert np.abs(I_l.inertia - S @ I_r.inertia @ S).max() < 1e-15
    # collision: every left primitive is the mirror image of its right one (compare distance fields)
    offsets = rng.uniform(-0.06, 0.06, (4000, 3))  # points around each shape, inside and out
    for k in (0, 17):
        prim_r, prim_l = placed_primitives(right, q_r[k]), placed_primitives(left, q_l[k])
        assert {names[l] for l in prim_r} == set(prim_l)
        for link, items in prim_r.items():
            assert len(items) == len(prim_l[names[link]])
            for (g_r, p_r), (g_l, p_l) in zip(items, prim_l[names[link]]):
                assert g_l == names[link] + g_r[len(link):] and p_l.kind == p_r.kind
                centre = np.mean([p_r.p0, p_r.p1], axis=0) if isinstance(p_r, Capsule) else np.asarray(p_r.center)
                x = centre + offsets
                assert np.abs(p_l.signed_distance(x @ S.T) - p_r.signed_distance(x)).max() < 1e-12, g_r


def test_left_svh_renames_right_to_left():
    t = table("schunk_svh", "left")
    assert all("right" not in n for n in t.link_names + t.joint_names)
    assert "left_hand_Thumb_Flexion" in t.movable_joint_names and "thtip" in t.link_names
    assert mirror_name_map("allegro")["joint_0.0"] == "joint_0.0"  # no 'right' in Allegro's names: kept


# ----------------------------------------------------------------------------------------------- primitives, fit
def test_numpy_distances_equal_coal():
    rng = np.random.default_rng(2)
    shapes = [
        (Capsule((0.01, -0.02, 0.0), (0.03, 0.01, 0.04), 0.008), None),
        (Box((0.0, 0.01, 0.02), (0.03, 0.02, 0.05), (0.3, -0.4, 1.1)), None),
        (Sphere((0.01, 0.0, -0.01), 0.012), None),
        (Cylinder((0.0, 0.0, 0.01), 0.01, 0.04, (1.0, 0.2, -0.5)), None),
    ]
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    point = coal.Sphere(1e-12)
    for shape, _ in shapes:
        xml = ('<robot name="t" version="1.1"><link name="a"><collision>'
               f'<origin xyz="{" ".join(map(repr, shape.urdf_origin()[0]))}" '
               f'rpy="{" ".join(map(repr, shape.urdf_origin()[1]))}"/><geometry>'
               f'<{shape.urdf_geometry()[0]} ' + " ".join(f'{k}="{v}"' for k, v in shape.urdf_geometry()[1].items())
               + '/></geometry></collision></link></robot>')
        model = pin.buildModelFromXML(xml)
        gm = pin.buildGeomFromUrdfString(model, xml, pin.COLLISION)
        g = gm.geometryObjects[0]
        T = g.placement
        pts = rng.uniform(-0.05, 0.06, (300, 3))
        ours = shape.signed_distance(pts)
        theirs = []
        for p in pts:
            res = coal.DistanceResult()
            theirs.append(coal.distance(g.geometry, coal.Transform3s(T.rotation, T.translation), point,
                                        coal.Transform3s(np.eye(3), p), req, res))
        # GJK/EPA are iterative: agreement to 1e-6 m; the shape placement from the URDF is what is checked
        assert np.abs(ours - np.array(theirs)).max() < 1e-6, shape.kind


def test_primitives_mirror_across_any_plane():
    rng = np.random.default_rng(7)
    S = reflection_matrix([0.3, -0.5, 0.8])  # oblique: a box must not simply be conjugated by S
    shapes = [Capsule((0.01, -0.02, 0.0), (0.03, 0.01, 0.04), 0.008), Sphere((0.01, 0.0, -0.01), 0.012),
              Box((0.0, 0.01, 0.02), (0.03, 0.02, 0.05), (0.3, -0.4, 1.1)),
              Cylinder((0.0, 0.0, 0.01), 0.01, 0.04, (1.0, 0.2, -0.5))]
    x = rng.uniform(-0.06, 0.06, (3000, 3))
    for p in shapes:
        m = p.mirrored(S)
        assert np.abs(m.signed_distance(x @ S.T) - p.signed_distance(x)).max() < 1e-12, p.kind
        assert np.isclose(m.volume, p.volume)


def test_fit_recovers_known_shapes():
    rng = np.random.default_rng(3)
    # points on a capsule of radius 8 mm around a tilted 40 mm segment
    a, b, r = np.array([0.0, 0.0, 0.0]), np.array([0.01, 0.02, 0.034]), 0.008
    t = rng.random(3000)
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = a + t[:, None] * (b - a) + r * d  # inside the capsule, many on its surface
    pts = pts[Capsule(tuple(a), tuple(b), r).signed_distance(pts) <= 1e-12]
    cap = fit_capsule(pts)
    assert abs(cap.radius - r) < 3e-4
    ends = sorted([np.asarray(cap.p0), np.asarray(cap.p1)], key=lambda e: e @ (b - a))
    assert np.linalg.norm(ends[0] - a) < 1.5e-3 and np.linalg.norm(ends[1] - b) < 1.5e-3
    assert cap.signed_distance(pts).max() < 1e-12  # encloses every point
    # the corners of a rotated box give back that box
    size, rpy, centre = np.array([0.02, 0.05, 0.01]), (0.2, -0.7, 1.3), np.array([0.01, 0.0, -0.03])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size / 2
    R = pin.rpy.rpyToMatrix(*rpy)
    box = fit_box(corners @ R.T + centre)
    assert np.allclose(sorted(box.size), sorted(size), atol=1e-9) and np.allclose(box.center, centre, atol=1e-9)
    res = fit_primitive(corners @ R.T + centre)  # rounded to 1 µm and grown by 2 µm for the table
    assert res.primitive.kind == "box" and res.covered_inside == 1.0
    assert np.allclose(sorted(res.primitive.size), sorted(size + 4e-6), atol=1.5e-6)
    assert np.allclose(res.primitive.center, centre, atol=1e-6) and abs(res.volume_ratio - 1) < 1e-3
    # enclosing_capsule covers everything for any axis
    u = np.array([0.0, 0.6, 0.8])
    a2, b2, r2 = enclosing_capsule(pts, pts.mean(0), u)
    assert Capsule(tuple(a2), tuple(b2), r2).signed_distance(pts).max() < 1e-12


def test_fit_rejects_bad_input(tmp_path):
    with pytest.raises(InputError, match="shape"):
        fit_primitive(np.zeros((10, 2)))
    pts = np.random.default_rng(0).random((10, 3))
    pts[3, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        fit_primitive(pts)
    mm = tmp_path / "finger_mm.obj"
    trimesh.creation.box((20.0, 20.0, 60.0)).export(mm)  # millimetres, no scale
    with pytest.raises(ModelError, match="millimetres"):
        mesh_vertices(mm, (1.0, 1.0, 1.0), (0, 0, 0), (0, 0, 0))


# ----------------------------------------------------------------------------------------------- vs vendor URDFs
@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_builtin_kinematics_equal_vendor(name):
    vendor, hand = vendor_hand(name), build(name)
    assert hand.joint_names == vendor.joint_names
    assert set(vendor.frame_names) <= set(hand.frame_names)  # every vendor link, joint and tip frame exists
    assert set(vendor.link_names) == set(hand.link_names)
    # the coupling reproduces the vendor's mimic tags exactly
    assert hand.independent_names == vendor.independent_names
    assert np.array_equal(hand.coupling.A, vendor.coupling.A) and np.array_equal(hand.coupling.b, vendor.coupling.b)
    assert np.array_equal(hand.lower, vendor.lower) and np.array_equal(hand.upper, vendor.upper)
    for attr in ("effortLimit", "velocityLimit"):
        assert np.array_equal(getattr(hand.model, attr), getattr(vendor.model, attr))
    for I_h, I_v in zip(hand.model.inertias, vendor.model.inertias):
        assert abs(I_h.mass - I_v.mass) < 1e-15
        assert np.abs(I_h.lever - I_v.lever).max() < 1e-12 and np.abs(I_h.inertia - I_v.inertia).max() < 1e-12
    rng = np.random.default_rng(0)
    q = random_q(vendor, rng, N_CONFIGS)
    frames = [f for f in vendor.frame_names if f != "universe"]
    F_h, F_v = hand.fk(q, frames), vendor.fk(q, frames)
    assert np.abs(F_h[..., :3, 3] - F_v[..., :3, 3]).max() < 1e-6  # metres
    assert np.abs(F_h[..., :3, :3] - F_v[..., :3, :3]).max() < 1e-6


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_builtin_collision_covers_vendor_geometry(name):
    vendor, hand = vendor_hand(name), build(name)
    q = random_q(vendor, np.random.default_rng(4), 1)[0]
    mine = placed_primitives(hand, q)
    names_v = [g.name for g in vendor.collision_model.geometryObjects]
    assert names_v == [g.name for g in hand.collision_model.geometryObjects]  # one primitive per vendor element
    for (gname, link, T), g in zip(vendor.collision_poses(q), vendor.collision_model.geometryObjects):
        prim = dict(mine[link])[gname]
        if not isinstance(g.geometry, coal.BVHModelBase):
            # vendor primitives are carried over unchanged: same shape, same placement
            theirs = coal_primitive(g.geometry, T)
            pts = np.random.default_rng(5).normal(size=(500, 3)) * 0.03 + T[:3, 3]
            assert type(prim) is type(theirs)
            assert np.abs(prim.signed_distance(pts) - theirs.signed_distance(pts)).max() < 1e-12, gname
            continue
        v = np.asarray(trimesh.load(g.meshPath, force="mesh").vertices) * np.asarray(g.meshScale)
        v_world = v @ T[:3, :3].T + T[:3, 3]
        own = prim.signed_distance(v_world)
        union = signed_distance(v_world, [p for _, p in mine[link]])
        # the fit encloses every vertex (1 µm float slack); the brief's bar was 90% within 3 mm
        assert np.mean(own <= 1e-6) == 1.0 and union.max() <= 1e-6, (gname, own.max())
        # ... and is not a loose bag: the chosen fits are 1.20x-1.67x the volume of the mesh's convex hull
        hull = trimesh.convex.convex_hull(v).volume
        assert prim.volume / hull < 1.75, (gname, prim.volume / hull)


def test_extract_reproduces_the_committed_table():
    urdf = shared_path("data", "hands", "allegro", VENDOR_FILE["allegro"])
    fresh, reports = extract_table(urdf, "allegro", (0.0, 1.0, 0.0), progress=False)
    committed = read_table(TABLE_DIR / "allegro.toml")
    assert fresh.joints == committed.joints  # kinematics are copied, bit for bit
    assert [l.inertial for l in fresh.links] == [l.inertial for l in committed.links]
    assert len(reports) == 4 and all(r.fit.covered_inside == 1.0 for r in reports)
    for lf, lc in zip(fresh.links, committed.links):
        assert lf.name == lc.name and len(lf.collision) == len(lc.collision)
        for pf, pc in zip(lf.collision, lc.collision):
            if pc.note == "vendor":
                assert pf == pc
            else:
                # A fit is a Nelder-Mead minimum of the enclosing volume. The fitted fingertip is nearly a sphere
                # (a 1 mm segment, 14 mm radius), so its axis direction is almost free: across CPUs the simplex
                # stops at another point of that flat valley (26 µm apart on an AMD EPYC): bit-level agreement
                # cannot hold. What the table is for is collision geometry: the surface must agree to 0.1 mm
                # (1/140 of the radius, 1/10 of the default 1 mm penetration voxel, 1/50 of the 5 mm contact
                # threshold), with every mesh vertex enclosed (covered_inside above).
                pts = np.random.default_rng(6).normal(size=(300, 3)) * 0.02 + np.asarray(
                    pc.p0 if isinstance(pc, Capsule) else pc.center)
                assert np.abs(pf.signed_distance(pts) - pc.signed_distance(pts)).max() < 1e-4


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_builtin_compiles_in_mujoco(name):
    mujoco = pytest.importorskip("mujoco")
    for side in SIDES:
        xml = urdf_xml(name, side).replace(
            'version="1.1">', 'version="1.1">\n<mujoco><compiler balanceinertia="true" discardvisual="true"/></mujoco>', 1)
        m = mujoco.MjModel.from_xml_string(xml)
        assert m.nq == build(name, side).n_joints
        assert m.ngeom == table(name, side).n_primitives
