"""MuJoCo grasp scenes: a robot hand whose wrist is welded to a mocap body, and a free object of convex parts.

One :class:`GraspScene` is compiled per (hand, object) and reused for any number of grasps: the grasp (joint
vector ``q``, ``T_world_wrist``, ``T_world_object``) is state, not model, so a batch pays the compile once.

How the scene is composed (every number is a field of :class:`SceneConfig`, stated there):
- Hand from a URDF (a :class:`hands.robot.Hand` loaded from a file or built in, or a ``.urdf`` path) or an
  MJCF file / MJCF Hand (e.g. the Menagerie Shadow ``right_hand.xml``). URDF: compiled by
  :func:`hands.robot.mujoco_compile.compile_urdf` (visuals dropped, ``balanceinertia`` for SVH and Allegro,
  static bodies not fused so link names stay URDF link names, OBJ meshes passed without the texture
  coordinates the vendor Shadow files warn about), whose XML and assets become the scene's MjSpec; mimic
  joints are joint equalities whose polycoef come from ``Hand.coupling`` (q_j = b_j + A_jk q_k), and each
  independent joint gets a position actuator (kp per hand, :data:`KP_PER_HAND`). MJCF: its own actuators,
  tendons and equalities are kept (the Menagerie Shadow couples J1+J2 with tendons).
- The hand's root body (its "wrist") gets a free joint welded stiffly to a mocap body (time constant two
  timesteps): moving the mocap drives the hand with real velocities, so friction carries a held object in the
  lift, and the object's weight cannot push the wrist (the deviation is reported, micrometres). Hand bodies have
  gravity compensation (``gravcomp=1``): gravity acts on the object, not on the fingers' own links.
- Hand-hand contacts (URDF hands, ``self_contacts``): on exactly the link pairs the geometric self-collision
  check tests (:mod:`.self_collision`: not adjacent links, not pairs that overlap at rest or at a joint's own end
  stop), so squeezing cannot press one finger into another; MJCF hands keep no hand-hand contacts.
- Contacts are as stiff as the timestep integrates (solref time constant two timesteps, ``contact_timeconst``):
  MuJoCo's default 0.02 s lets a squeezing finger sink millimetres into the object.
- Object: a free body whose collision is a set of convex parts (:mod:`transfer.parts`; an approximate
  decomposition is grown to contain the scan), with mass and inertia from the parts' volume times a density (or a
  given mass), friction μ on every hand and object geom.
"""
from __future__ import annotations

import os

# The GL backend is chosen when mujoco is first imported; offscreen CPU rendering needs osmesa (no display).
os.environ.setdefault("MUJOCO_GL", "osmesa")

import contextlib
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from hands.arrays import read_only
from hands.errors import UnknownNameError
from hands.robot import Hand, load_urdf
from hands.robot.mujoco_compile import compile_urdf
from hands.robot.urdf import resolve_mesh_path
from hands.transforms import check_transform, matrix_from_quat_wxyz, quat_wxyz_from_matrix
from transfer.parts import ConvexDecomposition, convex_decomposition

from ..errors import RetargetError
from .gravity import unit_gravity_dir
from .self_collision import self_collision_checker


class SimulationError(RetargetError):
    """Base of the MuJoCo checks' errors."""


class SceneInputError(SimulationError, ValueError):
    """Bad input to a MuJoCo scene or check: shapes, NaN, units, poses outside the limits, unknown names."""


class SceneModelError(SimulationError):
    """A hand or object that MuJoCo cannot compile into a scene (or compiles only with warnings, when strict)."""


# Position-actuator stiffness kp (N·m/rad) per vendor hand, matched on the hand's name. Chosen so that the
# squeeze (δ = 0.1 rad beyond the grasp, see mujoco_checks.CheckConfig) asks kp·δ = 0.3-0.5 N·m of each
# joint: about a quarter of the vendors' effort limits (Shadow 2 N·m, Inspire 1, LEAP 0.95, Allegro 10; SVH's
# 1000 is a placeholder), enough to hold ~0.5 kg with μ = 1 between two or more fingers.
KP_PER_HAND: dict[str, float] = {
    "shadow": 4.0,
    "svh": 5.0,
    "schunk": 5.0,
    "allegro": 5.0,
    "inspire": 3.0,
    "leap": 3.0,
}
DEFAULT_KP = 4.0
# Effort limits above this are vendor placeholders (the SVH URDF says 1000 N·m): no force limit then.
EFFORT_PLAUSIBLE_NM = 100.0

HAND_CONTYPE, HAND_CONAFFINITY = 2, 0
HAND_SELF_BIT = 4  # hand-hand contacts (SceneConfig.self_contacts): both contype and conaffinity
OBJECT_CONTYPE, OBJECT_CONAFFINITY = 1, 2
OBJECT_BODY = "grasp_object"
URDF_WORLD_RENAME = "urdf_world_link"
WRIST_MOCAP = "wrist_mocap"
HAND_FREE_JOINT = "hand_root_free"
OBJECT_HOLD = "object_hold"
MAX_TRANSLATION_M = 50.0  # a pose farther than this from the origin is in millimetres


