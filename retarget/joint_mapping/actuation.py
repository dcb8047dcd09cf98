"""The coupling matrix C of UniFucGrasp's second stage: robot joints -> actuator commands, and back.

    u = C · q                                   (C: n_act × n_joints, sparse, from the hand description)
    q = A_u · u + b_u,  A_u = A (C A)⁺,  b_u = (I − A_u C) b

with q = A q_ind + b the hand's joint coupling (URDF mimic tags, MuJoCo equalities, the description's
[[coupling]]). C comes from the description's [[actuators]], the MJCF's <actuator> on joints and fixed tendons
(Menagerie Shadow: J0 = J1 + J2), or one actuator per independent joint (Allegro, LEAP).

- Fully determined hands (C A square and invertible: SVH 9 motors, Inspire 6, Allegro and LEAP identity):
  the back map is exact and unique, u -> q -> u and q -> u -> q (for q on the coupling) are identities.
- Underactuated transmissions (C A wide: Shadow's 20 actuators over 24 joints, one tendon per J1+J2 pair): the
  back map gives the minimum-norm joint vector, i.e. J1 = J2 = J0/2; the physical split depends on contact and
  joint stiffness, which the actuator command alone does not fix (``nullity`` says how many such directions).

From joints to actuators, :meth:`Actuation.actuators_from_joints` gives the least-squares actuator vector
u = argmin ‖A_u u + b_u − q‖ (= C q whenever q is on the coupling) and the residual q − (A_u u + b_u): zero when
q satisfies the coupling and the actuators reproduce it, nonzero when q violates a mimic relation (or, for an
underactuated pair, when the pair differs from the equal split).

Actuator ranges: commands outside [lo, hi] (tolerance 1e-9) raise :class:`ActuatorRangeError` naming them, or with
``out_of_range="clip"`` are clipped and flagged in the result.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hands.arrays import read_only
from hands.errors import UnknownNameError

from .errors import ActuatorRangeError, JointMappingError, MappingShapeError

OUT_OF_RANGE = ("raise", "clip")
RANGE_TOL = 1e-9


@dataclass(frozen=True)
class ActuatorCommand:
    """Actuator commands and the joint vector they produce; arrays read-only, batched over leading axes."""

    actuator_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    u: np.ndarray  # (..., n_act) the commands (after clipping, if clipped)
    q: np.ndarray  # (..., n_joints) the joint vector the commands give: A_u u + b_u
    residual: np.ndarray  # (..., n_joints) q_given − q (zeros when the input was u)
    out_of_range: np.ndarray  # (..., n_act) bool: the command was outside its range before clipping
    clipped: bool  # whether clipping changed any command

    def __post_init__(self) -> None:
        for name in ("u", "q", "residual", "out_of_range"):
            object.__setattr__(self, name, read_only(getattr(self, name), None))

    @property
    def max_residual(self) -> np.ndarray:
        """max_j |residual_j| per vector (rad)."""
        return np.abs(self.residual).max(axis=-1)

    @property
    def consistent(self) -> np.ndarray:
        """The actuators reproduce the given joint vector (residual ≤ 1e-9 rad)."""
        return self.max_residual <= 1e-9

    def as_dict(self) -> dict[str, np.ndarray]:
        return {n: self.u[..., i] for i, n in enumerate(self.actuator_names)}


class Actuation:
    """C, its back map and the actuator ranges of one hand (needs ``hand.description``, bound to the hand)."""

    def __init__(self, hand):
        d = hand.description
        if d is None:
            raise JointMappingError(
                f"hand {hand.name!r} has no description, so no actuators: load it with hands.robot.load_hand(...)"
            )
        if tuple(d.joint_names) != tuple(hand.joint_names):
            raise JointMappingError(f"the description of {hand.name!r} is not bound to the hand (bind it first)")
        self.hand = hand
        self.actuator_names: tuple[str, ...] = tuple(d.actuator_names)
        self.joint_names: tuple[str, ...] = tuple(hand.joint_names)
        self.C = read_only(d.C)
        self.range = read_only(d.actuator_range)
        A, b = np.asarray(hand.coupling.A, float), np.asarray(hand.coupling.b, float)
        CA = self.C @ A
        rank = np.linalg.matrix_rank(CA)
        if rank < self.C.shape[0]:
            raise JointMappingError(
                f"the actuators of {hand.name!r} are not independent through the joint coupling (rank of C·A is "
                f"{rank} for {self.C.shape[0]} actuators): two actuators command the same motion"
            )
        self.A_u = read_only(A @ np.linalg.pinv(CA))
        self.b_u = read_only(b - self.A_u @ (self.C @ b))
        self._P = np.linalg.pinv(self.A_u)  # least-squares actuators of a joint vector
        self.nullity = int(hand.n_independent - rank)  # joint directions no actuator commands

    @property
    def n_actuators(self) -> int:
        return len(self.actuator_names)

    @property
    def exact(self) -> bool:
        """True when every joint vector on the coupling has exactly one actuator vector and back (nullity 0)."""
        return self.nullity == 0

    def actuator_index(self, name: str) -> int:
        try:
            return self.actuator_names.index(name)
        except ValueError:
            raise UnknownNameError("actuator", name, self.actuator_names, f"hand {self.hand.name!r}") from None

    # ------------------------------------------------------------------ range
    def check_range(self, u, out_of_range: str = "raise") -> tuple[np.ndarray, np.ndarray]:
        """(u clipped or unchanged, out-of-range mask); ``"raise"`` raises ActuatorRangeError naming them."""
        if out_of_range not in OUT_OF_RANGE:
            raise UnknownNameError("out_of_range mode", out_of_range, OUT_OF_RANGE)
        u = np.asarray(u, float)
        lo, hi = self.range[:, 0], self.range[:, 1]
        bad = (u < lo - RANGE_TOL) | (u > hi + RANGE_TOL)
        if bad.any() and out_of_range == "raise":
            flat = bad.reshape(-1, self.n_actuators)
            uf = u.reshape(-1, self.n_actuators)
            items = []
            for t, a in zip(*np.nonzero(flat)):
                if len(items) == 5:
                    break
                where = f" (vector {t})" if flat.shape[0] > 1 else ""
                items.append(f"{self.actuator_names[a]} = {uf[t, a]:.6g}{where} outside [{lo[a]:.6g}, {hi[a]:.6g}]")
            raise ActuatorRangeError(
                f"{int(bad.sum())} actuator command(s) of {self.hand.name!r} out of range: " + "; ".join(items)
                + ". Use out_of_range='clip' to clip them (flagged in the result)"
            )
        return (np.clip(u, lo, hi) if bad.any() else u), bad

    # ------------------------------------------------------------------ maps
    def _check(self, a, n: int, what: str, names) -> np.ndarray:
        a = np.asarray(a, float)
        if a.shape[-1:] != (n,):
            raise MappingShapeError(f"{what} must end in dimension {n} ({', '.join(names)}), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise MappingShapeError(f"{what} contains NaN or inf")
        return a

    def joints_from_actuators(self, u, out_of_range: str = "raise") -> ActuatorCommand:
        """q = A_u u + b_u for commands u (..., n_act); range-checked first."""
        u = self._check(u, self.n_actuators, "actuator commands", self.actuator_names)
        u_ok, bad = self.check_range(u, out_of_range)
        q = u_ok @ self.A_u.T + self.b_u
        return ActuatorCommand(self.actuator_names, self.joint_names, u_ok, q, np.zeros_like(q), bad, bool(bad.any()))

    def actuators_from_joints(self, q, out_of_range: str = "raise") -> ActuatorCommand:
        """Least-squares commands for joint vectors q (..., n_joints), the joints they give, and the residual."""
        q = self._check(q, len(self.joint_names), "joint vector", self.joint_names)
        u = (q - self.b_u) @ self._P.T
        u_ok, bad = self.check_range(u, out_of_range)
        q_u = u_ok @ self.A_u.T + self.b_u
        return ActuatorCommand(self.actuator_names, self.joint_names, u_ok, q_u, q - q_u, bad, bool(bad.any()))
