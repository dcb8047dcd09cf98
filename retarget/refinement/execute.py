"""Closed-loop execution of a refined grasp in MuJoCo, then the existing checks.

Protocol (times simulated; :class:`ExecuteOptions`, the checks' :class:`~retarget.validation.mujoco_checks.CheckConfig`):

1. Pregrasp and approach as :func:`~retarget.validation.mujoco_checks.execute_grasp` does (wrist backed off along
   the palm normal, joints opened as far as a free straight approach allows, else in place), the object held as
   a table would hold it; the wrist moves in along a smooth ramp.
2. Close under position control, with force feedback: every actuator's target moves from the pregrasp towards the
   refined q and on beyond it along its closing direction (sign of refined − open target) by up to
   ``overshoot`` (rad or m); each actuator's target freezes once the hand links it moves press on the object with a
   summed normal force ≥ ``contact_force_n`` (an actuator moving no intended link only goes to the refined q).
3. Squeeze: the frozen targets move ``squeeze`` further along their closing direction.
4. Release the object; the hand alone holds it for ``hold_s``. The settled joint configuration and wrist pose
   here are the annotation (``settled_q``); the gravity, ±xyz disturbance (2 cm / 15°) and 10 cm lift checks of
   :mod:`retarget.validation.mujoco_checks` start from this state.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from hands.arrays import read_only
from hands.robot.hand import closing_directions
from retarget.validation.mujoco_checks import (
    CheckConfig,
    ExecutionResult,
    JointStep,
    MujocoReport,
    _run,
    approach_direction,
    check_non_negative,
    hold_checks,
    mujoco_report,
    open_configuration,
    plan_pregrasp,
    slide_actuators,
)
from retarget.validation.mujoco_scene import GraspScene, rotation_angle_deg

from .errors import RefinementInputError


@dataclass(frozen=True)
class ExecuteOptions:
    """Closing under force feedback (step 2/3 of the module doc); the checks' own settings in ``checks``."""

    contact_force_n: float = 1.0
    overshoot: JointStep = JointStep(rad=0.5, m=0.01)
    close_s: float = 0.5
    control_period_s: float = 0.01
    # rad: kp·δ = 0.15–0.25 N·m per joint at the built-in hands' kp (3–5 N·m/rad, mujoco_scene.KP_PER_HAND);
    # 0.3 rad held as many grasps and pressed the fingers 3–7 mm into the object, 0.1 rad up to 2.3 mm
    # (bench/RESULTS.md, "Refinement")
    squeeze: JointStep = JointStep(rad=0.05, m=0.005)
    # Close every finger (not only the intended links') on to its joint limit unless it presses first: a finger
    # the refinement left short of the surface closes until it touches, as a real hand's grasp controller does.
    close_to_limit: bool = True
    close_all_fingers: bool = True
    # A grasp that drops the object under gravity fails the disturbance and lift checks too: they are then not
    # simulated (reported not run, failed), two thirds of a failing attempt's simulated time; one that fails a
    # disturbance direction is not pushed along the others or lifted.
    stop_at_first_failure: bool = True
    checks: CheckConfig = field(default_factory=CheckConfig)

    def __post_init__(self) -> None:
        check_non_negative(self, RefinementInputError)
        if self.control_period_s <= 0:
            raise RefinementInputError("ExecuteOptions.control_period_s must be positive")


@dataclass(frozen=True)
class ExecutionOutcome:
    """What the closed-loop execution did and what the checks said. ``settled_q`` (n,) and
    ``T_world_wrist_settled`` (4,4): the hand after release and hold (the annotation); ``link_forces_n`` summed
    normal contact force per touching link at that state; ``frozen`` per actuator whether force feedback stopped
    it; ``phase_contacts`` hand-object contact count at the end of each phase; ``report`` the checks (``report.passed``: gravity, disturbance and lift all passed)."""

    settled_q: np.ndarray
    T_world_wrist_settled: np.ndarray
    link_forces_n: dict
    frozen: np.ndarray
    report: MujocoReport
    phase_contacts: dict = field(default_factory=dict)
    T_world_object_settled: np.ndarray | None = None  # T_world_object (4,4) at the settled state
    not_run: tuple[str, ...] = ()  # checks skipped after one failed (``stop_at_first_failure``)

    @property
    def passed(self) -> bool:
        return bool(self.report.passed)

    @property
    def hold_margin(self) -> float:
        """1 − the largest fraction of its limit the object used in any check (gravity displacement, each
        disturbance's translation and rotation, the height the lift may lose): 1 when it did not move, ≤ 0 when a
        check failed, NaN when a check was not run. A grasp that passes at 0.1 slid to within a tenth of failing."""
        r = self.report
        if self.not_run:
            return float("nan")
        cfg = r.check_config
        lim = cfg.max_motion
        used = max(r.gravity.displacement_m / lim.translation_m, r.disturbance.worst_translation_m / lim.translation_m,
                   r.disturbance.worst_rotation_deg / lim.rotation_deg,
                   (cfg.lift_height_m - r.lift.object_lift_m) / (cfg.lift_height_m - cfg.lift_success_m))
        return float(1.0 - used)

    def checks_dict(self) -> dict:
        r = self.report
        return {"gravity": bool(r.gravity.passed), "disturbance": bool(r.disturbance.passed),
                "lift": bool(r.lift.passed), "stable": bool(r.stable)}