def kp_for_hand(name: str) -> float:
    low = name.lower()
    for key, kp in KP_PER_HAND.items():
        if key in low:
            return kp
    return DEFAULT_KP


@dataclass(frozen=True)
class SceneConfig:
    """Physical constants of a grasp scene (SI units). Every default is the stated choice of this toolkit.

    timestep 2 ms with the implicit-fast integrator and elliptic friction cones (impratio 10, as the Menagerie
    hands use) keeps finger contacts stable; μ = 1.0 (rubber-like pads on plastic; torsional 0.005 m, rolling
    1e-4 m); density 500 kg/m³ (a hollow plastic tool or a part-filled bottle; the YCB mustard bottle's 603 g
    over its 0.68 L hull is 890) unless ``object_mass`` (kg) is given; URDF joints get armature 1e-3 kg·m² and
    damping 0.05 N·m·s/rad where the URDF gives less (URDFs carry no reflected motor inertia, and without it the
    light finger links ring at kp); actuators are critically damped (dampratio 1). ``kp`` (N·m/rad, revolute
    joints) None takes :data:`KP_PER_HAND`; prismatic joints get ``kp_slide`` 500 N/m (2.5 N at a 5 mm squeeze).

    ``gravity_dir``: the direction gravity pulls in, in the world frame of the grasp (the frame of the keypoints,
    ``T_world_wrist`` and ``T_world_object``); any non-zero finite 3-vector, stored normalised. Default
    (0, 0, −1): world z is up. Data in a camera frame (DexMV) gives the camera-frame direction of down here
    instead of being rotated: the scene simulates in the caller's frame with gravity ``gravity`` m/s² along it.
    """

    timestep: float = 0.002
    friction: float = 1.0
    torsional_friction: float = 0.005
    rolling_friction: float = 1e-4
    density: float = 500.0
    object_mass: float | None = None
    kp: float | None = None
    kp_slide: float = 500.0
    joint_armature: float = 1e-3
    joint_damping: float = 0.05
    impratio: float = 10.0
    # Hand-object contacts (the object geoms' priority sets them) and hand-hand ones: time constant (None: 2
    # timesteps, the stiffest MuJoCo integrates stably) and damping ratio. MuJoCo's default 0.02 s lets a
    # squeezing finger sink 3–7 mm into the object; 2 timesteps keeps it under 1 mm (bench/RESULTS.md,
    # "Refinement").
    contact_timeconst: float | None = None
    contact_dampratio: float = 1.0
    contact_solimp: tuple[float, float, float] = (0.9, 0.95, 0.001)
    # Hand links collide with each other on exactly the link pairs the geometric self-collision check tests
    # (retarget.validation.self_collision): a squeeze cannot press one finger into another (URDF hands only).
    self_contacts: bool = True
    gravity: float = 9.81
    gravity_dir: tuple[float, float, float] = (0.0, 0.0, -1.0)
    strict: bool = True
    render_width: int = 640
    render_height: int = 480

    def __post_init__(self) -> None:
        for name in ("timestep", "friction", "density", "gravity", "impratio"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise SceneInputError(f"SceneConfig.{name} must be a positive finite number, got {v!r}")
        if self.timestep > 0.01:
            raise SceneInputError(f"SceneConfig.timestep {self.timestep} s is too coarse for finger contacts (≤ 0.01 s)")
        if self.contact_timeconst is not None and not (np.isfinite(self.contact_timeconst)
                                                       and self.contact_timeconst >= 2 * self.timestep):
            raise SceneInputError(f"SceneConfig.contact_timeconst must be at least 2 timesteps ({2 * self.timestep} s) "
                                  f"or None, got {self.contact_timeconst!r}")
        if not (np.isfinite(self.contact_dampratio) and self.contact_dampratio > 0):
            raise SceneInputError(f"SceneConfig.contact_dampratio must be positive, got {self.contact_dampratio!r}")
        if self.object_mass is not None and not (np.isfinite(self.object_mass) and self.object_mass > 0):
            raise SceneInputError(f"SceneConfig.object_mass must be positive (kg), got {self.object_mass!r}")
        if self.kp is not None and not (np.isfinite(self.kp) and self.kp > 0):
            raise SceneInputError(f"SceneConfig.kp must be positive (N·m/rad), got {self.kp!r}")
        object.__setattr__(self, "gravity_dir", unit_gravity_dir(self.gravity_dir, "SceneConfig.gravity_dir", SceneInputError))

    @property
    def up(self) -> np.ndarray:
        """Unit world vector opposite to gravity."""
        return -np.asarray(self.gravity_dir)

    @property
    def mujoco_solimp(self) -> list[float]:
        """MuJoCo's five solimp numbers of the contacts: ``contact_solimp`` and MuJoCo's default midpoint and power."""
        return [*self.contact_solimp, 0.5, 2.0]

    @property
    def contact_solref(self) -> tuple[float, float]:
        """MuJoCo solref (time constant s, damping ratio) of the hand's contacts, with the object and each other."""
        tc = 2 * self.timestep if self.contact_timeconst is None else self.contact_timeconst
        return float(tc), float(self.contact_dampratio)


def gravity_frame(gravity_dir) -> np.ndarray:
    """R_world_g (3,3): columns x_g, y_g, z_g of the gravity-aligned frame, z_g = −gravity_dir (up).

    x_g is the world axis least parallel to z_g (the first of x, y, z on ties) made orthogonal to z_g
    (Gram–Schmidt), y_g = z_g × x_g. With gravity (0, 0, −1) it is the identity: the world axes.
    """
    z = -np.asarray(unit_gravity_dir(gravity_dir, error=SceneInputError))
    e = np.eye(3)[int(np.argmin(np.abs(z) + 1e-12 * np.arange(3)))]
    x = e - (e @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


@dataclass(frozen=True)
class MujocoContacts:
    """Hand-object contacts of a MuJoCo state, in the world frame.

    ``points`` (k,3) m; ``normals`` (k,3) unit, pointing from the hand into the object (the object's inward
    normal, the direction the hand pushes); ``depths`` (k,) m, positive when penetrating; ``normal_forces`` (k,)
    N; ``links`` the hand body (URDF link) of each contact. Arrays read-only.
    """

    points: np.ndarray
    normals: np.ndarray
    depths: np.ndarray
    normal_forces: np.ndarray
    links: tuple[str, ...]

    @property
    def count(self) -> int:
        return len(self.links)

    @property
    def touching_links(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.links)))


