"""The mapping against an object's real shape (its convex decomposition), not its convex hull.

The YCB mug (025_mug) ships a V-HACD decomposition (65 parts); its handle's opening has room for a sphere of
9.5 mm radius about 15 mm inside the convex hull. A robot fingertip aimed there reaches it with the
decomposition and cannot with the hull. Penetration is measured on the real shape: the hand's collision
surface samples (retarget.validation.hand_geometry) against every part's exact planes (depth = max over the
parts containing a sample of its depth in that part).
"""
from __future__ import annotations

import numpy as np
import pytest

from _mapping_support import fk_targets, rule_correspondences
from conftest import shared_path
from hands.robot import load_hand
from retarget.mapping import ConvexParts, ProblemOptions, SolverOptions, build_problem
from retarget.mapping.geometry import hand_spheres
from retarget.mapping.retargeter import mapping_spec
from retarget.mapping.solvers import CompiledProblem, solve_lm


def _parts(name):
    from transfer.parts import convex_decomposition

    geom = convex_decomposition(shared_path("data", "objects", "ycb", name, "textured.obj"))
    assert geom.method == "sibling-vhacd"
    return geom.parts


def real_depth(hand, q_full, T_world_root, exact, T_world_object) -> float:
    """Deepest hand surface sample inside the object's parts (m; 0 when clear)."""
    return max(0.0, -min_signed_distance(hand, q_full, T_world_root, exact, T_world_object))


def min_signed_distance(hand, q_full, T_world_root, exact, T_world_object) -> float:
    """Smallest signed distance of a hand surface sample to the parts (exact inside, a lower bound outside;
    +inf when no sample is in the object's bounding box)."""
    from retarget.validation.hand_geometry import hand_geometry

    geo = hand_geometry(hand, 0.002)
    pts, _ = geo.surface_points(geo.poses(q_full, T_world_root))
    T_ow = np.linalg.inv(T_world_object)
    y = pts @ T_ow[:3, :3].T + T_ow[:3, 3]
    lo, hi = exact.box
    y = y[np.all((y >= lo - 1e-9) & (y <= hi + 1e-9), axis=1)]  # only samples in the object's box can be inside
    return float(np.min(exact.parts.signed_distance(y), initial=np.inf))


class Exact:
    """A decomposition with every plane of every part (exact depth inside) and its bounding box."""

    def __init__(self, parts):
        V = np.vstack([v for v, _ in parts])
        self.box = (V.min(axis=0), V.max(axis=0))
        self.parts = ConvexParts.from_parts(parts, max_faces=100_000)

    def signed_distance(self, p):
        return self.parts.signed_distance(p)


def _rot(axis_from, axis_to, spin):
    """A rotation taking unit axis_from to axis_to, then spun by ``spin`` about axis_to."""
    from scipy.spatial.transform import Rotation

    a, b = axis_from / np.linalg.norm(axis_from), axis_to / np.linalg.norm(axis_to)
    v, c = np.cross(a, b), float(a @ b)
    R0 = Rotation.from_rotvec(v / np.linalg.norm(v) * np.arccos(np.clip(c, -1, 1))) if np.linalg.norm(v) > 1e-9 \
        else Rotation.identity()
    return (Rotation.from_rotvec(b * spin) * R0).as_matrix()


