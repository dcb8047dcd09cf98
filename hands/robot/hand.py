"""The :class:`Hand`: one robot hand = Pinocchio model + Coal collision geometry + joint coupling.

Conventions
- Joint vectors ``q`` are *full*: one entry per movable joint, in :attr:`Hand.joint_names` order (Pinocchio's
  tree order), radians / metres. ``q_independent`` has one entry per independent joint
  (:attr:`Hand.independent_names`); ``hand.coupling.expand`` maps it to ``q``.
- The hand's root link is the "wrist" of the robot. ``T_world_wrist`` (4,4) is its pose in the world; omitted,
  the root link is the world (a fixed wrist at the origin).
- Jacobians are (k, 6, n): rows [linear; angular] of frame origin velocity in world-aligned axes
  (Pinocchio's LOCAL_WORLD_ALIGNED, rotated by T_world_wrist).
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..arrays import read_only
from ..errors import DescriptionError, InputError, ModelError, UnknownNameError
from ..transforms import check_pose
from .coupling import Coupling
from .description import HandDescription
from .description_io import as_description
from .urdf import check_meshes, parse_urdf, read_urdf_source


class Hand:
    """A robot hand. Get one from :func:`hands.robot.load_hand` (with its description), :func:`load_urdf`,
    :func:`hands.robot.mjcf.load_mjcf` or :func:`hands.robot.builtin.build`."""

    def __init__(
        self,
        model: pin.Model,
        collision_model: pin.GeometryModel,
        coupling: Coupling | None = None,
        *,
        name: str,
        side: str = "right",
        root_link: str | None = None,
        visual_model: pin.GeometryModel | None = None,
        source: str = "",
        description=None,
        source_format: str = "",
        package_dirs: Sequence[str | Path] = (),
        model_actuators: tuple = (),
    ):
        if side not in ("right", "left"):
            raise InputError(f"side must be 'right' or 'left', got {side!r}")
        bad = [model.names[i] for i in range(1, model.njoints) if model.joints[i].nq != 1 or model.joints[i].nv != 1]
        if bad:
            raise ModelError(
                f"{name}: only 1-DoF revolute/prismatic joints are supported, unsupported joints: {bad}"
            )
        self.model = model
        self.data = model.createData()
        self.collision_model = collision_model
        self.collision_data = pin.GeometryData(collision_model)
        self.visual_model = visual_model
        self.name, self.side, self.source = name, side, source
        self.root_link = root_link or (model.frames[1].name if model.nframes > 1 else "universe")
        self.joint_names: tuple[str, ...] = tuple(model.names[i] for i in range(1, model.njoints))
        self.coupling = coupling or Coupling.identity(self.joint_names)
        if self.coupling.joint_names != self.joint_names:
            raise ModelError(
                f"{name}: coupling joints {self.coupling.joint_names} differ from the model's {self.joint_names}"
            )
        self.lower = read_only(model.lowerPositionLimit)
        self.upper = read_only(model.upperPositionLimit)
        idx = self.coupling.independent_index
        self.lower_independent = read_only(self.lower[idx])
        self.upper_independent = read_only(self.upper[idx])
        self.frame_names: tuple[str, ...] = tuple(f.name for f in model.frames)
        self.link_names: tuple[str, ...] = tuple(
            f.name for f in model.frames if f.type == pin.FrameType.BODY
        )
        self.description = description
        # How the model was read ("urdf", "mjcf", "builtin" or ""), and from where: lets MuJoCo compile it again.
        self.source_format = source_format
        self.package_dirs: tuple[Path, ...] = tuple(Path(p) for p in package_dirs)
        # Actuators the model itself declares (MJCF <actuator>); a description without [[actuators]] uses them.
        self.model_actuators = tuple(model_actuators)
        self._fid: dict[str, int] = {}

    # ------------------------------------------------------------------ variants
    def _replace(self, **changes) -> "Hand":
        kw = dict(
            model=self.model, collision_model=self.collision_model, coupling=self.coupling, name=self.name,
            side=self.side, root_link=self.root_link, visual_model=self.visual_model, source=self.source,
            description=self.description, source_format=self.source_format, package_dirs=self.package_dirs,
            model_actuators=self.model_actuators,
        )
        kw.update(changes)
        model, collision = kw.pop("model"), kw.pop("collision_model")
        return Hand(model, collision, **kw)

    def with_coupling(self, coupling: Coupling) -> "Hand":
        """The same hand (shared Pinocchio/Coal models) with another joint coupling; the description is dropped."""
        return self._replace(coupling=coupling, description=None)

    def with_description(self, description) -> "Hand":
        """The same hand with a :class:`~hands.robot.description.HandDescription` attached.

        The description's extra ``[[coupling]]`` relations are merged into the hand's coupling (a conflict with
        the model's own mimic joints is a CouplingError), then the description is validated against the hand and
        bound to it (its actuator matrix gets the hand's joint order). One clear error per problem.
        """
        if not isinstance(description, HandDescription):
            raise InputError(f"with_description takes a HandDescription, got {type(description).__name__}")
        description.validate(self, check_couplings=False)
        coupling = self.coupling
        if description.couplings:
            coupling = coupling.with_relations(description.couplings, f"description {description.name!r}")
        hand = self._replace(coupling=coupling, description=None)
        if description.flexion or description.joint_ranges:
            hand = hand._replace(model=_with_limits(hand.model, *description.joint_limits(hand)))
        return hand._replace(description=description.bind(hand))

    # ------------------------------------------------------------------ names
    @property
    def independent_names(self) -> tuple[str, ...]:
        return self.coupling.independent_names

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_independent(self) -> int:
        return self.coupling.n_independent

    def frame_id(self, frame: str) -> int:
        fid = self._fid.get(frame)
        if fid is None:
            if not self.model.existFrame(frame):
                raise UnknownNameError("frame", frame, self.link_names, f"hand {self.name!r} (links listed)")
            fid = self._fid[frame] = self.model.getFrameId(frame)
        return fid

    def joint_index(self, joint: str) -> int:
        try:
            return self.joint_names.index(joint)
        except ValueError:
            raise UnknownNameError("joint", joint, self.joint_names, f"hand {self.name!r}") from None

    def joint_ancestors(self, joint: str) -> tuple[str, ...]:
        """Movable joints from the root down to ``joint`` (inclusive), root first."""
        i = self.model.getJointId(joint) if joint in self.joint_names else None
        if i is None:
            self.joint_index(joint)  # raises the UnknownNameError listing the joints
        out = []
        while i:
            out.append(self.model.names[i])
            i = self.model.parents[i]
        return tuple(reversed(out))

    def frame_joints(self, frame: str) -> tuple[str, ...]:
        """Movable joints that move ``frame`` (root first)."""
        j = self.model.frames[self.frame_id(frame)].parentJoint
        return self.joint_ancestors(self.model.names[j]) if j else ()

    def chains(self) -> tuple[tuple[str, ...], ...]:
        """Kinematic chains of movable joints, root to leaf: one per leaf joint (a hand's finger count)."""
        parents = {self.model.names[self.model.parents[i]] for i in range(1, self.model.njoints)}
        leaves = [j for j in self.joint_names if j not in parents]
        return tuple(self.joint_ancestors(j) for j in leaves)

    def neutral_q(self) -> np.ndarray:
        """The open pose: independent joints at zero clipped into their limits, expanded, clipped (read-only)."""
        q_ind = np.clip(np.zeros(self.n_independent), self.lower_independent, self.upper_independent)
        return read_only(np.clip(self.coupling.expand(q_ind), self.lower, self.upper), copy=False)

    # ------------------------------------------------------------------ inputs
    def check_q(self, q: np.ndarray, name: str = "q") -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (self.n_joints,):
            raise InputError(
                f"{name} must end in dimension {self.n_joints} (joints of {self.name}: "
                f"{', '.join(self.joint_names)}), got shape {q.shape}"
            )
        if not np.all(np.isfinite(q)):
            raise InputError(f"{name} contains NaN or inf")
        return q

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        q = self.check_q(q)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)

    def random_q(self, rng: np.random.Generator, n: int | None = None, margin: float = 0.0) -> np.ndarray:
        """Uniform random independent joints inside their limits, expanded; coupled joints clipped to limits."""
        lo, hi = self.lower_independent, self.upper_independent
        span = hi - lo
        shape = (self.n_independent,) if n is None else (n, self.n_independent)
        q_ind = lo + margin * span + rng.random(shape) * span * (1 - 2 * margin)
        return np.clip(self.coupling.expand(q_ind), self.lower, self.upper)

    # ------------------------------------------------------------------ kinematics
    def _frame_ids(self, frames: Sequence[str] | str | None) -> list[int]:
        if frames is None:
            return list(range(self.model.nframes))
        if isinstance(frames, str):
            frames = [frames]
        return [self.frame_id(f) for f in frames]

    def fk(self, q: np.ndarray, frames: Sequence[str] | str | None = None, T_world_wrist=None) -> np.ndarray:
        """Poses T_world_frame (k,4,4) of the named frames; q may be batched (T,n) -> (T,k,4,4)."""
        q = self.check_q(q)
        T_ww = check_pose(T_world_wrist)
        ids = self._frame_ids(frames)
        qs = q.reshape(-1, self.n_joints)
        out = np.empty((qs.shape[0], len(ids), 4, 4))
        for t, qt in enumerate(qs):
            pin.forwardKinematics(self.model, self.data, qt)
            for k, fid in enumerate(ids):
                out[t, k] = pin.updateFramePlacement(self.model, self.data, fid).homogeneous
        if T_ww is not None:
            out = T_ww @ out
        return out.reshape(q.shape[:-1] + (len(ids), 4, 4))

    def positions(self, q: np.ndarray, frames: Sequence[str] | str | None = None, T_world_wrist=None) -> np.ndarray:
        """Frame origins p_world_frame (k,3); batched q (T,n) -> (T,k,3)."""
        return self.fk(q, frames, T_world_wrist)[..., :3, 3]

    # ------------------------------------------------------------------ keypoints (need a description)
    def _desc(self):
        if self.description is None:
            raise DescriptionError(
                f"hand {self.name!r} has no description: load it with hands.robot.load_hand(...) or attach one with "
                "hand.with_description(load_description(...))"
            )
        return self.description

    @property
    def keypoint_names(self) -> tuple[str, ...]:
        """Human keypoints this hand has a robot point for (canonical order); needs a description."""
        return self._desc().keypoint_names

    def _keypoint_frames(self, names) -> tuple[list[str], np.ndarray]:
        d = self._desc()
        names = d.keypoint_names if names is None else ([names] if isinstance(names, str) else list(names))
        frames, offsets = d.keypoint_frames(names)
        return frames, offsets

    def keypoints(self, q: np.ndarray, names: Sequence[str] | str | None = None, T_world_wrist=None) -> np.ndarray:
        """Robot points p_world_keypoint (k,3) of human keypoints (frame origin + offset in that frame).

        ``names`` defaults to every described keypoint (:attr:`keypoint_names`); batched q (T,n) -> (T,k,3).
        """
        frames, offsets = self._keypoint_frames(names)
        T = self.fk(q, frames, T_world_wrist)
        return np.einsum("...kij,kj->...ki", T[..., :3, :3], offsets) + T[..., :3, 3]

    def keypoint_jacobians(
        self,
        q: np.ndarray,
        names: Sequence[str] | str | None = None,
        T_world_wrist=None,
        *,
        independent: bool = False,
        wrist: bool = False,
    ) -> np.ndarray:
        """Jacobians (k,3,n[+6]) of :meth:`keypoints`: d p_world_keypoint / d q (columns as in :meth:`jacobians`).

        A point at offset r = R_world_frame · offset from the frame origin moves with v + ω × r.
        """
        frames, offsets = self._keypoint_frames(names)
        J = self.jacobians(q, frames, T_world_wrist, independent=independent, wrist=wrist)
        R = self.fk(q, frames, T_world_wrist)[:, :3, :3]
        r = np.einsum("kij,kj->ki", R, offsets)
        return J[:, :3] - np.einsum("kij,kjn->kin", np.array([_skew(x) for x in r]).reshape(-1, 3, 3), J[:, 3:])

    def jacobians(
        self,
        q: np.ndarray,
        frames: Sequence[str] | str,
        T_world_wrist=None,
        *,
        independent: bool = False,
        wrist: bool = False,
    ) -> np.ndarray:
        """Jacobians (k,6,n) of the frames' origin velocity [v; ω] in world-aligned axes.

        ``independent=True`` gives them w.r.t. the independent joints (J · A). ``wrist=True`` appends 6 columns
        for a world-frame twist [v; ω] of the wrist (δT_world_wrist = exp([ω]×, v) T_world_wrist).
        """
        q = self.check_q(q)
        if q.ndim != 1:
            raise InputError(f"jacobians take one configuration (n,), got shape {q.shape}")
        T_ww = check_pose(T_world_wrist)
        R = np.eye(3) if T_ww is None else T_ww[:3, :3]
        ids = self._frame_ids(frames)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        ncol = self.n_independent if independent else self.n_joints
        out = np.zeros((len(ids), 6, ncol + (6 if wrist else 0)))
        for k, fid in enumerate(ids):
            J = pin.getFrameJacobian(self.model, self.data, fid, pin.LOCAL_WORLD_ALIGNED)
            J = np.vstack([R @ J[:3], R @ J[3:]])
            out[k, :, :ncol] = J @ self.coupling.A if independent else J
            if wrist:
                p = self.data.oMf[fid].translation
                p_world = p if T_ww is None else T_ww[:3, :3] @ p + T_ww[:3, 3]
                out[k, :3, ncol:ncol + 3] = np.eye(3)
                out[k, :3, ncol + 3:] = -_skew(p_world)
                out[k, 3:, ncol + 3:] = np.eye(3)
        return out

    # ------------------------------------------------------------------ geometry
    def collision_poses(self, q: np.ndarray, T_world_wrist=None) -> list[tuple[str, str, np.ndarray]]:
        """(geometry name, parent link, T_world_geometry) of every collision object at q."""
        q = self.check_q(q)
        T_ww = check_pose(T_world_wrist)
        pin.updateGeometryPlacements(self.model, self.data, self.collision_model, self.collision_data, q)
        out = []
        for g, M in zip(self.collision_model.geometryObjects, self.collision_data.oMg):
            T = M.homogeneous if T_ww is None else T_ww @ M.homogeneous
            out.append((g.name, self.model.frames[g.parentFrame].name, T))
        return out

    def __repr__(self) -> str:
        return (
            f"Hand({self.name!r}, side={self.side!r}, joints={self.n_joints}, independent={self.n_independent}, "
            f"collision_objects={self.collision_model.ngeoms})"
        )

    def __str__(self) -> str:
        """What the README's "Adding a new hand" asks to look at: every joint with its limits, its finger (with a
        description) and its coupling, then the chains."""
        d = self.description
        lines = [repr(self), f"  root link: {self.root_link}; source: {self.source or '-'}"]
        c = self.coupling
        coupled = set(c.coupled_names)
        for j, lo, hi in zip(self.joint_names, self.lower, self.upper):
            short = self.model.joints[self.model.getJointId(j)].shortname()  # JointModelPZ, ...PrismaticUnaligned
            unit = "m" if ("Prismatic" in short or short[:-1].endswith("JointModelP")) else "rad"
            s = f"  {j:<22} [{lo:+.4f}, {hi:+.4f}] {unit}"
            if d is not None:
                f = d.finger_of_joint(j) or ("wrist" if j in d.wrist_joints else "-")
                s += f"  finger={f}"
                if j in d.flexion:
                    s += f"  flexion={d.flexion[j]:+d}"
            if j in coupled:  # q[j] = Σ A[j,k]·q_ind[k] + b[j]
                row = c.A[c.joint_names.index(j)]
                terms = " + ".join(f"{a:g}·{n}" for a, n in zip(row, c.independent_names) if a != 0) or "0"
                b = c.b[c.joint_names.index(j)]
                s += f"  coupled: = {terms}" + (f" {b:+g}" if b else "")
            else:
                s += "  independent"
            lines.append(s)
        lines.append("  chains: " + " | ".join(" > ".join(c) for c in self.chains()))
        return "\n".join(lines)


def _with_limits(model: pin.Model, lower: np.ndarray, upper: np.ndarray) -> pin.Model:
    """A copy of ``model`` with other joint limits (one per movable joint, model order); the original is shared
    by other Hand objects and stays as it is."""
    m = pin.Model(model)
    lo, hi = np.array(m.lowerPositionLimit), np.array(m.upperPositionLimit)
    for k in range(1, m.njoints):
        lo[m.joints[k].idx_q], hi[m.joints[k].idx_q] = lower[k - 1], upper[k - 1]
    m.lowerPositionLimit, m.upperPositionLimit = lo, hi
    return m


def _skew(p: np.ndarray) -> np.ndarray:
    x, y, z = p
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])


