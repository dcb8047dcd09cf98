"""transfer.objects: loading with unit checks, winding-number signed distance (open scans), SDF grid, poses."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from conftest import shared_path
from transfer.errors import ObjectError
from transfer.objects import (
    load_object,
    nearest_rotation,
    object_from_mesh,
    read_pose,
    read_poses,
    to_object_frame,
)
from transfer.parts import convex_decomposition, cover_surface

YCB = ("048_hammer", "035_power_drill", "025_mug", "065-a_cups", "065-d_cups", "043_phillips_screwdriver",
       "044_flat_screwdriver", "022_windex_bottle", "021_bleach_cleanser", "006_mustard_bottle")


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


# ------------------------------------------------------------------------------------------------ exactness
def test_signed_distance_of_a_box_is_exact_and_its_gradient_is_the_outward_normal():
    obj = object_from_mesh(trimesh.creation.box((0.1, 0.06, 0.04)), name="box")
    assert obj.watertight and obj.volume == pytest.approx(0.1 * 0.06 * 0.04)
    p = np.array([[0, 0, 0], [0.08, 0, 0], [0, 0.031, 0], [0.06, 0.04, 0], [0.0, 0.0, -0.015]])
    sd, g = obj.signed_distance_and_gradient(p)
    expect = [-0.02, 0.03, 0.001, np.hypot(0.01, 0.01), -0.005]
    np.testing.assert_allclose(sd, expect, atol=1e-12)
    np.testing.assert_allclose(g[1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(g[4], [0, 0, -1], atol=1e-12)


def test_signed_distance_gradient_matches_finite_differences_in_a_posed_frame():
    rng = np.random.default_rng(0)
    obj = object_from_mesh(trimesh.creation.icosphere(4, 0.05), name="sphere")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = random_rotation(rng), [0.3, -0.2, 0.5]
    p = T[:3, 3] + rng.normal(size=(200, 3)) * 0.04
    sd, g = obj.signed_distance_and_gradient(p, T)
    h = 1e-6
    fd = np.stack([(obj.signed_distance(p + h * e, T) - obj.signed_distance(p - h * e, T)) / (2 * h)
                   for e in np.eye(3)], axis=1)
    keep = np.linalg.norm(p - T[:3, 3], axis=1) > 0.01  # away from the centre, where the gradient is undefined
    np.testing.assert_allclose(g[keep], fd[keep], atol=1e-5)
    # and the magnitude is the sphere's to the polygonisation error (icosphere 4: < 0.2 mm at r = 5 cm)
    np.testing.assert_allclose(sd, np.linalg.norm(p - T[:3, 3], axis=1) - 0.05, atol=2e-4)


def test_open_mesh_keeps_an_inside_by_the_winding_number():
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    top = np.flatnonzero(box.face_normals[:, 2] > 0.9)
    open_box = trimesh.Trimesh(box.vertices, np.delete(box.faces, top, axis=0), process=False)
    obj = object_from_mesh(open_box, name="open box")  # not an error: a stated method
    assert not obj.watertight
    w = obj.winding_number(np.array([[0, 0, 0], [0, 0, -0.02], [0, 0, 0.1], [0.1, 0, 0]]))
    assert w[0] == pytest.approx(5 / 6, abs=0.02) and w[1] > 0.9 and abs(w[2]) < 0.1 and abs(w[3]) < 0.02
    assert list(obj.contains(np.array([[0, 0, 0], [0.1, 0, 0]]))) == [True, False]


@pytest.mark.shared
@pytest.mark.parametrize("ycb_id", ["021_bleach_cleanser", "043_phillips_screwdriver", "048_hammer"])
def test_sign_matches_exact_containment_on_watertight_scans(ycb_id):
    obj = load_object(shared_path("data", "objects", "ycb", ycb_id, "textured.obj"))
    assert obj.watertight  # these three close up once texture seams are merged
    rng = np.random.default_rng(1)
    lo, hi = obj.bounds
    p = rng.uniform(lo - 0.005, hi + 0.005, size=(4000, 3))
    sd = obj.signed_distance(p)
    exact = obj.mesh.contains(p)  # ray parity: exact on a watertight mesh
    far = np.abs(sd) > 1e-4  # the sign of points within 0.1 mm of the surface is immaterial
    assert np.mean((sd[far] < 0) != exact[far]) == 0.0
    # volume of the winding-number inside vs the divergence theorem (2 mm voxel centres)
    h = 0.002
    axes = [np.arange(lo[i] + h / 2, hi[i], h) for i in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    vol = obj.contains(G).sum() * h**3
    assert vol == pytest.approx(obj.volume, rel=0.05)


@pytest.mark.shared
def test_vhacd_collision_parts_give_the_union_of_convex_parts():
    path = shared_path("data", "objects", "ycb", "025_mug", "collision_vhacd.stl")
    obj = load_object(path)
    raw = trimesh.load(str(path), force="mesh")
    cc = trimesh.graph.connected_components(raw.face_adjacency, nodes=np.arange(len(raw.faces)), engine="scipy")
    from scipy.spatial import ConvexHull

    eqs = [ConvexHull(raw.vertices[np.unique(raw.faces[c])]).equations for c in cc
           if len(np.unique(raw.faces[c])) >= 4]  # a few stray triangles are not parts
    rng = np.random.default_rng(2)
    lo, hi = obj.bounds
    p = rng.uniform(lo, hi, size=(5000, 3))
    inside_union = np.zeros(len(p), bool)
    margin = np.full(len(p), np.inf)
    for e in eqs:
        s = p @ e[:, :3].T + e[:, 3]
        inside_union |= np.all(s <= 0, axis=1)
        margin = np.minimum(margin, np.abs(s).min(axis=1))
    ours = obj.contains(p)
    clear = margin > 1e-4
    assert len(cc) > 3 and np.array_equal(ours[clear], inside_union[clear])


def _outside_union(parts, p):
    """Largest plane distance (≥ 0 outside) of points p to the nearest of the convex parts."""
    from scipy.spatial import ConvexHull

    return np.min([(p @ e[:, :3].T + e[:, 3]).max(1) for e in (ConvexHull(V).equations for V, _ in parts)], axis=0)


def test_cover_surface_grows_only_the_nearest_part_to_contain_points_outside():
    a = trimesh.creation.box((0.02, 0.02, 0.02))
    b = trimesh.creation.box((0.02, 0.02, 0.02))
    b.apply_translation([0.05, 0, 0])
    parts = [(np.asarray(m.vertices), np.asarray(m.faces)) for m in (a, b)]
    pts = np.array([[0.013, 0.0, 0.0], [0.05, 0.0, 0.0128], [0.0, 0.005, 0.005]])  # 3 mm off a, 2.8 mm off b, inside a
    grown, depth = cover_surface(parts, pts)
    assert depth == pytest.approx(0.003)
    assert np.all(_outside_union(grown, pts) <= 1e-9)
    np.testing.assert_allclose(np.sort(grown[0][0], 0)[-1], [0.013, 0.01, 0.01])  # a reaches the 3 mm point ...
    np.testing.assert_allclose(np.sort(grown[1][0], 0)[-1], [0.06, 0.01, 0.0128])  # ... b the other one
    same, d0 = cover_surface(parts, pts[2:])
    assert d0 <= 0 and same[0] is parts[0] and same[1] is parts[1]  # nothing outside: the parts as they were


@pytest.mark.shared
@pytest.mark.parametrize("ycb_id", ["025_mug", "048_hammer"])
def test_vhacd_parts_are_grown_to_contain_the_scan(ycb_id):
    """V-HACD's parts lie millimetres inside the scan in places: the decomposition used everywhere contains it."""
    path = shared_path("data", "objects", "ycb", ycb_id, "textured.obj")
    dec = load_object(path).convex_decomposition()
    raw = convex_decomposition(collision=path.with_name("collision_vhacd.stl"))  # the shipped parts, as given
    assert dec.method == "sibling-vhacd" and raw.method == "file" and len(dec.parts) == len(raw.parts)
    scan = trimesh.load(str(path), force="mesh", process=False)
    p, _ = trimesh.sample.sample_surface(scan, 5000, seed=1)
    before, after = _outside_union(raw.parts, p), _outside_union(dec.parts, p)
    assert before.max() > 0.003 and after.max() < 0.001  # 3.5–4.6 mm outside the shipped parts, < 1 mm now
    assert 0.003 < dec.grown_m < 0.006 and "grown by up to" in dec.warnings[0]
    assert dec.volume_m3 < 1.3 * raw.volume_m3  # grown by millimetres (thin walls: up to a fifth more), not filled in


