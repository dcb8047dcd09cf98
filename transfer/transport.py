"""Contact transport and refinement: a human grasp on a base tool carried to a target tool of the same class.

1. Align the base to the target (:func:`transfer.alignment.align`): A(p) = s R p + t.
2. The base grasp's contacts: the hand samples (:func:`transfer.hand_fit.hand_samples`) whose capsule surface is
   within ``contact_distance`` of the base (or inside it: captured grasps penetrate), and their closest points on
   the base surface, y_i, carried by A into the target frame.
3. The shape sequence φ_0 … φ_K from the aligned base to the target (:mod:`transfer.interpolation`). At each step
   k = 1 … K the contact points are projected onto φ_k = 0 (Newton steps y ← y − φ ∇φ / ‖∇φ‖²), giving targets
   g_i = y_i + n_i (r_i + ε) for the samples' axis points (n the unit normal ∇φ/‖∇φ‖), and the hand is refined
   (:class:`transfer.hand_fit.HandObjectProblem`: global pose and joint angles, bone lengths fixed; targets,
   touching, penetration of φ_k, L_self, joint limits, a pose prior to the previous step), warm-started from the
   previous step.

Variants (the paper's ablation): ``copy`` (the aligned base grasp, no refinement), ``transfer`` (steps 2–3 without
L_self) and ``transfer+self`` (with it, the default).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from hands.arrays import read_only
from hands.human import fit_hand_model
from hands.human.model import HumanHandModel

from .alignment import Alignment, align
from .errors import TransferError
from .hand_fit import TOUCH_TOLERANCE, FitWeights, HandObjectProblem, exp_so3
from .interaction_maps import InteractionMap, interaction_map
from .interpolation import shape_sequence
from .metrics import capsule_penetration_volume, self_collides

VARIANTS = ("copy", "transfer", "transfer+self")



@dataclass(frozen=True)
class BaseHand:
    """A human hand on the base tool, base-object frame: the model's pose, angles and (fixed) shape."""

    T_object_wrist: np.ndarray
    angles: np.ndarray
    bone_lengths: np.ndarray
    palm_angles: np.ndarray
    keypoints: np.ndarray  # (21,3) the model's keypoints (for a captured grasp: the fitted ones)
    fit_residual: float = 0.0  # m, mean distance of the fitted model to the captured keypoints (0 for a model grasp)

    @classmethod
    def from_grasp(cls, grasp) -> "BaseHand":
        """From a :class:`transfer.grasp_synthesis.HumanGrasp` (or anything with its fields)."""
        return cls(np.asarray(grasp.T_object_wrist), np.asarray(grasp.angles), np.asarray(grasp.bone_lengths),
                   np.asarray(grasp.palm_angles), np.asarray(grasp.keypoints))

    @classmethod
    def from_keypoints(cls, keypoints, T_world_object=None, model: HumanHandModel | None = None) -> "BaseHand":
        """From captured keypoints (21,3) in the world (camera) frame with the base tool's pose: the hand model
        is fitted (:func:`hands.human.fit_hand_model`: bone lengths, palm and angles of this frame)."""
        kp = np.asarray(getattr(keypoints, "positions", keypoints), float)
        if kp.shape != (21, 3):
            raise TransferError(f"a base grasp is one frame of 21 keypoints (21, 3), got {kp.shape}; pick a frame")
        T = np.eye(4) if T_world_object is None else np.asarray(T_world_object, float)
        Tinv = np.linalg.inv(T)
        local = kp @ Tinv[:3, :3].T + Tinv[:3, 3]
        fit = fit_hand_model(local, model, progress=False)
        return cls(fit.T_world_wrist[0], fit.angles[0], fit.bone_lengths, fit.palm_angles, fit.keypoints[0],
                   float(fit.residual[0]))


@dataclass(frozen=True)
class TransferOptions:
    """steps K of the shape sequence; grid spacing (m); ``variant`` (:data:`VARIANTS`); contact_distance (m) for
    the base contacts; ICP refinement and scale of the alignment; the fit's weights and per-step budget."""

    steps: int = 4
    grid_spacing: float = 0.004  # m: the shape sequence's grid (exact within its narrow band, objects.sample_on_grid)
    variant: str = "transfer+self"
    contact_distance: float = 0.006
    icp: bool = True
    scale: bool = False
    # L_self and penetration weigh more than in synthesis: transported targets pull neighbouring fingers together,
    # and a captured hand's contacts (inside the base) crowd onto few surface points; at penetration 10 the DexMV
    # frames 48-51 kept 2 mm (0.3-0.45 cm³) in the bleach bottle, at 50 none (bench/bench_transfer.py)
    weights: FitWeights = FitWeights(pose_prior=0.1, angle_prior=0.01, self_collision=10.0, penetration=50.0)
    max_nfev: int = 60
    progress: bool = False

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise TransferError(f"unknown transfer variant {self.variant!r}; valid: {', '.join(VARIANTS)}")
        if int(self.steps) < 1:
            raise TransferError(f"steps must be >= 1, got {self.steps}")


