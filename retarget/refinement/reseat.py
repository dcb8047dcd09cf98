"""Re-seating: when the refined pose does not hold, place the palm on the object and refine from there.

A capture can put the human hand beside the object rather than round it (the DexMV thumb is 55 mm off the bottle;
on Shadow its fingertips end on the bottle's side with the palm turned away), so no joint motion from the mapped
pose wraps the object. A re-seat keeps the mapped pose's side of the object and finger direction as far as it
can and gives the hand what it needs to hold:

1. Palm frame of the mapped pose: centre p (mean of the wrist and finger-base keypoints), palmar normal n (the
   description's palm axis, as :func:`retarget.validation.mujoco_checks.palm_normal_world`) and lateral axis l
   (index → pinky base).
2. Seats, each a wrist rotation about p and a side of the object:
   * *nearest side*: the smallest rotation taking n to −n_s, n_s the outward normal (signed-distance gradient)
     at the surface point nearest p: the palm turned to face the object where it already is;
   * *axis ±e2 / ±e3*: the palm on either side of the object across its long axis e1 (principal axes of its
     vertices), n = ∓e_k and l = ±e1, at the mapped pose's height along e1: a wrap round the long axis.
3. Preshape: the mapped q with every flexion joint open (abduction and thumb rotation kept); the wrist slides
   along the seat's direction until the hand's collision spheres are ``standoff_m`` off the object.
   Two more rounds, each tried by the caller only when no seat before it held (:data:`RESEAT_ROUNDS`): the same
   seats with the thumb turned to face the fingers (:func:`opposed_preshape`: a thumb mapped alongside the
   index, a transferred grasp of a large bottle on Inspire with its yaw near 0, cannot swing across the palm in
   the local refinement), then the nearest side with the hand rolled ±90° about the palm normal (fingers along
   the long axis instead of round it: Shadow high on the wide body of the bleach bottle).
4. Seats whose palm centre travels more than ``max_palm_travel_m`` (25 cm) are dropped (the object is then out of
   reach of this grasp, not a seat away); the rest ordered by wrist turn (degrees) + 1000 × palm travel (m): 1 cm
   of travel weighs as 10° of turn.

The caller (:func:`.refine.refine_one`) refines each seat with the grasp type's intent (all fingertips + palm for
a power grasp) from the mapped q at the seat's wrist pose and executes it, keeping the first that holds.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hands.arrays import read_only
from hands.robot.hand import closing_directions
from retarget.validation.mujoco_scene import rotation_angle_deg

from .errors import RefinementInputError
from .optimise import hand_model

PALM_KEYPOINTS = ("wrist", "index_mcp", "middle_mcp", "ring_mcp", "pinky_mcp")
PRESHAPES = ("open", "opposed")
# The re-seat rounds, in order, each tried only when no seat of the rounds before it held:
# (thumb preshape, rolls of the nearest-side seat about the palm normal in degrees, the axis seats too).
RESEAT_ROUNDS: tuple[tuple[str, tuple[float, ...], bool], ...] = (
    ("open", (0.0,), True), ("opposed", (0.0,), True), ("open", (90.0, -90.0), False))
# Where an opposed thumb's tip goes: this far in front of the palm centre along the palmar normal, where the
# surface of an object the palm is wrapped round lies (a hand-sized object: 3-8 cm across).
OPPOSITION_DEPTH_M = 0.04


@dataclass(frozen=True)
class ReseatCandidate:
    """A pregrasp to execute: ``q`` (n,) preshape, ``T_world_wrist`` (4,4); ``turn_deg`` the wrist rotation from
    the mapped pose, ``shift_m`` the palm centre's move."""

    label: str
    q: np.ndarray
    T_world_wrist: np.ndarray
    turn_deg: float
    shift_m: float

    @property
    def cost(self) -> float:
        """The order seats are tried in: degrees of wrist turn + 1000 × metres of palm travel."""
        return self.turn_deg + 1000 * self.shift_m


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit a to unit b (Rodrigues; half-turn about any axis ⟂ a when b = −a)."""
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(axis, float) * angle).as_matrix()


def preshape(hand, q) -> np.ndarray:
    """The mapped q with every flexion joint (:func:`.baseline.closing_directions`) at its open value."""
    q_ind = hand.coupling.reduce(np.asarray(q, float))[0]
    flex = closing_directions(hand) != 0
    q_ind = np.where(flex, np.clip(0.0, hand.lower_independent, hand.upper_independent), q_ind)
    return np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)


def opposed_preshape(hand, q, depth_m: float = OPPOSITION_DEPTH_M) -> np.ndarray:
    """:func:`preshape` with the thumb's independent joints set, on a grid over their ranges (5 values each, 4
    beyond three joints), to put the thumb tip closest to ``depth_m`` in front of the palm centre: the thumb
    opposing the fingers across the palm. The input q when the hand has no thumb tip, palm axis or thumb joints."""
    q_pre = preshape(hand, q)
    names = hand.independent_names
    d = hand.description
    thumb = [i for i, j in enumerate(names) if d is not None and d.finger_of_joint(j) == "thumb"]
    pf = _palm_frame(hand, q_pre, np.eye(4))
    if not thumb or pf is None or "thumb_tip" not in hand.keypoint_names:
        return q_pre
    p, n, _ = pf
    goal = p + depth_m * n
    ind = hand.coupling.reduce(q_pre)[0]
    k = 5 if len(thumb) <= 3 else 4
    grids = [np.linspace(hand.lower_independent[i], hand.upper_independent[i], k) for i in thumb]
    best, q_best = np.inf, q_pre
    for values in itertools.product(*grids):
        x = ind.copy()
        x[thumb] = values
        qq = np.clip(hand.coupling.expand(x), hand.lower, hand.upper)
        e = float(np.linalg.norm(hand.keypoints(qq, ["thumb_tip"], np.eye(4))[0] - goal))
        if e < best:
            best, q_best = e, qq
    return q_best


def _palm_frame(hand, q, T0):
    """(palm centre p, palmar normal n, lateral axis l: index → pinky base, ⟂ n) in the world, or None."""
    T_hr = getattr(hand.description, "T_humanwrist_root", None) if hand.description is not None else None
    names = [k for k in PALM_KEYPOINTS if k in hand.keypoint_names]
    if T_hr is None or not names:
        return None
    n = (T0 @ np.linalg.inv(np.asarray(T_hr, float)))[:3, 0]  # the palmar axis, as mujoco_checks.palm_normal_world
    n = n / np.linalg.norm(n)
    kp = dict(zip(names, hand.keypoints(q, names, T0)))
    p = np.mean(list(kp.values()), axis=0)
    side = [k for k in ("index_mcp", "pinky_mcp", "ring_mcp", "middle_mcp") if k in kp]
    l = kp[side[-1]] - kp[side[0]] if len(side) >= 2 else np.cross(n, [0.0, 0.0, 1.0])
    l = l - (l @ n) * n
    if np.linalg.norm(l) < 1e-9:
        l = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    return p, n, l / np.linalg.norm(l)


def _frame(a, b):
    """Rotation with columns a, b (orthonormalised), a × b."""
    b = b - (b @ a) * a
    b /= np.linalg.norm(b)
    return np.column_stack([a, b, np.cross(a, b)])


def object_axes(tool, T_world_object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre (3,), principal axes (3,3) columns longest first, half extents (3,)) of the object's vertices, world."""
    V = np.asarray(tool.vertices, float)
    c = V.mean(0)
    w, E = np.linalg.eigh(np.cov((V - c).T))
    E = E[:, ::-1]
    proj = (V - c) @ E
    mid = 0.5 * (proj.max(0) + proj.min(0))
    c = c + E @ mid
    half = 0.5 * (proj.max(0) - proj.min(0))
    T = np.asarray(T_world_object, float)
    return T[:3, :3] @ c + T[:3, 3], T[:3, :3] @ E, half


