"""Cases of the mapping against a non-convex object's real shape (issue 11), not a test module.

One place for what tests/retarget/mapping/test_mapping_nonconvex.py asserts and ``bench/bench_mapping_object.py
--parts nonconvex`` reports, so both measure the same thing:

- the real shape (:class:`RealShape`): a V-HACD decomposition with every plane of every part; penetration is the
  hand's collision surface samples (retarget.validation.hand_geometry, 2 mm) against it (depth = max over the parts
  containing a sample of its depth in that part: exact inside);
- the YCB mug's handle opening (:func:`mug_opening`) and two cases with a fingertip target in it: a robot pose
  (:func:`robot_mug_case`, the robot's own forward kinematics) and a human pose made with the project's human hand
  model (:func:`human_mug_case`: index straight, the other digits curled, placed clear of the real shape);
- a human power grasp on the YCB hammer's handle made with the human hand model
  (:func:`transfer.grasp_synthesis.synthesize_grasp`) and a short sequence of finger motion about it
  (:func:`hammer_sequence`), mapped with :func:`map_and_measure`.

The benchmark imports this module from tests/ (the other way round is forbidden: tests/test_architecture.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from _mapping_support import fk_targets, rule_correspondences

# The hammer's head is at y > HEAD_Y in its mesh frame (048_hammer: head y 0.04-0.14, handle y -0.19-0.04).
HAMMER_HEAD_Y = 0.05
# Finger motion about a grasp: every flexion angle of the digits opens by up to this much (rad) and closes back.
OPENING_AMPLITUDE = np.deg2rad(8.0)


def decomposition(mesh: Path):
    """The V-HACD parts beside a YCB scan ((vertices, faces) pairs), via transfer.parts.convex_decomposition."""
    from transfer.parts import convex_decomposition

    geom = convex_decomposition(mesh)
    if geom.method != "sibling-vhacd":
        raise ValueError(f"{mesh}: expected the sibling V-HACD decomposition, got {geom.method!r}")
    return geom.parts


def hull_of(parts):
    """The single convex hull of the parts (the object model of before issue 11)."""
    import trimesh

    from retarget.mapping import ConvexParts

    return ConvexParts.from_meshes([trimesh.util.concatenate([trimesh.Trimesh(v, f) for v, f in parts])])


class RealShape:
    """A decomposition with every plane of every part (exact depth inside) and its bounding box."""

    def __init__(self, parts):
        from retarget.mapping import ConvexParts

        V = np.vstack([v for v, _ in parts])
        self.box = (V.min(axis=0), V.max(axis=0))
        self.parts = ConvexParts.from_parts(parts, max_faces=100_000)

    def signed_distance(self, p):
        return self.parts.signed_distance(np.asarray(p, float))

    def min_signed_distance(self, hand, q_full, T_world_root, T_world_object) -> float:
        """Smallest signed distance of a hand surface sample to the parts (exact inside, a lower bound outside;
        +inf when no sample is in the object's bounding box)."""
        from retarget.validation.hand_geometry import hand_geometry

        geo = hand_geometry(hand, 0.002)
        pts, _ = geo.surface_points(geo.poses(q_full, T_world_root))
        T_ow = np.linalg.inv(T_world_object)
        y = pts @ T_ow[:3, :3].T + T_ow[:3, 3]
        lo, hi = self.box
        y = y[np.all((y >= lo - 1e-9) & (y <= hi + 1e-9), axis=1)]  # only samples in the object's box can be inside
        return float(np.min(self.signed_distance(y), initial=np.inf))

    def depth(self, hand, q_full, T_world_root, T_world_object) -> float:
        """Deepest hand surface sample inside the object's parts (m; 0 when clear)."""
        return max(0.0, -self.min_signed_distance(hand, q_full, T_world_root, T_world_object))

    def capsule_gap(self, segments, radii, step: float = 0.002) -> float:
        """Smallest (signed distance − radius) over points along capsules ``segments`` (C,2,3) of ``radii`` (C,),
        object frame: < 0 where a capsule enters the parts (exact inside, conservative outside)."""
        seg = np.asarray(segments, float)
        n = max(2, int(np.ceil(np.max(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)) / step)) + 1)
        s = np.linspace(0.0, 1.0, n)
        pts = seg[:, None, 0] + s[None, :, None] * (seg[:, None, 1] - seg[:, None, 0])
        gap = self.signed_distance(pts.reshape(-1, 3)).reshape(len(seg), n) - np.asarray(radii)[:, None]
        return float(gap.min())