def actuated_geoms(scene: GraspScene) -> np.ndarray:
    """(nu, ngeom) bool: the hand geoms each actuator moves (its joint's body and everything below it; for a URDF
    hand also the bodies of the joints coupled to it)."""
    m = scene.model
    out = np.zeros((m.nu, m.ngeom), bool)
    hand = scene.hand
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            out[a] = scene._hand_geom  # a tendon: any hand geom (no per-link feedback)
            continue
        j = int(m.actuator_trnid[a, 0])
        joints = {j}
        if hand is not None:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            if name in hand.independent_names:
                k = hand.independent_names.index(name)
                for i in np.flatnonzero(np.abs(hand.coupling.A[:, k]) > 1e-12):
                    joints.add(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, hand.joint_names[i]))
        bodies = {int(m.jnt_bodyid[jj]) for jj in joints if jj >= 0}
        for g in np.flatnonzero(scene._hand_geom):
            b = int(m.geom_bodyid[g])
            while b > 0:
                if b in bodies:
                    out[a, g] = True
                    break
                b = int(m.body_parentid[b])
    return out


def _closing(scene: GraspScene) -> np.ndarray:
    """(nu,) +1 / −1 for actuators of flexion joints (the sign that closes them, as
    :func:`hands.robot.hand.closing_directions`), 0 otherwise; NaN for every actuator without a Hand (the sign of the
    refined target against the open one decides there)."""
    m = scene.model
    out = np.full(m.nu, np.nan)
    if scene.hand is None:
        return out
    flex = dict(zip(scene.hand.independent_names, closing_directions(scene.hand)))
    for a in range(m.nu):
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            out[a] = float(flex.get(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.actuator_trnid[a, 0])), np.nan))
    return out


def _geom_forces(scene: GraspScene) -> np.ndarray:
    """(ngeom,) summed normal force of the hand-object contacts on each hand geom, now."""
    m, d = scene.model, scene.data
    f = np.zeros(m.ngeom)
    f6 = np.zeros(6)
    for i, _, _, hg in scene.hand_object_contacts():
        mujoco.mj_contactForce(m, d, i, f6)
        f[hg] += abs(f6[0])
    return f


def _limit_in_direction(scene: GraspScene, direction: np.ndarray) -> np.ndarray:
    """(nu,) the joint limit each joint actuator closes towards (``direction`` its sign; NaN: no joint limit)."""
    m = scene.model
    out = np.full(m.nu, np.nan)
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or direction[a] == 0:
            continue
        j = int(m.actuator_trnid[a, 0])
        if m.jnt_limited[j]:
            out[a] = m.jnt_range[j, 1] if direction[a] > 0 else m.jnt_range[j, 0]
    return out