def closing_directions(hand: Hand) -> np.ndarray:
    """+1 / −1 per independent joint that closes towards its far limit (the joint range lies mostly on one
    side of the open value 0: flexion), 0 for joints open in mid-range (abduction, thumb rotation)."""
    lo, hi = hand.lower_independent, hand.upper_independent
    return np.where(hi > 3 * np.maximum(-lo, 0), 1.0, np.where(-lo > 3 * np.maximum(hi, 0), -1.0, 0.0))


def load_urdf(
    path: str | Path | None = None,
    *,
    xml: str | None = None,
    name: str | None = None,
    side: str | None = None,
    package_dirs: Sequence[str | Path] = (),
    check_visual: bool = True,
    description=None,
) -> Hand:
    """Load a URDF (file ``path`` or string ``xml``) into a :class:`Hand`.

    Mimic tags become the coupling (not Pinocchio's mimic joints). Every referenced mesh must exist (one error
    lists the missing ones); ``check_visual=False`` only requires the collision meshes.
    """
    xml, base, path = read_urdf_source(path, xml)
    pkg = [Path(p) for p in package_dirs] + [base, base.parent]
    info = parse_urdf(xml, base, pkg)
    check_meshes(info, str(path or "URDF string"), ("collision", "visual") if check_visual else ("collision",))
    try:
        model = pin.buildModelFromXML(xml)
        # Mesh paths in the XML resolve against package_dirs and, for relative paths, the URDF's folder.
        if path is not None:
            collision = pin.buildGeomFromUrdf(model, str(path), pin.COLLISION, package_dirs=[str(p) for p in pkg])
        else:
            collision = pin.buildGeomFromUrdfString(model, xml, pin.COLLISION, package_dirs=[str(p) for p in pkg])
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"Pinocchio could not load {path or 'the URDF string'}: {exc}") from None
    joint_names = tuple(model.names[i] for i in range(1, model.njoints))
    coupling = Coupling.from_mimic(joint_names, info.mimic)
    if side is None:
        low = (info.robot_name + " " + (str(path) if path else "")).lower()
        side = "left" if "left" in low else "right"
    hand = Hand(
        model, collision, coupling, name=name or info.robot_name, side=side, root_link=info.root_link,
        source=str(path or "<xml>"), source_format="urdf", package_dirs=[Path(p) for p in package_dirs],
    )
    if description is None:
        return hand
    return hand.with_description(as_description(description))