def rotation_between(axis_from, axis_to, spin: float) -> np.ndarray:
    """A rotation taking unit axis_from to axis_to, then spun by ``spin`` about axis_to."""
    from scipy.spatial.transform import Rotation

    a, b = axis_from / np.linalg.norm(axis_from), axis_to / np.linalg.norm(axis_to)
    v, c = np.cross(a, b), float(a @ b)
    R0 = Rotation.from_rotvec(v / np.linalg.norm(v) * np.arccos(np.clip(c, -1, 1))) if np.linalg.norm(v) > 1e-9 \
        else Rotation.identity()
    return (Rotation.from_rotvec(b * spin) * R0).as_matrix()


# ------------------------------------------------------------------------------------------------ the mug
@dataclass(frozen=True)
class MugOpening:
    """The point of the mug handle's mid-plane farthest from every part that is inside the hull (object frame):
    ``clearance`` its real-shape signed distance (m), ``hull_depth`` how deep inside the hull it is (m, > 0)."""

    centre: np.ndarray
    clearance: float
    hull_depth: float


def mug_opening(dec, hull, exact: RealShape) -> MugOpening:
    """The handle's opening of 025_mug (its handle lies at x 0.02–0.045, z 0.02–0.06 about the plane y = 0.014)."""
    xs, zs = np.meshgrid(np.linspace(0.02, 0.045, 26), np.linspace(0.02, 0.06, 41), indexing="ij")
    P = np.column_stack([xs.ravel(), np.full(xs.size, 0.014), zs.ravel()])
    score = np.where(hull.signed_distance(P) < 0, dec.signed_distance(P), -1)
    c = P[int(np.argmax(score))]
    return MugOpening(c, float(exact.signed_distance(c[None])[0]), float(-hull.signed_distance(c[None])[0]))


@dataclass(frozen=True, eq=False)
class ObjectShapes:
    """A YCB scan's V-HACD parts ((vertices, faces) pairs), their mapping planes (``dec``, as
    ConvexParts.from_parts gives them), their single hull and their real shape."""

    parts: tuple
    dec: object
    hull: object
    exact: RealShape

    @staticmethod
    def shapes(mesh: Path) -> tuple:
        from retarget.mapping import ConvexParts

        parts = decomposition(mesh)
        return parts, ConvexParts.from_parts(parts), hull_of(parts), RealShape(parts)


@dataclass(frozen=True, eq=False)
class MugParts(ObjectShapes):
    """The mug's shapes and its handle's opening."""

    opening: MugOpening | None = None

    @classmethod
    def load(cls, mesh: Path) -> "MugParts":
        parts, dec, hull, exact = cls.shapes(mesh)
        return cls(parts, dec, hull, exact, mug_opening(dec, hull, exact))


@dataclass(frozen=True, eq=False)
class RobotMugCase:
    """A robot pose with the index straight through the mug handle's opening, the other fingers curled: q (full),
    its rule-C targets (K,3) (robot frame = world), the object pose placing the opening at the index tip, the
    deepest real-shape depth of the pose there (m), the index tip's row in the targets."""

    hand: object
    corr: tuple
    q: np.ndarray
    targets: np.ndarray
    T_world_object: np.ndarray
    depth: float
    tip: int


def robot_mug_case(hand, mug: MugParts) -> RobotMugCase:
    """The tests' robot-pose construction (searched over 24 placements about the index axis)."""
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
            T_wo[:3, :3] = rotation_between(np.array([0, sign, 0]), axis, spin)
            T_wo[:3, 3] = tgt[tip] - T_wo[:3, :3] @ mug.opening.centre
            d = mug.exact.depth(hand, q, np.eye(4), T_wo)
            if best is None or d < best[0]:
                best = (d, T_wo)
    return RobotMugCase(hand, tuple(corr), q, tgt, best[1], best[0], tip)


