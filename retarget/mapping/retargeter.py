"""The retargeter: a Hand + a rule (+ an object) -> robot joint angles for human keypoint frames.

    rt = Retargeter(hand, rule="C", wrist="fixed")
    seq = rt.map_sequence(keypoints)          # (T, 21, 3) metres, any world/camera frame
    seq.summary()                             # converged_fraction, mean_keypoint_error_mm, ms_per_frame, ...

Per frame: the canonical human wrist frame T_world_humanwrist comes from the keypoints (hands.human.wrist_frame),
the robot root is placed at T_world_root = T_world_humanwrist · T_humanwrist_root (the description's wrist
pose); human targets are scaled about the human wrist by ``scale`` (robot size / human size); the problem is
solved for q (and, for ``wrist="free"``, a 6-DoF wrist increment about that pose).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from hands.human import wrist_frame
from hands.keypoints import FINGERS
from transfer.objects import ToolObject

from ..errors import RetargetError
from .contact import ContactOptions, contact_model, correct_targets, scaled_targets
from .geometry import Sphere, hand_spheres
from .morphology import assess
from .problem import ConvexParts, ProblemOptions, build_problem
from .result import KEYPOINT_LIMIT, MappingResult, SequenceResult, classify_frames
from .rules import PIP_KEYPOINTS, Rule, resolve_rule
from .sides import left_keypoints, left_wrist_frames
from .solvers import OBJECT_IRLS_ITERATIONS, CompiledProblem, IpoptSolver, SolverOptions, solve_lm, start_compile

SCALE_MODES = ("auto", "optimise")
SOLVERS = ("lm", "ipopt")


@dataclass(frozen=True)
class HandMappingSpec:
    """What the mapping needs from a hand description."""

    keypoint_frames: dict  # human keypoint name -> (frame, offset (3,))
    fingers: dict  # finger -> joint names
    T_humanwrist_root: np.ndarray  # (4,4)
    user_rules: dict
    actuator_matrix: np.ndarray | None  # (n_act, n_joints) actuator = C q
    actuator_names: tuple[str, ...] = ()


def mapping_spec(hand) -> HandMappingSpec:
    """Read the mapping-relevant parts of ``hand.description`` (a hands.robot HandDescription)."""
    d = hand.description
    if d is None:
        raise RetargetError(
            f"hand {hand.name!r} has no description (which robot frame matches which human keypoint); "
            "load it with hands.robot.load_hand(MODEL, description=TOML) (command line: --description TOML)"
        )
    kf = {}
    for name, kp in d.keypoints.items():
        kf[name] = (kp.frame, tuple(kp.offset))
    fingers = {f: tuple(j) for f, j in d.fingers.items()}
    rules = {}
    for rname, r in getattr(d, "rules", {}).items():
        rules[rname] = r if isinstance(r, Rule) else Rule(rname, tuple(r.keypoints), tuple(r.weights))
    C = d.C if d.actuators else None
    names = tuple(d.actuator_names)
    return HandMappingSpec(kf, fingers, np.asarray(d.T_humanwrist_root, float), rules,
                           None if C is None or np.size(C) == 0 else np.asarray(C, float), names)


def human_hand_length(keypoints: np.ndarray) -> float:
    """Median over frames of the wrist→middle-fingertip chain length (wrist, MCP, PIP, DIP, tip), m."""
    k = np.asarray(keypoints, float).reshape(-1, 21, 3)
    chain = k[:, [0, 9, 10, 11, 12]]
    lengths = np.linalg.norm(np.diff(chain, axis=1), axis=2).sum(axis=1)
    lengths = lengths[np.isfinite(lengths)]
    if not lengths.size:
        raise RetargetError("no finite frame to measure the human hand size from")
    return float(np.median(lengths))


def compose_wrist_poses(T_ref: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Batched :func:`hands.kinematics.compose_wrist_pose`: T = [Exp(δθ)·R_ref, t_ref + δt] for (T,4,4), (T,6)."""
    out = np.array(T_ref, dtype=float, copy=True)
    if len(out):
        out[:, :3, :3] = Rotation.from_rotvec(delta[:, 3:]).as_matrix() @ out[:, :3, :3]
        out[:, :3, 3] += delta[:, :3]
    return out


