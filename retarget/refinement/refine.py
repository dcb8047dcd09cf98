"""One call from mapped poses to validated grasps: :func:`refine_grasps`.

Per grasp: contact intent (:mod:`.intent`) → contact refinement (:mod:`.optimise`) → geometric checks of the refined
q (:func:`retarget.validation.report.validate_grasp`: contacts, QP force-closure margin, penetration, self-collision)
→ closed-loop execution and the MuJoCo checks (:mod:`.execute`). When that pose does not hold (or breaks the
penetration / self-collision limit), up to ``max_reseats`` re-seats (:mod:`.reseat`: the palm placed on the
object; then, while none holds, again with the thumb opposed and with the hand rolled) are refined and executed the
same way; the first that holds is kept, with its ``strategy`` named. A held grasp's settled state (the
annotation) is checked geometrically again (``settled_fc_margin``, ``settled_max_penetration_m``). Every grasp
gets a :class:`RefinedGrasp` with a ``status`` and a ``reason``; none is dropped:

* ``held``: every MuJoCo check passed, penetration ≤ ``max_penetration_m``, no self-collision;
* ``refined``: the refinement made the intended contacts (MuJoCo not run: ``mujoco=False``);
* ``not_held``: refined, but a MuJoCo check (named in the reason) or the penetration / self-collision limit failed;
* ``no_contact``: fewer than two intended links come within ``reach_tolerance_m`` of the object (out of reach);
* ``mapping_not_converged``: the mapping flagged the frame and ``refine_unconverged`` is off (by default such a
  frame is refined, ``mapping_converged`` False and its reason starting "mapping did not converge");
* ``invalid_object``: the object cannot be grasped (no volume, unreadable): every grasp says why;
* ``invalid_input``: non-finite pose or keypoints of that frame.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hands.arrays import read_only
from hands.fileio import save_npz
from retarget.mapping.problem import ConvexParts
from retarget.mapping.result import STATUS_NAMES, resolve_npz_aliases, with_npz_aliases
from retarget.validation.mujoco_scene import SceneConfig, build_scene, rotation_angle_deg
from retarget.validation.report import ValidationOptions, validate_grasp
from transfer.errors import TransferError
from transfer.objects import ToolObject, load_object, object_from_mesh

from .errors import RefinementInputError
from .execute import ExecuteOptions, ExecutionOutcome, execute_refined
from .intent import (
    DEFAULT_CAPTURE_TOLERANCE,
    TIPS,
    ContactIntent,
    intent_for_grasp_type,
    intent_from_capture,
)
from .optimise import OptimiseOptions, OptimiseResult, refine_contacts
from .reseat import PALM_KEYPOINTS, RESEAT_ROUNDS, reseat_candidates

STATUSES = ("held", "refined", "not_held", "no_contact", "mapping_not_converged", "invalid_object", "invalid_input")
# Planes of the object's convex hull kept for the refinement: the mapping's 32 enlarge the DexMV bottle's hull by
# up to ~10 mm at its rounded edges (a plane dropped enlarges the polytope), enough to stop fingers short of the
# surface; 400 keep it within ~1 mm (sphere gaps against real link gaps, tests/retarget/refinement/test_refinement.py).
OBJECT_PLANES = 400
RESEAT_STARTS = ("mapped", "preshape", "both")
DEFAULT_MU = 1.0  # the MuJoCo scene's friction (SceneConfig.friction): the geometric verdict matches the simulation


@dataclass(frozen=True)
class RefineOptions:
    """Everything that shapes the refinement; the default needs no choices (a planner's call)."""

    grasp_type: str = "power"  # intent when no capture is given (and the opposition set's fallback)
    capture_tolerance_m: float = DEFAULT_CAPTURE_TOLERANCE
    optimise: OptimiseOptions = field(default_factory=OptimiseOptions)
    execute: ExecuteOptions = field(default_factory=ExecuteOptions)
    mujoco: bool = True
    # A frame the mapping flagged (keypoint error above its tolerance) is still a pose near the human's: refined,
    # with the mapping's verdict in its reason and ``mapping_converged``; False gives it the status
    # ``mapping_not_converged`` instead.
    refine_unconverged: bool = True
    # Re-seats (:mod:`.reseat`) tried, in order, when the refined pose does not hold, per round (reseat.RESEAT_ROUNDS:
    # thumb open, thumb opposed, hand rolled); 0: none.
    max_reseats: int = 6
    # the q a re-seat's refinement starts from: "mapped", "preshape" (flexion open: no finger starts on another),
    # or "both" (each seat refined from each; the mapped start first among equals)
    reseat_start: str = "both"
    reseat_optimise: OptimiseOptions = field(default_factory=lambda: OptimiseOptions(max_wrist_shift_m=0.03,
                                                                                     max_wrist_turn_rad=0.3))
    reach_tolerance_m: float = 0.015
    max_penetration_m: float = 0.001
    mu: float = DEFAULT_MU
    progress: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.max_reseats, (int, np.integer)) and self.max_reseats >= 0):
            raise RefinementInputError(f"RefineOptions.max_reseats must be an integer ≥ 0, got {self.max_reseats!r}")
        if self.reseat_start not in RESEAT_STARTS:
            raise RefinementInputError(f"RefineOptions.reseat_start {self.reseat_start!r} unknown; valid: "
                                       f"{', '.join(RESEAT_STARTS)}")


