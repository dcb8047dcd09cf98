"""Human functional grasps synthesised on a tool mesh with the project's own hand model.

:func:`synthesize_grasp` fits :class:`hands.human.HumanHandModel` (template bone lengths, fixed) onto the object
with :class:`transfer.hand_fit.HandObjectProblem`: global pose + 21 joint angles, contact rows pulling the grasp
type's contact samples onto the surface, the object-penetration hinge on every capsule, the L_self
self-collision loss and the joint limits, and a weak prior towards the grasp type's posture.

Grasp types (which hand samples must touch, :data:`CONTACT_SAMPLES`):

power      the five fingertips, the middle and proximal phalanges of the four fingers, the thumb's proximal
           phalanx and two palm points: the hand wraps the object, palm on it;
precision  thumb, index and middle fingertips (a tripod pinch), palm off the object.

Start poses (why several): the fit is local, so it starts from candidate placements and keeps the best. The
object's principal axes (PCA of area-sampled surface points) give the wrap axes a (each of the three in turn,
the long one first); a candidate is a point c = centroid + s·a (s at fractions of the extent along a), an
approach direction d ⟂ a at azimuth φ, and the thumb towards +a or −a. The palm's contact point is put on the
surface point found along c + τd (the last inside sample along the ray), the palmar axis −d, the fingers'
distal axis ±(a × d): the fingers close around a. Every candidate is scored by its start residual; the
best ``n_starts`` around the long axis and the best around each other axis are solved, and the one touching
with most contact samples wins, then the lowest cost (a penetrating fit loses to any that is clear; a digit
trapped between the object and its neighbours is released and the fit re-solved). ``seed`` jitters the
azimuths and fractions (deterministic for a given seed).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import trimesh

from hands.arrays import read_only
from hands.human.angles import ANGLE_INDEX, N_ANGLES
from hands.human.model import HumanHandModel

from .errors import TransferError
from .hand_fit import TOUCH_TOLERANCE, FitWeights, HandObjectFit, HandObjectProblem
from .metrics import capsule_penetration_volume

GRASP_TYPES = ("power", "precision")
MAX_PENETRATION = 0.002  # m: deeper than this (exact distance) a synthesised grasp is reported as failed
INTENTS = ("use", "hand_over")  # built-in labels; any other non-empty identifier is a user-defined intent
# The optimiser's signed-distance grid (diagnostics use the exact distance): 1/80 of the object's size, within
# 1.5–3 mm, so that thin walls (cups, mug) have grid nodes inside them (a 3 mm wall between 3 mm nodes vanishes
# from the trilinear field and fingers pass through it).
GRID_SPACING_RANGE = (0.0015, 0.003)


def grid_spacing_for(obj) -> float:
    return float(np.clip(np.max(obj.extents) / 80.0, *GRID_SPACING_RANGE))

_FINGERS = ("index", "middle", "ring", "pinky")
CONTACT_SAMPLES: dict[str, tuple[str, ...]] = {
    "power": ("kp4", "kp8", "kp12", "kp16", "kp20", "thumb_proximal@0.5",
              *(f"{f}_middle@0.5" for f in _FINGERS), *(f"{f}_proximal@0.5" for f in _FINGERS),
              "middle_metacarpal@0.75", "ring_metacarpal@0.75"),
    "precision": ("kp4", "kp8", "kp12"),
}


def _posture(grasp_type: str) -> np.ndarray:
    """The grasp type's reference angles (rad): the start and the weak prior."""
    a = np.zeros(N_ANGLES)
    deg = {}
    if grasp_type == "power":
        deg.update(thumb_cmc_abduction=45, thumb_cmc_flexion=-15, thumb_mcp_flexion=20, thumb_ip_flexion=20)
        for f in _FINGERS:
            deg.update({f"{f}_mcp_flexion": 45, f"{f}_pip_flexion": 55, f"{f}_dip_flexion": 25})
    else:
        deg.update(thumb_cmc_abduction=55, thumb_cmc_flexion=0, thumb_mcp_flexion=15, thumb_ip_flexion=10)
        for f in ("index", "middle"):
            deg.update({f"{f}_mcp_flexion": 40, f"{f}_pip_flexion": 35, f"{f}_dip_flexion": 15})
        for f in ("ring", "pinky"):
            deg.update({f"{f}_mcp_flexion": 55, f"{f}_pip_flexion": 70, f"{f}_dip_flexion": 35})
    for n, v in deg.items():
        a[ANGLE_INDEX[n]] = np.deg2rad(v)
    return a


