"""Hand-object contacts from a hand configuration and an object (mesh + pose), and from MuJoCo contacts.

Method: the surface samples of every collision object of the hand (:mod:`.hand_geometry`, 2 mm spacing by
default) are placed at (q, T_world_wrist); their exact signed distance to the object (:class:`ToolObject`) is
computed; a link touches the object when its closest sample is within ``threshold`` (default 5 mm; negative =
penetrating) of the surface. Each touching link gives ONE contact: the object surface point closest to that
sample, the object's inward normal there (minus the outward face normal) and the link's name. The resolution of
the distance test is the sample spacing: a contact patch smaller than it can be missed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hands.arrays import read_only

from .errors import ValidationInputError
from .hand_geometry import DEFAULT_SAMPLE_SPACING, samples_near_object

DEFAULT_CONTACT_THRESHOLD = 0.005  # m


@dataclass(frozen=True)
class ContactSet:
    """Contacts of one grasp, world frame. ``normals`` point INTO the object (the direction the hand pushes).

    ``distances`` (m,) the signed distance of each link's closest hand sample (negative = penetrating);
    ``hand_points`` that sample. Arrays read-only.
    """

    points: np.ndarray  # (m, 3) on the object surface
    normals: np.ndarray  # (m, 3) inward unit normals
    links: tuple[str, ...]
    geometries: tuple[str, ...]
    distances: np.ndarray  # (m,)
    hand_points: np.ndarray  # (m, 3)
    threshold: float
    sample_spacing: float
    source: str = "geometry"  # or "mujoco"
    min_distance_per_link: dict = field(default_factory=dict)  # every tested link -> closest signed distance (m)

    def __post_init__(self) -> None:
        for name in ("points", "normals", "distances", "hand_points"):
            object.__setattr__(self, name, read_only(getattr(self, name)))

    def __len__(self) -> int:
        return len(self.links)

    def to_dict(self) -> dict:
        return {
            "n_contacts": len(self), "contact_links": list(self.links), "contact_threshold_m": self.threshold,
            "contact_distances_mm": [round(float(d) * 1000, 3) for d in self.distances],
            "contact_source": self.source,
        }


PER_LINK_EXACT = 16


def _by_link(link_id: np.ndarray) -> list[np.ndarray]:
    """The sample indices of each link present, links in order of first appearance (a stable grouping)."""
    order = np.argsort(link_id, kind="stable")
    ids, start = np.unique(link_id[order], return_index=True)
    groups = np.split(order, start[1:])
    return [groups[k] for k in np.argsort([g[0] for g in groups], kind="stable")]


def _link_distances(obj, pts, groups, threshold, T_world_object) -> np.ndarray:
    """Signed distances of the samples: exact where the hull's lower bound allows a contact (≤ ``threshold``) and,
    per link (``groups``: its sample indices), at its ``PER_LINK_EXACT`` samples of smallest lower bound (so
    ``min_distance_per_link`` is an exact sample distance); the hull's lower bound elsewhere (those samples cannot
    be contacts)."""
    lb = obj.hull_lower_bound(pts, T_world_object, level=threshold)  # exact only up to the threshold
    need = lb <= threshold
    far = [sel for sel in groups if not need[sel].any()]
    if far:  # links with no sample within the threshold: their bounds in full (one call), for their nearest samples
        idx = np.concatenate(far)
        full = np.empty(len(pts))
        full[idx] = obj.hull_lower_bound(pts[idx], T_world_object)
        for sel in far:
            need[sel[np.argsort(full[sel])[:PER_LINK_EXACT]]] = True
    sd = lb.copy()
    idx = np.flatnonzero(need)
    if len(idx):
        sd[idx] = obj.signed_distance(pts[idx], T_world_object)
    return sd, need


@dataclass(frozen=True, eq=False)
class NearSamples:
    """The hand's surface samples near the object at one grasp (:func:`near_samples`): ``geo``, ``poses``, the
    object's world box ``lo``/``hi``, ``points`` (S,3), ``gid`` (S,) as :func:`samples_near_object` gives them for
    ``threshold``; ``sd`` (S,) their signed distances, exact where ``exact`` (every sample within ``threshold``, and
    each link's nearest few), a lower bound above ``threshold`` elsewhere. One computation serves a grasp's contact
    and penetration checks (:func:`retarget.validation.report.validate_grasp`)."""

    geo: object
    poses: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    points: np.ndarray
    gid: np.ndarray
    sd: np.ndarray
    exact: np.ndarray
    threshold: float
    sample_spacing: float
    link_id: np.ndarray  # (S,) each sample's link (index into geo.link_names)
    groups: list  # the sample indices of each link present, in order of first appearance (_by_link)


def near_samples(hand, q, T_world_wrist, obj, T_world_object=None, *, threshold: float = DEFAULT_CONTACT_THRESHOLD,
                 sample_spacing: float = DEFAULT_SAMPLE_SPACING) -> NearSamples:
    """The :class:`NearSamples` of a grasp (the distances :func:`find_contacts` needs)."""
    if not (np.isfinite(threshold) and 0 <= threshold <= 0.05):
        raise ValidationInputError(f"contact threshold must be in 0 .. 0.05 m (metres), got {threshold}")
    geo, poses, lo, hi, pts, gid = samples_near_object(hand, q, T_world_wrist, obj, T_world_object, threshold,
                                                       sample_spacing)
    link_id = geo.shape_link[gid]
    groups = _by_link(link_id) if len(pts) else []
    if len(pts):
        sd, exact = _link_distances(obj, pts, groups, threshold, T_world_object)
    else:
        sd, exact = np.zeros(0), np.zeros(0, bool)
    return NearSamples(geo, poses, lo, hi, pts, gid, sd, exact, float(threshold), float(sample_spacing), link_id,
                       groups)


def find_contacts(hand, q, T_world_wrist, obj, T_world_object=None, *, threshold: float = DEFAULT_CONTACT_THRESHOLD,
                  sample_spacing: float = DEFAULT_SAMPLE_SPACING, samples: NearSamples | None = None) -> ContactSet:
    """Contacts between ``hand`` at full joints ``q`` and wrist pose ``T_world_wrist`` and the ToolObject ``obj``
    at ``T_world_object`` (None: the object frame is the world). See the module docstring for the method.
    ``samples``: this grasp's :func:`near_samples` for the same threshold and spacing, if already computed."""
    if samples is None or samples.threshold != threshold or samples.sample_spacing != sample_spacing:
        samples = near_samples(hand, q, T_world_wrist, obj, T_world_object, threshold=threshold,
                               sample_spacing=sample_spacing)
    geo, pts, gid = samples.geo, samples.points, samples.gid
    empty = ContactSet(np.zeros((0, 3)), np.zeros((0, 3)), (), (), np.zeros(0), np.zeros((0, 3)), threshold,
                       sample_spacing)
    if len(pts) == 0:
        return empty
    link_id, groups, sd, exact = samples.link_id, samples.groups, samples.sd, samples.exact
    per_link = {}
    best = []
    for g in groups:
        sel = g[exact[g]]
        j = sel[np.argmin(sd[sel])]
        per_link[geo.link_names[link_id[j]]] = float(sd[j])
        if sd[j] <= threshold:
            best.append(j)
    if not best:
        return ContactSet(empty.points, empty.normals, (), (), empty.distances, empty.hand_points, threshold,
                          sample_spacing, min_distance_per_link=per_link)
    best = np.array(best)
    c, _, _, n_out = obj.closest_points(pts[best], T_world_object)
    n_in = -n_out / np.linalg.norm(n_out, axis=1, keepdims=True)
    return ContactSet(
        points=c, normals=n_in, links=tuple(geo.link_names[link_id[j]] for j in best),
        geometries=tuple(geo.shapes[gid[j]].name for j in best), distances=sd[best], hand_points=pts[best],
        threshold=threshold, sample_spacing=sample_spacing, min_distance_per_link=per_link,
    )


def contacts_from_mujoco(mj_contacts, threshold: float = 0.0) -> ContactSet:
    """A :class:`ContactSet` from MuJoCo contacts (``MujocoContacts`` of :mod:`.mujoco_scene`: points, normals
    from the hand into the object, depths positive when penetrating, links), one contact per MuJoCo contact."""
    pts = np.asarray(mj_contacts.points, dtype=float).reshape(-1, 3)
    nrm = np.asarray(mj_contacts.normals, dtype=float).reshape(-1, 3)
    depth = np.asarray(mj_contacts.depths, dtype=float).reshape(-1)
    return ContactSet(pts, nrm, tuple(mj_contacts.links), tuple(mj_contacts.links), -depth, pts, threshold, 0.0,
                      source="mujoco")
