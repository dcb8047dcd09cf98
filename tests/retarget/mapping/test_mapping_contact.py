"""Object-aware mapping: contact targets (lift, shortest shift), the analytic penalty Jacobians, real DexMV data."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from conftest import shared_path
from hands.robot import load_hand
from retarget.mapping import ContactOptions, ConvexParts, ProblemOptions, Retargeter, build_problem, resolve_rule
from retarget.mapping.contact import PROXIMAL_KEYPOINTS, keypoint_clearances, lift_targets, misregistered, palm_shift
from retarget.mapping.geometry import hand_spheres
from retarget.mapping.retargeter import mapping_spec


@pytest.fixture(scope="module")
def box_parts():
    return ConvexParts.from_meshes([trimesh.creation.box((0.10, 0.06, 0.20))])  # half sides 50, 30, 100 mm


def test_lift_targets_moves_only_points_closer_than_the_clearance(box_parts):
    pts = np.array([[[0.0, 0.0, 0.0],  # centre: nearest face is y = ±0.03 → lifted to y = ±(0.03 + c + m)
                     [0.045, 0.0, 0.0],  # 5 mm inside the +x face
                     [0.0, 0.05, 0.0],  # 20 mm outside +y: farther than the clearance, untouched
                     [np.nan, 0, 0]]])
    c = np.array([0.01, 0.008, 0.01, 0.01])
    out = lift_targets(pts, box_parts, c, margin=5e-4)
    sd = box_parts.signed_distance(out[0, :3])
    np.testing.assert_allclose(sd, [0.0105, 0.0085, 0.02], atol=2e-6)
    np.testing.assert_allclose(out[0, 1], [0.05 + 0.0085, 0, 0], atol=2e-6)  # straight out along the face normal
    np.testing.assert_array_equal(out[0, 2], pts[0, 2])
    np.testing.assert_array_equal(out[0, 3], pts[0, 3])  # non-finite rows come back unchanged (NaN stays NaN)


def _brute_force_shift(c, goal, parts, n_dir=2500):
    """Smallest α·u over many directions, α by bisection on the NumPy signed distance (reference for palm_shift)."""
    i = np.arange(n_dir) + 0.5
    z = 1 - 2 * i / n_dir
    phi = np.pi * (1 + 5 ** 0.5) * i
    U = np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])
    best = np.inf
    for u in U:
        lo, hi = 0.0, 0.5
        if not (parts.signed_distance(c + hi * u) >= goal).all():
            continue
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if (parts.signed_distance(c + mid * u) >= goal).all() else (mid, hi)
        best = min(best, hi)
    return best


def test_palm_shift_is_the_shortest_clearing_translation(box_parts):
    rng = np.random.default_rng(4)
    for _ in range(3):
        c = rng.uniform([-0.04, -0.02, -0.08], [0.04, 0.02, 0.08], (4, 3))
        r = rng.uniform(0.005, 0.015, 4)
        d = palm_shift(c[None], r, box_parts, margin=0.0)[0]
        assert (box_parts.signed_distance(c + d) >= r - 1e-9).all()  # every sphere clears
        ref = _brute_force_shift(c, r, box_parts)
        # 256 directions + the face normals: within 3 % of a 2500-direction bisection search
        assert 0.97 * ref <= np.linalg.norm(d) <= 1.03 * ref
    clear = np.array([[[0.2, 0, 0], [0, 0.2, 0]]])
    np.testing.assert_array_equal(palm_shift(clear, np.array([0.01, 0.01]), box_parts), np.zeros((1, 3)))
    assert np.isnan(palm_shift(np.full((1, 2, 3), np.nan), np.array([0.01, 0.01]), box_parts)).all()


@pytest.mark.parametrize("name", ["inspire", "shadow"])
def test_penetration_and_self_collision_jacobians_match_finite_differences(box_parts, name):
    hand = load_hand(name)
    spec = mapping_spec(hand)
    _, corr = resolve_rule("C", spec.keypoint_frames, list(spec.fingers))
    spheres = hand_spheres(hand, spec.fingers)
    prob = build_problem(hand, corr, ProblemOptions(wrist="free"), spheres=spheres, object_parts=box_parts,
                         self_collision=name == "inspire")  # Shadow's ~5000 pairs are slow to build symbolically
    rng = np.random.default_rng(1)
    K = len(corr)
    active = 0
    for _ in range(2):
        x = np.concatenate([hand.coupling.reduce(hand.random_q(rng, margin=0.1))[0], rng.normal(0, 0.02, 6)])
        T_ow = np.eye(4)
        T_ow[:3, 3] = rng.normal(0, 0.03, 3) + [0, 0, -0.08]
        p = np.concatenate([rng.normal(0, 0.1, 3 * K), np.eye(4).ravel(), T_ow.ravel()])
        r, J = (np.asarray(v) for v in prob.residual_jacobian_fn(x, p))
        h = 1e-7
        Jfd = np.column_stack([
            (np.asarray(prob.residual_fn(x + h * e, p)).ravel() - np.asarray(prob.residual_fn(x - h * e, p)).ravel())
            / (2 * h) for e in np.eye(len(x))
        ])
        np.testing.assert_allclose(J, Jfd, atol=1e-7)
        active += int((r[3 * K:] > 0).sum())
    assert active > 5  # the penalty rows were exercised, not only the keypoints


def test_clearances_come_from_the_link_geometry():
    hand = load_hand("shadow")
    spec = mapping_spec(hand)
    _, corr = resolve_rule("C", spec.keypoint_frames, list(spec.fingers))
    c = keypoint_clearances(hand, corr, hand_spheres(hand, spec.fingers))
    tips = [i for i, k in enumerate(corr) if k.keypoint.endswith("_tip")]
    # fingertip spheres of the built-in Shadow have 7–12 mm radius (distal capsules)
    assert np.all((c[tips] > 0.006) & (c[tips] < 0.015)), c


@pytest.fixture(scope="module")
def dexmv():
    from transfer.objects import load_object, nearest_rotation

    z = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))
    frames = slice(40, 80, 3)
    k = z["keypoints_cam"][frames]
    T_wo = np.tile(np.eye(4), (len(k), 1, 1))
    T_wo[:, :3, :] = z["mustard_pose_cam"][frames]
    T_wo[:, :3, :3] = [nearest_rotation(R, "DexMV bottle pose") for R in T_wo[:, :3, :3]]
    bottle = load_object(shared_path("data", "human", "dexmv_mustard_bottle_centered.obj"))
    return k, T_wo, bottle


def test_dexmv_shadow_grasp_stays_out_of_the_bottle(dexmv):
    """Real capture (hand up to 30 mm inside the bottle): the corrected mapping keeps every link out."""
    from retarget.validation.penetration import penetration
    from transfer.objects import object_from_mesh

    k, T_wo, bottle = dexmv
    hand = load_hand("shadow")
    parts = ConvexParts.from_meshes([bottle.mesh])
    seq = Retargeter(hand, "C", wrist="free", object_parts=parts).map_sequence(k, T_wo)
    hull = object_from_mesh(bottle.mesh.convex_hull, name="mustard_hull")
    pen = [penetration(hand, seq.q[t], seq.T_world_wrist[t], hull, T_wo[t], voxel=0.004).max_depth_m
           for t in range(len(k))]
    assert seq.converged_mean_only.all(), seq.frame_reasons()
    # the per-keypoint limit (40 mm) flags one frame of 14 here (thumb_mcp 41 mm off, measured): not more
    assert np.mean(seq.converged) >= 0.9, seq.frame_reasons()
    assert np.max(pen) < 1e-3, pen  # exact depth of the robot's collision geometry into the bottle's hull
    assert np.mean(seq.keypoint_error) < 0.010  # against the corrected targets
    # the capture is deep in the bottle: the correction is real (centimetres) and reported, not hidden
    assert 0.01 < np.mean(seq.target_shift) < 0.06
    s = seq.summary()
    assert s["mean_target_shift_mm"] > 10 and s["mean_capture_error_mm"] >= s["mean_keypoint_error_mm"]
    without = Retargeter(hand, "C", wrist="free", contact=ContactOptions(contact_targets=False), object_parts=parts).map_sequence(k, T_wo)
    assert without.target_shift is None
    # the plain penalty (targets left inside the bottle) ends much farther from what it aims at: measured 14.5 mm
    # against 7.7 mm for the corrected targets (every 3rd frame of 40–79, fresh CI run)
    assert np.mean(without.keypoint_error) > 1.5 * np.mean(seq.keypoint_error)


def test_signed_penetration_rows_are_the_hinge_before_clipping(box_parts):
    from retarget.errors import RetargetError
    from retarget.mapping.solvers import IpoptSolver

    hand = load_hand("inspire")
    spec = mapping_spec(hand)
    _, corr = resolve_rule("A", spec.keypoint_frames, list(spec.fingers))
    spheres = hand_spheres(hand, spec.fingers)
    prob = build_problem(hand, corr, ProblemOptions(wrist="free"), spheres=spheres, object_parts=box_parts)
    rng = np.random.default_rng(2)
    x = np.concatenate([hand.coupling.reduce(hand.random_q(rng, margin=0.1))[0], np.zeros(6)])
    T_ow = np.eye(4)
    T_ow[:3, 3] = [0, 0, -0.08]
    p = np.concatenate([np.zeros(3 * len(corr)), np.eye(4).ravel(), T_ow.ravel()])
    g = np.asarray(prob.penetration_fn(x, p)).ravel()
    names = [grp.name for grp in prob.groups]
    start = sum(grp.size for grp in prob.groups[:names.index("penetration")])
    r = np.asarray(prob.residual_fn(x, p)).ravel()[start:start + len(g)]
    np.testing.assert_allclose(r, np.maximum(g, 0), atol=1e-15)
    assert (g > 0).any() and (g < 0).any()
    plain = build_problem(hand, corr, ProblemOptions(wrist="free"))
    with pytest.raises(RetargetError, match="object"):
        IpoptSolver(plain, penetration_constraint=True)


@pytest.mark.parametrize("name", ["inspire", "schunk_svh", "leap"])
def test_palm_model_covers_the_real_palm_surface(name):
    """Every point of a palm primitive's surface is inside a model sphere (1 mm slack) or within 20 mm of a model
    point: the sphere grid alone left 12–19 mm holes at the Inspire palm's rim."""
    import coal
    import trimesh

    from hands.robot.meshes import primitive_mesh

    hand = load_hand(name)
    spec = mapping_spec(hand)
    spheres = [s for s in hand_spheres(hand, spec.fingers) if s.finger is None]
    model = hand.model
    worst = 0.0
    for g in hand.collision_model.geometryObjects:
        frame = model.frames[g.parentFrame]
        mine = [s for s in spheres if s.link == frame.name]
        mesh = primitive_mesh(g.geometry)
        if not mine or mesh is None or isinstance(g.geometry, coal.Sphere):
            continue
        M = frame.placement.inverse() * g.placement
        pts, _ = trimesh.sample.sample_surface(mesh, 400, seed=1)
        pts = np.asarray(pts) @ M.rotation.T + M.translation
        c = np.array([s.offset for s in mine])
        r = np.array([s.radius for s in mine])
        d = np.linalg.norm(pts[:, None] - c[None], axis=2)
        in_sphere = ((d - r) <= 1e-3) & (r > 0)
        near_point = (d <= 0.020) & (r == 0)  # 15 mm apart + the 8 mm sampling of the model
        covered = (in_sphere | near_point).any(axis=1)
        worst = max(worst, float(np.mean(~covered)))
    assert worst <= 0.01, worst  # at most 1 % of samples (between the thinned points) uncovered