def check_intent(intent) -> str:
    """An intent label: 'use', 'hand_over' or a user-defined identifier (letters, digits, '_', '-')."""
    if not isinstance(intent, str) or not intent or not all(ch.isalnum() or ch in "_-" for ch in intent):
        raise TransferError(f"intent must be {', '.join(INTENTS)} or a user-defined identifier "
                            f"(letters, digits, '_', '-'), got {intent!r}")
    return intent



@dataclass(frozen=True)
class HumanGrasp:
    """A human grasp on an object, in the object's frame (metres). Arrays read-only.

    keypoints (21,3) MediaPipe order; angles (21,) rad (:data:`hands.human.K2J_ANGLE_NAMES`); T_object_wrist
    (4,4) the model's wrist frame; T_world_object (4,4) the object pose used (identity: the grasp is made in the
    object's own frame); bone_lengths (20,), palm_angles (7,) the hand's fixed shape; contact_points (K,3) the
    surface points nearest the touching contact samples, contact_parts (K,) their sample names.
    Diagnostics: converged, reason, max_penetration (m, deepest capsule), penetration_volume (m³),
    n_contacts / n_contact_samples, self_collision (L_self, m), self_collision_depth (m), within_limits, seconds.
    """

    keypoints: np.ndarray
    angles: np.ndarray
    T_object_wrist: np.ndarray
    T_world_object: np.ndarray
    grasp_type: str
    intent: str
    object_name: str
    bone_lengths: np.ndarray
    palm_angles: np.ndarray
    contact_points: np.ndarray
    contact_parts: tuple[str, ...]
    converged: bool
    reason: str
    max_penetration: float
    penetration_volume: float
    n_contacts: int
    n_contact_samples: int
    self_collision: float
    self_collision_depth: float
    within_limits: bool
    seed: int = 0
    seconds: float = 0.0
    diagnostics: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        for name in ("keypoints", "angles", "T_object_wrist", "T_world_object", "bone_lengths", "palm_angles",
                     "contact_points"):
            object.__setattr__(self, name, read_only(getattr(self, name)))

    @property
    def success(self) -> bool:
        """A usable grasp: at least half its contact samples touch, no capsule deeper than MAX_PENETRATION in the
        object, no finger overlap deeper than MAX_PENETRATION (whether or not the optimiser met its tolerances
        within its budget: ``converged``)."""
        return bool(2 * self.n_contacts >= self.n_contact_samples and self.max_penetration <= MAX_PENETRATION
                    and self.self_collision_depth <= MAX_PENETRATION)

    def summary(self) -> str:
        return (f"{'usable' if self.success else 'FAILED'} {self.grasp_type} grasp on {self.object_name} (intent {self.intent}): {self.n_contacts}/"
                f"{self.n_contact_samples} contacts, max penetration {1e3 * self.max_penetration:.2f} mm, "
                f"volume {1e6 * self.penetration_volume:.3f} cm³, L_self {1e3 * self.self_collision:.2f} mm, "
                f"{'converged' if self.converged else 'NOT converged'} ({self.reason})")