@contextlib.contextmanager
def capture_mujoco_warnings():
    """Collect what MuJoCo warns while compiling: Python warnings from the bindings and mju_warning messages."""
    collected: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda msg: collected.append(str(msg)))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield collected
        collected.extend(str(w.message) for w in caught)
    finally:
        mujoco.set_mju_user_warning(previous)


# ---------------------------------------------------------------------------------------------------- hands
@dataclass
class _HandPart:
    spec: mujoco.MjSpec
    kind: str  # "urdf" | "mjcf"
    name: str
    source: str
    root_body: str
    joint_names: tuple[str, ...]


def _urdf_efforts(root: ET.Element) -> dict[str, float]:
    out = {}
    for j in root.findall("joint"):
        lim = j.find("limit")
        if lim is not None and lim.get("effort") is not None:
            out[j.get("name")] = float(lim.get("effort"))
    return out


def _urdf_text(hand: Hand) -> tuple[str, Path, list[Path]]:
    """(URDF XML, folder for relative paths, package dirs) of a Hand loaded from a URDF file or built in."""
    src = Path(hand.source) if hand.source and hand.source != "<xml>" else None
    if src is None:
        try:
            from hands.robot import builtin
        except ImportError:
            builtin = None
        if builtin is not None and hand.name in builtin.BUILTIN_NAMES:
            return builtin.urdf_xml(hand.name, hand.side), Path.cwd(), []
    if src is None or not src.is_file():
        raise SceneInputError(
            f"hand {hand.name!r} was not loaded from a URDF file (source {hand.source!r}); MuJoCo scenes are "
            "built from the file: load it with hands.robot.load_urdf(path)"
        )
    base = src.parent
    return src.read_text(), base, [*map(Path, getattr(hand, "package_dirs", ())), base, base.parent]