@pytest.mark.shared
def test_every_ycb_scan_loads_in_metres_with_a_volume():
    for ycb_id in YCB:
        obj = load_object(shared_path("data", "objects", "ycb", ycb_id, "textured.obj"))
        assert obj.name == ycb_id and 0.03 < obj.extents.max() < 0.4
        assert obj.contains(obj.center_of_mass[None])[0] or ycb_id in ("025_mug", "065-a_cups", "065-d_cups")


# ------------------------------------------------------------------------------------------------ fast path
@pytest.mark.shared
def test_sdf_grid_error_against_exact_and_its_gradient():
    obj = load_object(shared_path("data", "objects", "ycb", "065-a_cups", "textured.obj"))
    grid = obj.sdf_grid(0.002)
    rng = np.random.default_rng(3)
    lo, hi = obj.bounds
    p = rng.uniform(lo - 0.01, hi + 0.01, size=(6000, 3))
    exact, g_exact = obj.signed_distance_and_gradient(p)
    fast, g_fast = obj.signed_distance_fast(p)
    err = np.abs(fast - exact)
    near = np.abs(exact) < 0.01
    # trilinear interpolation at 2 mm: below half the spacing near the surface (measured: p99 0.6 mm)
    assert np.percentile(err[near], 99) < 1e-3 and np.median(err[near]) < 1e-4 and err.max() < 2e-3
    # the analytic gradient is the interpolant's (finite differences inside cells)
    h = 1e-7
    fd = np.stack([(grid(p + h * e) - grid(p - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    u = (p - grid.origin) / grid.spacing
    interior = np.all(np.abs(u - np.round(u)) > 1e-3, axis=1)  # the interpolant is only C0 across cell faces
    np.testing.assert_allclose(g_fast[interior], fd[interior], atol=1e-5)
    # and points along the exact gradient direction away from the surface's creases
    cos = np.sum(g_fast * g_exact, axis=1) / np.maximum(np.linalg.norm(g_fast, axis=1), 1e-12)
    assert np.median(cos[near]) > 0.99
    # outside the padded grid: sd(q) + ‖p − q‖, an upper bound (1-Lipschitz sd) that is right in the limit
    far = np.array([[1.0, 0, 0], [0.3, 0.2, -0.1]])
    f, e = obj.signed_distance_fast(far)[0], obj.signed_distance(far)
    assert np.all(f >= e - 1e-3) and np.all(f <= 1.05 * e)


# ------------------------------------------------------------------------------------------------ bad input
def test_millimetre_mesh_is_named():
    big = trimesh.creation.box((97.0, 67.0, 191.0))  # the mustard bottle in millimetres
    with pytest.raises(ObjectError, match="millimetres.*units='mm'"):
        object_from_mesh(big, name="bottle")
    obj = object_from_mesh(big, units="mm", name="bottle")
    assert obj.extents.max() == pytest.approx(0.191)


@pytest.mark.parametrize(
    "mesh,match",
    [
        ((np.zeros((0, 3)), np.zeros((0, 3), int)), "no faces"),
        ((np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]]), np.array([[0, 1, 2], [1, 3, 2]])), "flat"),
    ],
)
def test_meshes_without_volume_are_clear_errors(mesh, match):
    with pytest.raises(ObjectError, match=match):
        object_from_mesh(mesh, name="bad")


def test_open_sheet_encloses_no_volume():
    sphere = trimesh.creation.icosphere(3, 0.05)
    cap = sphere.faces[sphere.triangles_center[:, 2] > 0.03]
    with pytest.raises(ObjectError, match="encloses no volume"):
        object_from_mesh(trimesh.Trimesh(sphere.vertices, cap), name="cap")


def test_bad_queries_units_and_files_are_named(tmp_path):
    obj = object_from_mesh(trimesh.creation.box((0.05, 0.05, 0.05)))
    with pytest.raises(ObjectError, match="NaN"):
        obj.signed_distance(np.array([[np.nan, 0, 0]]))
    with pytest.raises(ObjectError, match=r"shape \(N, 3\)"):
        obj.signed_distance(np.zeros(3))
    with pytest.raises(ObjectError, match="valid units: m, cm, mm"):
        object_from_mesh(trimesh.creation.box((0.05, 0.05, 0.05)), units="inch")
    with pytest.raises(ObjectError, match="not found"):
        load_object(tmp_path / "nope.obj")
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(ObjectError, match="no triangles|no faces|cannot read"):
        load_object(tmp_path / "empty.obj")


# ------------------------------------------------------------------------------------------------ poses
def test_pose_files_in_every_form(tmp_path):
    rng = np.random.default_rng(4)
    Ts = np.stack([np.vstack([np.hstack([random_rotation(rng), rng.normal(size=(3, 1))]), [0, 0, 0, 1]])
                   for _ in range(3)])
    np.save(tmp_path / "one.npy", Ts[0])
    np.save(tmp_path / "seq34.npy", Ts[:, :3])
    np.savez(tmp_path / "seq.npz", other=np.zeros((3, 21, 3)), poses=Ts)
    np.savetxt(tmp_path / "rows.txt", Ts[:, :3].reshape(3, 12))
    np.savetxt(tmp_path / "block.csv", Ts[1], delimiter=",")
    np.testing.assert_allclose(read_pose(tmp_path / "one.npy"), Ts[0], atol=1e-12)
    np.testing.assert_allclose(read_poses(tmp_path / "seq34.npy"), Ts, atol=1e-12)
    np.testing.assert_allclose(read_poses(tmp_path / "seq.npz"), Ts, atol=1e-12)
    np.testing.assert_allclose(read_poses(tmp_path / "rows.txt"), Ts, atol=1e-12)
    np.testing.assert_allclose(read_pose(tmp_path / "block.csv"), Ts[1], atol=1e-12)
    np.testing.assert_allclose(read_pose(tmp_path / "seq.npz", frame=2), Ts[2], atol=1e-12)
    assert not read_poses(tmp_path / "seq.npz").flags.writeable
    with pytest.raises(ObjectError, match="valid frames 0..2"):
        read_pose(tmp_path / "seq.npz", frame=5)
    with pytest.raises(ObjectError, match="pass frame="):
        read_pose(tmp_path / "seq.npz")
    with pytest.raises(ObjectError, match="arrays: other, poses"):
        read_poses(tmp_path / "seq.npz", key="nope")
    bad = Ts[0].copy()
    bad[:3, :3] *= 1.5
    np.save(tmp_path / "bad.npy", bad)
    with pytest.raises(ObjectError, match="not a rotation"):
        read_poses(tmp_path / "bad.npy")
    with pytest.raises(ObjectError, match="proper rotation"):
        to_object_frame(np.zeros(3), bad)


@pytest.mark.shared
def test_dexmv_object_poses_are_projected_onto_rotations():
    path = shared_path("data", "human", "dexmv_relocate_mustard.npz")
    raw = np.load(path)["mustard_pose_cam"]
    poses = read_poses(path, "mustard_pose_cam")
    assert poses.shape == (123, 4, 4)
    R = poses[:, :3, :3]
    np.testing.assert_allclose(np.einsum("tji,tjk->tik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert np.abs(R - raw[:, :3, :3]).max() < 0.01  # DexMV's estimates are 7e-3 off orthonormal
    np.testing.assert_allclose(poses[:, :3, 3], raw[:, :, 3])
    np.testing.assert_allclose(nearest_rotation(R[0]), R[0], atol=1e-12)
    with pytest.raises(ObjectError, match="millimetres|not a rotation|proper"):
        nearest_rotation(np.eye(3) * 2)


def test_the_object_gives_its_convex_parts_once_to_every_stage():
    """One object type: the mapping's planes and the MuJoCo parts both come from ToolObject.convex_decomposition."""
    from retarget.mapping import ConvexParts
    from transfer.parts import convex_decomposition

    box = object_from_mesh(trimesh.creation.box((0.04, 0.06, 0.08)), name="box")
    parts = box.convex_decomposition()
    assert parts is box.convex_decomposition()  # found once, kept on the object
    assert parts.method == "given" and len(parts.parts) == 1
    assert parts.volume_m3 == pytest.approx(0.04 * 0.06 * 0.08, rel=1e-9)
    assert convex_decomposition(box) is parts
    planes = ConvexParts.from_object(box)
    assert planes.n_parts == 1 and planes.method == "given"
    d, _ = planes.distance_and_normal(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.1]]))
    assert d[0] == pytest.approx(-0.02, abs=1e-9) and d[1] == pytest.approx(0.06, abs=1e-9)
    # the one error of bad objects
    with pytest.raises(ObjectError, match="decompose must be"):
        box.convex_decomposition(decompose="vhacd")