@dataclass(frozen=True)
class RefinedGrasp:
    """One refined grasp and every number about it (distances m, times s; arrays read-only)."""

    frame: int | None
    status: str
    reason: str
    intent: ContactIntent | None
    q_mapped: np.ndarray
    T_world_wrist_mapped: np.ndarray
    q: np.ndarray
    T_world_wrist: np.ndarray
    settled_q: np.ndarray | None = None
    T_world_wrist_settled: np.ndarray | None = None
    contact_gaps_m: np.ndarray | None = None
    contact_links: tuple[str, ...] = ()
    touching_links: tuple[str, ...] = ()
    fc_margin: float = float("nan")
    force_closure: bool = False
    max_penetration_m: float = float("nan")
    self_collision: bool = False
    tip_displacement_m: float = float("nan")
    iterations: int = 0
    optimise_seconds: float = 0.0
    mujoco_seconds: float = 0.0
    seconds: float = 0.0
    # the process's CPU time over the grasp (wall ``seconds`` grows with other work on a shared machine; the
    # refinement runs on one thread, so this is its own time)
    cpu_seconds: float = float("nan")
    checks: dict = field(default_factory=dict)
    hold_margin: float = float("nan")  # ExecutionOutcome.hold_margin of the MuJoCo execution (NaN: not executed)
    optimisation: OptimiseResult | None = None
    execution: ExecutionOutcome | None = None
    strategy: str = ""  # "refined" (the mapped pose refined) or the re-seat that held (:mod:`.reseat`)
    attempt_log: tuple[tuple[str, str, str], ...] = ()  # (strategy, status, reason) of every attempt, in order
    mapping_converged: bool = True
    wrist_turn_deg: float = float("nan")  # the final wrist rotation from the mapped pose
    wrist_shift_m: float = float("nan")  # the palm centre's move from the mapped pose
    # the settled state (the annotation: MuJoCo's hand after release and hold, object where it settled) checked
    # geometrically as the refined q is: its QP force-closure margin, deepest penetration, touching links
    T_world_object_settled: np.ndarray | None = None
    settled_fc_margin: float = float("nan")
    settled_max_penetration_m: float = float("nan")
    settled_touching_links: tuple[str, ...] = ()
    settled_self_collision: bool | None = None  # the geometric self-collision check of the settled state (held only)

    @property
    def attempts(self) -> int:
        """Poses refined (each executed in MuJoCo unless over a geometric limit): the attempt log's length."""
        return len(self.attempt_log)

    @property
    def refined(self) -> bool:
        return self.status in ("held", "refined", "not_held")

    @property
    def held(self) -> bool:
        return self.status == "held"

    def to_dict(self) -> dict:
        def num(v, k=1.0, nd=3):
            return None if v is None or not np.isfinite(v) else round(float(v) * k, nd)

        return {
            "frame": self.frame, "status": self.status, "reason": self.reason,
            "intent": None if self.intent is None else self.intent.to_dict(),
            "contact_links": list(self.contact_links), "touching_links": list(self.touching_links),
            "contact_gaps_mm": None if self.contact_gaps_m is None else [num(g, 1000) for g in self.contact_gaps_m],
            "fc_margin": num(self.fc_margin, 1, 5), "force_closure": bool(self.force_closure),
            "max_penetration_mm": num(self.max_penetration_m, 1000), "self_collision": bool(self.self_collision),
            "tip_displacement_mm": num(self.tip_displacement_m, 1000), "iterations": self.iterations,
            "optimise_ms": round(1000 * self.optimise_seconds, 1), "mujoco_ms": round(1000 * self.mujoco_seconds, 1),
            "ms": round(1000 * self.seconds, 1), "cpu_ms": num(self.cpu_seconds, 1000, 1),
            "checks": dict(self.checks), "hold_margin": num(self.hold_margin, 1, 3),
            "strategy": self.strategy, "attempts": self.attempts,
            "attempt_log": [{"strategy": a, "status": b, "reason": c} for a, b, c in self.attempt_log], "mapping_converged": bool(self.mapping_converged),
            "wrist_turn_deg": num(self.wrist_turn_deg, 1, 1), "wrist_shift_mm": num(self.wrist_shift_m, 1000, 1),
            "settled_fc_margin": num(self.settled_fc_margin, 1, 5),
            "settled_max_penetration_mm": num(self.settled_max_penetration_m, 1000),
            "settled_touching_links": list(self.settled_touching_links),
            "settled_self_collision": self.settled_self_collision,
            "solver": None if self.optimisation is None else self.optimisation.solver_message,
        }