def _hand_from_urdf(hand: Hand, cfg: SceneConfig) -> _HandPart:
    text, base, pkg = _urdf_text(hand)
    root = ET.fromstring(text)
    for el in root.iter("mesh"):
        # Absolute paths: the compiler below reads an XML string, which has no folder of its own.
        cands = resolve_mesh_path(el.get("filename", ""), base, pkg)
        found = next((c for c in cands if c.is_file()), None)
        if found is not None:
            el.set("filename", str(found.resolve()))
    efforts = _urdf_efforts(root)
    root_body = hand.root_link
    if root_body == "world":
        # MuJoCo's URDF import merges a link named "world" into its world body, which would leave the hand
        # with no single body to hold; renamed, it stays the hand's root (the Shadow URDF has one).
        root_body = URDF_WORLD_RENAME
        for el in root.iter():
            if el.tag in ("link", "parent", "child"):
                for attr in ("name", "link"):
                    if el.get(attr) == "world":
                        el.set(attr, root_body)
    # hands.robot.mujoco_compile does the URDF -> MuJoCo part (visuals dropped, balanceinertia, no fused
    # bodies, meshes as in-memory assets without texture coordinates); its XML and assets become our spec.
    try:
        mh = compile_urdf(xml=ET.tostring(root, encoding="unicode"), joint_names=hand.joint_names)
    except Exception as exc:  # ModelError / InputError of hands: re-raised as this package's error
        raise SceneModelError(f"{hand.source or hand.name}: {exc}") from None
    spec = mujoco.MjSpec.from_string(mh.xml, assets=dict(mh.assets))
    # The <visual> elements are already gone; discarding at compile would also drop the object's visual mesh.
    spec.compiler.discardvisual = False
    urdf_path = hand.source or hand.name
    mj_joints = {j.name: j for j in spec.joints}
    missing = [n for n in hand.joint_names if n not in mj_joints]
    if missing:
        raise SceneModelError(f"{urdf_path}: MuJoCo's URDF import lacks joints {missing} that the Hand has")
    for j in spec.joints:
        j.armature = max(j.armature, cfg.joint_armature)
        damping = np.array(j.damping, dtype=float)  # MuJoCo 4: [linear, ...] coefficients
        damping[0] = max(damping[0], cfg.joint_damping)
        j.damping = damping.tolist()
    # The coupling is the toolkit's one source of truth for mimic joints, so MuJoCo's own mimic parse is
    # replaced by equalities built from it.
    for e in list(spec.equalities):
        spec.delete(e)
    C = hand.coupling
    ind_index = {n: k for k, n in enumerate(C.independent_names)}
    for i, jname in enumerate(C.joint_names):
        if jname in ind_index:
            continue
        row = C.A[i]
        nz = np.flatnonzero(np.abs(row) > 1e-12)
        if len(nz) == 0:
            # A coupled joint with no source is fixed at b_j: an equality against nothing.
            spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=jname, data=_polycoef(C.b[i], 0.0))
            continue
        if len(nz) > 1:
            raise SceneModelError(
                f"{hand.name}: joint {jname!r} depends on several independent joints "
                f"{[C.independent_names[k] for k in nz]}; MuJoCo joint equalities take one source"
            )
        k = int(nz[0])
        # Mimic joints are rigid gear/linkage couplings: as stiff as the timestep allows (2 steps), not
        # MuJoCo's default 20 ms spring, which lets a coupled finger lag millimetres behind under load.
        spec.add_equality(
            name=f"couple_{jname}", type=mujoco.mjtEq.mjEQ_JOINT, name1=jname, name2=C.independent_names[k],
            data=_polycoef(C.b[i], row[k]), solref=[2 * cfg.timestep, 1.0],
        )
    kp = cfg.kp if cfg.kp is not None else kp_for_hand(hand.name)
    for jname in C.independent_names:
        j = mj_joints[jname]
        a = spec.add_actuator(name=f"act_{jname}", target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=cfg.kp_slide if j.type == mujoco.mjtJoint.mjJNT_SLIDE else kp, dampratio=1.0)
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE  # squeeze targets may lie beyond the joint limit
        eff = efforts.get(jname, 0.0)
        if 0 < eff <= EFFORT_PLAUSIBLE_NM:
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.forcerange = [-eff, eff]
    if spec.body(root_body) is None:
        raise SceneModelError(f"{urdf_path}: root link {root_body!r} is not a MuJoCo body")
    return _HandPart(spec, "urdf", hand.name, str(urdf_path), root_body, tuple(hand.joint_names))


def _polycoef(b: float, a: float) -> list[float]:
    data = np.zeros(mujoco.mjNEQDATA)
    data[:5] = [b, a, 0.0, 0.0, 0.0]
    return data.tolist()


def _hand_from_mjcf(path: Path) -> _HandPart:
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise SceneModelError(f"MuJoCo cannot parse {path}: {exc}") from None
    tops = [b for b in spec.worldbody.bodies]
    if len(tops) != 1:
        raise SceneModelError(
            f"{path}: expected one hand body under <worldbody>, found {[b.name for b in tops]}; give the hand-only "
            "file (e.g. right_hand.xml, not scene_right.xml)"
        )
    for k in list(spec.keys):
        spec.delete(k)  # keyframes have the hand's qpos size, which the object's free joint changes
    joint_names = tuple(j.name for j in spec.joints)
    return _HandPart(spec, "mjcf", spec.modelname or path.stem, str(path), tops[0].name, joint_names)


def _hand_part(hand: Hand | str | Path, cfg: SceneConfig) -> tuple[_HandPart, Hand | None]:
    """The hand's MuJoCo spec and the Hand it belongs to (None for an MJCF path given without a Hand)."""
    if isinstance(hand, Hand):
        if getattr(hand, "source_format", "") == "mjcf":
            part = _hand_from_mjcf(Path(hand.source))
            part.joint_names = tuple(hand.joint_names)
            return part, hand
        return _hand_from_urdf(hand, cfg), hand
    p = Path(hand)
    if not p.is_file():
        raise SceneInputError(f"hand model file not found: {p} (give a Hand, a .urdf or an MJCF .xml path)")
    head = p.read_text(errors="replace")[:4000]
    if p.suffix.lower() == ".urdf" or (p.suffix.lower() == ".xml" and "<robot" in head and "<mujoco" not in head):
        h = load_urdf(p, check_visual=False)
        return _hand_from_urdf(h, cfg), h
    if p.suffix.lower() == ".xml":
        return _hand_from_mjcf(p), None
    raise SceneInputError(f"unknown hand model type {p.suffix!r} of {p}; valid: .urdf, .xml (MJCF)")


def _subtree(body) -> list:
    out = [body]
    for child in body.bodies:
        out += _subtree(child)
    return out