@dataclass(frozen=True)
class TransferResult:
    """The transferred human grasp on the target tool (target frame, metres). Arrays read-only.

    keypoints (21,3), angles (21,), T_object_wrist (4,4); copy_keypoints (21,3) the aligned base grasp;
    sequence_keypoints (K+1,21,3) the hand at every shape step; contact_samples (names of the hand samples that
    carried contacts), contact_targets (k,3) the transported contact points on the target; contact_map the
    interaction map of the result on the target; alignment. Metrics on the target: penetration_volume (m³),
    max_penetration (m), self_collision (L_self, m), self_collision_depth (m), self_collides, contact_agreement
    (fraction of the transported contacts the hand touches within 4 mm of their point), seconds; per step:
    step_converged (K,), step_reasons.
    """

    variant: str
    keypoints: np.ndarray
    angles: np.ndarray
    T_object_wrist: np.ndarray
    copy_keypoints: np.ndarray
    sequence_keypoints: np.ndarray
    contact_samples: tuple[str, ...]
    contact_targets: np.ndarray
    contact_map: InteractionMap
    alignment: Alignment
    penetration_volume: float
    max_penetration: float
    self_collision: float
    self_collision_depth: float
    self_collides: bool
    contact_agreement: float
    seconds: float
    step_converged: np.ndarray
    step_reasons: tuple[str, ...]
    intent: str = "use"
    diagnostics: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        for n in ("keypoints", "angles", "T_object_wrist", "copy_keypoints", "sequence_keypoints", "contact_targets"):
            object.__setattr__(self, n, read_only(getattr(self, n)))
        object.__setattr__(self, "step_converged", read_only(self.step_converged, bool))

    @property
    def converged(self) -> bool:
        """The refinement on the target itself (the last step) met its tolerances; intermediate shapes get a
        fixed budget each (their status is in ``step_converged``). A copy has nothing to converge."""
        return bool(self.step_converged[-1]) if len(self.step_converged) else True

    def summary_dict(self) -> dict:
        """The JSON keys of ``retarget transfer --json`` (human side)."""
        return {"variant": self.variant, "intent": self.intent, "alignment_residual_mm": self.alignment.residual_mm,
                "alignment_plausible": bool(self.alignment.plausible),
                "penetration_volume_cm3": 1e6 * self.penetration_volume,
                "max_penetration_mm": 1e3 * self.max_penetration, "self_collision": bool(self.self_collides),
                "self_collision_loss_mm": 1e3 * self.self_collision, "contact_agreement": self.contact_agreement,
                "converged": self.converged, "seconds": self.seconds}


def _project(grid, y, iterations: int = 4):
    """Points y (k,3) onto the zero level of the field (Newton along the gradient); (points, unit normals)."""
    for _ in range(iterations):
        v, g = grid.value_and_gradient(y)
        g2 = np.maximum(np.sum(g * g, axis=1), 1e-12)
        y = y - (v / g2)[:, None] * g
    _, g = grid.value_and_gradient(y)
    return y, g / np.maximum(np.linalg.norm(g, axis=1), 1e-12)[:, None]