def test_a_capture_counts_as_misregistered_only_when_its_skin_is_in_the_object():
    """The human hand model's template hand above a slab's top face, placed so that the deepest skin of its
    proximal joints (joint height above the face minus the model's radius there) is ``depth`` in: misregistered
    only past the skin tolerance (3 mm). A hand 1.2 x the template's size has 1.2 x thicker fingers: placed by the
    template's radii, its skin is deeper."""
    from hands.human import HumanHandModel
    from hands.human.model import keypoint_radii

    slab = ConvexParts.from_meshes([trimesh.creation.box((0.5, 0.5, 0.2))])  # top face z = 0.1, wider than a hand
    model = HumanHandModel()
    kp = np.asarray(model.keypoints(model.params()))
    kp = kp - kp.mean(axis=0)
    r = keypoint_radii()[list(PROXIMAL_KEYPOINTS)]

    def verdict(k, depth):
        z = k[list(PROXIMAL_KEYPOINTS), 2] - r  # the skin below each joint, template radii
        k = k + [0.0, 0.0, 0.1 - depth - z.min()]
        return misregistered(k[None, list(PROXIMAL_KEYPOINTS)], k[None], slab, 0.003).tolist()

    assert verdict(kp, -0.005) == [False]  # skin 5 mm clear
    assert verdict(kp, 0.0) == [False]  # on the surface
    assert verdict(kp, 0.002) == [False]  # 2 mm in: within the tolerance (soft tissue, the part model)
    assert verdict(kp, 0.004) == [True]  # 4 mm in
    assert verdict(kp, 0.03) == [True]  # joints deep inside, as in the DexMV bottle capture
    # 1.2 x the size, placed 1 mm in by the template's radii: its own radii (x 1.2, up to 15.6 mm) put it > 3 mm in
    assert verdict(1.2 * kp, 0.001) == [True]
    assert verdict(1.2 * kp, 0.001 - 0.2 * r.max()) == [False]  # lifted by the radii's difference: 1 mm in
    nan = np.full((1, 21, 3), np.nan)
    assert misregistered(nan[:, list(PROXIMAL_KEYPOINTS)], nan, slab, 0.003).tolist() == [False]