# ---------------------------------------------------------------------------------------------------- scene
class GraspScene:
    """A compiled hand + object scene; grasps are set as state. Build with :func:`build_scene`.

    Attributes: ``model``, ``data`` (MuJoCo), ``joint_names`` (the full hand joint vector order: the Hand's for
    URDF hands, the MJCF's joint order otherwise), ``lower``/``upper`` joint limits, ``hand_name``, ``kind``
    ("urdf"/"mjcf"), ``object`` (:class:`ConvexDecomposition`), ``object_mass`` (kg), ``kp`` (URDF hands),
    ``compile_warnings`` (what MuJoCo said while compiling; empty for the shipped hands), ``config``.
    """

    def __init__(self, part: _HandPart, obj: ConvexDecomposition, cfg: SceneConfig, hand: Hand | None):
        self.config = cfg
        self.kind, self.hand_name, self.source = part.kind, part.name, part.source
        self.hand = hand
        self.object = obj
        self.kp = (cfg.kp if cfg.kp is not None else kp_for_hand(part.name)) if part.kind == "urdf" else None
        spec = part.spec
        root = spec.body(part.root_body)
        if len(root.joints) != 0:
            raise SceneModelError(f"{part.source}: the root body {part.root_body!r} has joints; it must be fixed")
        hand_bodies = _subtree(root)
        # The wrist is welded to a mocap body rather than being the mocap body: a mocap body teleports with zero
        # velocity, so friction would never drag a held object along in the lift; a free root welded stiffly
        # (time constant 2 timesteps) moves with real velocities and still cannot be pushed by the object.
        root.add_freejoint(name=HAND_FREE_JOINT)
        spec.worldbody.add_body(name=WRIST_MOCAP, mocap=True)
        weld = np.zeros(mujoco.mjNEQDATA)
        weld[6] = 1.0  # relpose: identity (anchor 0, relpos 0, relquat 1 0 0 0)
        weld[10] = 1.0  # torquescale
        spec.add_equality(
            name="wrist_weld", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY, name1=WRIST_MOCAP,
            name2=part.root_body, data=weld.tolist(), solref=[2 * cfg.timestep, 1.0],
        )
        self_bits = HAND_SELF_BIT if cfg.self_contacts and hand is not None and part.kind == "urdf" else 0
        for b in hand_bodies:
            b.gravcomp = 1.0
            for g in b.geoms:
                if g.contype or g.conaffinity:
                    g.contype, g.conaffinity = HAND_CONTYPE | self_bits, HAND_CONAFFINITY | self_bits
                    g.friction = [cfg.friction, cfg.torsional_friction, cfg.rolling_friction]
                    g.solref, g.solimp = list(cfg.contact_solref), cfg.mujoco_solimp
        if self_bits:
            self._exclude_unchecked_pairs(spec, hand_bodies, hand, part.root_body)
        self._add_object(spec, obj, cfg)
        # Holds the object where it is while the hand closes (inactive until hold_object(True)): see there.
        spec.add_equality(
            name=OBJECT_HOLD, type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY, name1=OBJECT_BODY,
            active=False, solref=[2 * cfg.timestep, 1.0],
        )
        spec.option.timestep = cfg.timestep
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = cfg.impratio
        spec.option.gravity = (cfg.gravity * np.asarray(cfg.gravity_dir)).tolist()
        spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, cfg.render_width)
        spec.visual.global_.offheight = max(spec.visual.global_.offheight, cfg.render_height)
        g_dir = np.asarray(cfg.gravity_dir)
        spec.worldbody.add_light(  # from above: renders are lit the same in any world frame
            pos=(-2.0 * g_dir).tolist(), dir=g_dir.tolist(), type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
            castshadow=False,
        )
        spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
        spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
        with capture_mujoco_warnings() as msgs:
            try:
                self.model = spec.compile()
            except ValueError as exc:
                raise SceneModelError(f"MuJoCo cannot compile the scene of {part.source}: {exc}") from None
        self.compile_warnings: tuple[str, ...] = tuple(msgs)
        if msgs and cfg.strict:
            raise SceneModelError(f"MuJoCo warned while compiling the scene of {part.source}: {msgs}")
        self.spec = spec
        m = self.model
        self.data = mujoco.MjData(m)
        self._scratch = mujoco.MjData(m)
        self.joint_names = part.joint_names
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.joint_names]
        if min(jids) < 0:
            raise SceneModelError(f"joints missing after compile: {[n for n, i in zip(self.joint_names, jids) if i < 0]}")
        self._jid = np.array(jids)
        self._qadr = m.jnt_qposadr[self._jid].copy()
        self._dadr = m.jnt_dofadr[self._jid].copy()
        self._is_slide = m.jnt_type[self._jid] == mujoco.mjtJoint.mjJNT_SLIDE
        if hand is not None:
            self.lower, self.upper = read_only(hand.lower), read_only(hand.upper)
        else:
            rng = m.jnt_range[self._jid]
            lim = m.jnt_limited[self._jid].astype(bool)
            self.lower = read_only(np.where(lim, rng[:, 0], -np.inf))
            self.upper = read_only(np.where(lim, rng[:, 1], np.inf))
        self._root_bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, part.root_body)
        self._mocap = int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, WRIST_MOCAP)])
        fj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, HAND_FREE_JOINT)
        self._root_qadr, self._root_dadr = int(m.jnt_qposadr[fj]), int(m.jnt_dofadr[fj])
        self._obj_bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, OBJECT_BODY)
        self._obj_jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, OBJECT_BODY + "_free")
        self._obj_qadr = int(m.jnt_qposadr[self._obj_jid])
        self._obj_dadr = int(m.jnt_dofadr[self._obj_jid])
        self.object_mass = float(m.body_mass[self._obj_bid])
        self._hold_eq = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, OBJECT_HOLD)
        hand_bids = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b.name) for b in hand_bodies}
        self._hand_geom = np.array([m.geom_bodyid[g] in hand_bids for g in range(m.ngeom)])
        self._obj_geom = m.geom_bodyid == self._obj_bid
        self.actuator_names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(m.nu))
        self.hand_root = part.root_body
        # Hand link name <-> MuJoCo body name (only the renamed URDF "world" link differs).
        self._body_of_link = {"world": URDF_WORLD_RENAME} if part.root_body == URDF_WORLD_RENAME else {}
        self._link_of_body = {v: k for k, v in self._body_of_link.items()}

    # ------------------------------------------------------------------------------------------ building
    @staticmethod
    def _exclude_unchecked_pairs(spec: mujoco.MjSpec, bodies: list, hand: Hand, root_body: str) -> None:
        """MuJoCo excludes for every pair of hand bodies with geoms that the self-collision check does not test
        (adjacent, overlapping at rest, joint end stops): those touch by design."""
        checked = set(self_collision_checker(hand).checked_link_pairs)
        named = [(b.name, hand.root_link if b.name == root_body else b.name) for b in bodies
                 if any(g.contype for g in b.geoms)]
        for i, (body_a, link_a) in enumerate(named):
            for body_b, link_b in named[i + 1:]:
                if tuple(sorted((link_a, link_b))) not in checked:
                    spec.add_exclude(bodyname1=body_a, bodyname2=body_b)

    @staticmethod
    def _add_object(spec: mujoco.MjSpec, obj: ConvexDecomposition, cfg: SceneConfig) -> None:
        mass = cfg.object_mass if cfg.object_mass is not None else cfg.density * obj.volume_m3
        density = mass / obj.volume_m3
        body = spec.worldbody.add_body(name=OBJECT_BODY)
        body.add_freejoint(name=OBJECT_BODY + "_free")
        body.explicitinertial = True
        body.mass = mass
        body.ipos = obj.com_object.tolist()
        I = obj.inertia_per_density * density
        body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        for k, (V, F) in enumerate(obj.parts):
            mesh = spec.add_mesh(name=f"{OBJECT_BODY}_part{k}")
            mesh.uservert = V.ravel().tolist()
            mesh.userface = F.ravel().tolist()
            # Inertia is given explicitly above; "convex" keeps MuJoCo from judging thin parts' volumes.
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
            body.add_geom(
                name=f"{OBJECT_BODY}_part{k}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name,
                contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY, condim=4, priority=1,
                friction=[cfg.friction, cfg.torsional_friction, cfg.rolling_friction],
                solref=list(cfg.contact_solref), solimp=cfg.mujoco_solimp,
                rgba=[0.85, 0.65, 0.1, 1.0 if obj.visual is None else 0.0], group=3 if obj.visual else 0,
            )
        if obj.visual is not None:
            V, F = obj.visual
            mesh = spec.add_mesh(name=f"{OBJECT_BODY}_visual")
            mesh.uservert = V.ravel().tolist()
            mesh.userface = F.ravel().tolist()
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # scans are not watertight
            body.add_geom(
                name=f"{OBJECT_BODY}_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, contype=0,
                conaffinity=0, group=2, rgba=[0.9, 0.75, 0.1, 1.0],
            )

    # ------------------------------------------------------------------------------------------ inputs
    def check_q(self, q, name: str = "q", *, limits: bool = True) -> np.ndarray:
        """q (n,) in ``joint_names`` order, finite and (``limits``) within the joint limits (1e-6 slack)."""
        q = np.asarray(q, dtype=float)
        n = len(self.joint_names)
        if q.shape != (n,):
            raise SceneInputError(
                f"{name} must have shape ({n},) (joints of {self.hand_name}: {', '.join(self.joint_names)}), "
                f"got {q.shape}"
            )
        if not np.all(np.isfinite(q)):
            raise SceneInputError(f"{name} contains NaN or inf")
        if limits:
            bad = np.flatnonzero((q < self.lower - 1e-6) | (q > self.upper + 1e-6))
            if len(bad):
                desc = ", ".join(
                    f"{self.joint_names[i]}={q[i]:.4f} not in [{self.lower[i]:.4f}, {self.upper[i]:.4f}]" for i in bad
                )
                raise SceneInputError(f"{name} is outside the joint limits of {self.hand_name}: {desc}")
        return q

    # ------------------------------------------------------------------------------------------ state
    def set_T_world_wrist(self, T_world_wrist: np.ndarray, *, move_hand: bool = True) -> None:
        """Set the mocap (wrist target) to T_world_wrist and, with ``move_hand``, the hand's root there too."""
        T = check_transform(T_world_wrist, "T_world_wrist", error=SceneInputError,
                            max_translation_m=MAX_TRANSLATION_M)
        quat = quat_wxyz_from_matrix(T[:3, :3])
        self.data.mocap_pos[self._mocap] = T[:3, 3]
        self.data.mocap_quat[self._mocap] = quat
        if move_hand:
            a = self._root_qadr
            self.data.qpos[a:a + 3] = T[:3, 3]
            self.data.qpos[a + 3:a + 7] = quat
            self.data.qvel[self._root_dadr:self._root_dadr + 6] = 0.0

    def T_world_wrist_target(self) -> np.ndarray:
        """T_world_mocap: where the weld holds the wrist."""
        T = np.eye(4)
        T[:3, 3] = self.data.mocap_pos[self._mocap]
        T[:3, :3] = matrix_from_quat_wxyz(self.data.mocap_quat[self._mocap])
        return T

    def T_world_wrist(self) -> np.ndarray:
        """The simulated hand root's pose (after mj_forward / mj_step)."""
        return self._T_world_body(self._root_bid)

    def _T_world_body(self, bid: int) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[bid].reshape(3, 3)
        T[:3, 3] = self.data.xpos[bid]
        return T

    def set_T_world_object(self, T_world_object: np.ndarray) -> None:
        T = check_transform(T_world_object, "T_world_object", error=SceneInputError,
                            max_translation_m=MAX_TRANSLATION_M)
        a = self._obj_qadr
        self.data.qpos[a:a + 3] = T[:3, 3]
        self.data.qpos[a + 3:a + 7] = quat_wxyz_from_matrix(T[:3, :3])
        self.data.qvel[self._obj_dadr:self._obj_dadr + 6] = 0.0

    def set_hand_q(self, q: np.ndarray) -> None:
        self.data.qpos[self._qadr] = self.check_q(q, limits=False)
        self.data.qvel[self._dadr] = 0.0

    def hand_q(self) -> np.ndarray:
        return self.data.qpos[self._qadr].copy()

    def reset(self, q: np.ndarray, T_world_wrist: np.ndarray, T_world_object: np.ndarray) -> None:
        """Zero state; hand at q (actuator targets at q) and the wrist and object at their poses; forward."""
        mujoco.mj_resetData(self.model, self.data)
        self._place(q, T_world_wrist, T_world_object)
        self.data.ctrl[:] = self.actuator_targets(q)
        self.set_gravity(False)
        mujoco.mj_forward(self.model, self.data)

    def _place(self, q: np.ndarray, T_world_wrist: np.ndarray, T_world_object: np.ndarray) -> None:
        self.set_hand_q(q)
        self.set_T_world_wrist(T_world_wrist)
        self.set_T_world_object(T_world_object)

    def actuator_targets(self, q: np.ndarray) -> np.ndarray:
        """The actuator lengths (position targets) that hold the hand at q: q of independent joints for URDF
        hands, joint or tendon lengths through each actuator's transmission for MJCF hands."""
        s = self._scratch
        s.qpos[:] = self.model.qpos0
        s.qpos[self._qadr] = q
        mujoco.mj_kinematics(self.model, s)
        mujoco.mj_comPos(self.model, s)
        mujoco.mj_tendon(self.model, s)
        mujoco.mj_transmission(self.model, s)
        return s.actuator_length.copy()

    def set_gravity(self, on: bool) -> None:
        """Gravity ``config.gravity`` m/s² along ``config.gravity_dir`` (world frame) on, or zero."""
        g = self.config.gravity * np.asarray(self.config.gravity_dir)
        self.model.opt.gravity[:] = g if on else 0.0

    @property
    def up(self) -> np.ndarray:
        """Unit world vector opposite to gravity (``-config.gravity_dir``)."""
        return self.config.up

    def T_world_object(self) -> np.ndarray:
        """The simulated object's pose (its body frame, the mesh's frame)."""
        return self._T_world_body(self._obj_bid)

    def hold_object(self, on: bool) -> None:
        """Weld the object to the world at its current pose (on) or release it (off).

        While the hand closes, the object is held as a table and its own inertia hold a real one: a floating
        object without gravity would otherwise be pushed away by whichever finger touches first, before the
        opposing fingers arrive. Released, the closed hand alone must hold it (the checks start after release).
        """
        if on:
            mujoco.mj_kinematics(self.model, self.data)
            R = self.data.xmat[self._obj_bid].reshape(3, 3)
            p = self.data.xpos[self._obj_bid]
            quat = self.data.xquat[self._obj_bid].copy()
            quat[1:] *= -1.0
            # MuJoCo's weld relpose is the pose of body2 (the world) in body1's frame: T_world_object⁻¹.
            data = np.zeros(mujoco.mjNEQDATA)
            data[3:6], data[6:10], data[10] = -R.T @ p, quat, 1.0  # anchor 0, relpos, relquat, torquescale
            self.model.eq_data[self._hold_eq] = data
        self.data.eq_active[self._hold_eq] = 1 if on else 0

    def object_com(self) -> np.ndarray:
        return self.data.xipos[self._obj_bid].copy()

    def apply_object_force(self, f_world: np.ndarray | None) -> None:
        """External force (N) at the object's centre of mass, world axes; None clears it."""
        self.data.xfrc_applied[self._obj_bid] = 0.0
        if f_world is not None:
            self.data.xfrc_applied[self._obj_bid, :3] = f_world

    def T_world_bodies(self, names: Sequence[str]) -> np.ndarray:
        """T_world_body (k,4,4) of named bodies (URDF links) in the current state."""
        out = np.tile(np.eye(4), (len(names), 1, 1))
        for k, n in enumerate(names):
            bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, self._body_of_link.get(n, n))
            if bid < 0:
                valid = [self.model.body(i).name for i in range(self.model.nbody)]
                raise UnknownNameError("body", n, valid, f"the MuJoCo scene of {self.hand_name}")
            out[k] = self._T_world_body(bid)
        return out

    def hand_object_contacts(self):
        """(index in data.contact, the contact, +1/−1: its frame's normal points from the hand / from the object,
        the hand geom) of every hand-object contact in the data now."""
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if self._hand_geom[g1] and self._obj_geom[g2]:
                yield i, c, 1.0, g1
            elif self._hand_geom[g2] and self._obj_geom[g1]:
                yield i, c, -1.0, g2

    def contacts(self) -> MujocoContacts:
        """Hand-object contacts of the current state (after mj_forward or mj_step)."""
        m, d = self.model, self.data
        pts, nrm, dep, fn, links = [], [], [], [], []
        f6 = np.zeros(6)
        for i, c, sign, hg in self.hand_object_contacts():
            mujoco.mj_contactForce(m, d, i, f6)
            pts.append(c.pos.copy())
            nrm.append(sign * c.frame[:3])
            dep.append(-c.dist)
            fn.append(f6[0])
            body = m.body(int(m.geom_bodyid[hg])).name
            links.append(self._link_of_body.get(body, body))
        return MujocoContacts(
            read_only(np.reshape(pts, (-1, 3))), read_only(np.reshape(nrm, (-1, 3))), read_only(dep), read_only(fn),
            tuple(links),
        )

    def penetration_now(self) -> float:
        """Deepest hand-object penetration (m) in the current state, after collision detection."""
        c = self.contacts()
        return float(max(c.depths.max(initial=0.0), 0.0))

    def penetration_at(self, q: np.ndarray, T_world_wrist: np.ndarray, T_world_object: np.ndarray) -> float:
        """:meth:`penetration_now` after :meth:`reset` to (q, T_world_wrist, T_world_object), from the kinematics and
        the collision detection alone (no dynamics): the pregrasp search asks it of dozens of trial poses. The state
        is left at those positions with stale velocities and forces: :meth:`reset` before simulating."""
        m, d = self.model, self.data
        d.qpos[:] = m.qpos0
        self._place(q, T_world_wrist, T_world_object)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        return max([0.0, *(-float(c.dist) for _, c, _, _ in self.hand_object_contacts())])

    def warning_counts(self) -> dict[str, int]:
        return {
            mujoco.mjtWarning(i).name: int(self.data.warning[i].number)
            for i in range(int(mujoco.mjtWarning.mjNWARNING))
            if self.data.warning[i].number
        }

    def save_state(self) -> np.ndarray:
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        st = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, st, spec)
        return st

    def restore_state(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)

    def __repr__(self) -> str:
        return (
            f"GraspScene({self.hand_name!r} ({self.kind}), joints={len(self.joint_names)}, actuators={self.model.nu}, "
            f"object parts={len(self.object.parts)}, mass={self.object_mass:.3f} kg)"
        )


def build_scene(
    hand: Hand | str | Path,
    obj: ConvexDecomposition | str | Path | Sequence,
    config: SceneConfig | None = None,
) -> GraspScene:
    """Compile the scene of a hand (Hand from a URDF, .urdf or MJCF path) and an object (see
    :func:`transfer.parts.convex_decomposition` for what ``obj`` may be). Raises SceneModelError when MuJoCo warns (``strict``)."""
    cfg = config or SceneConfig()
    geom = obj if isinstance(obj, ConvexDecomposition) else convex_decomposition(obj)
    part, h = _hand_part(hand, cfg)
    return GraspScene(part, geom, cfg, h)


# ---------------------------------------------------------------------------------------------------- poses

def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (degrees) of the relative rotation R_a R_bᵀ: θ = arccos((tr(R_a R_bᵀ) − 1) / 2)."""
    c = (np.trace(R_a @ R_b.T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
