"""Robot self-collision: pairs of links whose collision geometries intersect deeper than a tolerance (Coal).

The rule (:class:`SelfCollisionChecker`). Every pair of collision objects of ``Hand.collision_model`` is tested
at q, except pairs excluded once per hand, each list returned by link name so nothing is hidden:

- ``excluded_adjacent``: objects on the same rigid body (a link and the links fixed to it) and parent-child
  bodies (one body's joint is the other's parent joint): adjacent links touch at their joint by design.
- ``excluded_at_rest``: pairs intersecting (at any depth) at the rest configuration (every
  independent joint at 0, clipped into its limits, coupled joints following): vendor collision shapes that
  overlap by construction. A pair that overlaps at every configuration overlaps at rest, so this also covers
  "always in collision" pairs.
- ``excluded_joint_stops``: pairs of links on one kinematic chain (one body is an ancestor of the other, so
  only the joints between them move one against the other) that intersect, at any depth up to
  ``stop_depth_max_m`` (default 5 mm), when ONE independent joint moves from the rest
  configuration to one of its limits. That contact is the joint's own end stop: the parts meet at the vendor's
  limit and the coarse collision primitives overlap there by a few millimetres (LEAP: the ``dip`` and
  ``mcp_joint`` servo boxes overlap 1.5 mm at joint 2's lower limit, up to 3.3 mm with abduction, where the
  vendor's visual meshes touch within 0.6 mm; ``thumb_pip`` and ``palm_lower`` at joint 12's upper limit;
  Shadow: ``thproximal`` runs 0.3 mm clear of ``palm`` and meets it at THJ4's upper limit, 2 mm deep with THJ5
  moved too).
  Each entry names the joint, the limit and the depth there. Not excluded: a same-chain pair that goes deeper
  than ``stop_depth_max_m`` at any single-joint limit (parts passing through each other, e.g. LEAP's
  ``thumb_dip`` 17 mm into ``palm_lower`` at joint 14's upper limit: the pose is not reachable), pairs on
  different fingers (a finger pushed into its neighbour at an abduction limit is a real collision), and pairs
  that need two or more joints moved to collide (a finger curled into the palm).

``depth_tolerance_m`` (default 1 mm): intersections no deeper than it are reported as touching
(``touching_pairs``), not as collisions. The collision primitives approximate the parts to a few millimetres,
so shallower overlaps are below the model's resolution. A pair for which Coal returns no depth counts as
colliding.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import ValidationInputError

DEFAULT_DEPTH_TOLERANCE_M = 1e-3
DEFAULT_STOP_DEPTH_MAX_M = 5e-3

Pair = tuple[str, str]


@dataclass(frozen=True)
class JointStopPair:
    """A same-chain link pair excluded because it intersects when ``joint`` alone moves to its ``limit``."""

    links: Pair
    joint: str
    limit: str  # "lower" | "upper"
    depth_m: float


@dataclass(frozen=True)
class SelfCollisionResult:
    """``pairs``: (link_a, link_b) intersecting deeper than ``depth_tolerance_m`` at q, ``depths_m`` Coal's
    penetration depth of each (the deepest over the links' collision objects; NaN where Coal gives none);
    ``touching_pairs``/``touching_depths_m`` those within the tolerance. The excluded pairs and the rule are
    described in the module docstring."""

    in_collision: bool
    pairs: tuple[Pair, ...]
    depths_m: tuple[float, ...]
    touching_pairs: tuple[Pair, ...]
    touching_depths_m: tuple[float, ...]
    depth_tolerance_m: float
    checked_pairs: int
    excluded_adjacent: tuple[Pair, ...]
    excluded_at_rest: tuple[Pair, ...]
    excluded_joint_stops: tuple[JointStopPair, ...]

    @property
    def max_depth_m(self) -> float:
        return max(self.depths_m, default=0.0)

    def to_dict(self) -> dict:
        return {
            "self_collision": bool(self.in_collision),
            "self_collision_pairs": [list(p) for p in self.pairs],
            "self_collision_depths_mm": [d * 1e3 for d in self.depths_m],
            "self_collision_depth_tolerance_mm": self.depth_tolerance_m * 1e3,
            "self_collision_checked_pairs": self.checked_pairs,
            "self_collision_excluded_at_rest": [list(p) for p in self.excluded_at_rest],
            "self_collision_excluded_joint_stops": [
                {"links": list(s.links), "joint": s.joint, "limit": s.limit, "depth_mm": s.depth_m * 1e3}
                for s in self.excluded_joint_stops
            ],
        }


def rest_configuration(hand) -> np.ndarray:
    """Every independent joint at 0 clipped into its limits, coupled joints following (clipped)."""
    q_ind = np.clip(0.0, hand.lower_independent, hand.upper_independent)
    return np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)


def single_joint_limit_configurations(hand, q_ind_rest: np.ndarray):
    """(independent joint name, "lower"|"upper", full q): the rest pose with one independent joint at a limit.

    Configurations equal to the rest pose (a limit at the rest value) are left out."""
    q_rest = np.clip(hand.coupling.expand(q_ind_rest), hand.lower, hand.upper)
    for i, name in enumerate(hand.coupling.independent_names):
        for label, value in (("lower", hand.lower_independent[i]), ("upper", hand.upper_independent[i])):
            q_ind = np.array(q_ind_rest, dtype=float)
            q_ind[i] = value
            q = np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)
            if not np.allclose(q, q_rest, atol=1e-12):
                yield name, label, q


def _depth_argument(name: str, value, example: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0 or v > 0.02:
        raise ValidationInputError(f"{name} must be a depth in metres in [0, 0.02] (e.g. {example}), got {value!r}")
    return v


class SelfCollisionChecker:
    """Collision pairs of one hand, filtered once (rule in the module docstring); :meth:`check` tests a q.

    ``rest_q``: the rest configuration used for the rest and joint-stop exclusions (default
    :func:`rest_configuration`); ``depth_tolerance_m`` and ``stop_depth_max_m``: see the module docstring."""

    def __init__(self, hand, rest_q: np.ndarray | None = None,
                 depth_tolerance_m: float = DEFAULT_DEPTH_TOLERANCE_M,
                 stop_depth_max_m: float = DEFAULT_STOP_DEPTH_MAX_M):
        tol = _depth_argument("depth_tolerance_m", depth_tolerance_m, "1e-3 for 1 mm")
        stop_max = _depth_argument("stop_depth_max_m", stop_depth_max_m, "5e-3 for 5 mm")
        self.hand, self.depth_tolerance_m = hand, tol
        model = hand.model
        objs = list(hand.collision_model.geometryObjects)
        self._link = [model.frames[g.parentFrame].name for g in objs]
        joint = [int(g.parentJoint) for g in objs]
        parents, supports = list(model.parents), [set(s) for s in model.supports]
        adjacent, candidates, same_chain = set(), [], set()
        for a in range(len(objs)):
            for b in range(a + 1, len(objs)):
                ja, jb = joint[a], joint[b]
                if ja == jb or parents[ja] == jb or parents[jb] == ja:
                    adjacent.add(self._key(a, b))
                else:
                    candidates.append((a, b))
                    if ja in supports[jb] or jb in supports[ja]:
                        same_chain.add((a, b))
        self._gm, self._gd = self._geometry(hand.collision_model, candidates)
        self._data, self._pairs = model.createData(), candidates

        q0 = rest_configuration(hand) if rest_q is None else hand.check_q(rest_q)
        if q0.shape != (hand.n_joints,):
            raise ValidationInputError(f"rest_q must be one configuration ({hand.n_joints},), got shape {q0.shape}")
        q_ind_rest = q0[hand.coupling.independent_index]
        at_rest = {self._key(*self._pairs[k]) for k in self._depths(q0)}
        stops: dict[Pair, JointStopPair] = {}
        too_deep: set[Pair] = set()  # same chain, one joint, but deeper than a stop: a real intrusion
        for jname, label, q in single_joint_limit_configurations(hand, q_ind_rest):
            for k, depth in self._depths(q).items():
                key = self._key(*self._pairs[k])
                if key in at_rest or self._pairs[k] not in same_chain:
                    continue
                if not depth <= stop_max:
                    too_deep.add(key)
                elif key not in stops or depth > stops[key].depth_m:
                    stops[key] = JointStopPair(key, jname, label, depth)
        for key in too_deep:
            stops.pop(key, None)
        keep = [c for c in candidates if self._key(*c) not in at_rest | set(stops)]
        self.excluded_adjacent = tuple(sorted(adjacent))
        self.excluded_at_rest = tuple(sorted(at_rest))
        self.excluded_joint_stops = tuple(stops[k] for k in sorted(stops))
        self._gm, self._gd = self._geometry(hand.collision_model, keep)
        self._pairs = keep

    # ---------------------------------------------------------------------------------------------- internals
    def _key(self, a: int, b: int) -> Pair:
        return tuple(sorted((self._link[a], self._link[b])))

    @staticmethod
    def _geometry(gm0, pairs):
        gm = gm0.copy()
        gm.removeAllCollisionPairs()
        for a, b in pairs:
            gm.addCollisionPair(pin.CollisionPair(a, b))
        gd = pin.GeometryData(gm)
        for req in gd.collisionRequests:
            req.enable_contact = True
            req.num_max_contacts = 1
        return gm, gd

    def _depths(self, q: np.ndarray) -> dict[int, float]:
        """Index into ``self._pairs`` -> penetration depth (NaN: intersecting, depth unknown) of intersecting pairs."""
        pin.computeCollisions(self.hand.model, self._data, self._gm, self._gd, q, False)
        out = {}
        for k in range(len(self._pairs)):
            res = self._gd.collisionResults[k]
            if res.isCollision():
                # Coal's sign convention for penetration_depth changed across versions: the magnitude is the depth
                out[k] = abs(float(res.getContact(0).penetration_depth)) if res.numContacts() else float("nan")
        return out

    # ---------------------------------------------------------------------------------------------- public
    @property
    def n_pairs(self) -> int:
        """Collision-object pairs tested (a link pair counts once per pair of its objects)."""
        return len(self._pairs)

    @property
    def checked_link_pairs(self) -> tuple[Pair, ...]:
        """The (link_a, link_b) pairs tested, sorted: every pair of links with collision geometry minus the
        excluded ones (e.g. for a mapping term that should penalise exactly what this check flags)."""
        return tuple(sorted({self._key(a, b) for a, b in self._pairs}))

    def check(self, q) -> SelfCollisionResult:
        q = self.hand.check_q(q)
        if q.ndim != 1:
            raise ValidationInputError(f"self-collision takes one configuration (n,), got shape {q.shape}")
        deepest: dict[Pair, float] = {}
        for k, depth in self._depths(q).items():
            key = self._key(*self._pairs[k])
            old = deepest.get(key)
            # NaN (depth unknown) wins: it must count as a collision, never be hidden under the tolerance
            deepest[key] = depth if old is None or np.isnan(depth) else (old if np.isnan(old) else max(old, depth))
        hit = sorted(p for p, d in deepest.items() if not d <= self.depth_tolerance_m)
        touch = sorted(p for p, d in deepest.items() if d <= self.depth_tolerance_m)
        return SelfCollisionResult(
            in_collision=bool(hit), pairs=tuple(hit), depths_m=tuple(deepest[p] for p in hit),
            touching_pairs=tuple(touch), touching_depths_m=tuple(deepest[p] for p in touch),
            depth_tolerance_m=self.depth_tolerance_m, checked_pairs=len(self._pairs),
            excluded_adjacent=self.excluded_adjacent, excluded_at_rest=self.excluded_at_rest,
            excluded_joint_stops=self.excluded_joint_stops,
        )


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def self_collision_checker(hand) -> SelfCollisionChecker:
    """The hand's checker with the default rule and tolerance, built once per Hand."""
    if hand not in _CACHE:
        _CACHE[hand] = SelfCollisionChecker(hand)
    return _CACHE[hand]


def self_collision(hand, q) -> SelfCollisionResult:
    """Self-collision of ``hand`` at full joints ``q`` (default rule and tolerance; the filtered pairs are
    cached per hand)."""
    return self_collision_checker(hand).check(q)