def solve_robot_mug(case: RobotMugCase, parts, mug: MugParts) -> dict:
    """The robot-pose case solved on its problem (rule C, free wrist, self-collision, 16 restarts) against
    ``parts`` (the decomposition or the hull): status, backend, index tip error and its hull signed distance (m),
    the real-shape depth (m)."""
    from hands.kinematics import compose_wrist_pose
    from retarget.mapping import ProblemOptions, SolverOptions, build_problem
    from retarget.mapping.geometry import hand_spheres
    from retarget.mapping.retargeter import mapping_spec
    from retarget.mapping.solvers import CompiledProblem, solve_lm

    hand, K, n_ind = case.hand, len(case.corr), case.hand.n_independent
    spheres = hand_spheres(hand, mapping_spec(hand).fingers)
    prob = build_problem(hand, case.corr, ProblemOptions(wrist="free"), spheres=spheres, object_parts=parts,
                         self_collision=True)
    params = np.concatenate([case.targets.ravel(), np.eye(4).ravel(), np.linalg.inv(case.T_world_object).ravel()])
    sol = solve_lm(prob, params[None], np.zeros(prob.n_var), SolverOptions(restarts=16), CompiledProblem(prob))
    res = sol.residuals[0, :3 * K].reshape(K, 3)
    q_full = hand.coupling.expand(sol.x[0, :n_ind])
    T_root = compose_wrist_pose(np.eye(4), sol.x[0, n_ind:])
    tip_obj = np.linalg.inv(case.T_world_object) @ np.append(case.targets[case.tip] + res[case.tip], 1.0)
    return dict(status=int(sol.status[0]), backend=sol.backend, tip_error=float(np.linalg.norm(res[case.tip])),
                tip_hull_sd=float(mug.hull.signed_distance(tip_obj[None, :3])[0]),
                tip_real_sd=float(mug.exact.signed_distance(tip_obj[None, :3])[0]),
                depth=mug.exact.depth(hand, q_full, T_root, case.T_world_object))


def _human_angles(**deg) -> np.ndarray:
    from hands.human.angles import ANGLE_INDEX, N_ANGLES

    a = np.zeros(N_ANGLES)
    for n, v in deg.items():
        a[ANGLE_INDEX[n]] = np.deg2rad(v)
    return a


# The human "pointing" pose of the mug case: index straight, middle/ring/pinky curled into the palm, thumb over them.
POINTING_DEG = dict(thumb_cmc_abduction=40, thumb_cmc_flexion=-5, thumb_mcp_flexion=35, thumb_ip_flexion=30,
                    **{f"{f}_{j}_flexion": v for f in ("middle", "ring", "pinky")
                       for j, v in (("mcp", 80), ("pip", 95), ("dip", 45))})


@dataclass(frozen=True)
class HumanMugCase:
    """Human hand-model keypoints (T,21,3) in the mug's frame: the hand slides along its index's axis until the
    index tip is in the handle's opening (the last ``hold`` frames). At the last frame: the tip's distance from the
    opening's centre (m), its real-shape signed distance and hull depth (m), the smallest capsule gap of the
    human hand to the real shape (m, ≥ 0: clear); ``approach_gap`` the smallest over all frames; the placement
    (sign, spin, push)."""

    keypoints: np.ndarray
    tip_from_centre: float
    tip_clearance: float
    tip_hull_depth: float
    human_gap: float
    approach_gap: float
    placement: tuple[float, float, float]


