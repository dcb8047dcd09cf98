"""Robot self-collision: pairs of non-adjacent links whose collision geometries intersect (Coal via Pinocchio).

Pairs tested: every pair of collision objects of ``Hand.collision_model`` except
- objects on the same rigid body (same Pinocchio joint: a link and the links fixed to it);
- parent-child bodies (one body's joint is the other's parent joint): adjacent links touch at their joint by
  design;
- pairs that already intersect at the rest configuration (every independent joint at 0, clipped into its
  limits, coupled joints following) on the model itself: vendor collision meshes overlap at some joints
  (e.g. knuckle and palm), and such a pair would flag every grasp. Both excluded lists are returned, by link
  name, in :class:`SelfCollisionResult` so the choice is visible.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from .errors import ValidationInputError


@dataclass(frozen=True)
class SelfCollisionResult:
    """``pairs``: intersecting (link_a, link_b) pairs at q; ``depths_m`` Coal's penetration depth of each (NaN
    where Coal gives none, e.g. mesh-mesh)."""

    in_collision: bool
    pairs: tuple[tuple[str, str], ...]
    depths_m: tuple[float, ...]
    checked_pairs: int
    excluded_adjacent: tuple[tuple[str, str], ...]
    excluded_at_rest: tuple[tuple[str, str], ...]

    def to_dict(self) -> dict:
        return {
            "self_collision": bool(self.in_collision),
            "self_collision_pairs": [list(p) for p in self.pairs],
            "self_collision_checked_pairs": self.checked_pairs,
            "self_collision_excluded_at_rest": [list(p) for p in self.excluded_at_rest],
        }


def rest_configuration(hand) -> np.ndarray:
    """Every independent joint at 0 clipped into its limits, coupled joints following (clipped)."""
    q_ind = np.clip(0.0, hand.lower_independent, hand.upper_independent)
    return np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)


class SelfCollisionChecker:
    """Collision pairs of one hand, filtered once (see the module docstring); :meth:`check` tests a q."""

    def __init__(self, hand, rest_q: np.ndarray | None = None):
        import pinocchio as pin

        self.hand = hand
        model, gm0 = hand.model, hand.collision_model
        objs = list(gm0.geometryObjects)
        link = [model.frames[g.parentFrame].name for g in objs]
        joint = [int(g.parentJoint) for g in objs]
        parents = list(model.parents)
        adjacent, candidates = set(), []
        for a in range(len(objs)):
            for b in range(a + 1, len(objs)):
                ja, jb = joint[a], joint[b]
                if ja == jb or parents[ja] == jb or parents[jb] == ja:
                    adjacent.add(tuple(sorted((link[a], link[b]))))
                else:
                    candidates.append((a, b))
        gm = gm0.copy()
        gm.removeAllCollisionPairs()
        for a, b in candidates:
            gm.addCollisionPair(pin.CollisionPair(a, b))
        gd = pin.GeometryData(gm)
        q0 = rest_configuration(hand) if rest_q is None else hand.check_q(rest_q)
        pin.computeCollisions(model, hand.model.createData(), gm, gd, q0, False)
        at_rest = [k for k in range(len(candidates)) if gd.collisionResults[k].isCollision()]
        keep = [c for k, c in enumerate(candidates) if k not in set(at_rest)]
        self.excluded_adjacent = tuple(sorted(adjacent))
        self.excluded_at_rest = tuple(sorted({tuple(sorted((link[candidates[k][0]], link[candidates[k][1]])))
                                              for k in at_rest}))
        gm.removeAllCollisionPairs()
        for a, b in keep:
            gm.addCollisionPair(pin.CollisionPair(a, b))
        self._gm, self._gd, self._data = gm, pin.GeometryData(gm), model.createData()
        for req in self._gd.collisionRequests:
            req.enable_contact = True
            req.num_max_contacts = 1
        self._pairs = keep
        self._link = link

    @property
    def n_pairs(self) -> int:
        return len(self._pairs)

    def check(self, q) -> SelfCollisionResult:
        import pinocchio as pin

        q = self.hand.check_q(q)
        if q.ndim != 1:
            raise ValidationInputError(f"self-collision takes one configuration (n,), got shape {q.shape}")
        pin.computeCollisions(self.hand.model, self._data, self._gm, self._gd, q, False)
        found: dict[tuple[str, str], float] = {}
        for k, (a, b) in enumerate(self._pairs):
            res = self._gd.collisionResults[k]
            if res.isCollision():
                key = tuple(sorted((self._link[a], self._link[b])))
                depth = float(res.getContact(0).penetration_depth) if res.numContacts() else float("nan")
                depth = abs(depth) if np.isfinite(depth) else depth
                found[key] = max(found.get(key, 0.0), depth) if np.isfinite(depth) else found.get(key, depth)
        pairs = tuple(sorted(found))
        return SelfCollisionResult(
            in_collision=bool(pairs), pairs=pairs, depths_m=tuple(found[p] for p in pairs),
            checked_pairs=len(self._pairs), excluded_adjacent=self.excluded_adjacent,
            excluded_at_rest=self.excluded_at_rest,
        )


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def self_collision(hand, q) -> SelfCollisionResult:
    """Self-collision of ``hand`` at full joints ``q`` (the filtered pairs are cached per hand)."""
    if hand not in _CACHE:
        _CACHE[hand] = SelfCollisionChecker(hand)
    return _CACHE[hand].check(q)