@dataclass(frozen=True)
class RefinementResult:
    """The refined grasps of one hand on one object, with the summary of the issue: ``grasps`` one per input frame,
    in input order, each q in the order of ``joint_names``; ``hand`` and ``object`` name what was refined."""

    hand: str
    object: str
    joint_names: tuple[str, ...]
    grasps: tuple[RefinedGrasp, ...]

    def summary(self) -> dict:
        g = self.grasps
        n = len(g)
        refined = [x for x in g if x.refined]
        fc = [x.fc_margin for x in refined if np.isfinite(x.fc_margin)]
        pen = [x.max_penetration_m for x in refined if np.isfinite(x.max_penetration_m)]
        held = [x for x in g if x.held]
        s_pen = [x.settled_max_penetration_m for x in held if np.isfinite(x.settled_max_penetration_m)]
        tips = [x.tip_displacement_m for x in refined if np.isfinite(x.tip_displacement_m)]
        return {
            "hand": self.hand, "object": self.object, "frames": n,
            "refined_fraction": len(refined) / n if n else 0.0,
            "hold_fraction": sum(x.held for x in g) / n if n else 0.0,
            "fc_positive_fraction": sum(x.fc_margin > 0 for x in refined) / n if n else 0.0,
            "mean_fc_margin": float(np.mean(fc)) if fc else None,
            "settled_fc_positive_fraction": sum(x.settled_fc_margin > 0 for x in held) / n if n else 0.0,
            "settled_max_penetration_mm": 1000 * float(np.max(s_pen)) if s_pen else None,
            "max_penetration_mm": 1000 * float(np.max(pen)) if pen else None,
            "self_collision_fraction": sum(x.self_collision for x in refined) / n if n else 0.0,
            "settled_self_collision_fraction": sum(bool(x.settled_self_collision) for x in held) / n if n else 0.0,
            "mean_tip_displacement_mm": 1000 * float(np.mean(tips)) if tips else None,
            "ms_per_grasp": 1000 * float(np.median([x.seconds for x in g])) if n else None,
            "cpu_ms_per_grasp": 1000 * float(np.nanmedian([x.cpu_seconds for x in g])) if n and any(
                np.isfinite(x.cpu_seconds) for x in g) else None,
            "statuses": {s: sum(x.status == s for x in g) for s in STATUSES if any(x.status == s for x in g)},
            "per_frame": [x.to_dict() for x in g],
        }

    def save_npz(self, path) -> None:
        """q, joint_names, T_world_wrist (refined, as ``retarget map`` writes them) plus settled_q,
        T_world_wrist_settled, q_mapped, T_world_wrist_mapped, status, reason, frame, contact links, checks, hold_margin (the
        renamed keys also under their 0.1 names, :data:`retarget.mapping.result.NPZ_KEY_ALIASES`)."""
        g = self.grasps
        n = len(self.joint_names)

        def stack(attr, shape):
            return np.stack([np.full(shape, np.nan) if getattr(x, attr) is None else np.asarray(getattr(x, attr))
                             for x in g]) if g else np.zeros((0, *shape))

        checks = ("gravity", "disturbance", "lift", "stable")

        save_npz(path, with_npz_aliases(dict(
            q=stack("q", (n,)), joint_names=np.array(self.joint_names), T_world_wrist=stack("T_world_wrist", (4, 4)),
            settled_q=stack("settled_q", (n,)), T_world_wrist_settled=stack("T_world_wrist_settled", (4, 4)),
            q_mapped=stack("q_mapped", (n,)), T_world_wrist_mapped=stack("T_world_wrist_mapped", (4, 4)),
            frame=np.array([-1 if x.frame is None else x.frame for x in g], int),
            status=np.array([x.status for x in g]), reason=np.array([x.reason for x in g]),
            held=np.array([x.held for x in g], bool),
            contact_links=np.array([";".join(x.contact_links) for x in g]),
            touching_links=np.array([";".join(x.touching_links) for x in g]),
            check_names=np.array(checks),
            checks=np.array([[bool(x.checks.get(c, False)) for c in checks] for x in g], bool).reshape(-1, 4),
            hold_margin=np.array([x.hold_margin for x in g], float),
            fc_margin=np.array([x.fc_margin for x in g], float),
            max_penetration=np.array([x.max_penetration_m for x in g], float),
            tip_displacement=np.array([x.tip_displacement_m for x in g], float),
            strategy=np.array([x.strategy for x in g]), attempts=np.array([x.attempts for x in g], int),
            T_world_object_settled=stack("T_world_object_settled", (4, 4)),
            settled_fc_margin=np.array([x.settled_fc_margin for x in g], float),
            settled_max_penetration=np.array([x.settled_max_penetration_m for x in g], float),
            settled_self_collision=np.array([bool(x.settled_self_collision) for x in g], bool),  # held grasps only
            mapping_converged=np.array([x.mapping_converged for x in g], bool),
            hand=np.array(self.hand), object=np.array(self.object),
        )))