@pytest.fixture(scope="module")
def mug_case():
    """Inspire with the index straight through the mug handle's opening, the other fingers curled: a pose whose
    fingertip target is in the opening and which is clear of the real shape (searched over placements)."""
    import trimesh

    hand = load_hand("inspire")
    parts = _parts("025_mug")
    dec = ConvexParts.from_parts(parts)
    exact = Exact(parts)
    hull = ConvexParts.from_meshes([trimesh.util.concatenate([trimesh.Trimesh(v, f) for v, f in parts])])
    # the opening: the point of the handle's mid-plane farthest from every part that is inside the hull
    xs, zs = np.meshgrid(np.linspace(0.02, 0.045, 26), np.linspace(0.02, 0.06, 41), indexing="ij")
    P = np.column_stack([xs.ravel(), np.full(xs.size, 0.014), zs.ravel()])
    score = np.where(hull.signed_distance(P) < 0, dec.signed_distance(P), -1)
    centre = P[int(np.argmax(score))]
    assert exact.signed_distance(centre[None])[0] > 0.009 and hull.signed_distance(centre[None])[0] < -0.012
    corr = rule_correspondences(hand, "C")
    names = [c.keypoint for c in corr]
    tip, dip = names.index("index_tip"), names.index("index_pip")
    lo, hi = np.asarray(hand.lower), np.asarray(hand.upper)
    q = lo + 0.8 * (hi - lo)  # curled ...
    for j, n in enumerate(hand.joint_names):
        if "index" in n:
            q[j] = np.clip(0.0, lo[j], hi[j])  # ... except the index, straight
    q = hand.coupling.expand(hand.coupling.reduce(q)[0])
    tgt = fk_targets(hand, corr, q, np.eye(4)).reshape(-1, 3)
    axis = tgt[tip] - tgt[dip]
    best = None
    for sign in (1.0, -1.0):
        for spin in np.linspace(0, 2 * np.pi, 12, endpoint=False):
            T_wo = np.eye(4)
            T_wo[:3, :3] = _rot(np.array([0, sign, 0]), axis, spin)
            T_wo[:3, 3] = tgt[tip] - T_wo[:3, :3] @ centre
            d = real_depth(hand, q, np.eye(4), exact, T_wo)
            if best is None or d < best[0]:
                best = (d, T_wo)
    assert best[0] < 1e-4, f"no clear placement of the pose through the handle (deepest {best[0] * 1e3:.1f} mm)"
    return hand, corr, q, tgt, best[1], dec, hull, exact, tip


@pytest.mark.parametrize("shape", ["decomposition", "hull"])
def test_fingertip_enters_the_mug_handle_with_the_real_shape(mug_case, shape):
    hand, corr, q, tgt, T_wo, dec, hull, exact, tip = mug_case
    spheres = hand_spheres(hand, mapping_spec(hand).fingers)
    parts = dec if shape == "decomposition" else hull
    prob = build_problem(hand, corr, ProblemOptions(wrist="free"), spheres=spheres, object_parts=parts,
                         self_collision=True)
    params = np.concatenate([tgt.ravel(), np.eye(4).ravel(), np.linalg.inv(T_wo).ravel()])[None]
    sol = solve_lm(prob, params, np.zeros(prob.n_var), SolverOptions(restarts=16), CompiledProblem(prob))
    assert sol.backend == "compiled"
    K = len(corr)
    err = np.linalg.norm(sol.residuals[0, :3 * K].reshape(K, 3), axis=1)
    n_ind = hand.n_independent
    q_full = hand.coupling.expand(sol.x[0, :n_ind])
    from hands.kinematics import compose_wrist_pose

    T_root = compose_wrist_pose(np.eye(4), sol.x[0, n_ind:])
    depth = real_depth(hand, q_full, T_root, exact, T_wo)
    tip_obj = np.linalg.inv(T_wo) @ np.append(tgt[tip] + sol.residuals[0, 3 * tip:3 * tip + 3], 1.0)
    if shape == "decomposition":
        assert sol.status[0] <= 2
        assert err[tip] < 2e-3, err[tip]  # the fingertip gets into the opening ...
        assert hull.signed_distance(tip_obj[None, :3])[0] < -0.01  # ... which is deep inside the hull
        assert depth <= 1e-3, depth  # without entering the real shape
    else:
        # the hull fills the opening: the fingertip is held out of it, centimetres from its target
        assert err[tip] > 0.01, err[tip]


