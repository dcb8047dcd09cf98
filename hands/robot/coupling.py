"""Joint coupling: every joint of a hand as an affine function of its independent joints.

q_full = A · q_independent + b. Mimic joints (URDF ``<mimic>``), MuJoCo joint equalities and description
couplings all end up here, so that the rest of the toolkit never sees Pinocchio's own mimic handling (which
raises on the vendor SVH URDF).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..arrays import read_only
from ..errors import CouplingError, InputError, UnknownNameError


@dataclass(frozen=True)
class MimicRelation:
    """q[joint] = multiplier · q[source] + offset (URDF mimic semantics)."""

    joint: str
    source: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True, eq=False)
class Coupling:
    """q_full = A @ q_independent + b, with names for both sides.

    ``A`` is (n_joints, n_independent) and ``b`` (n_joints,), both read-only. Independent joints have a unit
    row in ``A``; coupled joints the multipliers of their (transitively resolved) sources.
    """

    joint_names: tuple[str, ...]
    independent_names: tuple[str, ...]
    A: np.ndarray
    b: np.ndarray

    def __post_init__(self) -> None:
        A, b = np.asarray(self.A, float), np.asarray(self.b, float)
        n, m = len(self.joint_names), len(self.independent_names)
        if A.shape != (n, m) or b.shape != (n,):
            raise CouplingError(f"coupling matrix A must be ({n},{m}) and b ({n},), got {A.shape} and {b.shape}")
        missing = [j for j in self.independent_names if j not in self.joint_names]
        if missing:
            raise UnknownNameError("joint", missing[0], self.joint_names, "the coupling's independent joints")
        object.__setattr__(self, "A", read_only(A))
        object.__setattr__(self, "b", read_only(b))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_independent(self) -> int:
        return len(self.independent_names)

    @property
    def independent_index(self) -> np.ndarray:
        """Positions of the independent joints in ``joint_names``."""
        return np.array([self.joint_names.index(j) for j in self.independent_names], dtype=int)

    @property
    def coupled_names(self) -> tuple[str, ...]:
        ind = set(self.independent_names)
        return tuple(j for j in self.joint_names if j not in ind)

    @property
    def is_identity(self) -> bool:
        return self.n_joints == self.n_independent and not self.coupled_names

    def expand(self, q_independent: np.ndarray) -> np.ndarray:
        """Full joint vector(s) (..., n_joints) from independent ones (..., n_independent)."""
        q = np.asarray(q_independent, dtype=float)
        if q.shape[-1:] != (self.n_independent,):
            raise InputError(
                f"independent joint vector must end in dimension {self.n_independent} "
                f"({', '.join(self.independent_names)}), got shape {q.shape}"
            )
        return q @ self.A.T + self.b

    def reduce(self, q_full: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Least-squares independent vector for full vector(s), and the residual q_full − expand(q_ind).

        A zero residual means ``q_full`` satisfies the coupling exactly.
        """
        q = np.asarray(q_full, dtype=float)
        if q.shape[-1:] != (self.n_joints,):
            raise InputError(f"joint vector must end in dimension {self.n_joints}, got shape {q.shape}")
        rhs = (q - self.b).reshape(-1, self.n_joints).T
        q_ind = np.linalg.lstsq(self.A, rhs, rcond=None)[0].T.reshape(q.shape[:-1] + (self.n_independent,))
        return q_ind, q - self.expand(q_ind)

    def relation_residual(self, q_full: np.ndarray, relation: MimicRelation) -> np.ndarray:
        """q[joint] − (multiplier · q[source] + offset) of full vector(s); zero where the relation holds."""
        q = np.asarray(q_full, dtype=float)
        i, s = self._index(relation.joint), self._index(relation.source)
        return q[..., i] - (relation.multiplier * q[..., s] + relation.offset)

    def _index(self, joint: str) -> int:
        try:
            return self.joint_names.index(joint)
        except ValueError:
            raise UnknownNameError("joint", joint, self.joint_names, "the coupling") from None

    def with_relations(self, relations: Sequence[MimicRelation], where: str = "") -> "Coupling":
        """This coupling with further relations q[joint] = m · q[source] + o merged in.

        A relation on a joint that is already coupled must say the same thing (it is then redundant), otherwise
        it is a conflict (CouplingError). A relation on an independent joint removes it from the independent set:
        its column is substituted by m · (row of source) + o in every row. Works on any Coupling (URDF mimic,
        MuJoCo equalities, hand-made), not only on ones built from relations.
        """
        loc = f" ({where})" if where else ""
        A, b = np.array(self.A), np.array(self.b)
        independent = list(self.independent_names)
        seen: set[str] = set()
        for r in relations:
            for name, role in ((r.joint, "coupled joint"), (r.source, f"source of coupled joint {r.joint!r}")):
                if name not in self.joint_names:
                    raise CouplingError(
                        f"coupling{loc} names {role} {name!r}, which is not a joint of the hand; valid joints: "
                        + ", ".join(self.joint_names)
                    )
            if r.joint == r.source:
                raise CouplingError(f"coupling{loc}: joint {r.joint!r} is coupled to itself")
            if r.joint in seen:
                raise CouplingError(f"coupling{loc}: joint {r.joint!r} has two coupling relations")
            seen.add(r.joint)
            if not (np.isfinite(r.multiplier) and np.isfinite(r.offset)):
                raise CouplingError(f"coupling{loc} of joint {r.joint!r}: multiplier and offset must be finite")
            i, s = self.joint_names.index(r.joint), self.joint_names.index(r.source)
            row_new, off_new = r.multiplier * A[s], r.multiplier * b[s] + r.offset
            if r.joint not in independent:
                if np.allclose(A[i], row_new, atol=1e-12) and abs(b[i] - off_new) <= 1e-12:
                    continue  # redundant with the model's own coupling
                raise CouplingError(
                    f"coupling{loc}: joint {r.joint!r} is already coupled by the model "
                    f"(q = {_affine_text(A[i], b[i], independent)}); the relation "
                    f"q[{r.joint}] = {r.multiplier:g}·q[{r.source}] + {r.offset:g} conflicts with it"
                )
            c = independent.index(r.joint)
            if abs(row_new[c]) > 0:
                raise CouplingError(
                    f"coupling{loc}: joint {r.joint!r} would depend on itself through {r.source!r} (a cycle)"
                )
            # every row's dependence on the removed column now goes through the source's row
            col = A[:, c].copy()
            A = np.delete(A + np.outer(col, row_new), c, axis=1)
            b = b + col * off_new
            independent.pop(c)
        return Coupling(self.joint_names, tuple(independent), A, b)

    @classmethod
    def identity(cls, joint_names: Sequence[str]) -> "Coupling":
        n = len(joint_names)
        return cls(tuple(joint_names), tuple(joint_names), np.eye(n), np.zeros(n))

    @classmethod
    def from_mimic(cls, joint_names: Sequence[str], relations: Sequence[MimicRelation]) -> "Coupling":
        """Resolve mimic relations (possibly chained) into A, b over the non-mimic joints."""
        joint_names = tuple(joint_names)
        by_joint: Mapping[str, MimicRelation] = {}
        for r in relations:
            for name, role in ((r.joint, "mimic joint"), (r.source, f"source of mimic joint {r.joint!r}")):
                if name not in joint_names:
                    raise UnknownNameError("joint", name, joint_names, f"the coupling ({role})")
            if r.joint in by_joint:
                raise CouplingError(f"joint {r.joint!r} has two coupling relations")
            if r.joint == r.source:
                raise CouplingError(f"joint {r.joint!r} mimics itself")
            by_joint[r.joint] = r
        independent = tuple(j for j in joint_names if j not in by_joint)
        col = {j: k for k, j in enumerate(independent)}
        n, m = len(joint_names), len(independent)
        A, b = np.zeros((n, m)), np.zeros(n)

        def resolve(j: str, seen: tuple[str, ...]) -> tuple[np.ndarray, float]:
            if j in col:
                row = np.zeros(m)
                row[col[j]] = 1.0
                return row, 0.0
            if j in seen:
                raise CouplingError(f"mimic relations form a cycle: {' -> '.join(seen + (j,))}")
            r = by_joint[j]
            row, off = resolve(r.source, seen + (j,))
            return r.multiplier * row, r.multiplier * off + r.offset

        for i, j in enumerate(joint_names):
            A[i], b[i] = resolve(j, ())
        return cls(joint_names, independent, A, b)


def _affine_text(row: np.ndarray, off: float, names: Sequence[str]) -> str:
    terms = [f"{c:g}·q[{n}]" for c, n in zip(row, names) if c != 0]
    return " + ".join(terms + ([f"{off:g}"] if off or not terms else []))