def execute_refined(
    scene: GraspScene, q: np.ndarray, T_world_wrist: np.ndarray, T_world_object: np.ndarray,
    links: tuple[str, ...] = (), options: ExecuteOptions | None = None, approach_dir_world=None,
) -> ExecutionOutcome:
    """Run the module doc's protocol on one refined grasp (``links``: the intended contact links, whose actuators
    close on beyond the refined q until they press) and the MuJoCo checks; returns an :class:`ExecutionOutcome`."""
    t_wall = time.perf_counter()
    o = options or ExecuteOptions()
    cfg = o.checks
    m, d = scene.model, scene.data
    q = scene.check_q(q, "q")
    T_ww, T_wo = np.asarray(T_world_wrist, float), np.asarray(T_world_object, float)
    n = approach_direction(scene, q, T_ww, T_wo) if approach_dir_world is None else np.asarray(approach_dir_world, float)
    q_open = open_configuration(scene)
    q_pre, alpha, T_pre, mode, grasp_pen = plan_pregrasp(scene, q, q_open, T_ww, T_wo, n, cfg)
    ctrl_pre, ctrl_ref = scene.actuator_targets(q_pre), scene.actuator_targets(q)
    closes = _closing(scene)
    direction = np.where(np.isnan(closes), np.sign(ctrl_ref - scene.actuator_targets(q_open)), closes)
    aff = actuated_geoms(scene)
    body_link = {}
    for g in np.flatnonzero(scene._hand_geom):
        name = m.body(int(m.geom_bodyid[g])).name
        body_link[g] = scene._link_of_body.get(name, name)
    intended = np.array([any(body_link.get(g) in links for g in np.flatnonzero(aff[a])) for a in range(m.nu)])
    slide = slide_actuators(scene)
    # Only flexion closes on beyond the refined q: abduction and thumb rotation (range around 0) stay where the
    # refinement put them, or they would swing the fingers sideways into the object.
    flex = (direction != 0).astype(float)
    closing = (intended | o.close_all_fingers) * flex
    over = o.overshoot.per_actuator(slide) * direction * closing
    if o.close_to_limit:
        to_limit = _limit_in_direction(scene, direction) - ctrl_ref
        over = np.where(np.isfinite(to_limit) & (to_limit * direction > np.abs(over)), to_limit, over) * closing
    squeeze = o.squeeze.per_actuator(slide) * direction * flex

    scene.reset(q_pre, T_pre, T_wo)
    pre_pen = scene.penetration_now()
    com0, R0 = scene.object_com(), scene.T_world_object()[:3, :3]
    scene.hold_object(True)
    ok = _run(scene, cfg.approach_s, pos_from=T_pre[:3, 3], pos_to=T_ww[:3, 3])
    phases = {"approach": scene.contacts().count}
    # closing: a ramp from the pregrasp to the refined q, then on along the closing direction; per actuator the
    # target freezes when its links press with contact_force_n
    steps = max(1, int(round(o.control_period_s / m.opt.timestep)))
    n_ctrl = max(2, int(round(o.close_s / o.control_period_s)))
    frozen = np.zeros(m.nu, bool)
    target = ctrl_pre.copy()
    for i in range(1, 2 * n_ctrl + 1):
        s = min(i / n_ctrl, 1.0)
        s2 = max(i / n_ctrl - 1.0, 0.0)
        want = ctrl_pre + (3 * s * s - 2 * s ** 3) * (ctrl_ref - ctrl_pre) + s2 * over
        target = np.where(frozen, target, want)
        d.ctrl[:] = target
        mujoco.mj_step(m, d, nstep=steps)
        if not np.all(np.isfinite(d.qpos)):
            ok = False
            break
        pressing = aff @ _geom_forces(scene) >= o.contact_force_n
        frozen |= pressing & (direction != 0)
        if i >= n_ctrl and (frozen | (closing == 0) | (direction == 0)).all():
            break
    ctrl_close = target.copy()
    phases["close"] = scene.contacts().count
    ok &= _run(scene, cfg.squeeze_s, ctrl_from=ctrl_close, ctrl_to=ctrl_close + squeeze * (frozen | intended))
    phases["squeeze"] = scene.contacts().count
    scene.hold_object(False)
    ok &= _run(scene, cfg.hold_s)
    phases["hold"] = scene.contacts().count
    mujoco.mj_forward(m, d)
    com1, R1 = scene.object_com(), scene.T_world_object()[:3, :3]
    settled_q, settled_T, settled_obj = scene.hand_q(), scene.T_world_wrist(), scene.T_world_object()
    contacts = scene.contacts()
    forces: dict[str, float] = {}
    for link, f in zip(contacts.links, contacts.normal_forces):
        forces[link] = forces.get(link, 0.0) + float(abs(f))
    ex = ExecutionResult(
        q_grasp=read_only(q), q_open=read_only(q_open), q_pregrasp=read_only(q_pre), open_fraction=float(alpha),
        T_world_pregrasp=read_only(T_pre), approach_dir_world=read_only(n),
        backoff_m=float(np.linalg.norm(T_ww[:3, 3] - T_pre[:3, 3])),
        object_displacement_m=float(np.linalg.norm(com1 - com0)), object_rotation_deg=rotation_angle_deg(R1, R0),
        contacts=contacts, tracking_error=float(np.abs(d.actuator_length - ctrl_ref).max(initial=0.0)),
        pregrasp_penetration_m=pre_pen, grasp_penetration_m=grasp_pen, sim_time_s=float(d.time), stable=bool(ok),
        pregrasp_mode=mode,
    )
    grav, dist, lift, not_run = hold_checks(scene, scene.save_state(), cfg, stop_at_first_failure=o.stop_at_first_failure)
    report = mujoco_report(scene, ex, grav, dist, lift, cfg, time.perf_counter() - t_wall)
    return ExecutionOutcome(read_only(settled_q), read_only(settled_T), forces, read_only(frozen, bool), report,
                            phases, read_only(settled_obj), not_run)

