"""Human-side grasp metrics: penetration volume of the hand's capsules in an object, self-collision.

Penetration volume (the paper's metric, cm³): the volume of the union of the hand's capsules
(:data:`hands.human.model.CAPSULES`) that lies inside the object, by voxel counting: lattice points of spacing h
inside any capsule and with signed distance < 0 each count h³. With h = 1 mm its error against a Monte Carlo
estimate (the whole hand; a half-space cut through it) is measured in tests/transfer/test_transfer_synthesis.py.

Self-collision of a grasp: the L_self loss of :mod:`hands.human.self_collision`; a grasp *self-collides* when its
deepest finger–finger overlap exceeds :data:`SELF_COLLISION_DEPTH` (1 mm; below that the capsule radii, which are
half the phalanx widths, are within the skin's compliance). The rate over a set of grasps is the fraction that
self-collides.

Simulation displacement (the paper's stability metric): the hand's capsules held fixed, the object free under
gravity in MuJoCo for one second; how far its centre of mass moved (m). A grasp that holds keeps it within
millimetres; a hand sunk into the object pushes it out (contact forces resolve the overlap), one that does not
enclose it lets it fall.
"""
from __future__ import annotations

import numpy as np

from hands.human.model import CAPSULES, HumanHandModel
from hands.human.self_collision import self_collision_loss

SELF_COLLISION_DEPTH = 0.001  # m
SIMULATION_SECONDS = 1.0


def _segment_distance(P: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    u = np.clip((P - a) @ ab / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    return np.linalg.norm(P - (a + u[:, None] * ab), axis=1)


def capsule_penetration_volume(keypoints, sdf, model: HumanHandModel | None = None, scale: float = 1.0,
                               spacing: float = 0.001, bounds=None) -> float:
    """m³ of the hand (capsules on ``keypoints`` (21,3), object frame) inside the object.

    ``sdf``: points (N,3) -> signed distance (N,), negative inside (e.g. ``ToolObject.signed_distance`` or an
    :class:`transfer.objects.SdfGrid`); ``bounds`` (2,3), optional: the object's box (only there can sd be < 0)."""
    model = HumanHandModel() if model is None else model
    kp = np.asarray(keypoints, float).reshape(21, 3)
    radii = model.capsule_radii * scale
    # one global lattice (linear cell ids) so that overlapping capsules count each voxel once; only cells
    # inside the object's box can be inside it
    box = None if bounds is None else np.asarray(bounds, float)
    cells = []
    for (name, a, b, _), r in zip(CAPSULES, radii):
        lo = np.minimum(kp[a], kp[b]) - r
        hi = np.maximum(kp[a], kp[b]) + r
        if box is not None:
            lo, hi = np.maximum(lo, box[0]), np.minimum(hi, box[1])
            if np.any(lo >= hi):
                continue
        i0, i1 = np.floor(lo / spacing).astype(int), np.ceil(hi / spacing).astype(int)
        ax = [np.arange(i0[k], i1[k] + 1) for k in range(3)]
        I = np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1).reshape(-1, 3)
        cells.append(I[_segment_distance(I * spacing, kp[a], kp[b]) <= r])
    if not cells:
        return 0.0
    I = np.concatenate(cells)
    if len(I) == 0:
        return 0.0
    base = I.min(axis=0)
    span = I.max(axis=0) - base + 1
    ids = np.unique(np.ravel_multi_index((I - base).T, span))
    P = (np.stack(np.unravel_index(ids, span), axis=1) + base) * spacing
    sd = np.asarray(sdf(P), float)
    return float(np.sum(sd < 0) * spacing ** 3)


def self_collides(keypoints, scale: float = 1.0) -> bool:
    """Whether the grasp's deepest finger–finger overlap exceeds :data:`SELF_COLLISION_DEPTH`."""
    return bool(self_collision_loss(np.asarray(keypoints, float), scale=scale).max_penetration > SELF_COLLISION_DEPTH)


def simulation_displacement(keypoints, obj, model: HumanHandModel | None = None, scale: float = 1.0, *,
                            seconds: float = SIMULATION_SECONDS, gravity=(0.0, 0.0, -9.81), density: float = 500.0,
                            friction: float = 1.0, timestep: float = 0.002) -> float:
    """Metres the object's centre of mass moves in ``seconds`` under ``gravity`` (object frame = world), the
    hand's capsules on ``keypoints`` (21,3) fixed and the object (a :class:`transfer.objects.ToolObject`, its
    convex parts, ``density`` kg/m³) free; friction μ on every pair. Not finite if the simulation diverged."""
    import mujoco  # deferred: mujoco

    model = HumanHandModel() if model is None else model
    kp = np.asarray(keypoints, float).reshape(21, 3)
    radii = model.capsule_radii * scale
    dec = obj.convex_decomposition()

    def f(xs) -> str:
        return " ".join(f"{float(x):.9g}" for x in xs)

    assets = "".join(
        f'<mesh name="p{i}" vertex="{f(V.ravel())}" face="{" ".join(str(int(i)) for i in F.ravel())}"/>'
        for i, (V, F) in enumerate(dec.parts))
    hand = "".join(
        f'<geom type="capsule" fromto="{f([*kp[a], *kp[b]])}" size="{float(r):.9g}"/>'
        for (_, a, b, _), r in zip(CAPSULES, radii))
    parts = "".join(f'<geom type="mesh" mesh="p{i}" density="{float(density):.9g}"/>' for i in range(len(dec.parts)))
    xml = f"""<mujoco><option timestep="{float(timestep):.9g}" gravity="{f(gravity)}" integrator="implicitfast"
        cone="elliptic" impratio="10"/><default><geom friction="{float(friction):.9g} 0.005 0.0001" condim="4"/></default>
        <asset>{assets}</asset><worldbody>{hand}<body name="object"><freejoint/>{parts}</body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    body = m.body("object").id
    c0 = d.xipos[body].copy()
    for _ in range(int(round(seconds / timestep))):
        mujoco.mj_step(m, d)
    return float(np.linalg.norm(d.xipos[body] - c0))