# ---------------------------------------------------------------------------------------------------- inputs
def _as_object(obj):
    """(ToolObject, None) or (None, reason) for a ToolObject, a mesh path or (vertices, faces)."""
    try:
        if isinstance(obj, ToolObject):
            o = obj
        elif isinstance(obj, (str, Path)):
            o = load_object(obj)
        else:
            o = object_from_mesh(obj)
    except TransferError as exc:
        return None, f"object unusable: {exc}"
    if not o.volume > 1e-7:
        return None, f"object {o.name!r} has no volume ({o.volume:.3g} m³): nothing to close the hand on"
    return o, ""


def _mapped_arrays(mapped, n_joints: int):
    """(q (T,n), T_world_wrist (T,4,4), converged (T,), reasons) from a SequenceResult, a dict / .npz of
    ``retarget map --out``, or a (q, T_world_wrist) pair."""
    if isinstance(mapped, (str, Path)):
        from retarget.validation.batch import load_grasp_file  # deferred: concurrent

        mapped = load_grasp_file(mapped)
    if isinstance(mapped, dict):
        mapped = resolve_npz_aliases(mapped)
        q, W = np.asarray(mapped["q"], float), np.asarray(mapped["T_world_wrist"], float)
        conv = mapped.get("converged")
        reasons = None
        if "status" in mapped and conv is not None:
            st = np.asarray(mapped["status"]).reshape(-1)
            reasons = [STATUS_NAMES[int(s)] if 0 <= int(s) < len(STATUS_NAMES) else str(s) for s in st]
    elif hasattr(mapped, "T_world_wrist") and hasattr(mapped, "q"):
        q, W, conv = np.asarray(mapped.q, float), np.asarray(mapped.T_world_wrist, float), mapped.converged
        reasons = list(getattr(mapped, "reasons", None) or [])
    else:
        q, W = (np.asarray(a, float) for a in mapped)
        conv, reasons = None, None
    if q.ndim == 1:
        q, W = q[None], W[None]
    if q.ndim != 2 or q.shape[1] != n_joints or W.shape != (len(q), 4, 4):
        raise RefinementInputError(
            f"mapped poses must be q (T, {n_joints}) and T_world_wrist (T, 4, 4), got {q.shape} and {W.shape}"
        )
    conv = np.ones(len(q), bool) if conv is None else np.asarray(conv, bool).reshape(-1)
    reasons = reasons if reasons and len(reasons) == len(q) else ["" for _ in q]
    return q, W, conv, reasons