def _z_of(T: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.concatenate([np.zeros(3), T[:3, 3], angles]), T[:3, :3].copy()


def transfer_grasp(base, target, base_hand: BaseHand, options: TransferOptions = TransferOptions(), *,
                   intent: str = "use", alignment: Alignment | None = None, sequence=None,
                   model: HumanHandModel | None = None) -> TransferResult:
    """Carry ``base_hand`` (on ToolObject ``base``) onto ToolObject ``target`` (module docstring).

    ``alignment`` and ``sequence`` (a :class:`transfer.interpolation.ShapeSequence`) may be passed to reuse them
    across variants."""
    t0 = time.perf_counter()
    model = HumanHandModel() if model is None else model
    al = align(base, target, icp_refine=options.icp, scale=options.scale) if alignment is None else alignment
    seq = shape_sequence(base, target, al, options.steps, options.grid_spacing) if sequence is None else sequence
    L, pa = np.asarray(base_hand.bone_lengths), np.asarray(base_hand.palm_angles)
    scale_hand = model.global_scale_of(L)
    T_tb = np.eye(4)
    T_tb[:3, :3], T_tb[:3, 3] = al.R, al.t
    T_tw = T_tb @ np.asarray(base_hand.T_object_wrist)
    z, R0 = _z_of(T_tw, np.asarray(base_hand.angles))
    target_grid = seq.field(len(seq) - 1)
    final_problem = HandObjectProblem(target_grid, model, bone_lengths=L, palm_angles=pa, scale=scale_hand,
                                      weights=options.weights, use_self_collision=options.variant == "transfer+self",
                                      exact_sdf=target.signed_distance)
    copy_kp = final_problem.keypoints(z, R0)[0]
    # base contacts: samples touching (or inside) the base, and their closest base-surface points
    base_kp = np.asarray(base_hand.keypoints)
    P_b = final_problem.sample_points(final_problem.keypoints(*_z_of(np.asarray(base_hand.T_object_wrist),
                                                                     np.asarray(base_hand.angles)))[0])
    gap_b = base.signed_distance(P_b) - final_problem.radii
    contact_idx = np.flatnonzero(gap_b < options.contact_distance)
    if contact_idx.size == 0:
        raise TransferError(f"the base grasp touches nothing: its closest capsule is {1e3 * gap_b.min():.1f} mm from "
                            f"{base.name} (contacts need < {1e3 * options.contact_distance:.0f} mm); is the tool pose "
                            f"right?")
    y, _, _, _ = base.closest_points(P_b[contact_idx])
    y = al.apply(y)
    seq_kp = [copy_kp]
    step_ok, reasons = [], []
    if options.variant != "copy":
        rng = range(1, len(seq))
        for k in tqdm(rng, desc="transfer steps", disable=not options.progress, leave=False):
            grid = seq.field(k)
            y, n = _project(grid, y)
            last = k == len(seq) - 1
            prob = final_problem if last else HandObjectProblem(
                grid, model, bone_lengths=L, palm_angles=pa, scale=scale_hand, weights=options.weights,
                use_self_collision=options.variant == "transfer+self")
            g = y + n * (prob.radii[contact_idx] + prob.clearance)[:, None]
            # the last step gets a larger budget: a captured hand that starts deep in the base (DexMV: 30 mm) is
            # still settling when the shape reaches the target
            fit = prob.solve(z, R0, contact_idx, targets=(contact_idx, g), theta_ref=z[6:].copy(), z_ref=z.copy(),
                             max_nfev=options.max_nfev * (4 if last else 1))
            z = np.array(fit.z)
            seq_kp.append(np.asarray(fit.keypoints))
            step_ok.append(fit.converged)
            reasons.append(fit.reason)
    else:
        y, _ = _project(target_grid, y)
    kp = final_problem.keypoints(z, R0)[0]
    ev = final_problem.evaluate(z, R0, contact_idx)
    P = final_problem.sample_points(kp)[contact_idx]
    near_target = np.linalg.norm(P - y, axis=1) - final_problem.radii[contact_idx] < 0.01
    agree = float(np.mean((np.abs(np.asarray(ev.contact_gap)) < TOUCH_TOLERANCE) & near_target))
    vol = capsule_penetration_volume(kp, target_grid, model, scale=scale_hand, bounds=target.bounds)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R0 @ exp_so3(z[:3]), z[3:6]
    return TransferResult(
        variant=options.variant, keypoints=kp, angles=z[6:], T_object_wrist=T, copy_keypoints=copy_kp,
        sequence_keypoints=np.stack(seq_kp), contact_samples=tuple(final_problem.sample_names[i] for i in contact_idx),
        contact_targets=y, contact_map=interaction_map(kp, target, model=model), alignment=al,
        penetration_volume=vol, max_penetration=ev.max_penetration, self_collision=ev.self_collision,
        self_collision_depth=ev.self_collision_depth, self_collides=self_collides(kp, scale_hand),
        contact_agreement=agree, seconds=time.perf_counter() - t0, step_converged=np.array(step_ok, bool),
        step_reasons=tuple(reasons), intent=intent,
        diagnostics={"base_contact_gap": gap_b[contact_idx], "z": z, "R0": R0, "n_steps": len(seq) - 1,
                     "base_fit_residual": base_hand.fit_residual, "base_keypoints": base_kp})