def principal_axes(obj, n: int = 4000, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroid (3,), axes (3,3) columns by decreasing variance, variances (3,)) of area-sampled surface
    points (deterministic for a seed)."""
    pts, _ = trimesh.sample.sample_surface(obj.mesh, n, seed=seed)
    c = pts.mean(axis=0)
    lam, V = np.linalg.eigh(np.cov((pts - c).T))
    order = np.argsort(lam)[::-1]
    V = V[:, order]
    if np.linalg.det(V) < 0:
        V[:, 2] = -V[:, 2]
    return c, V, lam[order]


def _surface_along(sdf, c: np.ndarray, d: np.ndarray, reach: float, step: float = 0.001):
    """The outermost point of the object along the ray c + τ d (τ in [0, reach]), or None."""
    tau = np.arange(0.0, reach, step)
    sd = sdf(c[None] + tau[:, None] * d[None])
    inside = np.flatnonzero(sd <= 0)
    if inside.size == 0:
        return None
    return c + tau[inside[-1]] * d


def _candidates(obj, sdf, grasp_type: str, rng: np.random.Generator, problem: HandObjectProblem):
    """Start configurations (z0, R0) for the module docstring's placements."""
    c0, V, _ = principal_axes(obj)
    reach = float(np.linalg.norm(obj.extents))
    theta = _posture(grasp_type)
    kp0 = problem.model.keypoints_base(theta, problem.L, problem.pa)
    palm_i = problem.sample_index("middle_metacarpal@0.75")
    p_palm = problem.S[palm_i] @ kp0
    r_palm = problem.radii[palm_i]
    stand_off = r_palm + (0.002 if grasp_type == "power" else 0.045)
    out = []
    fractions = np.clip(np.array([0.2, 0.35, 0.5, 0.65, 0.8]) + rng.uniform(-0.04, 0.04, 5), 0.05, 0.95)
    phis = np.arange(8) * np.pi / 4 + rng.uniform(0, np.pi / 4)
    # the long axis first; the other two principal axes too (a mug's long axis runs through its handle, while
    # the hand wraps its body around the second one)
    for w in range(3):
        a1, b1, b2 = V[:, w], V[:, (w + 1) % 3], V[:, (w + 2) % 3]
        proj = (obj.vertices - c0) @ a1
        lo, hi = proj.min(), proj.max()
        for f in fractions:
            c = c0 + (lo + f * (hi - lo)) * a1
            for phi in phis:
                d = np.cos(phi) * b1 + np.sin(phi) * b2
                S = _surface_along(sdf, c, d, reach)
                if S is None:
                    continue
                for thumb in (1.0, -1.0):
                    x = -d
                    z = thumb * np.cross(a1, d)
                    R = np.column_stack([x, np.cross(z, x), z])
                    t = S + d * stand_off - R @ p_palm
                    out.append((np.concatenate([np.zeros(3), t, theta]), R, w))
    return out, theta


_DIGIT_OF_KEYPOINT = ("palm",) + tuple(d for d in ("thumb", "index", "middle", "ring", "pinky") for _ in range(4))


def sample_digit(name: str) -> str:
    """The digit ('thumb' .. 'pinky', or 'palm') a hand sample (:func:`transfer.hand_fit.hand_samples`) is on."""
    if name.startswith("kp"):
        k = int(name[2:])
        return "palm" if k in (0, 1, 5, 9, 13, 17) else _DIGIT_OF_KEYPOINT[k]
    part = name.split("@")[0]
    return "palm" if part.startswith("palm") or part.endswith("metacarpal") and not part.startswith("thumb") \
        else part.split("_")[0]


def _release_penetrating_digits(problem, fit, R0, contacts, theta, max_nfev):
    """A second solve when the best fit still penetrates: a hand too large to wrap a small object (a cup) gets
    a digit trapped between the object and its neighbours (a local minimum of the hinges), so that digit's
    contact rows are dropped and its joints reopened to the posture, and the fit is re-solved from there."""
    P = problem.sample_points(fit.keypoints)
    gap = np.asarray(problem.exact(P)) - problem.radii
    bad = {sample_digit(problem.sample_names[i]) for i in np.flatnonzero(gap < -MAX_PENETRATION)} - {"palm"}
    if not bad:
        return fit
    keep = [c for c in contacts if sample_digit(problem.sample_names[c]) not in bad]
    z = np.array(fit.z)
    for d in bad:
        idx = [ANGLE_INDEX[n] for n in ANGLE_INDEX if n.startswith(d + "_") and "abduction" not in n]
        z[6 + np.array(idx)] = 0.0  # straight digit: out of the trap, the penetration rows curl it back
    second = problem.solve(z, R0, keep, theta_ref=theta, max_nfev=max_nfev)
    second = problem.evaluate(second.z, R0, contacts, cost=second.cost, converged=second.converged,
                              reason=f"{second.reason}; contacts of {', '.join(sorted(bad))} released",
                              nfev=fit.nfev + second.nfev)
    return second if second.max_penetration < fit.max_penetration else fit