def _per_frame(a, T: int, shape, name: str):
    if a is None:
        return [None] * T
    a = np.asarray(a, float)
    if a.shape == shape:
        return [a] * T
    if a.shape == (T, *shape):
        return list(a)
    raise RefinementInputError(f"{name} must be {shape} or ({T}, {', '.join(map(str, shape))}), got {a.shape}")


def _tips(hand) -> tuple[str, ...]:
    return tuple(t for t in TIPS if t in hand.keypoint_names)


# ---------------------------------------------------------------------------------------------------- the call
def refine_grasps(
    hand,
    mapped,
    obj,
    T_world_object=None,
    *,
    keypoints=None,
    frames: Sequence[int] | None = None,
    intents: Sequence[ContactIntent] | ContactIntent | None = None,
    gravity_dir=None,
    options: RefineOptions | None = None,
    scene=None,
) -> RefinementResult:
    """Refine and validate grasps of ``hand`` on ``obj``.

    ``mapped``: the mapping's poses (a :class:`~retarget.mapping.result.SequenceResult`, a ``retarget map --out``
    .npz path or its dict, or a (q, T_world_wrist) pair); ``obj`` a ToolObject, a mesh path or (V, F);
    ``T_world_object`` (4,4) or one per frame (None: identity); ``keypoints`` (T,21,3) the human capture in the
    same world frame (gives the capture intent; without it the grasp type's); ``frames`` the indices to refine
    (default all; the frame numbers reported are these indices); ``intents`` overrides the intent (one for all or
    one per frame); ``gravity_dir`` the world direction of gravity for MuJoCo (default (0, 0, −1)); ``scene`` a
    compiled :class:`~retarget.validation.mujoco_scene.GraspScene` to reuse."""
    o = options or RefineOptions()
    q_all, W_all, conv, reasons = _mapped_arrays(mapped, hand.n_joints)
    T = len(q_all)
    idx = list(range(T)) if frames is None else [int(f) for f in frames]
    bad = [f for f in idx if not 0 <= f < T]
    if bad:
        raise RefinementInputError(f"frames {bad[:5]} outside the {T} mapped frames (0..{T - 1})")
    poses = _per_frame(T_world_object if T_world_object is not None else np.eye(4), T, (4, 4), "T_world_object")
    kps = _per_frame(keypoints, T, (21, 3), "keypoints")
    if isinstance(intents, ContactIntent) or intents is None:
        given = [intents] * T
    else:
        given = list(intents)
        if len(given) != T:
            raise RefinementInputError(f"intents: give one ContactIntent or one per mapped frame ({T}), got {len(given)}")
    tool, obj_reason = _as_object(obj)
    name = tool.name if tool is not None else str(getattr(obj, "name", obj))[:60]
    out: list[RefinedGrasp] = []
    if tool is not None:
        parts = object_parts(tool)
        if o.mujoco and scene is None:
            scene = _scene(hand, tool, gravity_dir)
    iterator = idx
    if o.progress and len(idx) > 1:
        from tqdm import tqdm  # deferred: tqdm

        iterator = tqdm(idx, desc=f"refine {hand.name}", file=sys.stderr, leave=False)
    for f in iterator:
        base: dict[str, Any] = dict(frame=f, q_mapped=read_only(q_all[f]), T_world_wrist_mapped=read_only(W_all[f]),
                    q=read_only(q_all[f]), T_world_wrist=read_only(W_all[f]))
        if tool is None:
            out.append(RefinedGrasp(status="invalid_object", reason=obj_reason, intent=None, **base))
            continue
        if not (np.all(np.isfinite(q_all[f])) and np.all(np.isfinite(W_all[f]))):
            out.append(RefinedGrasp(status="invalid_input", reason="mapped q or wrist pose is not finite", intent=None,
                                    **base))
            continue
        if not conv[f] and not o.refine_unconverged:
            why = reasons[f] or "not converged"
            out.append(RefinedGrasp(status="mapping_not_converged", intent=None,
                                    reason=f"the mapping did not converge on this frame ({why}); not refined", **base))
            continue
        g = refine_one(hand, q_all[f], W_all[f], tool, parts, poses[f], keypoints=kps[f], intent=given[f],
                       frame=f, options=o, scene=scene)
        if not conv[f]:
            g = replace(g, mapping_converged=False,
                        reason=f"mapping did not converge ({reasons[f] or 'not converged'}), refined anyway: {g.reason}")
        out.append(g)
    return RefinementResult(hand.name, name, tuple(hand.joint_names), tuple(out))