def human_mug_case(mug: MugParts, pushes=(0.0, 0.004, 0.008, -0.004), *, frames: int = 16, hold: int = 4,
                   approach: float = 0.04) -> HumanMugCase:
    """The pointing hand (:data:`POINTING_DEG`, template hand) placed with its index tip at the opening's centre
    pushed ``push`` (m) along the index's distal axis, the index axis along ±y of the mug (the opening's axis),
    searched over 24 spins about it; the first push (in the given order) with a placement whose every capsule is
    clear of the real shape, and of those the one with the largest gap. ``frames`` frames: the hand ``approach``
    (m) back along the index axis, sliding in over ``frames − hold`` frames, then held."""
    from hands.human import HumanHandModel

    model = HumanHandModel()
    params = model.params(_human_angles(**POINTING_DEG))
    kp = np.asarray(model.keypoints(params))
    seg0, radii = model.capsules(params, kp)
    axis = kp[8] - kp[7]
    axis = axis / np.linalg.norm(axis)
    c = mug.opening.centre
    for push in pushes:
        best = None
        for sign in (1.0, -1.0):
            for spin in np.linspace(0, 2 * np.pi, 24, endpoint=False):
                R = rotation_between(axis, np.array([0.0, sign, 0.0]), spin)  # hand frame -> mug frame
                t = c + push * R @ axis - R @ kp[8]
                seg = np.asarray(seg0) @ R.T + t
                gap = mug.exact.capsule_gap(seg, radii)
                if best is None or gap > best[0]:
                    best = (gap, R, t, (sign, float(spin), push))
        if best[0] >= 0:
            break
    gap, R, t, placement = best
    # the approach: the hand slides along the index's axis from APPROACH behind the placement into it, then holds
    s = np.concatenate([np.linspace(-approach, 0.0, frames - hold), np.zeros(hold)])
    k = kp @ R.T + t + s[:, None, None] * (R @ axis)
    gaps = [mug.exact.capsule_gap(np.asarray(seg0) @ R.T + t + si * (R @ axis), radii) for si in s]
    tip = k[-1, 8]
    return HumanMugCase(k, float(np.linalg.norm(tip - c)), float(mug.exact.signed_distance(tip[None])[0]),
                        float(-mug.hull.signed_distance(tip[None])[0]), float(gap), float(min(gaps)), placement)


# ------------------------------------------------------------------------------------------------ the hammer
@dataclass(frozen=True, eq=False)
class HammerParts(ObjectShapes):
    """The hammer's shapes and the mapping planes of its handle's and its head's parts."""

    handle: object = None
    head: object = None

    @classmethod
    def load(cls, mesh: Path) -> "HammerParts":
        from retarget.mapping import ConvexParts

        parts, dec, hull, exact = cls.shapes(mesh)
        handle = [p for p in parts if p[0][:, 1].max() < HAMMER_HEAD_Y]
        head = [p for p in parts if p[0][:, 1].max() >= HAMMER_HEAD_Y]
        return cls(parts, dec, hull, exact, ConvexParts.from_parts(handle), ConvexParts.from_parts(head))

    def on_handle(self, points) -> bool:
        """Every point nearer a handle part than a head part (signed distances of the two part sets)."""
        p = np.asarray(points, float).reshape(-1, 3)
        return bool(p.size and np.all(self.handle.signed_distance(p) < self.head.signed_distance(p)))


@dataclass(frozen=True, eq=False)
class RobotHammerCase:
    """A partly closed robot hand (frames (T,3K) of rule-C targets from its own forward kinematics: small finger
    motion about the pose) with the hammer's handle across the palm, placed clear of the real shape and within
    4 mm of it: the object pose, the gap of the placement (m), the correspondences."""

    hand: object
    corr: tuple
    frames: np.ndarray
    T_world_object: np.ndarray
    gap: float