@dataclass(frozen=True)
class MappingOptions:
    """How a :class:`Retargeter` resolves its rule, solves and judges frames (the problem's own costs and limits are
    ``problem``, the LM iterations ``solver_options``).

    ``solver`` "lm" (compiled, fast) or "ipopt" (cold, reference); ``problem``: the problem's options (None: the
    defaults; the retargeter's ``wrist`` replaces theirs; the robust kernel is ``problem.keypoint_cost.kernel``);
    ``thumb_pip``: the human keypoint that plays the thumb's PIP in the built-in rules; ``retry_restarts``: the
    quasi-random restarts a frame that did not converge gets (0: no retry); ``keypoint_limit`` (m): a frame
    converges only if no keypoint of the rule is further off (:data:`retarget.mapping.result.KEYPOINT_LIMIT`).
    """

    solver: str = "lm"
    solver_options: SolverOptions = SolverOptions()
    problem: ProblemOptions | None = None
    thumb_pip: str = PIP_KEYPOINTS["thumb"]
    retry_restarts: int = 24
    keypoint_limit: float = KEYPOINT_LIMIT

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise RetargetError(f"unknown solver {self.solver!r}; valid solvers: {', '.join(SOLVERS)}")
        if self.retry_restarts < 0:
            raise RetargetError(f"retry_restarts must be >= 0, got {self.retry_restarts}")
        if not (np.isfinite(self.keypoint_limit) and self.keypoint_limit > 0):
            raise RetargetError(f"keypoint_limit must be > 0 (m), got {self.keypoint_limit}")


@dataclass(frozen=True)
class FrameParams:
    """What :meth:`Retargeter.frame_params` builds for a sequence: the solver's per-frame parameters and the
    targets they hold, computed once and read by the result."""

    params: np.ndarray  # (T, n_params)
    T_world_root: np.ndarray  # (T, 4, 4) the root's reference poses (NaN for non-finite frames)
    finite: np.ndarray  # (T,) the frames with finite keypoints
    targets: np.ndarray  # (T, K, 3) what each frame aims at (after the contact correction, if any)
    capture_targets: np.ndarray  # (T, K, 3) the scaled captured keypoints, before any correction
    # (T,) bool: frames the contact correction found misregistered (contact.misregistered); None without it
    misregistered: np.ndarray | None = None


# a solve's per-frame solution (what a retry that does better replaces) and its accounting (what every retry adds to)
_SOLUTION = ("x", "residuals", "cost", "status")
_SOLVE_ARRAYS = _SOLUTION + ("iterations", "seconds")


def _writable(raw) -> dict:
    """Copies of a solve's per-frame arrays, for a retry to update."""
    return {f: np.array(getattr(raw, f), copy=True) for f in _SOLVE_ARRAYS}


def _object_poses(T_world_object, T: int) -> np.ndarray:
    """(T, 4, 4) object poses from one (4, 4) pose or T of them."""
    T_wo = np.asarray(T_world_object, float)
    return np.broadcast_to(T_wo, (T, 4, 4)) if T_wo.shape == (4, 4) else T_wo