@pytest.fixture(scope="module")
def hammer_case():
    """Shadow holding the YCB hammer (048_hammer) by its handle: a partly closed hand (10 frames of small finger
    motion) with the handle across the palm, placed (searched over spins and offsets) clear of the real shape and
    within 4 mm of it (the closest such placement)."""
    hand = load_hand("shadow")
    parts = _parts("048_hammer")
    dec, exact = ConvexParts.from_parts(parts), Exact(parts)
    V = np.vstack([v for v, _ in parts if v[:, 1].max() < 0.05])  # the handle's parts (the head is at y > 0.05)
    c = V.mean(axis=0)
    axis = np.linalg.svd(V - c, full_matrices=False)[2][0]
    corr = rule_correspondences(hand, "C")
    lo, hi = np.asarray(hand.lower), np.asarray(hand.upper)
    best = None
    for alpha in (0.45, 0.35, 0.25):
        q = hand.coupling.expand(hand.coupling.reduce(lo + alpha * (hi - lo))[0])
        kf = mapping_spec(hand).keypoint_frames

        def at(name):
            frame, off = kf[name]
            T = hand.fk(q, frame)[0]
            return T[:3, :3] @ np.asarray(off) + T[:3, 3]

        lateral = at("index_mcp") - at("pinky_mcp")
        centre = 0.5 * (at("index_mcp") + at("pinky_mcp"))
        along = centre - at("wrist")
        normal = np.cross(lateral, along)
        normal /= np.linalg.norm(normal)
        for sign in (1.0, -1.0):
            for spin in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                for off in (0.020, 0.026, 0.032):
                    T_wo = np.eye(4)
                    T_wo[:3, :3] = _rot(axis, lateral, spin)
                    T_wo[:3, 3] = centre + sign * off * normal - 0.3 * along - T_wo[:3, :3] @ c
                    gap = min_signed_distance(hand, q, np.eye(4), exact, T_wo)
                    if 0 <= gap and (best is None or gap < best[0]):  # clear, and the closest to touching
                        best = (gap, q, T_wo)
        if best is not None and best[0] < 0.004:
            break
    assert best is not None and best[0] < 0.004, f"no clear handle placement within 4 mm ({best and best[0]})"
    _, q, T_wo = best
    # 10 frames: the fingers move a little about the grasp (warm-started sequence)
    n_ind = hand.n_independent
    qi = hand.coupling.reduce(q)[0]
    lo_i, hi_i = np.asarray(hand.lower_independent), np.asarray(hand.upper_independent)
    frames = []
    for t in range(10):
        qt = np.clip(qi + 0.04 * np.sin(0.6 * t + np.arange(n_ind)), lo_i, hi_i)
        frames.append(fk_targets(hand, corr, hand.coupling.expand(qt), np.eye(4)))
    return hand, corr, np.array(frames), T_wo, dec, exact


def test_hammer_handle_grasp_maps_as_without_the_object(hammer_case):
    """With the real shape the mapping of a hand on the handle is within 5 mm of its object-free error, >= 95 %
    converged, <= 1 mm into the real shape (the issue's acceptance)."""
    from hands.kinematics import compose_wrist_pose

    hand, corr, frames, T_wo, dec, exact = hammer_case
    spheres = hand_spheres(hand, mapping_spec(hand).fingers)
    K, n_ind = len(corr), hand.n_independent
    base = np.hstack([frames, np.tile(np.eye(4).ravel(), (len(frames), 1))])
    with_obj = np.hstack([base, np.tile(np.linalg.inv(T_wo).ravel(), (len(frames), 1))])
    out = {}
    for shape, parts in (("free", None), ("decomposition", dec)):
        prob = build_problem(hand, corr, ProblemOptions(wrist="free"), spheres=spheres if parts else (),
                             object_parts=parts)
        sol = solve_lm(prob, with_obj if parts else base, np.zeros(prob.n_var), SolverOptions(),
                       CompiledProblem(prob))
        err = np.linalg.norm(sol.residuals[:, :3 * K].reshape(len(frames), K, 3), axis=2).mean(axis=1)
        depth = [real_depth(hand, hand.coupling.expand(x[:n_ind]), compose_wrist_pose(np.eye(4), x[n_ind:]), exact,
                            T_wo) for x in sol.x]
        out[shape] = (np.mean(sol.status <= 2), float(np.mean(err)), float(np.max(depth)))
    conv, err, depth = out["decomposition"]
    assert conv >= 0.95, out
    assert err <= out["free"][1] + 0.005, out
    assert depth <= 1e-3, out


def test_convex_distance_in_the_core_matches_numpy():
    """ConvexParts.distance_and_normal (C++ core) against its NumPy reference on a three-part union, points
    inside, between and far outside the parts: the same distances to 1e-12 and the same attaining normals."""
    import trimesh

    rng = np.random.default_rng(3)
    meshes = [trimesh.creation.icosphere(subdivisions=2, radius=0.03 + 0.01 * k).apply_translation([0.05 * k, 0, 0])
              for k in range(3)]
    parts = ConvexParts.from_meshes(meshes, max_faces=64)
    p = rng.uniform(-0.1, 0.2, size=(2000, 3)) * [1, 0.6, 0.6]
    sd, n = parts.distance_and_normal(p)
    sd0, n0 = parts.distance_and_normal_numpy(p)
    np.testing.assert_allclose(sd, sd0, atol=1e-12)
    np.testing.assert_allclose(n, n0, atol=1e-12)
    assert (sd < 0).any() and (sd > 0.05).any()  # both sides covered
    sd2, n2 = parts.distance_and_normal(p.reshape(40, 50, 3))  # any leading shape
    assert sd2.shape == (40, 50) and n2.shape == (40, 50, 3)
    np.testing.assert_allclose(sd2.ravel(), sd0, atol=1e-12)