def test_hull_lower_bound_and_the_culled_distance_are_exact_where_they_must_be():
    """hull_lower_bound ≤ the exact signed distance everywhere (a non-convex mesh: a torus); signed_distance_below
    equals the exact one wherever either is ≤ the level, and stays above the level elsewhere."""
    from transfer.objects import object_from_mesh

    obj = object_from_mesh(trimesh.creation.torus(0.05, 0.015), name="torus")
    rng = np.random.default_rng(7)
    p = rng.uniform(-0.09, 0.09, size=(3000, 3)) * [1, 1, 0.4]
    T = np.eye(4)
    T[:3, 3] = [0.3, -0.1, 0.2]
    pw = p @ T[:3, :3].T + T[:3, 3]
    exact = obj.signed_distance(pw, T)
    lb = obj.hull_lower_bound(pw, T)
    assert np.all(lb <= exact + 1e-9)
    for level in (-0.01, 0.0, 0.005):  # the early-exit bound: the full one up to the level, above it elsewhere
        lb_level = obj.hull_lower_bound(pw, T, level=level)
        np.testing.assert_allclose(lb_level[lb <= level], lb[lb <= level], rtol=0, atol=1e-15)
        assert np.all(lb_level[lb > level] > level) and np.all(lb_level <= lb)
    for level in (0.0, 0.005):
        cut = obj.signed_distance_below(pw, level, T)
        sel = (exact <= level) | (cut <= level)
        np.testing.assert_allclose(cut[sel], exact[sel], atol=1e-12)
        assert np.all(cut[~sel] > level)
    assert (exact < 0).any() and ((exact > 0) & (lb < 0)).any()  # the hole: outside the torus, inside its hull
    # contains asks the winding number only inside the hull's planes: the same verdict as asking it everywhere
    far = np.vstack([pw, T[:3, 3] + rng.uniform(-0.2, 0.2, size=(2000, 3))])
    np.testing.assert_array_equal(obj.contains(far, T), obj.winding_number(far, T) > 0.5)