MAX_PALM_TRAVEL_M = 0.25  # a seat further from the mapped palm is not a refinement of it: the object is out of reach


def reseat_candidates(hand, q, T_world_wrist, tool, parts, T_world_object, *, rolls_deg=(0.0,),
                      standoff_m: float = 0.004, max_candidates: int = 6,
                      max_palm_travel_m: float = MAX_PALM_TRAVEL_M, thumb: str = "open",
                      axis_seats: bool = True) -> list[ReseatCandidate]:
    """Pregrasps facing the object (module doc), fewest degrees of wrist turn first; [] for a hand without a
    palm axis in its description. Families: the palm turned to the nearest surface (``rolls_deg`` about its
    normal), and the palm on each side of the object across its long axis (±second and ±third principal axis,
    lateral palm axis along the long axis both ways: a wrap round the long axis; ``axis_seats=False`` leaves
    them out). ``thumb``: the preshape's thumb, "open" (:func:`preshape`) or "opposed" (:func:`opposed_preshape`)."""
    if thumb not in PRESHAPES:
        raise RefinementInputError(f"thumb {thumb!r} unknown; valid: {', '.join(PRESHAPES)}")
    T0 = np.asarray(T_world_wrist, float)
    pf = _palm_frame(hand, q, T0)
    if pf is None:
        return []
    p, n, l = pf
    T_wo = np.asarray(T_world_object, float)
    sd, grad = tool.signed_distance_and_gradient(p[None], T_wo)
    n_s = grad[0] / (np.linalg.norm(grad[0]) + 1e-12)
    if sd[0] < 0:  # the palm centre inside the object: face the object from where the palm is
        n_s = -n_s
    c, E, half = object_axes(tool, T_wo)
    q_pre = preshape(hand, q)
    if thumb == "opposed":
        q_open, q_pre = q_pre, opposed_preshape(hand, q)
        if np.allclose(q_pre, q_open):
            return []  # no thumb to turn: the open round's seats again
    spheres, _ = hand_model(hand)
    frames = sorted({s.frame for s in spheres})
    fidx = np.array([frames.index(s.frame) for s in spheres])
    off = np.array([s.offset for s in spheres], float)
    rad = np.array([s.radius for s in spheres], float)
    F0 = _frame(n, l)
    seats = []  # (label, R world rotation about p, slide direction towards the object, palm centre before sliding)
    R_align = _rotation_between(n, -n_s)
    for roll in rolls_deg:
        seats.append((f"nearest side roll {roll:+.0f}°", _axis_angle(-n_s, np.radians(roll)) @ R_align, -n_s, p))
    along = float(np.clip((p - c) @ E[:, 0], -0.6 * half[0], 0.6 * half[0]))  # where along the long axis
    for k in (1, 2) if axis_seats else ():
        for sgn in (1.0, -1.0):
            d = sgn * E[:, k]  # the side of the object the palm goes to
            for lsgn in (1.0, -1.0):
                R = _frame(-d, lsgn * E[:, 0]) @ F0.T
                start = c + along * E[:, 0] + d * (half[k] + 0.05)
                seats.append((f"axis {'+-'[sgn < 0]}e{k + 1} lateral {'+-'[lsgn < 0]}e1", R, -d, start))
    out = []
    for label, R, towards, start in seats:
        T = np.eye(4)
        T[:3, :3] = R @ T0[:3, :3]
        T[:3, 3] = R @ (T0[:3, 3] - p) + start
        F = hand.fk(q_pre, frames, T)[fidx]
        cs = np.einsum("kij,kj->ki", F[:, :3, :3], off) + F[:, :3, 3]

        def gaps_at(slides):
            """(len(slides),) smallest sphere clearance with the wrist slid by each amount, in one core call."""
            pts = (cs[None] + np.asarray(slides, float)[:, None, None] * towards - T_wo[:3, 3]) @ T_wo[:3, :3]
            return (parts.signed_distance(pts) - rad).min(axis=1)

        def gap(s):
            return float(gaps_at([s])[0])

        # slide along ``towards`` (negative: away from the object): the first touch from 15 cm back, on a 1 cm
        # grid and then by bisection to 0.6 µm (a slide too far would pass through a thin object and out of it
        # again). A slide costs one pass over every sphere, so the bisection's 14 passes beat any finer grid.
        grid = np.arange(-0.15, max_palm_travel_m + 1e-9, 0.01)
        gaps = gaps_at(grid)
        if gaps[0] < standoff_m or not (gaps <= standoff_m).any():
            continue  # touching even backed off, or the object beyond the palm's reach from this side
        k = int(np.argmax(gaps <= standoff_m))
        lo, hi = grid[k - 1], grid[k]
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if gap(mid) > standoff_m else (lo, mid)
        T[:3, 3] += lo * towards
        turn = rotation_angle_deg(R, np.eye(3))
        shift = float(np.linalg.norm(start + lo * towards - p))
        if shift > max_palm_travel_m:
            continue
        out.append(ReseatCandidate(label, read_only(q_pre), read_only(T), turn, shift))
    out.sort(key=lambda cand: cand.cost)  # 1 cm of palm travel ~ 10° of turn
    return out[:max_candidates]