def object_parts(tool):
    """The object geometry the refinement keeps the hand out of: its convex hull's ``OBJECT_PLANES`` planes."""
    return ConvexParts.from_meshes([tool.mesh], max_faces=OBJECT_PLANES)


def _scene(hand, tool, gravity_dir):
    cfg = SceneConfig() if gravity_dir is None else SceneConfig(gravity_dir=tuple(np.asarray(gravity_dir, float)))
    # a file's decomposition is the object's own (cached, in metres whatever the file's units); a mesh made in
    # memory collides as itself
    target = tool.convex_decomposition() if tool.source else [(np.asarray(tool.vertices), np.asarray(tool.faces))]
    return build_scene(hand, target, cfg)


def _displacement(hand, q, T, q0, T0) -> tuple[float, float, float]:
    """(mean fingertip displacement m, wrist turn deg, palm shift m) of (q, T) from (q0, T0); the palm's shift is
    its centre's (wrist and finger-base keypoints: a root link can sit far from the hand, Shadow's at the forearm)."""
    tips = _tips(hand)
    disp = np.linalg.norm(hand.keypoints(q, tips, T) - hand.keypoints(q0, tips, T0), axis=1)
    turn = rotation_angle_deg(np.asarray(T)[:3, :3], np.asarray(T0)[:3, :3])
    palm = [k for k in PALM_KEYPOINTS if k in hand.keypoint_names] or list(tips)
    shift = np.linalg.norm(hand.keypoints(q, palm, T).mean(0) - hand.keypoints(q0, palm, T0).mean(0))
    return float(disp.mean()), turn, float(shift)


def refine_one(hand, q, T_world_wrist, tool, parts, T_world_object, *, keypoints=None, intent=None, frame=None,
               options: RefineOptions | None = None, scene=None) -> RefinedGrasp:
    """Refine and check one grasp (see :func:`refine_grasps`; ``parts`` the object's ConvexParts): the mapped pose
    refined towards the intent first; when that does not hold, up to ``max_reseats`` re-seats (:mod:`.reseat`:
    the palm placed on the object, then the same refinement with the grasp type's intent; more rounds while none
    held, :data:`.reseat.RESEAT_ROUNDS`), the first that holds kept. Numbers (displacement, times) are from the
    mapped pose and over every attempt."""
    t0, c0 = time.perf_counter(), time.process_time()
    o = options or RefineOptions()
    T_wo = np.asarray(T_world_object, float)
    if intent is None:
        intent = (intent_from_capture(hand, keypoints, tool, T_wo, o.capture_tolerance_m) if keypoints is not None
                  else intent_for_grasp_type(hand, o.grasp_type))
    first = _attempt(hand, q, T_world_wrist, tool, parts, T_wo, intent, o, o.optimise, scene, frame)
    t_opt, t_mj = first.optimise_seconds, first.mujoco_seconds
    log = [("refined", first.status, first.reason)]
    best = replace(first, strategy="refined")
    if not first.held and o.mujoco and o.max_reseats > 0:
        # The later rounds (reseat.RESEAT_ROUNDS: thumb opposed, then the hand rolled) only when no seat held.
        seat_intent = intent_for_grasp_type(hand, intent.grasp_type or o.grasp_type)
        fallback = None
        for round_ in RESEAT_ROUNDS:
            held, failed, dt_opt, dt_mj = _reseat_round(hand, q, T_world_wrist, tool, parts, T_wo, seat_intent, o,
                                                        scene, frame, round_, log)
            t_opt, t_mj = t_opt + dt_opt, t_mj + dt_mj
            fallback = fallback or failed
            if held is not None:
                best = replace(held, reason=f"held after {held.strategy} (the refined pose: {first.reason})")
                break
        else:
            if len(log) > 1:
                if first.status == "no_contact" and fallback is not None:
                    best = fallback  # a re-seat reached the object: its failure says more than "out of reach"
                best = replace(best, reason=f"{first.reason}; {len(log) - 1} re-seats tried, none held")
    disp, turn, shift = _displacement(hand, best.q, best.T_world_wrist, q, T_world_wrist)
    return replace(best, q_mapped=read_only(q), T_world_wrist_mapped=read_only(T_world_wrist), tip_displacement_m=disp,
                   wrist_turn_deg=turn, wrist_shift_m=shift, attempt_log=tuple(log), optimise_seconds=t_opt,
                   mujoco_seconds=t_mj, seconds=time.perf_counter() - t0, cpu_seconds=time.process_time() - c0)