def test_registered_frames_that_fail_are_retried_as_misregistered(dexmv, monkeypatch):
    """DexMV 40–79 on Allegro with the bottle: frames whose capture looks registered but fail every start get
    one more solve with the correction moving the whole hand and the wrist target. A frame it takes is converged
    and aims at moved targets; it never loses a converged frame (the retry only replaces failures)."""
    z = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))
    k_all, T_all = z["keypoints_cam"][40:80], np.tile(np.eye(4), (40, 1, 1))
    T_all[:, :3, :] = z["mustard_pose_cam"][40:80]
    from transfer.objects import nearest_rotation

    T_all[:, :3, :3] = [nearest_rotation(R, "DexMV bottle pose") for R in T_all[:, :3, :3]]
    _, _, bottle = dexmv
    hand = load_hand("allegro")
    parts = ConvexParts.from_meshes([bottle.mesh])
    rt = Retargeter(hand, "C", wrist="free", object_parts=parts)
    seq = rt.map_sequence(k_all, T_all)
    monkeypatch.setattr(Retargeter, "_retry_as_misregistered", lambda self, k, s, T, fp, raw: (fp, raw))
    plain = Retargeter(hand, "C", wrist="free", object_parts=parts).map_sequence(k_all, T_all)
    taken = np.flatnonzero(np.any(np.abs(seq.targets - plain.targets) > 1e-9, axis=(1, 2)))
    # here (measured) frames 69, 71 and 72, whose robot wrist otherwise ends 47–67 mm from the captured one
    assert len(taken) >= 1 and np.all(seq.converged[taken]) and not np.any(plain.converged[taken])
    assert np.all(seq.converged | ~plain.converged)  # nothing converged is lost
    assert seq.converged.sum() >= plain.converged.sum()
    # a moved wrist target: the retry's targets are farther from the capture than the first pass's
    assert np.all(seq.target_shift[taken].mean(axis=1) >= plain.target_shift[taken].mean(axis=1) - 1e-9)