def robot_hammer_case(hand, hammer: "HammerParts", frames: int = 10) -> RobotHammerCase:
    """The tests' robot-pose construction: closures 0.45/0.35/0.25 of the joint ranges, the handle's principal
    axis along the palm's lateral axis (index MCP − the ulnar-most finger's MCP), searched over 8 spins, both palm sides and 3 offsets; the closest clear
    placement (the first closure with one within 4 mm)."""
    from retarget.mapping.retargeter import mapping_spec

    V = np.vstack([v for v, _ in hammer.parts if v[:, 1].max() < HAMMER_HEAD_Y])  # the handle's parts
    c = V.mean(axis=0)
    axis = np.linalg.svd(V - c, full_matrices=False)[2][0]
    corr = rule_correspondences(hand, "C")
    kf = mapping_spec(hand).keypoint_frames
    lo, hi = np.asarray(hand.lower), np.asarray(hand.upper)
    best = None
    for alpha in (0.45, 0.35, 0.25):
        q = hand.coupling.expand(hand.coupling.reduce(lo + alpha * (hi - lo))[0])

        def at(name):
            frame, off = kf[name]
            T = hand.fk(q, frame)[0]
            return T[:3, :3] @ np.asarray(off) + T[:3, 3]

        last = "pinky_mcp" if "pinky_mcp" in kf else "ring_mcp"  # the ulnar-most finger (Allegro, LEAP: ring)
        lateral = at("index_mcp") - at(last)
        centre = 0.5 * (at("index_mcp") + at(last))
        along = centre - at("wrist")
        normal = np.cross(lateral, along)
        normal /= np.linalg.norm(normal)
        for sign in (1.0, -1.0):
            for spin in np.linspace(0, 2 * np.pi, 8, endpoint=False):
                for off in (0.020, 0.026, 0.032):
                    T_wo = np.eye(4)
                    T_wo[:3, :3] = rotation_between(axis, lateral, spin)
                    T_wo[:3, 3] = centre + sign * off * normal - 0.3 * along - T_wo[:3, :3] @ c
                    gap = hammer.exact.min_signed_distance(hand, q, np.eye(4), T_wo)
                    if 0 <= gap and (best is None or gap < best[0]):  # clear, and the closest to touching
                        best = (gap, q, T_wo)
        if best is not None and best[0] < 0.004:
            break
    if best is None:
        raise ValueError(f"{hand.name}: no clear placement of the handle")
    gap, q, T_wo = best
    n_ind = hand.n_independent
    qi = hand.coupling.reduce(q)[0]
    lo_i, hi_i = np.asarray(hand.lower_independent), np.asarray(hand.upper_independent)
    out = [fk_targets(hand, corr, hand.coupling.expand(np.clip(qi + 0.04 * np.sin(0.6 * t + np.arange(n_ind)),
                                                                    lo_i, hi_i)), np.eye(4)) for t in range(frames)]
    return RobotHammerCase(hand, tuple(corr), np.array(out), T_wo, float(gap))


def solve_robot_hammer(case: RobotHammerCase, parts, exact: "RealShape") -> tuple[float, float, float]:
    """The robot-pose hammer frames solved on their problem (rule C, free wrist; spheres only with ``parts``):
    (converged fraction (status ≤ 2), mean keypoint error m, max real-shape depth m)."""
    from hands.kinematics import compose_wrist_pose
    from retarget.mapping import ProblemOptions, SolverOptions, build_problem
    from retarget.mapping.geometry import hand_spheres
    from retarget.mapping.retargeter import mapping_spec
    from retarget.mapping.solvers import CompiledProblem, solve_lm

    hand, frames = case.hand, case.frames
    K, n_ind = len(case.corr), hand.n_independent
    spheres = hand_spheres(hand, mapping_spec(hand).fingers) if parts is not None else ()
    base = np.hstack([frames, np.tile(np.eye(4).ravel(), (len(frames), 1))])
    params = base if parts is None else np.hstack([base, np.tile(np.linalg.inv(case.T_world_object).ravel(),
                                                                 (len(frames), 1))])
    prob = build_problem(hand, case.corr, ProblemOptions(wrist="free"), spheres=spheres, object_parts=parts)
    sol = solve_lm(prob, params, np.zeros(prob.n_var), SolverOptions(), CompiledProblem(prob))
    err = np.linalg.norm(sol.residuals[:, :3 * K].reshape(len(frames), K, 3), axis=2).mean(axis=1)
    depth = [exact.depth(hand, hand.coupling.expand(x[:n_ind]), compose_wrist_pose(np.eye(4), x[n_ind:]),
                         case.T_world_object) for x in sol.x]
    return float(np.mean(sol.status <= 2)), float(np.mean(err)), float(np.max(depth))


@dataclass(frozen=True)
class HammerSequence:
    """Frames (T,21,3) of the human hand model in the hammer's frame about a synthesised grasp: the grasp's
    seed, contacts made / samples, its max capsule penetration (m, the scan's exact distance), whether its contact
    points and fingertips are on the handle, the smallest capsule gap to the real shape over the frames (m)."""

    keypoints: np.ndarray
    seed: int
    n_contacts: int
    n_contact_samples: int
    grasp_penetration: float
    on_handle: bool
    human_gap: float
    seconds: float