def _reseat_round(hand, q, T_world_wrist, tool, parts, T_wo, intent, o: RefineOptions, scene, frame, round_,
                  log: list) -> tuple[RefinedGrasp | None, RefinedGrasp | None, float, float]:
    """One round of re-seats (``round_`` an entry of :data:`.reseat.RESEAT_ROUNDS`): the seats, fewest degrees of
    turn first (each from each start), are refined and checked one after another; a refined seat whose q is
    force closure is executed at once, the others after every force-closure seat failed (in the same order),
    until one holds. That is the order of refining every seat first and sorting them force closure first, without
    refining the seats after the one that holds. Appends every attempt to ``log``; returns (the held grasp or None,
    the first executed failure or None, optimisation s, MuJoCo s)."""
    thumb, rolls, axis_seats = round_
    starts = ("mapped", "preshape") if o.reseat_start == "both" else (o.reseat_start,)
    t_opt = t_mj = 0.0
    failed: RefinedGrasp | None = None
    deferred: list[tuple[str, RefinedGrasp]] = []

    def execute(label: str, g: RefinedGrasp) -> RefinedGrasp:
        nonlocal t_mj, failed
        g = replace(_execute(hand, g, tool, T_wo, o, scene), strategy=label)
        t_mj += g.mujoco_seconds
        log.append((label, g.status, g.reason))
        if not g.held:
            failed = failed or g
        return g

    for cand in reseat_candidates(hand, q, T_world_wrist, tool, parts, T_wo, max_candidates=o.max_reseats,
                                  thumb=thumb, rolls_deg=rolls, axis_seats=axis_seats):
        for start in starts:
            label = f"{cand.label} from {start}" + (", thumb opposed" if thumb == "opposed" else "")
            g = _attempt(hand, q if start == "mapped" else cand.q, cand.T_world_wrist, tool, parts, T_wo, intent, o,
                         o.reseat_optimise, scene, frame, run_mujoco=False)
            t_opt += g.optimise_seconds
            if g.status != "refined":
                log.append((label, g.status, g.reason))
            elif not g.fc_margin > 0:
                deferred.append((label, g))
            elif (g := execute(label, g)).held:
                return g, failed, t_opt, t_mj
    for label, g in deferred:
        if (g := execute(label, g)).held:
            return g, failed, t_opt, t_mj
    return None, failed, t_opt, t_mj