def test_a_convex_mesh_inside_takes_its_face_planes_with_the_closest_point_answer():
    """A closed convex mesh (a hull, a cylinder) answers points inside from its face planes: the same signed
    distance and gradient as the closest-point query (AABB tree, winding-number sign) to rounding; a non-convex
    mesh (a torus) and an open one keep the closest-point query everywhere."""
    torus = object_from_mesh(trimesh.creation.torus(0.05, 0.015), name="torus")
    hull = object_from_mesh(torus.mesh.convex_hull, name="torus hull")
    cylinder = object_from_mesh(trimesh.creation.cylinder(0.02, 0.1, sections=48), name="cylinder")
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    open_box = object_from_mesh(trimesh.Trimesh(box.vertices, box.faces[2:], process=False), name="open box")
    assert torus._trees()[4] is None and open_box._trees()[4] is None
    rng = np.random.default_rng(3)
    for obj in (hull, cylinder):
        V, F, tree, fwn, planes = obj._trees()
        assert planes is not None and len(planes[0]) == len(F)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = random_rotation(rng), [0.2, 0.1, -0.3]
        p = rng.uniform(obj.bounds[0] - 0.01, obj.bounds[1] + 0.01, size=(4000, 3))
        sd, g = obj.signed_distance_and_gradient(p @ T[:3, :3].T + T[:3, 3], T)
        sd0, g0 = obj._closest_point_signed_distance(p, V, F, tree, fwn)
        inside = sd0 < -1e-6  # (the gradient of a point equidistant from two faces is either face's normal)
        assert inside.mean() > 0.2 and (sd0 > 0).mean() > 0.2
        np.testing.assert_allclose(sd, sd0, atol=1e-12)
        np.testing.assert_allclose(g[inside] @ T[:3, :3], g0[inside], atol=1e-6)


def test_a_mesh_file_in_millimetres_is_decomposed_in_metres(tmp_path):
    """The one decomposition path (ToolObject.convex_decomposition) serves a file read in other units too: its
    mesh scaled to metres is decomposed (what `retarget map --object-units mm` collides with)."""
    from retarget.mapping import ConvexParts

    path = tmp_path / "box_mm.stl"
    trimesh.creation.box((40.0, 60.0, 80.0)).export(path)
    box = load_object(path, units="mm")
    parts = box.convex_decomposition()
    assert parts is box.convex_decomposition() and parts.method in ("coacd", "convex-hull")
    assert parts.volume_m3 == pytest.approx(0.04 * 0.06 * 0.08, rel=0.05)
    d, _ = ConvexParts.from_object(box).distance_and_normal(np.array([[0.0, 0.0, 0.0]]))
    assert d[0] == pytest.approx(-0.02, abs=2e-3)