def synthesize_grasp(obj, grasp_type: str = "power", intent: str = "use", seed: int = 0, *,
                     model: HumanHandModel | None = None, n_starts: int = 4, grid_spacing: float | None = None,
                     weights: FitWeights = FitWeights(), use_self_collision: bool = True,
                     max_nfev: int = 300, hand_scale: float = 1.0) -> HumanGrasp:
    """A human ``grasp_type`` grasp ("power" or "precision") on ``obj`` (a :func:`transfer.objects.load_object`
    ToolObject), labelled ``intent``; deterministic for a ``seed``. ``hand_scale``: the human hand's size against
    the model's template (bone lengths and capsule radii), e.g. a hand the size of a robot hand's so that the
    robot reaches the grasp without scaling it about the wrist (which moves its contacts off the object). See the
    module docstring."""
    t_start = time.perf_counter()
    if grasp_type not in GRASP_TYPES:
        raise TransferError(f"unknown grasp type {grasp_type!r}; valid: {', '.join(GRASP_TYPES)}")
    intent = check_intent(intent)
    if not hasattr(obj, "sdf_grid"):
        raise TransferError(f"obj must be a ToolObject (transfer.objects.load_object), got {type(obj).__name__}")
    if int(n_starts) < 1:
        raise TransferError(f"n_starts must be >= 1, got {n_starts}")
    if not (np.isfinite(hand_scale) and hand_scale > 0):
        raise TransferError(f"hand_scale must be > 0 (1 = the template hand), got {hand_scale}")
    # exact near the surface only (objects.sample_on_grid): the fit's samples that matter are there
    grid = obj.sdf_grid(grid_spacing_for(obj) if grid_spacing is None else grid_spacing, band_factor=4)
    problem = HandObjectProblem(grid, model, weights=weights, use_self_collision=use_self_collision,
                                exact_sdf=obj.signed_distance, scale=float(hand_scale))
    contacts = [problem.sample_index(n) for n in CONTACT_SAMPLES[grasp_type]]
    rng = np.random.default_rng(seed)
    cands, theta = _candidates(obj, grid, grasp_type, rng, problem)
    if not cands:
        raise TransferError(f"{obj.name}: no start placement found (no surface along the principal axes)")
    start_costs = np.array([0.5 * float(np.sum(problem.residual(z, R, contacts, None, theta, None)[0] ** 2))
                            for z, R, _ in cands])
    axis = np.array([c[2] for c in cands])
    # the best n_starts around the long axis, and the best one around each other axis
    chosen = [i for w, k in ((0, int(n_starts)), (1, 1), (2, 1))
              for i in np.flatnonzero(axis == w)[np.argsort(start_costs[axis == w])][:k]]
    best: tuple[tuple, HandObjectFit, np.ndarray] | None = None
    for i in chosen:
        z0, R0, _ = cands[i]
        fit = problem.solve(z0, R0, contacts, theta_ref=theta, max_nfev=max_nfev)
        # a grasp that penetrates (exact distance; the grid can miss thin walls) loses to any that does not; then
        # more contacts made wins (the cost alone prefers many near misses to fewer touches), then the cost
        rank = (fit.max_penetration > MAX_PENETRATION, -fit.n_contacts, fit.cost)
        if best is None or rank < best[0]:
            best = (rank, fit, R0)
    _, fit, R0 = best
    if fit.max_penetration > MAX_PENETRATION:
        fit = _release_penetrating_digits(problem, fit, R0, contacts, theta, max_nfev)
    kp = np.asarray(fit.keypoints)
    P = problem.sample_points(kp)[contacts]
    touching = np.abs(np.asarray(fit.contact_gap)) < TOUCH_TOLERANCE
    cp, _, _, _ = obj.closest_points(P[touching]) if touching.any() else (np.zeros((0, 3)),) * 4
    vol = capsule_penetration_volume(kp, grid, problem.model, bounds=obj.bounds)
    reason = fit.reason
    converged = fit.converged
    if fit.max_penetration > MAX_PENETRATION:
        converged, reason = False, f"penetrates the object by {1e3 * fit.max_penetration:.1f} mm ({fit.reason})"
    elif fit.n_contacts == 0:
        converged, reason = False, f"no contact made ({fit.reason})"
    return HumanGrasp(
        keypoints=kp, angles=fit.angles, T_object_wrist=fit.T_object_wrist, T_world_object=np.eye(4),
        grasp_type=grasp_type, intent=intent, object_name=obj.name, bone_lengths=problem.L,
        palm_angles=problem.pa, contact_points=cp,
        contact_parts=tuple(n for n, k in zip(CONTACT_SAMPLES[grasp_type], touching) if k),
        converged=converged, reason=reason, max_penetration=fit.max_penetration, penetration_volume=vol,
        n_contacts=fit.n_contacts, n_contact_samples=len(contacts), self_collision=fit.self_collision,
        self_collision_depth=fit.self_collision_depth, within_limits=fit.within_limits, seed=int(seed),
        seconds=time.perf_counter() - t_start,
        diagnostics={"cost": fit.cost, "nfev": fit.nfev, "n_candidates": len(cands), "z": np.asarray(fit.z),
                     "R0": R0})