def _attempt(hand, q, T_world_wrist, tool, parts, T_wo, intent, o: RefineOptions, opt_options, scene, frame,
             run_mujoco: bool = True) -> RefinedGrasp:
    """One refinement from (q, T_world_wrist) with ``intent``, its geometric checks and (``run_mujoco`` and
    ``o.mujoco``) its MuJoCo execution; status "refined" when it was not executed but is within the limits."""
    t0 = time.perf_counter()
    com = T_wo[:3, :3] @ tool.center_of_mass + T_wo[:3, 3]
    opt = refine_contacts(hand, q, T_world_wrist, intent, parts, T_wo, com, opt_options)
    base: dict[str, Any] = dict(frame=frame, intent=intent, q_mapped=read_only(q), T_world_wrist_mapped=read_only(T_world_wrist),
                q=opt.q, T_world_wrist=opt.T_world_wrist, contact_gaps_m=opt.contact_gaps_m, contact_links=opt.links,
                iterations=opt.iterations, optimise_seconds=opt.seconds, optimisation=opt)
    far = [f"{l} {1000 * g:.0f} mm" for l, g in zip(opt.links, opt.contact_gaps_m) if g > o.reach_tolerance_m]
    if len(opt.links) - len(far) < 2:  # one touching link cannot oppose anything: no grasp is possible
        return RefinedGrasp(status="no_contact", reason=f"out of reach: intended links stay off the object ({', '.join(far)})",
                            seconds=time.perf_counter() - t0, **base)
    rep = validate_grasp(hand, opt.q, opt.T_world_wrist, tool, T_wo, options=_checks(o))
    geo: dict[str, Any] = dict(fc_margin=rep.fc_margin, force_closure=rep.is_force_closure,
               max_penetration_m=rep.penetration.max_depth_m, self_collision=rep.self_collision.in_collision,
               touching_links=tuple(sorted(set(rep.contacts.links))))
    problems = []
    if rep.penetration.max_depth_m > o.max_penetration_m:
        problems.append(f"penetration {1000 * rep.penetration.max_depth_m:.2f} mm > {1000 * o.max_penetration_m:.1f} mm")
    if rep.self_collision.in_collision:
        problems.append("self-collision")
    status = "not_held" if problems else "refined"
    g = RefinedGrasp(status=status, reason="; ".join(problems) or f"refined: {opt.solver_message}",
                     seconds=time.perf_counter() - t0, **base, **geo)
    if not (o.mujoco and run_mujoco) or problems:  # a pose over a limit is not executed: it cannot be the annotation
        return g
    return _execute(hand, g, tool, T_wo, o, scene)


def _checks(o: RefineOptions):
    """The geometric checks of a refined grasp: the refinement's friction and penetration limit."""
    return ValidationOptions(mu=o.mu, max_penetration=o.max_penetration_m)


def _execute(hand, g: RefinedGrasp, tool, T_wo, o: RefineOptions, scene) -> RefinedGrasp:
    """The closed-loop MuJoCo execution of a refined grasp ``g``, its checks and the settled state's check."""
    t1 = time.perf_counter()
    ex = execute_refined(scene, g.q, g.T_world_wrist, T_wo, g.contact_links, o.execute)
    checks = ex.checks_dict()
    failed = [f"MuJoCo {k} {'not run' if k in ex.not_run else 'failed'}" for k, v in checks.items() if not v]
    status = "held" if not failed else "not_held"
    # MuJoCo's joint limits are soft: a squeezed joint settles up to a few hundredths of a radian past its limit.
    # The annotation is the settled configuration clipped into the limits (the raw one stays in ``execution``).
    settled_q = read_only(np.clip(ex.settled_q, hand.lower, hand.upper))
    settled: dict[str, Any] = {}
    if status == "held":
        s_rep = validate_grasp(hand, settled_q, ex.T_world_wrist_settled, tool, ex.T_world_object_settled,
                               options=_checks(o))
        settled = dict(T_world_object_settled=ex.T_world_object_settled, settled_fc_margin=s_rep.fc_margin,
                       settled_max_penetration_m=s_rep.penetration.max_depth_m,
                       settled_self_collision=bool(s_rep.self_collision.in_collision),
                       settled_touching_links=tuple(sorted(set(s_rep.contacts.links))))
    return replace(g, status=status, reason="; ".join(failed) or "held: every MuJoCo check passed",
                   settled_q=settled_q, T_world_wrist_settled=ex.T_world_wrist_settled, checks=checks,
                   hold_margin=ex.hold_margin,
                   mujoco_seconds=time.perf_counter() - t1, seconds=g.seconds + time.perf_counter() - t1, execution=ex,
                   **settled)
