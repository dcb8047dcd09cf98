"""Grasp execution and the MuJoCo checks: disturbance, lift, displacement under gravity.

Protocol (every time and magnitude is a field of :class:`CheckConfig`; simulated time, timestep from
:class:`~.mujoco_scene.SceneConfig`, 2 ms by default):

1. Pregrasp: the wrist backed off by ``backoff_m`` (3 cm) against the approach direction (given, else the palm
   normal of a hand with a description, else the direction from the hand links near the object to the
   object's centre of mass); the joints open: q_pre = q + α (q_open − q) with q_open every independent joint
   at 0 clipped into its limits (coupled joints following) and α the largest of 1, 0.9, ..., 0 whose straight
   approach enters the object no deeper than the grasp itself does plus ``pregrasp_depth_m`` (1 mm; touching
   is allowed). When no approach is free even closed (a wrap grasp's opposing thumb lies beyond the object
   on every line in), the pregrasp is "in place": the wrist at the grasp pose and each joint opened as far as
   it can be without entering the object; gravity off.
2. Approach (0.25 s): the wrist (mocap) moves to T_world_wrist. Close (0.4 s): actuator targets move from open
   to the grasp. Squeeze (0.15 s): targets move δ beyond the grasp along the closing direction
   (0.1 rad revolute, 5 mm prismatic; per actuator, sign(target_grasp − target_open)). During these three
   the object is held in place (:meth:`~.mujoco_scene.GraspScene.hold_object`, as a table would: otherwise
   the first finger to touch pushes the floating object away); then it is released and the hand alone holds
   it for 0.2 s. The state here is the *grasped state*; every check starts from it. An unbalanced grasp
   (contacts on one side) loses the object in this hold.
3. (a) Disturbance: gravity off, a force ``disturbance_force_n`` (default m·g) at the object's centre of mass along
   +x, −x, +y, −y, +z, −z of the *gravity-aligned* frame (:func:`~.mujoco_scene.gravity_frame`: z up, against
   ``SceneConfig.gravity_dir``; x, y horizontal; the world axes themselves for the default gravity −z) in
   turn, 0.5 s each: per direction the displacement and rotation of the object; a direction fails when the
   object moves more than 2 cm or turns more than 15°. Gravity-aligned rather than world axes so that the same
   physical grasp gets the same test whatever frame its data is in (a camera frame): −z is the push of the
   object's own weight, +z its reverse.
   (b) Lift: gravity on, the wrist rises 10 cm against gravity in 0.5 s and holds 0.5 s; success when the
   object rose (along up) at least 8 cm and still touches the hand. (c) Gravity: gravity on, hand static, 1 s:
   the displacement of the object's centre of mass (m), the "simulation displacement" of knowledge-infused
   grasp synthesis (lower is better); it passes under 2 cm.

Gravity is ``SceneConfig.gravity_dir`` (world frame, default (0, 0, −1)); nothing here assumes world z is up.
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")  # before the first mujoco import: offscreen CPU renders

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path

import mujoco
import numpy as np

from hands.arrays import read_only
from hands.robot import Hand
from hands.transforms import check_transform
from transfer.parts import ConvexDecomposition

from .mujoco_scene import (
    MAX_TRANSLATION_M,
    GraspScene,
    MujocoContacts,
    SceneConfig,
    SceneInputError,
    build_scene,
    gravity_frame,
    rotation_angle_deg,
)

DIRECTION_LABELS = ("+x", "-x", "+y", "-y", "+z", "-z")  # axes of the gravity-aligned frame, z up
_SIGNED_AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)


def disturbance_directions(gravity_dir=(0.0, 0.0, -1.0)) -> np.ndarray:
    """(6,3) world unit vectors ±x_g, ±y_g, ±z_g of :func:`gravity_frame` (z_g up), in DIRECTION_LABELS order."""
    return read_only(_SIGNED_AXES @ gravity_frame(gravity_dir).T)


DIRECTIONS = disturbance_directions()  # the default gravity's: the world axes


def check_non_negative(settings, error=SceneInputError) -> None:
    """Every number field of the settings dataclass ``settings`` finite and ≥ 0 (None and nested settings, which
    check themselves, skipped); else ``error`` naming the field."""
    for f in fields(settings):
        v = getattr(settings, f.name)
        if v is None or is_dataclass(v) or isinstance(v, bool):
            continue
        if not np.isfinite(v) or v < 0:
            raise error(f"{type(settings).__name__}.{f.name} must be a finite non-negative number, got {v!r}")


@dataclass(frozen=True)
class JointStep:
    """One amount per joint type: ``rad`` where an actuator drives a hinge (or a tendon), ``m`` a slide joint."""

    rad: float
    m: float

    def __post_init__(self) -> None:
        check_non_negative(self)

    def per_actuator(self, slide: np.ndarray) -> np.ndarray:
        """(nu,) the amount of each actuator (``slide``: :func:`slide_actuators`)."""
        return np.where(slide, self.m, self.rad)


@dataclass(frozen=True)
class MotionLimit:
    """How far the object may move during a check and still pass: its centre of mass ``translation_m``, its
    orientation ``rotation_deg``."""

    translation_m: float = 0.02
    rotation_deg: float = 15.0

    def __post_init__(self) -> None:
        check_non_negative(self)


@dataclass(frozen=True)
class CheckConfig:
    """Times (s, simulated), distances (m), angles and magnitudes of the execution and the checks, in the order
    of the protocol (module doc)."""

    backoff_m: float = 0.03
    pregrasp_depth_m: float = 0.001  # the approach may touch as deep as the grasp itself does, plus this
    approach_s: float = 0.25
    close_s: float = 0.4
    squeeze_s: float = 0.15
    squeeze: JointStep = JointStep(rad=0.1, m=0.005)
    hold_s: float = 0.2
    disturbance_force_n: float | None = None  # None: object mass × gravity
    disturbance_s: float = 0.5
    max_motion: MotionLimit = MotionLimit()  # of the disturbance and the gravity checks
    lift_height_m: float = 0.10
    lift_s: float = 0.5
    lift_hold_s: float = 0.5
    lift_success_m: float = 0.08
    gravity_s: float = 1.0
    # A check stops as soon as the object has moved this many times its motion limit (``max_motion``): it has
    # failed (a falling or pushed-out object does not come back into a static hand), and the rest of the
    # check's time would only be spent watching it fall. 0: every check runs its whole time.
    fail_fast_factor: float = 2.0

    def __post_init__(self) -> None:
        check_non_negative(self)
        if self.lift_success_m > self.lift_height_m:
            raise SceneInputError(
                f"CheckConfig.lift_success_m {self.lift_success_m} exceeds lift_height_m {self.lift_height_m}"
            )

    @classmethod
    def quick(cls) -> "CheckConfig":
        """Shorter phases (about a third of the simulated time) for tests; same thresholds."""
        return cls(approach_s=0.1, close_s=0.2, squeeze_s=0.08, hold_s=0.1, disturbance_s=0.25, lift_s=0.3,
                   lift_hold_s=0.2, gravity_s=0.4)



@dataclass(frozen=True)
class ExecutionResult:
    """What executing the grasp did. ``object_displacement_m``/``object_rotation_deg``: object motion from its
    given pose to the grasped state (closing can push it); ``contacts``: hand-object contacts of the grasped
    state; ``tracking_error``: max |actuator length − grasp target| (rad or m: contact stops fingers short);
    ``pregrasp_penetration_m``: hand-object penetration at the pregrasp; ``open_fraction`` α of the pregrasp
    q_pre = q + α (q_open − q) (1: fully open; the mean over the joints for an in-place pregrasp; NaN when
    ``q_pregrasp`` was given); ``pregrasp_mode`` "approach" (wrist backed off ``backoff_m``, straight approach),
    "in-place" (no free approach: wrist at the grasp pose, joints opened one by one, ``backoff_m`` 0) or
    "given"."""

    q_grasp: np.ndarray
    q_open: np.ndarray
    q_pregrasp: np.ndarray
    open_fraction: float
    T_world_pregrasp: np.ndarray
    approach_dir_world: np.ndarray
    backoff_m: float
    object_displacement_m: float
    object_rotation_deg: float
    contacts: MujocoContacts
    tracking_error: float
    pregrasp_penetration_m: float
    grasp_penetration_m: float
    sim_time_s: float
    stable: bool
    pregrasp_mode: str = "approach"


@dataclass(frozen=True)
class DisturbanceResult:
    """Per direction (``labels`` +x..−z of the gravity-aligned frame, z up; ``directions`` (6,3) the same as world
    unit vectors) the object's displacement (m) and rotation (deg) after ``duration_s`` of force ``force_n``;
    ``passed_each`` (6,) and ``passed`` (all)."""

    labels: tuple[str, ...]
    directions: np.ndarray
    force_n: float
    duration_s: float
    translation_m: np.ndarray
    rotation_deg: np.ndarray
    passed_each: np.ndarray
    passed: bool
    max_translation_m: float
    max_rotation_deg: float
    stable: bool
    simulated_s: float = float("nan")  # all six directions (less than 6 × duration_s when one failed fast)

    @classmethod
    def not_run(cls, directions: np.ndarray, force_n: float, cfg: "CheckConfig") -> "DisturbanceResult":
        """The record of a disturbance check that was not simulated: every direction failed, displacement inf."""
        inf = read_only(np.full(6, np.inf))
        return cls(DIRECTION_LABELS, read_only(directions), float(force_n), 0.0, inf, inf,
                   read_only(np.zeros(6, bool), bool), False, cfg.max_motion.translation_m,
                   cfg.max_motion.rotation_deg, True, 0.0)

    @property
    def worst_translation_m(self) -> float:
        return float(self.translation_m.max())

    @property
    def worst_rotation_deg(self) -> float:
        return float(self.rotation_deg.max())

    @property
    def worst_direction(self) -> str:
        score = np.maximum(self.translation_m / self.max_translation_m, self.rotation_deg / self.max_rotation_deg)
        return self.labels[int(np.argmax(score))]


@dataclass(frozen=True)
class LiftResult:
    """Wrist raised ``wrist_lift_m``; the object rose ``object_lift_m`` (centre of mass, along up = −gravity_dir),
    moved ``slip_m`` relative to the wrist, and touches the hand at ``contacts_at_end`` points at the end."""

    wrist_lift_m: float
    object_lift_m: float
    slip_m: float
    contacts_at_end: int
    success_height_m: float
    passed: bool
    stable: bool
    simulated_s: float = float("nan")  # the rise and the hold; 0 when the check was not run

    @classmethod
    def not_run(cls, cfg: CheckConfig) -> "LiftResult":
        """The record of a lift that was not simulated: failed, the object never lifted."""
        return cls(0.0, -np.inf, np.inf, 0, cfg.lift_success_m, False, True, 0.0)


@dataclass(frozen=True)
class GravityResult:
    """Displacement (m) and rotation (deg) of the object's centre of mass after ``duration_s`` under gravity
    with the hand static; ``passed`` when under ``max_translation_m``. ``wrist_deviation_m``: how far the
    welded wrist is from its mocap target at the end (the object's weight must not push the hand)."""

    displacement_m: float
    rotation_deg: float
    duration_s: float
    max_translation_m: float
    passed: bool
    stable: bool
    wrist_deviation_m: float = 0.0
    simulated_s: float = float("nan")  # less than duration_s when the check failed fast


@dataclass(frozen=True)
class MujocoReport:
    """Every number of the MuJoCo checks of one grasp. ``passed`` = disturbance and lift and gravity passed."""

    hand: str
    object_source: str
    object_method: str
    object_mass_kg: float
    friction: float
    timestep_s: float
    kp: float | None
    gravity_dir: tuple[float, float, float]
    execution: ExecutionResult
    disturbance: DisturbanceResult
    lift: LiftResult
    gravity: GravityResult
    passed: bool
    stable: bool
    sim_warnings: dict = field(default_factory=dict)
    renders: tuple[str, ...] = ()
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    check_config: CheckConfig = field(default_factory=CheckConfig)
    object_warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """Plain JSON-ready summary (floats, lists, strings; a number the simulation could not give, after an
        unstable phase, is None)."""
        d, lf, g, ex = self.disturbance, self.lift, self.gravity, self.execution
        return _json_safe({
            "mujoco_passed": bool(self.passed),
            "stable": bool(self.stable),
            "hand": self.hand,
            "object": self.object_source,
            "object_collision": self.object_method,
            "object_mass_kg": self.object_mass_kg,
            "friction": self.friction,
            "timestep_s": self.timestep_s,
            "kp": self.kp,
            "gravity_dir": list(self.gravity_dir),
            "disturbance_passed": bool(d.passed),
            "disturbance_force_n": d.force_n,
            "disturbance_worst_translation_m": d.worst_translation_m,
            "disturbance_worst_rotation_deg": d.worst_rotation_deg,
            "disturbance_worst_direction": d.worst_direction,
            "disturbance_translation_m": dict(zip(d.labels, map(float, d.translation_m))),
            "disturbance_rotation_deg": dict(zip(d.labels, map(float, d.rotation_deg))),
            "disturbance_directions_world": dict(zip(d.labels, d.directions.tolist())),
            "lift_passed": bool(lf.passed),
            "lift_object_m": lf.object_lift_m,
            "lift_slip_m": lf.slip_m,
            "lift_contacts_at_end": lf.contacts_at_end,
            "gravity_displacement_m": g.displacement_m,
            "gravity_rotation_deg": g.rotation_deg,
            "gravity_passed": bool(g.passed),
            "gravity_wrist_deviation_m": g.wrist_deviation_m,
            "execution_object_displacement_m": ex.object_displacement_m,
            "execution_contacts": ex.contacts.count,
            "execution_touching_links": list(ex.contacts.touching_links),
            "execution_tracking_error": ex.tracking_error,
            "pregrasp_penetration_m": ex.pregrasp_penetration_m,
            "pregrasp_backoff_m": ex.backoff_m,
            "pregrasp_open_fraction": ex.open_fraction,
            "pregrasp_mode": ex.pregrasp_mode,
            "grasp_penetration_m": ex.grasp_penetration_m,
            "sim_warnings": dict(self.sim_warnings),
            "renders": list(self.renders),
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "object_warnings": list(self.object_warnings),
        })


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


# ---------------------------------------------------------------------------------------------------- pieces
def open_configuration(scene: GraspScene) -> np.ndarray:
    """The opened hand: every independent joint at 0 clipped into its limits, coupled joints following."""
    if scene.hand is not None:
        h = scene.hand
        q_ind = np.clip(0.0, h.lower_independent, h.upper_independent)
        return np.clip(h.coupling.expand(q_ind), h.lower, h.upper)
    return np.clip(0.0, scene.lower, scene.upper)


def palm_normal_world(scene: GraspScene, T_world_wrist) -> np.ndarray | None:
    """The palmar axis (x of the hands.keypoints wrist frame: out of the palm) in the world, for a Hand with a
    description: x_world = R_world_root R_humanwrist_rootᵀ e_x. None without a description."""
    d = getattr(scene.hand, "description", None) if scene.hand is not None else None
    T_hr = getattr(d, "T_humanwrist_root", None)
    if T_hr is None:
        return None
    T_world_humanwrist = np.asarray(T_world_wrist, float) @ np.linalg.inv(np.asarray(T_hr, float))
    x = T_world_humanwrist[:3, 0]
    return x / np.linalg.norm(x)


def approach_direction(scene: GraspScene, q: np.ndarray, T_world_wrist, T_world_object, radius: float = 0.10) -> np.ndarray:
    """Unit world direction the hand moves in to reach the grasp: the palm normal (:func:`palm_normal_world`)
    for a Hand with a description; otherwise from the mean origin of the hand bodies within ``radius`` of the
    object's centre of mass (all bodies when none is) to that centre."""
    n = palm_normal_world(scene, T_world_wrist)
    if n is not None:
        return n
    scene.reset(q, T_world_wrist, T_world_object)
    c = scene.object_com()
    m, d = scene.model, scene.data
    bids = np.unique(m.geom_bodyid[scene._hand_geom])
    P = d.xpos[bids]
    near = np.linalg.norm(P - c, axis=1) < radius
    p = P[near].mean(0) if near.any() else P.mean(0)
    v = c - p
    n = np.linalg.norm(v)
    if n < 1e-6:
        v = c - np.asarray(T_world_wrist)[:3, 3]
        n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.asarray(scene.config.gravity_dir, float)  # degenerate: approach from above


def _smooth(s: float) -> float:
    return s * s * (3.0 - 2.0 * s)  # zero velocity at both ends: no jerk into contact


def _steps(scene: GraspScene, seconds: float) -> int:
    return max(1, int(round(seconds / scene.model.opt.timestep)))


def _run(scene: GraspScene, seconds: float, ctrl_from=None, ctrl_to=None, pos_from=None, pos_to=None) -> bool:
    """Step ``seconds``, ramping ctrl and/or the mocap position smoothly; False when the state blew up."""
    m, d = scene.model, scene.data
    n = _steps(scene, seconds)
    bad0 = _bad_count(scene)
    ramp = ctrl_from is not None or pos_from is not None
    if not ramp:
        mujoco.mj_step(m, d, nstep=n)
    else:
        mid = scene._mocap
        for i in range(1, n + 1):
            s = _smooth(i / n)
            if ctrl_from is not None:
                d.ctrl[:] = ctrl_from + s * (ctrl_to - ctrl_from)
            if pos_from is not None:
                d.mocap_pos[mid] = pos_from + s * (pos_to - pos_from)
            mujoco.mj_step(m, d)
    # MuJoCo resets a state whose accelerations blow up and counts it: a phase with new counts is unusable.
    return bool(np.all(np.isfinite(d.qpos)) and _bad_count(scene) == bad0)


def _run_watched(scene: GraspScene, seconds: float, cfg: CheckConfig, c0: np.ndarray, R0: np.ndarray
                 ) -> tuple[bool, float]:
    """:func:`_run` without ramps, stopped once the object's centre of mass is ``cfg.fail_fast_factor`` times the
    motion limit from ``c0`` (or it turned that many times the rotation limit from ``R0``); (ok, seconds run)."""
    m, d = scene.model, scene.data
    n = _steps(scene, seconds)
    f = cfg.fail_fast_factor
    if f <= 0:
        return _run(scene, seconds), n * m.opt.timestep
    bad0 = _bad_count(scene)
    chunk = max(1, _steps(scene, 0.02))
    done = 0
    lim = cfg.max_motion
    while done < n:
        k = min(chunk, n - done)
        mujoco.mj_step(m, d, nstep=k)
        done += k
        if not np.all(np.isfinite(d.qpos)):
            return False, done * m.opt.timestep
        c, R = _pose(scene)
        if np.linalg.norm(c - c0) > f * lim.translation_m or rotation_angle_deg(R, R0) > f * lim.rotation_deg:
            break
    return _bad_count(scene) == bad0, done * m.opt.timestep


def _bad_count(scene: GraspScene) -> int:
    w = scene.data.warning
    return int(w[mujoco.mjtWarning.mjWARN_BADQACC].number + w[mujoco.mjtWarning.mjWARN_BADQPOS].number
               + w[mujoco.mjtWarning.mjWARN_BADQVEL].number)


def pregrasp_opening(
    scene: GraspScene, q: np.ndarray, q_open: np.ndarray, T_pre: np.ndarray, T_grasp: np.ndarray,
    T_world_object: np.ndarray, fractions: Sequence[float] = tuple(np.linspace(1.0, 0.0, 11)), samples: int = 5,
    allowed_depth_m: float = 0.0,
) -> tuple[np.ndarray, float]:
    """The most opened pregrasp q_pre = q + α (q_open − q), α from 1 down in steps of 0.1, whose approach from
    T_pre to T_grasp (checked at ``samples`` wrist positions, both ends included) penetrates the object by at
    most ``allowed_depth_m``: straight open fingers would sweep through the object of a wrap grasp on the way
    in. Touching is allowed (a grasp whose palm rests on the object touches it at the end of every approach;
    demanding no contact at all would force α = 0, the hand sliding in already closed). When none is free,
    α = 0; the pregrasp's penetration is reported."""
    for alpha in fractions:
        q_pre = q + alpha * (q_open - q)
        if _path_free(scene, q_pre, T_pre, T_grasp, T_world_object, allowed_depth_m, samples):
            return q_pre, float(alpha)
    return q.copy(), 0.0


def _path_free(scene, q_pre, T_pre, T_grasp, T_world_object, allowed_depth_m, samples: int = 5) -> bool:
    for s in np.linspace(0.0, 1.0, samples):
        T = T_grasp.copy()
        T[:3, 3] = T_pre[:3, 3] + s * (T_grasp[:3, 3] - T_pre[:3, 3])
        if scene.penetration_at(q_pre, T, T_world_object) > allowed_depth_m:
            return False
    return True


def in_place_opening(
    scene: GraspScene, q: np.ndarray, q_open: np.ndarray, T_grasp: np.ndarray, T_world_object: np.ndarray,
    fractions: Sequence[float] = tuple(np.linspace(1.0, 0.0, 11)), allowed_depth_m: float = 0.0,
) -> tuple[np.ndarray, float]:
    """Pregrasp at the grasp's wrist pose: each independent joint k in turn (the others as already chosen) goes
    to q_k + α_k (q_open,k − q_k) with α_k the largest of 1, 0.9, ..., 0 at which the hand penetrates the object
    by at most ``allowed_depth_m``. Returns (q_pre, mean α_k). Independent joints are the Hand's coupling's (a
    URDF hand: mimic joints follow) or the MJCF's joints."""
    h = scene.hand
    if h is not None:
        x_grasp, x_open = h.coupling.reduce(q)[0], h.coupling.reduce(q_open)[0]

        def full(x):
            return np.clip(h.coupling.expand(x), h.lower, h.upper)
    else:
        x_grasp, x_open = np.array(q, float), np.array(q_open, float)

        def full(x):
            return np.clip(x, scene.lower, scene.upper)
    x = x_grasp.copy()
    alphas = np.zeros(len(x))
    for k in range(len(x)):
        if abs(x_open[k] - x_grasp[k]) < 1e-9:
            alphas[k] = 1.0
            continue
        for a in fractions:
            trial = x.copy()
            trial[k] = x_grasp[k] + a * (x_open[k] - x_grasp[k])
            if scene.penetration_at(full(trial), T_grasp, T_world_object) <= allowed_depth_m:
                x, alphas[k] = trial, float(a)
                break
    return full(x), float(alphas.mean())


def slide_actuators(scene: GraspScene) -> np.ndarray:
    """(nu,) bool: the actuators whose transmission is a slide (prismatic) joint."""
    m = scene.model
    return np.array([m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                     and m.jnt_type[m.actuator_trnid[a, 0]] == mujoco.mjtJoint.mjJNT_SLIDE for a in range(m.nu)],
                    dtype=bool)


def squeeze_targets(scene: GraspScene, ctrl_open: np.ndarray, ctrl_grasp: np.ndarray, cfg: CheckConfig) -> np.ndarray:
    """Targets δ beyond the grasp along the closing direction sign(ctrl_grasp − ctrl_open), per actuator
    (δ = ``cfg.squeeze``: rad for hinge/tendon transmissions, m for slide joints); actuators that do not move
    between open and grasp (|Δ| < 1e-3) get no squeeze."""
    delta = cfg.squeeze.per_actuator(slide_actuators(scene))
    diff = ctrl_grasp - ctrl_open
    return ctrl_grasp + delta * np.sign(diff) * (np.abs(diff) > 1e-3)


def plan_pregrasp(scene: GraspScene, q, q_open, T_ww, T_wo, n, cfg: CheckConfig, *, given: bool = False):
    """(q_pre, α, T_pre, mode, grasp penetration) of step 1 of the module doc: the wrist backed off ``backoff_m``
    against the approach direction ``n`` with the most opened free pregrasp, else the in-place opening;
    ``given``: ``q_open`` is the caller's pregrasp, used as it is."""
    scene.reset(q, T_ww, T_wo)
    grasp_pen = scene.penetration_now()
    T_pre = T_ww.copy()
    T_pre[:3, 3] -= cfg.backoff_m * n
    if given:
        return q_open, float("nan"), T_pre, "given", grasp_pen
    allowed = grasp_pen + cfg.pregrasp_depth_m
    q_pre, alpha = pregrasp_opening(scene, q, q_open, T_pre, T_ww, T_wo, allowed_depth_m=allowed)
    mode = "approach"
    if alpha == 0.0 and not _path_free(scene, q, T_pre, T_ww, T_wo, allowed):
        # No straight approach: the opposing thumb of a wrap grasp lies beyond the object along any line the
        # palm comes in on. The hand then starts at the grasp's wrist pose with each joint opened as far as
        # it can be without entering the object, and only the fingers move (the wrist does not push).
        T_pre = T_ww.copy()
        q_pre, alpha = in_place_opening(scene, q, q_open, T_ww, T_wo, allowed_depth_m=allowed)
        mode = "in-place"
    return q_pre, alpha, T_pre, mode, grasp_pen


def execute_grasp(
    scene: GraspScene,
    q: np.ndarray,
    T_world_wrist: np.ndarray,
    T_world_object: np.ndarray,
    cfg: CheckConfig | None = None,
    *,
    q_pregrasp: np.ndarray | None = None,
    approach_dir_world: np.ndarray | None = None,
    on_pregrasp=None,
) -> ExecutionResult:
    """Run the pregrasp → approach → close → squeeze → hold sequence; leaves ``scene.data`` in the grasped
    state. ``on_pregrasp(scene)`` is called at the pregrasp (used for the "before" render)."""
    cfg = cfg or CheckConfig()
    q = scene.check_q(q, "q")
    pose = {"error": SceneInputError, "max_translation_m": MAX_TRANSLATION_M}
    T_ww = check_transform(T_world_wrist, "T_world_wrist", **pose)
    T_wo = check_transform(T_world_object, "T_world_object", **pose)
    q_open = open_configuration(scene) if q_pregrasp is None else scene.check_q(q_pregrasp, "q_pregrasp")
    if approach_dir_world is None:
        n = approach_direction(scene, q, T_ww, T_wo)
    else:
        n = np.asarray(approach_dir_world, float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
            raise SceneInputError(f"approach_dir_world must be a finite non-zero (3,) vector, got {n!r}")
        n = n / np.linalg.norm(n)
    ctrl_grasp = scene.actuator_targets(q)
    q_pre, alpha, T_pre, mode, grasp_pen = plan_pregrasp(scene, q, q_open, T_ww, T_wo, n, cfg,
                                                         given=q_pregrasp is not None)
    ctrl_open = scene.actuator_targets(q_pre)
    ctrl_squeeze = squeeze_targets(scene, scene.actuator_targets(q_open), ctrl_grasp, cfg)
    scene.reset(q_pre, T_pre, T_wo)
    pre_pen = scene.penetration_now()
    com0, R0 = scene.object_com(), scene.T_world_object()[:3, :3]
    if on_pregrasp is not None:
        on_pregrasp(scene)
    scene.hold_object(True)
    ok = _run(scene, cfg.approach_s, pos_from=T_pre[:3, 3], pos_to=T_ww[:3, 3])
    ok &= _run(scene, cfg.close_s, ctrl_from=ctrl_open, ctrl_to=ctrl_grasp)
    ok &= _run(scene, cfg.squeeze_s, ctrl_from=ctrl_grasp, ctrl_to=ctrl_squeeze)
    scene.hold_object(False)
    ok &= _run(scene, cfg.hold_s)
    mujoco.mj_forward(scene.model, scene.data)
    com1, R1 = scene.object_com(), scene.T_world_object()[:3, :3]
    tracking = float(np.abs(scene.data.actuator_length - ctrl_grasp).max(initial=0.0))
    return ExecutionResult(
        q_grasp=read_only(q), q_open=read_only(q_open), T_world_pregrasp=read_only(T_pre),
        approach_dir_world=read_only(n),
        backoff_m=float(np.linalg.norm(T_ww[:3, 3] - T_pre[:3, 3])), q_pregrasp=read_only(q_pre),
        open_fraction=float(alpha), pregrasp_mode=mode,
        object_displacement_m=float(np.linalg.norm(com1 - com0)), object_rotation_deg=rotation_angle_deg(R1, R0),
        contacts=scene.contacts(), tracking_error=tracking, pregrasp_penetration_m=pre_pen,
        grasp_penetration_m=grasp_pen, sim_time_s=float(scene.data.time), stable=bool(ok),
    )


def _pose(scene: GraspScene) -> tuple[np.ndarray, np.ndarray]:
    return scene.object_com(), scene.T_world_object()[:3, :3]


def _disturbance_force(scene: GraspScene, cfg: CheckConfig) -> float:
    """F (N): the configured disturbance force, else the object's weight."""
    return float(cfg.disturbance_force_n if cfg.disturbance_force_n is not None
                 else scene.object_mass * scene.config.gravity)


def disturbance_test(scene: GraspScene, grasped_state: np.ndarray, cfg: CheckConfig | None = None, *,
                     stop_at_failure: bool = False) -> DisturbanceResult:
    """(a) From the grasped state, gravity off, force F along ±x, ±y, ±z of the gravity-aligned frame
    (:func:`disturbance_directions`) in turn at the object's centre of mass; per direction the displacement
    |c_T − c_0| and rotation angle of R_T R_0ᵀ. ``stop_at_failure``: the directions after the first that fails are
    not simulated (recorded as failed, displacement inf, rotation 180°)."""
    cfg = cfg or CheckConfig()
    F = _disturbance_force(scene, cfg)
    directions = disturbance_directions(scene.config.gravity_dir)
    lim = cfg.max_motion
    trans, rot, ok_all, simulated = np.full(6, np.inf), np.full(6, 180.0), True, 0.0
    for k, dvec in enumerate(directions):
        if stop_at_failure and k and not (trans[k - 1] <= lim.translation_m and rot[k - 1] <= lim.rotation_deg):
            break
        scene.restore_state(grasped_state)
        scene.set_gravity(False)
        c0, R0 = _pose(scene)
        scene.apply_object_force(F * dvec)
        ok, ran = _run_watched(scene, cfg.disturbance_s, cfg, c0, R0)
        simulated += ran
        scene.apply_object_force(None)
        mujoco.mj_forward(scene.model, scene.data)
        c1, R1 = _pose(scene)
        trans[k] = np.linalg.norm(c1 - c0) if ok else np.inf
        rot[k] = rotation_angle_deg(R1, R0) if ok else 180.0
        ok_all &= ok
    passed_each = (trans <= lim.translation_m) & (rot <= lim.rotation_deg)
    return DisturbanceResult(
        DIRECTION_LABELS, directions, float(F), cfg.disturbance_s, read_only(trans), read_only(rot),
        read_only(passed_each, bool), bool(passed_each.all()), lim.translation_m, lim.rotation_deg,
        bool(ok_all), simulated,
    )


def lift_test(scene: GraspScene, grasped_state: np.ndarray, cfg: CheckConfig | None = None) -> LiftResult:
    """(b) From the grasped state, gravity on, raise the wrist ``lift_height_m`` against gravity and hold."""
    cfg = cfg or CheckConfig()
    up = scene.up
    scene.restore_state(grasped_state)
    scene.set_gravity(True)
    c0, _ = _pose(scene)
    T0 = scene.T_world_wrist()
    p0 = scene.T_world_wrist_target()[:3, 3].copy()
    p1 = p0 + cfg.lift_height_m * up
    ok = _run(scene, cfg.lift_s, pos_from=p0, pos_to=p1)
    ok &= _run(scene, cfg.lift_hold_s)
    mujoco.mj_forward(scene.model, scene.data)
    c1, _ = _pose(scene)
    T1 = scene.T_world_wrist()
    # Slip: the object's centre in the wrist frame before and after (the wrist only translates here).
    slip = float(np.linalg.norm(T1[:3, :3].T @ (c1 - T1[:3, 3]) - T0[:3, :3].T @ (c0 - T0[:3, 3])))
    n_contacts = scene.contacts().count
    lift = float((c1 - c0) @ up) if ok else -np.inf
    scene.set_gravity(False)
    return LiftResult(
        float((T1[:3, 3] - T0[:3, 3]) @ up), lift, slip if ok else np.inf, n_contacts, cfg.lift_success_m,
        bool(ok and lift >= cfg.lift_success_m and n_contacts > 0), bool(ok), cfg.lift_s + cfg.lift_hold_s,
    )


def gravity_test(scene: GraspScene, grasped_state: np.ndarray, cfg: CheckConfig | None = None) -> GravityResult:
    """(c) From the grasped state, gravity on with the hand static: the object's displacement after
    ``gravity_s`` (the "simulation displacement", m)."""
    cfg = cfg or CheckConfig()
    scene.restore_state(grasped_state)
    scene.set_gravity(True)
    c0, R0 = _pose(scene)
    ok, ran = _run_watched(scene, cfg.gravity_s, cfg, c0, R0)
    mujoco.mj_forward(scene.model, scene.data)
    c1, R1 = _pose(scene)
    wrist_dev = float(np.linalg.norm(scene.T_world_wrist()[:3, 3] - scene.T_world_wrist_target()[:3, 3]))
    scene.set_gravity(False)
    disp = float(np.linalg.norm(c1 - c0)) if ok else np.inf
    return GravityResult(
        disp, rotation_angle_deg(R1, R0) if ok else 180.0, cfg.gravity_s, cfg.max_motion.translation_m,
        bool(ok and disp <= cfg.max_motion.translation_m), bool(ok), wrist_dev, ran,
    )


# ---------------------------------------------------------------------------------------------------- all
def run_mujoco_checks(
    hand: Hand | str | Path | None,
    q: np.ndarray,
    T_world_wrist: np.ndarray,
    obj_mesh_path_or_parts: ConvexDecomposition | str | Path | Sequence | None,
    T_world_object: np.ndarray,
    *,
    config: CheckConfig | None = None,
    scene_config: SceneConfig | None = None,
    scene: GraspScene | None = None,
    render_dir: str | Path | None = None,
    render_prefix: str = "grasp",
    q_pregrasp: np.ndarray | None = None,
    approach_dir_world: np.ndarray | None = None,
) -> MujocoReport:
    """Execute one grasp in MuJoCo and run the disturbance, lift and gravity checks.

    ``hand``: a Hand loaded from a URDF, a .urdf path or an MJCF path; ``q`` (n,) its full joint vector
    (``scene.joint_names`` order: the Hand's for URDF hands); ``T_world_wrist`` (4,4) the pose of its root link;
    ``obj_mesh_path_or_parts`` a mesh path, a decomposition, (vertices, faces) parts or a ConvexDecomposition;
    ``T_world_object`` (4,4) the mesh frame's pose. Pass ``scene`` (from :func:`build_scene`) to reuse a
    compiled scene across grasps (hand and object may then be None). ``render_dir`` writes
    ``<prefix>_before.png`` (pregrasp), ``<prefix>_grasped.png`` and ``<prefix>_after.png`` (after the lift).
    Gravity: ``scene_config.gravity_dir`` (world frame; default (0, 0, −1), world z up).
    """
    t0 = time.perf_counter()
    cfg = config or CheckConfig()
    if scene is None:
        if hand is None or obj_mesh_path_or_parts is None:
            raise SceneInputError("give hand and obj_mesh_path_or_parts, or a compiled scene=")
        scene = build_scene(hand, obj_mesh_path_or_parts, scene_config)
    elif scene_config is not None and scene_config != scene.config:
        raise SceneInputError("scene_config differs from the given scene's config: rebuild the scene with it")
    renders: list[str] = []
    render_dir = Path(render_dir) if render_dir is not None else None

    def shot(name: str):
        if render_dir is not None:
            from .render import render_png  # deferred: mujoco

            renders.append(str(render_png(scene, render_dir / f"{render_prefix}_{name}.png")))

    ex = execute_grasp(
        scene, q, T_world_wrist, T_world_object, cfg, q_pregrasp=q_pregrasp, approach_dir_world=approach_dir_world,
        on_pregrasp=(lambda s: shot("before")) if render_dir is not None else None,
    )
    shot("grasped")
    grav, dist, lift, _ = hold_checks(scene, scene.save_state(), cfg)
    shot("after")
    return mujoco_report(scene, ex, grav, dist, lift, cfg, time.perf_counter() - t0, renders)


def hold_checks(scene: GraspScene, grasped_state: np.ndarray, cfg: CheckConfig, *,
                stop_at_first_failure: bool = False) -> tuple[GravityResult, DisturbanceResult, LiftResult, tuple[str, ...]]:
    """The gravity, disturbance and lift checks from the grasped state, in that order, and the names of those not
    run. ``stop_at_first_failure``: what follows a failed check is recorded failed, not simulated (after a failed
    disturbance direction its other directions and the lift: a failing grasp's last 1–4 simulated seconds)."""
    grav = gravity_test(scene, grasped_state, cfg)
    not_run: tuple[str, ...] = ()
    if stop_at_first_failure and not grav.passed:
        dist = DisturbanceResult.not_run(disturbance_directions(scene.config.gravity_dir),
                                         _disturbance_force(scene, cfg), cfg)
        not_run = ("disturbance",)
    else:
        dist = disturbance_test(scene, grasped_state, cfg, stop_at_failure=stop_at_first_failure)
    if stop_at_first_failure and not dist.passed:
        lift, not_run = LiftResult.not_run(cfg), not_run + ("lift",)
    else:
        lift = lift_test(scene, grasped_state, cfg)
    return grav, dist, lift, not_run


def mujoco_report(scene: GraspScene, ex: ExecutionResult, grav: GravityResult, dist: DisturbanceResult,
                  lift: LiftResult, cfg: CheckConfig, wall_time_s: float, renders=()) -> MujocoReport:
    """The report of an execution and its checks; the simulator's warnings are counted since the execution's
    reset (every phase of this grasp)."""
    stable = ex.stable and grav.stable and dist.stable and lift.stable
    return MujocoReport(
        hand=scene.hand_name, object_source=scene.object.source, object_method=scene.object.method,
        object_mass_kg=scene.object_mass, friction=scene.config.friction, timestep_s=scene.config.timestep,
        kp=scene.kp, gravity_dir=tuple(scene.config.gravity_dir), execution=ex, disturbance=dist, lift=lift,
        gravity=grav, passed=bool(stable and dist.passed and lift.passed and grav.passed), stable=stable,
        sim_warnings=scene.warning_counts(), renders=tuple(renders),
        sim_time_s=float(ex.sim_time_s + grav.simulated_s + dist.simulated_s + lift.simulated_s),
        wall_time_s=float(wall_time_s), check_config=cfg, object_warnings=scene.object.warnings,
    )