def hammer_sequence(obj, hammer: HammerParts, seed: int = 0, frames: int = 12,
                    amplitude: float = OPENING_AMPLITUDE) -> HammerSequence:
    """A human power grasp on ``obj`` (the 048_hammer ToolObject) by ``synthesize_grasp(obj, "power", seed=seed)``
    and ``frames`` frames of its hand model (the grasp's own bone lengths and palm angles): every flexion angle of
    the digits opens by amplitude·(1 − cos(2π t/frames))/2·(0.6 + 0.4 sin(digit phase)) and closes back (frame 0 is
    the grasp; opening only, so no frame goes deeper into the object than the grasp)."""
    from hands.human import HumanHandModel
    from hands.human.angles import K2J_ANGLE_NAMES
    from hands.human.model import CAPSULES
    from transfer.grasp_synthesis import synthesize_grasp

    g = synthesize_grasp(obj, "power", seed=seed)
    model = HumanHandModel()
    digits = ("thumb", "index", "middle", "ring", "pinky")
    flex = np.array([("flexion" in n) and not n.startswith("thumb_cmc") for n in K2J_ANGLE_NAMES], float)
    phase = np.array([digits.index(n.split("_")[0]) for n in K2J_ANGLE_NAMES]) * 1.3
    lo, hi = model.angle_limits[:, 0], model.angle_limits[:, 1]
    ia, ib = [c[1] for c in CAPSULES], [c[2] for c in CAPSULES]
    radii = model.capsule_radii * model.global_scale_of(g.bone_lengths)
    out, gaps = [], []
    for t in range(frames):
        w = 0.5 * (1 - np.cos(2 * np.pi * t / frames)) * (0.6 + 0.4 * np.sin(phase))
        a = np.clip(np.asarray(g.angles) - amplitude * w * flex, lo, hi)
        kp = model.keypoints_base(a, g.bone_lengths, g.palm_angles)
        T = np.asarray(g.T_object_wrist)
        k = kp @ T[:3, :3].T + T[:3, 3]
        gaps.append(hammer.exact.capsule_gap(np.stack([k[ia], k[ib]], axis=1), radii))
        out.append(k)
    tips = np.asarray(g.keypoints)[[4, 8, 12, 16, 20]]
    pts = np.vstack([np.asarray(g.contact_points).reshape(-1, 3), tips])
    return HammerSequence(np.array(out), int(seed), int(g.n_contacts), int(g.n_contact_samples),
                          float(g.max_penetration), hammer.on_handle(pts), float(min(gaps)), float(g.seconds))


# ------------------------------------------------------------------------------------------------ mapping
def robot_keypoints(rt, seq, t: int) -> np.ndarray:
    """(K,3) the robot's rule keypoints at frame t of a mapped sequence (world)."""
    pts = []
    for c in rt.correspondences:
        T = rt.hand.fk(seq.q[t], c.frame, seq.T_world_wrist[t])[0]
        pts.append(T[:3, :3] @ np.asarray(c.offset) + T[:3, 3])
    return np.array(pts)


def map_and_measure(hand, keypoints, parts, exact: RealShape, *, scale=1.0, contact_targets: bool = True):
    """``Retargeter(hand, "C", wrist="free", object_parts=parts, scale=scale)`` on keypoints (T,21,3) in the
    object's frame (T_world_object = identity; ``contact_targets``: the retargeter's contact correction of the
    targets, its default on). Returns (retargeter, sequence, per-frame real-shape depth (T,) m, NaN where a frame
    has no finite solution)."""
    from retarget.mapping import Retargeter
    from retarget.mapping.contact import ContactOptions

    k = np.asarray(keypoints, float)
    rt = Retargeter(hand, "C", wrist="free", object_parts=parts, scale=scale,
                    contact=ContactOptions(contact_targets=contact_targets))
    T_wo = np.tile(np.eye(4), (len(k), 1, 1))
    seq = rt.map_sequence(k, T_wo if parts is not None else None)
    depth = np.array([exact.depth(hand, seq.q[t], seq.T_world_wrist[t], np.eye(4))
                      if np.isfinite(seq.q[t]).all() and np.isfinite(seq.T_world_wrist[t]).all() else np.nan
                      for t in range(len(k))])
    return rt, seq, depth
