"""Contact-aware keypoint targets: the capture corrected against the object before the mapping aims at it.

Captured hands and tracked objects disagree by centimetres (the DexMV mustard capture has keypoints up to 30 mm
inside the bottle), and a robot link is thicker than the point that stands for it. Aiming a robot keypoint at a
target inside the object pits the keypoint cost against the penetration term, and the solver settles in
between: in the object, far from the target, or both. The retargeter therefore corrects each frame in three steps:

1. :func:`palm_shift` of the captured hand, in the frames whose capture shows it is misregistered
   (:func:`misregistered`: the skin of its proximal joints :data:`PROXIMAL_KEYPOINTS`, the human hand model's
   radii there, deeper in the object than ``skin_tolerance``): the shortest translation that puts those joints a
   robot finger radius clear of the object; the whole hand and the robot's reference pose move with it. A capture
   whose skin is clear (a hand wrapped round a thin handle: its joints are a human finger radius from the surface,
   which is closer than a robot finger radius) is taken where it is: the robot's thicker links are the
   penetration term's to resolve, not a reason to move the whole hand (it moved a human grasp on the YCB hammer's
   handle by 9-12 mm on Allegro and LEAP);
2. the same for the robot palm's spheres at the reference pose: the root reference (the solver's start) moves,
   and the wrist target with it in the frames step 1 found misregistered;
3. finger targets: a keypoint that touches in the capture (within the retargeter's ``contact_distance``) goes to
   where it touched, on the offset surface {p : sd(p) = c_i + m} (:func:`snap_to_surface`, c_i the robot link's
   radius there, :func:`keypoint_clearances`); any other target closer than c_i + m is moved out to it
   (:func:`lift_targets`), v̂'_i = v̂_i + (c_i + m − sd(v̂_i)) n(v̂_i); farther ones are untouched.

sd is the signed distance of the object's convex parts (the model the penetration term uses: exact inside, a
lower bound outside, so a corrected target is at least c_i + m from the true surface) and n the normal of the
face attaining it. The hand is not pushed away from the object: a finger that touched it in the capture touches
it after mapping, on the surface instead of in it. The mapping reports its keypoint error against the corrected
targets and, separately, how far each target moved and its error against the capture.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

import hands._core as _core
from hands.arrays import read_only
from hands.human.model import BONES, TEMPLATE_BONE_LENGTHS, keypoint_radii
from hands.keypoints import KEYPOINT_INDEX

from ..errors import RetargetError
from .geometry import Sphere
from .problem import ConvexParts
from .self_collision import sphere_centres

# wrist, thumb CMC and MCP, the finger MCPs and PIPs (MediaPipe indices): the joints that carry the fingers. A
# capture with these inside the object is misregistered as a whole; it is translated out before any finger is lifted.
PROXIMAL_KEYPOINTS = (0, 1, 2, 5, 6, 9, 10, 13, 14, 17, 18)
# the human hand model's radius at each of them (its template hand; scaled to the captured hand's size per frame):
# how deep the joint is under the skin
_PROXIMAL_HUMAN_RADII = read_only(keypoint_radii()[list(PROXIMAL_KEYPOINTS)])


@dataclass(frozen=True)
class ContactOptions:
    """The hand against the object (a retargeter's ``object_parts``) and against itself.

    ``contact_targets`` (with an object): correct the captured targets before aiming at them (this module's
    three steps); ``contact_distance`` (m): a captured keypoint this close to the surface touched it (step 3);
    ``skin_tolerance`` (m): how deep the captured hand's skin at its proximal joints may be in the object before
    the capture counts as misregistered and is shifted out as a whole (step 1, :func:`misregistered`): a grasping
    hand's soft tissue gives by a few millimetres where the rigid capsules of the human hand model do not, and an
    object model of convex parts stands out of the real surface by as much (the human hand model's power grasps of
    the YCB hammer, clear of its scan, are up to 2.5 mm inside its V-HACD parts at those joints; the DexMV bottle
    capture's skin there is up to 43 mm inside, deeper than 3 mm in 35 of its frames 40-79);
    ``sphere_spacing`` (m): between the collision spheres along a link (:func:`retarget.mapping.geometry.hand_spheres`);
    ``self_collision``: penalise finger–finger sphere overlaps in the problem.
    """

    contact_targets: bool = True
    contact_distance: float = 0.015
    sphere_spacing: float = 0.015
    self_collision: bool = False
    skin_tolerance: float = 0.003

    def __post_init__(self) -> None:
        if not (np.isfinite(self.contact_distance) and self.contact_distance >= 0):
            raise RetargetError(f"contact_distance must be >= 0 (m), got {self.contact_distance}")
        if not (np.isfinite(self.skin_tolerance) and self.skin_tolerance >= 0):
            raise RetargetError(f"skin_tolerance must be >= 0 (m), got {self.skin_tolerance}")
        if not (np.isfinite(self.sphere_spacing) and self.sphere_spacing > 0):
            raise RetargetError(f"sphere_spacing must be > 0 (m), got {self.sphere_spacing}")


@dataclass(frozen=True)
class ContactModel:
    """What the correction needs from the hand, found once per retargeter (:func:`contact_model`)."""

    human_index: np.ndarray  # (K,) the correspondences' human keypoint indices
    is_wrist: np.ndarray  # (K,) bool: the correspondence is the wrist (it moves with the palm, step 2)
    clearances: np.ndarray  # (K,) c_i, m (:func:`keypoint_clearances`)
    palm_centres: np.ndarray  # (P, 3) root frame, zero pose: the spheres on no finger (the palm and its carrier)
    palm_radii: np.ndarray  # (P,)
    finger_radius: float  # median finger sphere radius: the clearance of the captured proximal joints (step 1)


def contact_model(hand, correspondences, spheres: Sequence[Sphere]) -> ContactModel:
    """The :class:`ContactModel` of a hand's correspondences and collision spheres."""
    q0 = np.clip(hand.coupling.expand(np.zeros(hand.n_independent)), hand.lower, hand.upper)
    palm = [s for s in spheres if s.finger is None]
    centres = sphere_centres(hand, palm, q0) if palm else np.zeros((0, 3))
    radii = [sp.radius for sp in spheres if sp.finger is not None and sp.radius > 0]
    return ContactModel(
        human_index=read_only([c.human_index for c in correspondences], np.int64),
        is_wrist=read_only([c.keypoint == "wrist" for c in correspondences], bool),
        clearances=read_only(keypoint_clearances(hand, correspondences, spheres)),
        palm_centres=read_only(centres), palm_radii=read_only([s.radius for s in palm]),
        finger_radius=float(np.median(radii)) if radii else 0.0,
    )


def scaled_targets(keypoints: np.ndarray, human_index, scale: float) -> np.ndarray:
    """(T, K, 3) keypoints ``human_index`` of (T, 21, 3), scaled by ``scale`` about the human wrist."""
    wrist = keypoints[:, [KEYPOINT_INDEX["wrist"]]]
    return wrist + scale * (keypoints[:, list(human_index)] - wrist)


def misregistered(proximal_object: np.ndarray, keypoints: np.ndarray, parts: ConvexParts,
                  skin_tolerance: float) -> np.ndarray:
    """(T,) bool: the captured hand's skin at its proximal joints ``proximal_object`` (T, 11, 3), object frame,
    is deeper than ``skin_tolerance`` (m) in the object somewhere: max_j (s_t r_j − sd(p_j)) > tolerance, r_j the
    human hand model's radius at joint j (:func:`hands.human.model.keypoint_radii`) and s_t the captured hand's
    size relative to the model's template (its 20 bone lengths' sum, frame ``keypoints`` (T, 21, 3)). A hand's
    skin cannot be in a solid object, so a frame where it is deeper than the tolerance is misregistered (its
    hand or object pose is off); one with non-finite joints is not."""
    k = np.asarray(keypoints, float)
    a, b = np.array([bone[1:] for bone in BONES]).T
    size = np.linalg.norm(k[:, b] - k[:, a], axis=-1).sum(axis=1) / float(np.sum(TEMPLATE_BONE_LENGTHS))
    sd = parts.signed_distance(proximal_object.reshape(-1, 3)).reshape(proximal_object.shape[:2])
    with np.errstate(invalid="ignore"):  # NaN frames compare False
        return np.max(size[:, None] * _PROXIMAL_HUMAN_RADII - sd, axis=1) > skin_tolerance


def correct_targets(model: ContactModel, parts: ConvexParts, keypoints: np.ndarray, scale: float,
                    T_world_root: np.ndarray, T_world_object: np.ndarray, *, margin: float,
                    contact_distance: float, skin_tolerance: float = 0.003, T_object_world: np.ndarray | None = None,
                    treat_as_misregistered: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corrected targets (T, K, 3), root reference poses (T, 4, 4) and the frames found misregistered (T,) bool
    (:func:`misregistered`) of captured (T, 21, 3) keypoints against the object at ``T_world_object`` (T, 4, 4):
    the three steps of the module docstring. ``margin``: the penetration term's (m); ``skin_tolerance``:
    :class:`ContactOptions`'; ``T_object_world``: the inverse poses, if the caller has them already;
    ``treat_as_misregistered``: every frame corrected as a misregistered one (the retargeter's last retry)."""
    T_wo = T_world_object
    T_ow = np.linalg.inv(T_wo) if T_object_world is None else T_object_world
    T_root = np.array(T_world_root, dtype=float, copy=True)

    def to_obj(p):
        return rotate(T_ow[:, :3, :3], p) + T_ow[:, None, :3, 3]

    def to_world(p):
        return rotate(T_wo[:, :3, :3], p) + T_wo[:, None, :3, 3]

    # 1. a misregistered capture as a whole: its proximal joints must clear the object by a robot finger's radius
    #    (where it was captured says nothing about where the robot hand fits); a registered one stays
    proximal = to_obj(keypoints[:, PROXIMAL_KEYPOINTS])
    shown = misregistered(proximal, keypoints, parts, skin_tolerance) | treat_as_misregistered
    d_obj = palm_shift(proximal, np.full(len(PROXIMAL_KEYPOINTS), model.finger_radius), parts, margin)
    d_obj = np.where(shown[:, None], d_obj, 0.0)
    d_hand = rotate(T_wo[:, :3, :3], np.nan_to_num(d_obj)[:, None])[:, 0]
    k = keypoints + d_hand[:, None, :]
    T_root[:, :3, 3] += d_hand
    out = scaled_targets(k, model.human_index, scale)
    # 2. the robot palm at the reference pose: the solver starts with it out of the object; the wrist target moves
    #    with it only where the capture is misregistered (a registered wrist is where the capture put it: a thicker
    #    robot palm backs off from it by the penetration term, in the direction the fingers' targets allow)
    d_palm = np.zeros((len(T_root), 3))
    if len(model.palm_radii):
        T_obj_root = T_ow @ T_root
        c_obj = rotate(T_obj_root[:, :3, :3], model.palm_centres[None]) + T_obj_root[:, None, :3, 3]
        d_palm = rotate(T_wo[:, :3, :3], np.nan_to_num(palm_shift(c_obj, model.palm_radii, parts, margin))[:, None])[:, 0]
        T_root[:, :3, 3] += d_palm
    out[:, model.is_wrist] += np.where(shown[:, None], d_palm, 0.0)[:, None, :]
    # 3. keypoints touching in the capture keep touching: the robot point goes to where the human one touched,
    #    at the robot's clearance; the others keep their scaled place, lifted out if inside
    fingers = ~model.is_wrist
    clear = model.clearances[fingers]
    human_obj = to_obj(k[:, model.human_index[fingers]])
    sd_h, _ = parts.distance_and_normal(human_obj)
    touching = sd_h < contact_distance
    snapped = snap_to_surface(human_obj, parts, clear, margin)
    lifted = lift_targets(to_obj(out[:, fingers]), parts, clear, margin)
    out[:, fingers] = to_world(np.where(touching[..., None], snapped, lifted))
    return out, T_root, shown


def rotate(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(T, K, 3): rotations R (T, 3, 3) applied to points p (T, K, 3) (or (1, K, 3), the same for every t),
    out[t, k, i] = sum_j R[t, i, j] p[t, k, j].

    The terms are added in the order ``np.einsum`` added them where the mapping's figures were made (NumPy 2.4,
    AVX2: (j=0 + j=2) + j=1, and a zero is +0), which the correction used before: the same targets to the last
    bit (a warm-started DexMV sequence changes which frames converge on a last-bit change; bench/RESULTS.md), now
    in a fixed order whatever NumPy's SIMD loop, at a quarter of einsum's time on these small axes (its iterator
    cost ~1.3 ms of a 40-frame sequence, a third of the correction)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    out = np.empty(np.broadcast_shapes(p.shape, (len(R), 1, 3)))
    for i in range(3):
        r = R[:, i, :, None]  # (T, 3, 1): row i, against the K points
        out[..., i] = ((r[:, 0] * x + r[:, 2] * z) + r[:, 1] * y) + 0.0
    return out


def keypoint_clearances(hand, correspondences, spheres: Sequence[Sphere], slack: float = 2e-3) -> np.ndarray:
    """c_i (K,): radius of the robot's collision spheres around each correspondence point, metres.

    At the hand's zero pose (clipped to its limits), the largest radius among the spheres whose centre lies within
    their radius + ``slack`` of the keypoint point; 0 where no sphere surrounds it (e.g. a mesh-only link, whose
    samples have radius 0, or a frame beyond the geometry).
    """
    q0 = np.clip(hand.coupling.expand(np.zeros(hand.n_independent)), hand.lower, hand.upper)
    out = np.zeros(len(correspondences))
    if not len(spheres):
        return out
    centres = sphere_centres(hand, spheres, q0)
    points = sphere_centres(hand, [Sphere(c.frame, c.offset, 0.0) for c in correspondences], q0)
    radii = np.array([s.radius for s in spheres])
    for i in range(len(correspondences)):
        d = np.linalg.norm(centres - points[i], axis=1)
        inside = (d <= radii + slack) & (radii > 0)
        out[i] = float(radii[inside].max()) if inside.any() else 0.0
    return out


def lift_targets(
    targets_object: np.ndarray, parts: ConvexParts, clearance: np.ndarray, margin: float = 5e-4,
    iterations: int = 8,
) -> np.ndarray:
    """Move targets (..., K, 3), in the object frame, out to sd ≥ clearance + margin (see the module doc).

    Returns the lifted targets (same shape). Non-finite rows are returned unchanged (NaN stays NaN).
    """
    return _to_offset_surface(targets_object, parts, clearance, margin, iterations, outward_only=True)


def snap_to_surface(
    points_object: np.ndarray, parts: ConvexParts, clearance: np.ndarray, margin: float = 5e-4, iterations: int = 8,
) -> np.ndarray:
    """Move points (..., K, 3), object frame, onto the offset surface sd = clearance + margin from either side
    (inside: out along the deepest face's normal; outside: in along the face that attains sd)."""
    return _to_offset_surface(points_object, parts, clearance, margin, iterations, outward_only=False)


def _to_offset_surface(points, parts: ConvexParts, clearance, margin: float, iterations: int,
                       outward_only: bool) -> np.ndarray:
    p = np.array(points, dtype=float)
    if p.shape[-1] != 3 or p.ndim < 2 or p.shape[-2] != len(clearance):
        raise RetargetError(f"targets must be (..., {len(clearance)}, 3), got {p.shape}")
    goal = np.asarray(clearance, float) + margin
    flat = p.reshape(-1, len(clearance), 3)
    ok = np.isfinite(flat).all(axis=-1)
    for _ in range(iterations):
        sd, n = parts.distance_and_normal(flat)
        step = np.where(ok, goal - sd, 0.0)
        if outward_only:
            step = np.where(step > 1e-7, step + 1e-6, 0.0)  # + 1 µm: at a corner, clear both planes, not land on them
        if np.all(np.abs(step) < 1e-7):
            break
        flat = flat + step[..., None] * n
    return flat.reshape(p.shape)


@lru_cache(maxsize=8)
def _fibonacci_directions(n: int) -> np.ndarray:
    """n near-uniform unit vectors (read-only: computed once per n, palm_shift asks for the same two per call)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5 ** 0.5) * i
    rho = np.sqrt(1 - z * z)
    return read_only(np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z]))


def palm_shift(
    centres_object: np.ndarray, radii: np.ndarray, parts: ConvexParts, margin: float = 5e-4,
    directions: int = 256,
) -> np.ndarray:
    """δ (T, 3), object frame: the shortest translation that takes spheres (T, N, 3) with radii (N,) out of the
    object, i.e. sd(c_j + δ) ≥ r_j + m for every sphere (0 when they already clear; NaN for non-finite rows).

    For a convex part sd is a max of planes, so along a direction u the smallest α with
    sd(c + α u) ≥ ρ is closed form: α = max(0, min_{f: n_f·u > 0} (ρ − (n_f·c − d_f)) / (n_f·u)); for several
    spheres and parts α(u) is the max of those. δ = α(u*) u* for the best of ``directions`` near-uniform unit
    vectors plus the parts' face normals, refined locally around the best (the search is over directions only;
    α is exact for each).
    """
    c = np.ascontiguousarray(centres_object, float)
    goal = np.ascontiguousarray(np.asarray(radii, float) + margin)  # (N,)
    U = np.ascontiguousarray(np.vstack([_fibonacci_directions(directions), *parts.normals]))  # (D, 3)
    # the frame loop is in the C++ core (hands._core.palm_shift): in NumPy its per-frame overhead was most of
    # the mapping's time per frame with an object; _palm_shift_numpy is its reference
    return _core.palm_shift(c, goal, *parts.stacked_planes, U, _fibonacci_directions(48), np.array(_SPREADS))


# the two rounds of local refinement around the best grid direction (the grid is ~13° apart)
_SPREADS = (0.12, 0.04)


def _palm_shift_numpy(centres_object: np.ndarray, radii: np.ndarray, parts: ConvexParts, margin: float = 5e-4,
                      directions: int = 256) -> np.ndarray:
    """:func:`palm_shift` with the frame loop in NumPy (the reference of the C++ loop)."""
    c = np.asarray(centres_object, float)
    goal = np.asarray(radii, float) + margin  # (N,)
    U = np.vstack([_fibonacci_directions(directions), *parts.normals])  # (D, 3)
    local = _fibonacci_directions(48)
    delta = np.full((c.shape[0], 3), np.nan)
    u_prev = None
    for t in range(c.shape[0]):
        if not np.isfinite(c[t]).all():
            continue
        sd, _ = parts.distance_and_normal(c[t])
        inside = sd < goal
        if not inside.any():
            delta[t] = 0.0
            continue
        ci, gi = c[t][inside], goal[inside]
        cand = U if u_prev is None else np.vstack([u_prev, U])
        alpha = _shift_lengths(ci, gi, parts, cand)
        k = int(np.argmin(alpha))
        u, a = cand[k], alpha[k]
        for spread in _SPREADS:
            V = u + spread * local
            V /= np.linalg.norm(V, axis=1, keepdims=True)
            av = _shift_lengths(ci, gi, parts, V)
            j = int(np.argmin(av))
            if av[j] < a:
                u, a = V[j], av[j]
        delta[t] = a * u
        u_prev = u if np.isfinite(a) else None
    return delta


def _shift_lengths(c: np.ndarray, goal: np.ndarray, parts: ConvexParts, U: np.ndarray) -> np.ndarray:
    """α(u) (D,) for spheres c (N,3) that must reach sd ≥ goal (N,), exact at its minimum (entries above it may
    be lower bounds): the closed form of :func:`palm_shift`, in the C++ core (``hands._core.shift_lengths``, which skips the parts every sphere clears; it was 95 % of the
    mapping's per-frame time with an object in NumPy). :func:`_shift_lengths_numpy` is its reference."""
    n, d, starts = parts.stacked_planes
    # prune: palm_shift only takes the argmin, and a direction stops once it cannot beat the best before it
    return _core.shift_lengths(np.ascontiguousarray(c, float), np.ascontiguousarray(goal, float), n, d, starts,
                               np.ascontiguousarray(U, float), prune=True)


def _shift_lengths_numpy(c: np.ndarray, goal: np.ndarray, parts: ConvexParts, U: np.ndarray) -> np.ndarray:
    """α(u) (D,) for spheres c (N,3) that must reach sd ≥ goal (N,): the closed form of :func:`palm_shift`."""
    alpha = np.zeros(len(U))
    for n, d in zip(parts.normals, parts.offsets):
        s = c @ n.T - d  # (N, F)
        nu = (U @ n.T).T  # (F, D)
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(nu[None] > 1e-9, (goal[:, None, None] - s[:, :, None]) / nu[None], np.inf)
        a = np.maximum(need.min(axis=1), 0.0)  # (N, D)
        a[(s >= goal[:, None]).any(axis=1)] = 0.0  # this part is already cleared
        alpha = np.maximum(alpha, a.max(axis=0))
    return alpha