class Retargeter:
    """Keypoint mapping of one hand with one rule. Build once; map many frames.

    Parameters: ``rule`` "A" | "B" | "C" | a user rule name from the description | a Rule; ``wrist`` "fixed" |
    "free" | "auto" (fixed unless :func:`retarget.mapping.morphology.assess` finds the thumb where no fixed
    wrist can match a human's; the reason is in ``summary()["wrist_reason"]``); ``scale`` a number, "auto" (robot
    length / human length, measured per sequence; with an object, 1 is often better: see bench/RESULTS.md,
    mapping study) or "optimise" (the scale minimising the keypoint error over a subsample of the sequence, once
    per sequence); ``object_parts``: the object's convex parts (object frame) to penalise penetration, or the
    object itself (a :class:`~transfer.objects.ToolObject`: its :meth:`ConvexParts.from_object`);
    ``correspondences``: explicit (keypoint, frame, offset, weight) pairs instead of a rule; ``contact``
    (:class:`~retarget.mapping.contact.ContactOptions`): with an object, the captured targets are corrected
    before aiming at them (unless ``contact_targets=False``) — the hand translated out of the object (its
    proximal joints a finger radius clear), the robot palm's reference pose out of it, and finger targets closer
    than the link radius lifted onto the offset surface (:mod:`retarget.mapping.contact`); results then report
    ``keypoint_error`` against the corrected targets, ``target_shift`` (how far each moved) and
    ``capture_error`` (against the targets as captured); ``self_collision`` penalises finger–finger overlaps.
    ``options`` (:class:`MappingOptions`): solver, problem options, thumb PIP, retries, keypoint limit.
    """

    def __init__(
        self,
        hand,
        rule: str | Rule = "C",
        *,
        wrist: str = "fixed",
        scale: float | str = "auto",
        object_parts: ConvexParts | ToolObject | None = None,
        correspondences=None,
        contact: ContactOptions = ContactOptions(),
        options: MappingOptions = MappingOptions(),
    ):
        if isinstance(scale, str) and scale not in SCALE_MODES:
            raise RetargetError(f"scale must be a number or one of {', '.join(SCALE_MODES)}, got {scale!r}")
        if not isinstance(scale, str) and not (np.isfinite(scale) and scale > 0):
            raise RetargetError(f"scale must be > 0, got {scale}")
        self.hand = hand
        self.spec = mapping_spec(hand)
        self.options, self.contact = options, contact
        self.side = hand.description.side  # a left hand matches left-hand keypoints (retarget.mapping.sides)
        # "auto": the fixed wrist unless the hand's thumb cannot stand where a human's does (morphology.assess)
        self.morphology = assess(hand)
        if wrist == "auto":
            wrist = self.morphology.wrist
        fingers = [f for f in FINGERS if f in self.spec.fingers]
        if correspondences is not None:
            # explicit pairs (e.g. another tool's link list); ``rule`` then only names them
            self.correspondences = tuple(correspondences)
            self.rule = Rule(str(rule), tuple(c.keypoint for c in self.correspondences),
                             tuple(c.weight for c in self.correspondences))
            for c in self.correspondences:
                hand.frame_id(c.frame)
        else:
            self.rule, self.correspondences = resolve_rule(
                rule, self.spec.keypoint_frames, fingers, user_rules=self.spec.user_rules,
                thumb_pip=options.thumb_pip, hand_name=hand.name, omit=self.morphology.omit,
            )
        self.problem_options = replace(options.problem or ProblemOptions(), wrist=wrist)
        if isinstance(object_parts, ToolObject):
            object_parts = ConvexParts.from_object(object_parts)
        if options.solver_options.irls_iterations is None:  # the default: see SolverOptions.irls_iterations
            irls = OBJECT_IRLS_ITERATIONS if object_parts is not None else 0
            self.options = options = replace(options, solver_options=replace(options.solver_options,
                                                                             irls_iterations=irls))
        spheres: tuple[Sphere, ...] = ()
        if object_parts is not None or contact.self_collision:
            spheres = hand_spheres(hand, self.spec.fingers, spacing=contact.sphere_spacing)
        # with self-collision the kernel compiles while the pairs are sampled (solvers.start_compile)
        prefetch = start_compile if options.solver == "lm" and contact.self_collision and spheres else None
        self.problem = build_problem(hand, self.correspondences, self.problem_options, spheres=spheres,
                                     object_parts=object_parts, self_collision=contact.self_collision,
                                     on_kernel=prefetch)
        self.object_parts = object_parts
        # Lift targets out of the object only when there is an object (see retarget.mapping.contact).
        self.contact_targets = bool(contact.contact_targets) and object_parts is not None
        self.contact_model = contact_model(hand, self.correspondences, spheres) if self.contact_targets else None
        self.scale_mode = scale
        self._compiled = CompiledProblem(self.problem) if self.options.solver == "lm" else None
        self._ipopt = IpoptSolver(self.problem) if self.options.solver == "ipopt" else None
        self.robot_length = self._robot_length()
        # One-time set-up belongs to construction: the per-frame call path, once (what it loads and caches on first use).
        if self.options.solver == "lm":  # a skipped (NaN) frame: runs the whole call path once, solves nothing
            solve_lm(self.problem, np.full((1, self.problem.n_params), np.nan), self.x0, self.options.solver_options,
                     self._compiled)

    @property
    def clearances(self) -> np.ndarray | None:
        """c_i (K,) of the contact correction (None without it): :func:`retarget.mapping.contact.keypoint_clearances`."""
        return None if self.contact_model is None else self.contact_model.clearances

    # ------------------------------------------------------------------ set-up helpers
    def _robot_length(self) -> float:
        """Wrist keypoint → middle (else index) fingertip distance of the robot at its zero / clipped pose."""
        kf = self.spec.keypoint_frames
        tip = next((k for k in ("middle_tip", "index_tip", "ring_tip") if k in kf), None)
        if tip is None or "wrist" not in kf:
            raise RetargetError(f"{self.hand.name}: the description must map 'wrist' and a fingertip for scaling")
        q0 = np.clip(self.hand.coupling.expand(np.zeros(self.hand.n_independent)), self.hand.lower, self.hand.upper)
        pts = []
        for name in ("wrist", tip):
            frame, off = kf[name]
            T = self.hand.fk(q0, frame)[0]
            pts.append(T[:3, :3] @ np.asarray(off) + T[:3, 3])
        return float(np.linalg.norm(pts[1] - pts[0]))

    @property
    def x0(self) -> np.ndarray:
        """Initial guess: independent joints at zero clipped into their limits (open hand), wrist increment 0."""
        n_q = self.hand.n_independent
        q = np.clip(np.zeros(n_q), self.problem.lower[:n_q], self.problem.upper[:n_q])
        return np.concatenate([q, np.zeros(self.problem.n_var - n_q)])

    def check_keypoints(self, keypoints) -> np.ndarray:
        """(T, 21, 3) metres from an array or a :class:`hands.human.HumanKeypoints` (its ``positions``)."""
        if hasattr(keypoints, "positions") and hasattr(keypoints, "valid"):
            keypoints = keypoints.positions
        k = np.asarray(keypoints, dtype=float)
        if k.ndim == 2:
            k = k[None]
        if k.ndim != 3 or k.shape[1:] != (21, 3):
            raise RetargetError(f"keypoints must be (21, 3) or (T, 21, 3) in metres, got shape {np.shape(keypoints)}")
        finite = np.isfinite(k).all(axis=(1, 2))
        if finite.any():
            span = np.linalg.norm(k[finite][:, 12] - k[finite][:, 0], axis=-1)
            if np.median(span) > 1.0:
                raise RetargetError(
                    f"the hand is {np.median(span):.3g} long from wrist to middle tip: keypoints must be in metres "
                    "(millimetres? divide by 1000)"
                )
        return k

    def frame_params(self, keypoints: np.ndarray, scale: float, T_world_object: np.ndarray | None = None, *,
                     treat_as_misregistered: bool = False) -> FrameParams:
        """Per-frame problem parameters (T, n_params), the human wrist poses, a finite-input mask and the targets
        (``treat_as_misregistered``: the contact correction's, see :func:`.contact.correct_targets`)."""
        k = self.check_keypoints(keypoints)
        T = k.shape[0]
        finite = np.isfinite(k).all(axis=(1, 2))
        T_world_root = np.full((T, 4, 4), np.nan)
        if finite.any():
            T_wh = np.asarray(wrist_frame(k[finite]))
            if self.side == "left":  # k holds left-hand keypoints (map_sequence); their frame, y ulnar
                T_wh = left_wrist_frames(T_wh)
            T_world_root[finite] = T_wh @ self.spec.T_humanwrist_root
        capture = self._scaled_targets(k, scale)
        targets = capture
        T_ow = None
        shown = None
        if self.problem.has_object:
            if T_world_object is None:
                raise RetargetError("this retargeter was built with an object: give T_world_object (4,4) or (T,4,4)")
            T_wo = _object_poses(T_world_object, T)
            if T_wo.shape != (T, 4, 4):
                raise RetargetError(f"T_world_object must be (4,4) or ({T},4,4), got {np.shape(T_world_object)}")
            T_ow = np.linalg.inv(T_wo)
            if self.contact_model is not None and self.object_parts is not None:  # built together
                targets, T_world_root, shown = correct_targets(
                    self.contact_model, self.object_parts, k, scale, T_world_root, T_wo,
                    margin=self.problem_options.penetration_margin, contact_distance=self.contact.contact_distance,
                    skin_tolerance=self.contact.skin_tolerance, T_object_world=T_ow,
                    treat_as_misregistered=treat_as_misregistered)
        parts = [targets.reshape(T, -1), T_world_root.reshape(T, 16)]
        if T_ow is not None:
            parts.append(T_ow.reshape(T, 16))
        return FrameParams(np.concatenate(parts, axis=1), T_world_root, finite, targets, capture, shown)

    def capture_targets(self, keypoints: np.ndarray, scale: float, input_mirror=None) -> np.ndarray:
        """(T, K, 3) the human keypoints of the rule, scaled about the human wrist (side-mirrored for a left hand,
        as :meth:`map_sequence` does): the targets before any contact correction."""
        return self._scaled_targets(self.side_keypoints(keypoints, input_mirror, False), scale)

    def side_keypoints(self, keypoints, input_mirror=None, with_object: bool = False) -> np.ndarray:
        """Checked (T,21,3) keypoints; for a left hand, the left hand's (:mod:`retarget.mapping.sides`): what
        :meth:`frame_params` takes."""
        if input_mirror is None and getattr(keypoints, "side", None) == "left":
            input_mirror = keypoints.mirror
        k = self.check_keypoints(keypoints)
        if self.side != "left":
            return k
        if input_mirror is None and with_object:
            raise RetargetError(
                f"{self.hand.name} is a left hand and the keypoints a right hand: with an object, give left "
                "human keypoints (load_keypoints(..., side='left'), --input-side left) or a right robot hand"
            )
        return left_keypoints(k, input_mirror)

    def _scaled_targets(self, k: np.ndarray, scale: float) -> np.ndarray:
        return scaled_targets(k, [c.human_index for c in self.correspondences], scale)

    def resolve_scale(self, keypoints: np.ndarray, T_world_object=None) -> float:
        if not isinstance(self.scale_mode, str):
            return float(self.scale_mode)
        s0 = self.robot_length / human_hand_length(keypoints)
        if self.scale_mode == "auto":
            return s0
        return self._optimise_scale(keypoints, s0, T_world_object)

    def _optimise_scale(self, keypoints, s0: float, T_world_object) -> float:
        """Golden-section search of the total keypoint error over s ∈ [0.6 s0, 1.6 s0] on ≤ 20 frames."""
        k = self.check_keypoints(keypoints)
        sel = np.linspace(0, len(k) - 1, min(20, len(k))).astype(int)
        ks = k[sel]
        T_wo = None if T_world_object is None else (
            T_world_object if np.shape(T_world_object) == (4, 4) else np.asarray(T_world_object)[sel]
        )

        def err(s: float) -> float:
            fp = self.frame_params(ks, s, T_wo)
            raw = self._solve(fp.params, fp.misregistered)
            e = self._keypoint_errors(raw.residuals)
            # Error relative to the human size the robot is scaled to: compares scales fairly.
            return float(np.nanmean(e) / s)

        lo, hi = 0.6 * s0, 1.6 * s0
        g = (np.sqrt(5) - 1) / 2
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        fa, fb = err(a), err(b)
        for _ in range(14):
            if fa < fb:
                hi, b, fb = b, a, fa
                a = hi - g * (hi - lo)
                fa = err(a)
            else:
                lo, a, fa = a, b, fb
                b = lo + g * (hi - lo)
                fb = err(b)
        return float(0.5 * (lo + hi))

    def _solve(self, params, misregistered=None):
        if self.options.solver == "lm":
            raw = solve_lm(self.problem, params, self.x0, self.options.solver_options, self._compiled)
            return self._retry_failed(params, raw, misregistered) if self.options.retry_restarts else raw
        return self._ipopt.solve(params, self.x0, warm_start=self.options.solver_options.warm_start)

    def _retry_failed(self, params, raw, misregistered=None):
        """Frames that did not converge (solver test, mean error tolerance or per-keypoint limit) are solved again
        from the open hand and ``retry_restarts`` quasi-random starts; the lower-cost solution of the two is kept,
        its status and the iterations and time of both attempts are reported. A warm start that led into a poor
        local minimum (e.g. after the contact correction jumps) is recovered. With an object, a frame that still
        fails gets a third start, the object-free solution (:meth:`_retry_from_object_free`), unless the contact
        correction found it misregistered (``misregistered`` (T,) bool): there the capture is in the object, and so
        is its object-free solution. A frame that fails every way stays failed."""
        # every verdict, the per-keypoint limit too: on DexMV with the bottle a warm start carried from one poor
        # frame leaves the following ones converged by the mean but a keypoint past the limit, and restarts
        # recover them (Shadow 0.90 -> 0.975 converged, every built-in hand as many or more, bench/RESULTS.md);
        # a keypoint the hand cannot reach costs the retry's time on that frame only
        ok = self._classify(raw.status, self._keypoint_errors(raw.residuals), np.ones(len(raw.status), bool))
        bad = np.flatnonzero(~ok.converged & np.isfinite(params).all(axis=1))
        if not len(bad):
            return raw
        opts = replace(self.options.solver_options, restarts=self.options.retry_restarts, restart_every_frame=True,
                       warm_start=False)
        again = solve_lm(self.problem, params[bad], self.x0, opts, self._compiled)
        better = again.cost < raw.cost[bad]
        out = _writable(raw)
        for k in _SOLUTION:
            out[k][bad[better]] = getattr(again, k)[better]
        out["iterations"][bad] += again.iterations
        out["seconds"][bad] += again.seconds
        if self.problem.has_object:
            self._retry_from_object_free(params, bad if misregistered is None else bad[~misregistered[bad]], out)
        return replace(raw, **out)

    def _retry_from_object_free(self, params, bad, out) -> None:
        """The frames ``bad`` that still fail (in ``out``, updated in place) are solved once more, from the
        object-free solution of the same targets. From the open hand the object stands between a finger and a
        target on its far side (a thumb round a handle): the descent stops against it. The object-free solution has
        every finger on its own side already, so the penetration term only has to push it out locally. The lower
        cost is kept, as above."""
        ok = self._classify(out["status"], self._keypoint_errors(out["residuals"]), np.ones(len(out["status"]), bool))
        bad = bad[~ok.converged[bad]]
        if not len(bad):
            return
        # the object-free problem is this one with the object out of reach: T_object_world translated by 1 km makes
        # every penetration row inactive (the same rows, targets and reference poses; nothing else to build)
        a, b = self.problem.param_layout["T_object_world"]
        far = np.array(params[bad], copy=True)
        T_far = np.eye(4)
        T_far[:3, 3] = 1e3
        far[:, a:b] = T_far.ravel()
        free = solve_lm(self.problem, far, self.x0, self.options.solver_options, self._compiled)
        cold = replace(self.options.solver_options, warm_start=False)
        for i, t in enumerate(bad):
            sol = solve_lm(self.problem, params[t:t + 1], free.x[i], cold, self._compiled)
            if sol.cost[0] < out["cost"][t]:
                for k in _SOLUTION:
                    out[k][t] = getattr(sol, k)[0]
            out["iterations"][t] += free.iterations[i] + sol.iterations[0]
            out["seconds"][t] += free.seconds[i] + sol.seconds[0]

    def _retry_as_misregistered(self, k, scale: float, T_world_object, fp: FrameParams, raw):
        """Frames the contact correction found registered that still fail every start, their wrist the keypoint
        farthest from its target, are mapped once more with the capture corrected as a misregistered one (the
        whole hand and the wrist target moved out of the object): a robot palm thicker than the human's may not
        fit where the capture put the wrist (DexMV frames 69, 71, 72 on Allegro: the wrist otherwise ends 47–67 mm
        from the captured one). Kept only where it converges and the first did not; the targets reported are then
        the ones it aimed at."""
        if fp.misregistered is None or self.contact_model is None or not self.options.retry_restarts:
            return fp, raw
        err = self._keypoint_errors(raw.residuals)
        first = self._classify(raw.status, err, fp.finite)
        wrist_worst = self.contact_model.is_wrist[np.argmax(np.nan_to_num(err, nan=-1.0), axis=1)]
        bad = np.flatnonzero(~first.converged & fp.finite & ~fp.misregistered & wrist_worst)
        if not len(bad):
            return fp, raw
        tic = time.perf_counter()
        alt = self.frame_params(k[bad], scale, _object_poses(T_world_object, len(k))[bad], treat_as_misregistered=True)
        # one cold start each (these frames had every restart already): from the open hand, into the moved targets
        cold = replace(self.options.solver_options, warm_start=False)
        sol = solve_lm(self.problem, alt.params, self.x0, cold, self._compiled)
        won = self._classify(sol.status, self._keypoint_errors(sol.residuals), alt.finite).converged
        out = _writable(raw)
        out["iterations"][bad] += sol.iterations
        # the retry's own time (its targets and its solves) is these frames', not every frame's overhead
        out["seconds"][bad] += sol.seconds + max(time.perf_counter() - tic - float(np.sum(sol.seconds)), 0.0) / len(bad)
        take = bad[won]
        for f in _SOLUTION:
            out[f][take] = getattr(sol, f)[won]
        if not len(take):
            return fp, replace(raw, **out)
        arrays = {f: np.array(getattr(fp, f), copy=True) for f in ("params", "T_world_root", "targets",
                                                                    "misregistered")}
        for f in arrays:
            arrays[f][take] = getattr(alt, f)[won]
        return replace(fp, **arrays), replace(raw, **out)

    def _classify(self, status, err, finite):
        return classify_frames(status, err, finite, self.problem_options.error_tolerance, self.options.keypoint_limit)

    def _keypoint_errors(self, residuals: np.ndarray) -> np.ndarray:
        K = len(self.correspondences)
        return np.linalg.norm(residuals[:, :3 * K].reshape(-1, K, 3), axis=2)

    # ------------------------------------------------------------------ mapping
    def map_sequence(self, keypoints, T_world_object=None, *, scale: float | None = None,
                     input_mirror: np.ndarray | None = None) -> SequenceResult:
        """Map (T,21,3) keypoints (warm-started frame after frame). Failed frames are flagged, never copied.

        Keypoints are right-hand form (as :func:`hands.human.load_keypoints` gives them). On a left hand they are
        mirrored first (:mod:`retarget.mapping.sides`): with ``input_mirror`` (the loader's ``mirror`` of a left
        human hand; taken from a HumanKeypoints input) back into the user's frame, else reflected x -> -x (results
        are then in that reflected frame); an object's pose must be in the user's frame of a left human hand."""
        tic = time.perf_counter()
        k = self.side_keypoints(keypoints, input_mirror, T_world_object is not None)
        s = float(scale) if scale is not None else self.resolve_scale(k, T_world_object)
        t_scale = time.perf_counter() - tic
        tic = time.perf_counter()
        fp = self.frame_params(k, s, T_world_object)
        raw = self._solve(fp.params, fp.misregistered)
        fp, raw = self._retry_as_misregistered(k, s, T_world_object, fp, raw)
        # what each frame aimed at, and the whole human hand as scaled (and side-mirrored): for `retarget render`
        extra = dict(targets=fp.targets, human_keypoints=scaled_targets(k, range(21), s))
        if self.contact_targets:
            K = len(self.correspondences)
            robot = fp.targets + raw.residuals[:, :3 * K].reshape(-1, K, 3)
            extra.update(target_shift=np.linalg.norm(fp.targets - fp.capture_targets, axis=2),
                         capture_error=np.linalg.norm(robot - fp.capture_targets, axis=2))
        # built with every field at once (each SequenceResult freezes all its arrays); only the timing comes after
        out = self._assemble(raw, fp.T_world_root, fp.finite, s, k.shape[0], **extra)
        overhead = (time.perf_counter() - tic - float(np.sum(raw.seconds))) / max(k.shape[0], 1)
        seconds = raw.seconds + max(overhead, 0.0)
        return replace(out, seconds=seconds, info={
            **out.info, "scale_seconds": t_scale, "backend": raw.backend,
            "fallback_reason": getattr(self._compiled, "fallback_reason", ""),
            "python_overhead_ms_per_frame": max(overhead, 0.0) * 1e3,
        })

    def map(self, keypoints, T_world_object=None, *, scale: float | None = None) -> MappingResult:
        """Map one (21,3) frame: a one-frame :meth:`map_sequence`, so it starts cold from the initial guess."""
        return self.map_sequence(np.asarray(keypoints)[None] if np.ndim(keypoints) == 2 else keypoints,
                                 T_world_object, scale=scale).frame(0)

    def _assemble(self, raw, T_world_root, finite, scale: float, T: int, **fields) -> SequenceResult:
        """The SequenceResult of a solve, with ``fields`` (its optional fields: targets, ...) set too."""
        hand = self.hand
        n_ind = hand.n_independent
        q_ind = raw.x[:, :n_ind]
        q = hand.coupling.expand(np.where(np.isfinite(q_ind), q_ind, 0.0))  # NaN rows restored below
        q[~np.isfinite(q_ind).all(axis=1)] = np.nan
        wrist = T_world_root.copy()
        if self.problem_options.wrist == "free":
            ok = np.isfinite(raw.x).all(axis=1) & np.isfinite(T_world_root).all(axis=(1, 2))
            wrist[ok] = compose_wrist_poses(T_world_root[ok], raw.x[ok, n_ind:])
        err = self._keypoint_errors(raw.residuals)
        verdict = self._classify(raw.status, err, finite)
        act = None
        if self.spec.actuator_matrix is not None:
            act = q @ self.spec.actuator_matrix.T
        pen = None
        if self.object_parts is not None and self.problem.spheres:
            pen = self._penetration(raw)
        return SequenceResult(
            hand=hand.name, rule=self.rule.name, joint_names=hand.joint_names,
            keypoint_names=tuple(c.keypoint for c in self.correspondences), q=q, q_independent=q_ind,
            actuators=act, T_world_wrist=wrist, keypoint_error=err, converged=verdict.converged, status=verdict.status,
            iterations=raw.iterations, cost=raw.cost, scale=scale, max_penetration=pen,
            converged_mean_only=verdict.converged_mean_only,
            info={"wrist": self.problem_options.wrist, "solver": self.options.solver, "side": self.side,
                  "error_tolerance_mm": self.problem_options.error_tolerance * 1e3,
                  "keypoint_limit_mm": self.options.keypoint_limit * 1e3, **self.morphology.info()},
            seconds=raw.seconds, **fields,
        )

    def _penetration(self, raw) -> np.ndarray:
        """Max sphere penetration depth into the object's convex parts per frame (m, > 0 inside)."""
        names = [g.name for g in self.problem.groups]
        start = sum(g.size for g in self.problem.groups[: names.index("penetration")])
        size = self.problem.groups[names.index("penetration")].size
        # residual = max(0, margin + r − sd): depth = residual − margin where positive
        r = raw.residuals[:, start:start + size]
        depth = np.where(r > 0, r - self.problem_options.penetration_margin, -np.inf).max(axis=1)
        return np.where(np.isfinite(raw.residuals).all(axis=1), np.maximum(depth, 0.0), np.nan)
