"""One call that runs every check of a grasp and returns a :class:`GraspReport`.

Checks: contacts (:mod:`.contacts`), force closure of those contacts (:mod:`.force_closure`, torque reference
= the object's centre of mass), penetration depth and volume (:mod:`.penetration`), self-collision
(:mod:`.self_collision`) and, when asked and importable, the MuJoCo checks of
:func:`retarget.validation.mujoco_checks.run_mujoco_checks` (disturbance, lift, displacement under gravity).

``passed`` = force closure AND max penetration ≤ ``max_penetration_m`` (default 5 mm, the contact threshold)
AND no self-collision AND (the MuJoCo checks passed, when they ran).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from .contacts import DEFAULT_CONTACT_THRESHOLD, ContactSet, find_contacts, near_samples
from .errors import ValidationInputError
from .force_closure import DEFAULT_K, ForceClosureResult, force_closure
from .gravity import unit_gravity_dir
from .hand_geometry import DEFAULT_SAMPLE_SPACING
from .penetration import DEFAULT_VOXEL, PenetrationResult, penetration
from .self_collision import SelfCollisionResult, self_collision

DEFAULT_MU = 0.5  # friction coefficient of the geometric check (UniFucGrasp gives none; rubber on plastic ≈ 0.5)
DEFAULT_MAX_PENETRATION = 0.005  # m


@dataclass(frozen=True)
class GraspReport:
    """Every number of the geometric checks of one grasp, and the MuJoCo report when it ran.

    ``force_closure`` is None when there are no contacts (``fc_verdict`` "no_contacts", not closure).
    ``mujoco`` holds the MuJoCo engineer's ``MujocoReport`` (None when skipped; ``mujoco_skipped`` says why).
    """

    hand: str
    object: str
    frame: int | None
    mu: float
    contacts: ContactSet
    force_closure: ForceClosureResult | None
    penetration: PenetrationResult
    self_collision: SelfCollisionResult
    mujoco: Any  # MujocoReport | None (mujoco_checks loads MuJoCo: not imported here)
    mujoco_skipped: str
    passed: bool
    seconds: float
    max_penetration_m: float = DEFAULT_MAX_PENETRATION
    gravity_dir: tuple[float, float, float] = (0.0, 0.0, -1.0)

    @property
    def is_force_closure(self) -> bool:
        return self.force_closure is not None and self.force_closure.is_force_closure

    @property
    def fc_margin(self) -> float:
        return float("nan") if self.force_closure is None else self.force_closure.margin

    def to_dict(self) -> dict:
        """Plain JSON-ready summary: the issue's fields first, then the diagnostics."""
        fc = self.force_closure
        d: dict[str, Any] = {
            "hand": self.hand,
            "object": self.object,
            "frame": self.frame,
            "passed": bool(self.passed),
            "force_closure": bool(self.is_force_closure),
            "fc_margin": None if fc is None else float(fc.margin),
            "max_penetration_mm": round(self.penetration.max_depth_mm, 4),
            "penetration_volume_cm3": round(self.penetration.volume_cm3, 5),
            "self_collision": bool(self.self_collision.in_collision),
            "gravity_dir": [float(v) for v in self.gravity_dir],
        }
        mj = self.mujoco
        if mj is not None:
            m = mj.to_dict()
            d["mujoco"] = {
                "passed": m["mujoco_passed"],
                "disturbance_passed": m["disturbance_passed"],
                "disturbance_worst_displacement_m": m["disturbance_worst_translation_m"],
                "disturbance_worst_rotation_deg": m["disturbance_worst_rotation_deg"],
                "lift_passed": m["lift_passed"],
                "gravity_displacement_m": m["gravity_displacement_m"],
                "details": m,
            }
        else:
            d["mujoco"] = None
            d["mujoco_skipped"] = self.mujoco_skipped
        d.update({
            "mu": self.mu,
            "fc_verdict": "no_contacts" if fc is None else fc.verdict,
            "fc_status": None if fc is None else fc.status,
            "fc_solver": None if fc is None else fc.solver,
            **self.contacts.to_dict(),
            **{k: v for k, v in self.penetration.to_dict().items() if k not in d},
            **{k: v for k, v in self.self_collision.to_dict().items() if k not in d},
            "max_penetration_allowed_mm": self.max_penetration_m * 1000,
            "seconds": round(self.seconds, 4),
        })
        return d


def check_joint_limits(hand, q, tol: float = 1e-6) -> np.ndarray:
    """q (n,) finite and within the hand's limits (± tol rad/m); raises naming every joint outside."""
    q = hand.check_q(q)
    if q.ndim != 1:
        raise ValidationInputError(f"one grasp configuration q (n,) expected, got shape {q.shape}")
    bad = np.flatnonzero((q < hand.lower - tol) | (q > hand.upper + tol))
    if bad.size:
        items = ", ".join(
            f"{hand.joint_names[i]} = {q[i]:.4f} not in [{hand.lower[i]:.4f}, {hand.upper[i]:.4f}]" for i in bad[:8]
        )
        raise ValidationInputError(
            f"hand pose outside the joint limits of {hand.name}: {items}{' ...' if bad.size > 8 else ''}"
        )
    return q


@dataclass(frozen=True)
class ValidationOptions:
    """The geometric checks' parameters: ``mu`` the friction coefficient, ``k`` the friction cone's edges
    (:mod:`.force_closure`), ``contact_threshold`` (m) the largest gap that counts as a contact (:mod:`.contacts`),
    ``voxel`` (m) the penetration volume's grid (:mod:`.penetration`), ``sample_spacing`` (m) between the hand's
    surface samples, ``max_penetration`` (m) the deepest penetration a passing grasp may have."""

    mu: float = DEFAULT_MU
    k: int = DEFAULT_K
    contact_threshold: float = DEFAULT_CONTACT_THRESHOLD
    voxel: float = DEFAULT_VOXEL
    sample_spacing: float = DEFAULT_SAMPLE_SPACING
    max_penetration: float = DEFAULT_MAX_PENETRATION

    def __post_init__(self) -> None:
        for name in ("mu", "contact_threshold", "voxel", "sample_spacing", "max_penetration"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValidationInputError(f"{name} must be a finite number >= 0, got {v}")


@dataclass(frozen=True)
class MujocoOptions:
    """The MuJoCo checks of :func:`validate_grasp` (:func:`retarget.validation.mujoco_checks.run_mujoco_checks`):
    ``config`` its CheckConfig, ``scene_config`` / ``scene`` the SceneConfig or a compiled GraspScene to reuse,
    ``render_dir`` / ``render_prefix`` where its PNGs go, ``collision`` the convex parts the hand collides with
    instead of the object's own decomposition (a file such as a VHACD, or parts), ``q_pregrasp`` and
    ``approach_dir_world`` the approach."""

    config: Any = None  # CheckConfig | None (mujoco_checks loads MuJoCo: not imported here)
    scene_config: Any = None  # SceneConfig | None
    scene: Any = None  # GraspScene | None
    render_dir: str | Path | None = None
    render_prefix: str = "grasp"
    collision: Any = None
    q_pregrasp: np.ndarray | None = None
    approach_dir_world: np.ndarray | None = None

    def check_kwargs(self) -> dict:
        """The keyword arguments of ``run_mujoco_checks``."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "collision"}


def run_mujoco(hand, q, T_world_wrist, obj, T_world_object, options: MujocoOptions = MujocoOptions()):
    """(MujocoReport | None, reason skipped): the MuJoCo checks when their module is importable."""
    try:
        from .mujoco_checks import run_mujoco_checks  # deferred: mujoco, casadi, scipy
    except ImportError as exc:
        return None, f"MuJoCo checks unavailable: {exc}"
    # the object's own convex parts (ToolObject.convex_decomposition) unless others are given
    target = obj if options.collision is None else options.collision
    T_wo = np.eye(4) if T_world_object is None else T_world_object
    return run_mujoco_checks(hand, q, T_world_wrist, target, T_wo, **options.check_kwargs()), ""


def validate_grasp(
    hand,
    q,
    T_world_wrist,
    obj,
    T_world_object=None,
    *,
    frame: int | None = None,
    options: ValidationOptions = ValidationOptions(),
    mujoco: MujocoOptions | bool = False,
    gravity_dir=None,
) -> GraspReport:
    """Run every check on one grasp: ``hand`` (a Hand) at full joints ``q`` with root-link pose ``T_world_wrist``,
    the ToolObject ``obj`` at ``T_world_object`` (None: object frame = world), with the geometric checks'
    ``options``. ``mujoco``: True or :class:`MujocoOptions` also runs the MuJoCo checks. ``gravity_dir``: the
    direction of gravity in the world frame of the grasp (a 3-vector, normalised; None: (0, 0, −1), or that of
    the MuJoCo options' ``scene_config`` / ``scene``), used by the MuJoCo checks and recorded in the report."""
    t0 = time.perf_counter()
    o = options
    q = check_joint_limits(hand, q)
    mj_options = MujocoOptions() if mujoco is True else (mujoco or None)
    if mj_options is not None:
        g_dir, mj_options = resolve_gravity_dir(gravity_dir, mj_options)
    else:
        g_dir = _unit_or_default(gravity_dir)
    # one set of samples and distances for the contact and the penetration checks
    near = near_samples(hand, q, T_world_wrist, obj, T_world_object, threshold=o.contact_threshold,
                        sample_spacing=o.sample_spacing)
    contacts = find_contacts(hand, q, T_world_wrist, obj, T_world_object, threshold=o.contact_threshold,
                             sample_spacing=o.sample_spacing, samples=near)
    fc = None
    if len(contacts):
        com = obj.center_of_mass if T_world_object is None else (
            np.asarray(T_world_object)[:3, :3] @ obj.center_of_mass + np.asarray(T_world_object)[:3, 3]
        )
        fc = force_closure(contacts.points, contacts.normals, o.mu, o.k, center=com)
    pen = penetration(hand, q, T_world_wrist, obj, T_world_object, voxel=o.voxel, sample_spacing=o.sample_spacing,
                      samples=near)
    sc = self_collision(hand, q)
    mj, skipped = None, "not requested (pass mujoco=True)"
    if mj_options is not None:
        mj, skipped = run_mujoco(hand, q, T_world_wrist, obj, T_world_object, mj_options)
    passed = bool(
        fc is not None and fc.is_force_closure and pen.max_depth_m <= o.max_penetration and not sc.in_collision
        and (mj is None or mj.passed)
    )
    return GraspReport(
        hand=hand.name, object=obj.name, frame=frame, mu=float(o.mu), contacts=contacts, force_closure=fc,
        penetration=pen, self_collision=sc, mujoco=mj, mujoco_skipped=skipped if mj is None else "", passed=passed,
        seconds=time.perf_counter() - t0, max_penetration_m=o.max_penetration, gravity_dir=g_dir,
    )


def _unit_or_default(gravity_dir) -> tuple[float, float, float]:
    if gravity_dir is None:
        return (0.0, 0.0, -1.0)
    return unit_gravity_dir(gravity_dir, "gravity_dir", error=ValidationInputError)


def resolve_gravity_dir(gravity_dir, options: MujocoOptions) -> tuple[tuple[float, float, float], MujocoOptions]:
    """The gravity direction of the MuJoCo checks and ``options`` with it in their ``scene_config`` (unless a
    compiled ``scene`` carries it). Raises when ``gravity_dir`` contradicts the given scene or scene_config."""
    from .mujoco_scene import SceneConfig  # deferred: mujoco, casadi, scipy

    scene, cfg = options.scene, options.scene_config
    have = scene.config if scene is not None else cfg
    if gravity_dir is None:
        return (tuple(have.gravity_dir) if have is not None else (0.0, 0.0, -1.0)), options
    g = _unit_or_default(gravity_dir)
    if have is not None and np.abs(np.subtract(have.gravity_dir, g)).max() > 1e-9:
        raise ValidationInputError(
            f"gravity_dir {list(g)} differs from the MuJoCo scene's {list(have.gravity_dir)}: give one of them"
        )
    if scene is None:
        options = replace(options, scene_config=replace(cfg or SceneConfig(), gravity_dir=g))
    return g, options
