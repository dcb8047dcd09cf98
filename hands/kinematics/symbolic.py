"""Symbolic (CasADi SX) forward kinematics and Jacobians built directly from a Pinocchio model.

The ``pin`` wheel has no ``pinocchio.casadi``, so this module walks the model itself: ``model.parents``,
``model.jointPlacements``, the joint types and ``model.frames`` become SX homogeneous transforms. It is what
the CasADi problems of the mapping layer differentiate, and what :mod:`hands.kinematics.codegen` compiles.

Variables and parameter (the same for every function built here)
- ``x`` (n_var,): the joint variable, then for ``wrist="free"`` six wrist increments:
  ``x = [q, δt (3), δθ (3)]``. ``q`` is the independent joint vector (``independent=True``: the coupling
  q_full = A·q + b is inside the expressions) or the full one (``independent=False``: every movable joint
  free, the coupling ignored).
- ``T`` (4,4): for ``wrist="fixed"`` the wrist pose T_world_wrist itself; for ``wrist="free"`` a reference
  pose T_ref around which the wrist moves:

      T_world_wrist(δt, δθ; T_ref) = [ Exp(δθ)·R_ref   t_ref + δt ]
                                      [       0              1    ]

  i.e. a translation plus a rotation vector applied as a *left* perturbation in world-aligned axes, rotating
  about the wrist origin (not the world origin). Near the warm start (δ = 0) this is well conditioned: the
  rotation columns of the Jacobian do not grow with the distance of the wrist from the world origin, and
  there is no gimbal lock. After a step, re-base with :func:`compose_wrist_pose` and restart from δ = 0.
  The root link of the hand is the wrist (the convention of :class:`hands.robot.Hand`).

Outputs (stacked point-major)
- positions ``p`` (3k,): [p_world_0; p_world_1; ...] of the k points (frame origin + offset in the frame),
- their Jacobian ``J = ∂p/∂x`` (3k, n_var),
- for the orientation frames, rotations ``R`` (3m, 3) (rows 3i..3i+2 are R_world_frame_i) and the angular
  Jacobian ``J_w`` (3m, n_var) with ω = J_w·ẋ the world-frame angular velocity ([ω]× = Ṙ Rᵀ), the angular
  rows of Pinocchio's LOCAL_WORLD_ALIGNED Jacobian.
"""
from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
import pinocchio as pin

from ..arrays import read_only
from ..errors import CouplingError, InputError, ModelError, UnknownNameError
from ..robot.hand import Hand
from ..transforms import check_pose
from .codegen import CompiledKinematics

WRIST_MODES = ("fixed", "free")
WRIST_VARIABLE_NAMES = ("wrist_dtx", "wrist_dty", "wrist_dtz", "wrist_drx", "wrist_dry", "wrist_drz")
SUPPORTED_JOINTS = (
    "JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
    "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned",
)
# An offset this long is not a point on a hand link in metres: almost surely millimetres.
_MAX_OFFSET_M = 0.5
# Below this θ² the rotation-vector exponential uses its Taylor series (exact formula is 0/0 at θ = 0);
# the truncation error there is θ⁶/5040 < 1e-22.
_EXP_TAYLOR_THETA2 = 1e-6


# ---------------------------------------------------------------------------------------------- SX algebra
def skew_sx(v) -> ca.SX:
    """[v]×, the matrix of the cross product v × ·."""
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]),
        ca.horzcat(v[2], 0, -v[0]),
        ca.horzcat(-v[1], v[0], 0),
    )


def axis_angle_rotation_sx(axis: np.ndarray, angle) -> ca.SX:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues): R = cos θ·I + sin θ·[a]× + (1 − cos θ)·a aᵀ."""
    a = np.asarray(axis, dtype=float)
    c, s = ca.cos(angle), ca.sin(angle)
    return c * ca.SX.eye(3) + s * ca.SX(ca.DM(_skew_np(a))) + (1 - c) * ca.SX(ca.DM(np.outer(a, a)))


def so3_exp_sx(w) -> ca.SX:
    """Exp of a rotation vector w (θ = |w|): R = I + (sin θ/θ)·[w]× + ((1 − cos θ)/θ²)·[w]×².

    (1 − cos θ)/θ² is computed as ½·(sin(θ/2)/(θ/2))² (no cancellation); below θ² = 1e-6 both coefficients
    switch to their Taylor series, so the value and every derivative are finite at w = 0.
    """
    th2 = ca.dot(w, w)
    small = th2 < _EXP_TAYLOR_THETA2
    # θ from a θ² that is 1 on the Taylor side: √ is then never differentiated at 0, so reverse-mode
    # derivatives (IPOPT's gradients) stay finite at w = 0 instead of 0·∞ = NaN through the unused branch.
    th = ca.sqrt(ca.if_else(small, 1.0, th2))
    half_sinc = ca.sin(th / 2) / (th / 2)
    a_coef = ca.if_else(small, 1 - th2 / 6 + th2 * th2 / 120, ca.sin(th) / th)
    b_coef = ca.if_else(small, 0.5 - th2 / 24 + th2 * th2 / 720, 0.5 * half_sinc * half_sinc)
    W = skew_sx(w)
    return ca.SX.eye(3) + a_coef * W + b_coef * (W @ W)


def wrist_pose_sx(T_ref: ca.SX, dt, dtheta) -> tuple[ca.SX, ca.SX]:
    """(R, t) of T_world_wrist = [Exp(δθ)·R_ref, t_ref + δt]: the left-perturbation wrist parametrisation."""
    return so3_exp_sx(dtheta) @ T_ref[:3, :3], T_ref[:3, 3] + dt


def joint_motion_sx(joint: pin.JointModel, q) -> tuple[ca.SX | None, ca.SX | None]:
    """(R, p) of a 1-DoF joint's motion at q (None for an identity part); ModelError for other joint types."""
    kind = joint.shortname()
    if kind in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        c, s = ca.cos(q), ca.sin(q)
        i = "XYZ".index(kind[-1])
        j, k = (i + 1) % 3, (i + 2) % 3
        R = ca.SX.eye(3)
        R[j, j], R[j, k], R[k, j], R[k, k] = c, -s, s, c
        return R, None
    if kind == "JointModelRevoluteUnaligned":
        return axis_angle_rotation_sx(joint.extract().axis, q), None
    if kind in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        p = ca.SX.zeros(3)
        p["XYZ".index(kind[-1])] = q
        return None, p
    if kind == "JointModelPrismaticUnaligned":
        return None, ca.SX(ca.DM(np.asarray(joint.extract().axis, dtype=float))) * q
    raise ModelError(
        f"joint type {kind} is not supported by the symbolic kinematics; supported: {', '.join(SUPPORTED_JOINTS)}"
    )


def _compose(Ra, pa, Rb, pb):
    """(Ra, pa)·(Rb, pb) with None meaning identity rotation / zero translation (keeps the graph small)."""
    if Rb is None:
        R = Ra
    elif Ra is None:
        R = Rb
    else:
        R = Ra @ Rb
    if pb is None:
        p = pa
    else:
        rp = pb if Ra is None else Ra @ pb
        p = rp if pa is None else pa + rp
    return R, p


def _placement(M: pin.SE3):
    R = np.asarray(M.rotation, dtype=float)
    p = np.asarray(M.translation, dtype=float)
    return (None if np.array_equal(R, np.eye(3)) else ca.SX(ca.DM(R)),
            None if not p.any() else ca.SX(ca.DM(p)))


def joint_axis(joint: pin.JointModel) -> tuple[str, np.ndarray]:
    """("revolute" | "prismatic", unit axis in the joint frame) of a supported 1-DoF joint."""
    kind = joint.shortname()
    if kind not in SUPPORTED_JOINTS:
        raise ModelError(f"joint type {kind} is not supported; supported: {', '.join(SUPPORTED_JOINTS)}")
    motion = "revolute" if kind.startswith("JointModelR") else "prismatic"
    if kind.endswith("Unaligned"):
        return motion, np.asarray(joint.extract().axis, dtype=float)
    return motion, np.eye(3)["XYZ".index(kind[-1])]


class KinematicTreeSX:
    """Symbolic placements of a Pinocchio model's joints and frames (in the root = wrist frame) at q_full.

    oMi = oMi[parent] · jointPlacement_i · M_i(q[idx_q(i)]) down the tree, oMf = oMi[parentJoint] · placement_f.
    Built lazily: only the joints on the paths to the asked frames enter the graph.
    """

    def __init__(self, model: pin.Model, q_full: ca.SX):
        self.model, self.q_full = model, q_full
        self._joints: dict[int, tuple] = {0: (None, None)}

    def _joint(self, i: int):
        if i not in self._joints:
            m = self.model
            jm = m.joints[i]
            if jm.nq != 1 or jm.nv != 1:
                raise ModelError(
                    f"joint {m.names[i]!r} has nq={jm.nq}, nv={jm.nv}; the symbolic kinematics supports "
                    f"1-DoF joints only: {', '.join(SUPPORTED_JOINTS)}"
                )
            Rm, pm = joint_motion_sx(jm, self.q_full[jm.idx_q])
            Rp, pp = self._joint(m.parents[i])
            self._joints[i] = _compose(*_compose(Rp, pp, *_placement(m.jointPlacements[i])), Rm, pm)
        return self._joints[i]

    def joint_pose(self, i: int) -> tuple[ca.SX, ca.SX]:
        """(R_root_joint, p_root_joint) of joint i after its motion."""
        R, p = self._joint(i)
        return (ca.SX.eye(3) if R is None else R, ca.SX.zeros(3) if p is None else p)

    def frame_pose(self, fid: int) -> tuple[ca.SX, ca.SX]:
        """(R_root_frame, p_root_frame) of frame fid."""
        f = self.model.frames[fid]
        R, p = _compose(*self._joint(f.parentJoint), *_placement(f.placement))
        return (ca.SX.eye(3) if R is None else R, ca.SX.zeros(3) if p is None else p)


def frame_placements_sx(model: pin.Model, q_full: ca.SX, frame_ids: Sequence[int]) -> list[tuple[ca.SX, ca.SX]]:
    """(R_root_frame, p_root_frame) of the frames at the symbolic full joint vector q_full (Pinocchio order)."""
    tree = KinematicTreeSX(model, q_full)
    return [tree.frame_pose(fid) for fid in frame_ids]


def point_jacobian_column_sx(motion: str, a_world, o_world, p_world) -> ca.SX:
    """∂p/∂q_j of a point p moved by joint j (world axis a, origin o): a × (p − o) revolute, a prismatic."""
    return ca.cross(a_world, p_world - o_world) if motion == "revolute" else a_world


def coupled_joints_sx(q: ca.SX, A: np.ndarray, b: np.ndarray) -> ca.SX:
    """q_full = A·q + b, written entry by entry over A's nonzeros (no 0·q terms in the graph)."""
    q_full = ca.SX.zeros(A.shape[0])
    for i in range(A.shape[0]):
        acc = ca.SX(float(b[i])) if b[i] != 0 else None
        for j in np.flatnonzero(A[i]):
            term = q[int(j)] if A[i, j] == 1.0 else float(A[i, j]) * q[int(j)]
            acc = term if acc is None else acc + term
        q_full[i] = 0 if acc is None else acc
    return q_full


def joint_jacobians_sx(tree: KinematicTreeSX, T_world_wrist: tuple[ca.SX, ca.SX], A: np.ndarray,
                       points: Sequence[tuple[int, ca.SX]], orientation_frames: Sequence[int]):
    """Joint-variable Jacobian blocks: (3, m) per point, ∂p/∂q = Σ_j col_j · A[j, :], and (3, m) per frame, J_ω.

    For each joint j supporting the point's frame, with world axis a_j and origin o_j:
    col_j = a_j × (p − o_j) (revolute) or a_j (prismatic), and ω-column a_j (revolute) or 0 (prismatic).
    ``points`` are (frame id, world position SX); the coupling A (n_joints, m) maps full to variable columns.
    """
    model = tree.model
    R_ww, t_ww = T_world_wrist
    m = A.shape[1]
    axes: dict[int, tuple[str, ca.SX, ca.SX]] = {}

    def world_axis(j: int):
        if j not in axes:
            motion, a_local = joint_axis(model.joints[j])
            R_j, p_j = tree.joint_pose(j)
            k = np.flatnonzero(a_local)
            # an axis along a joint-frame basis vector is a column of R_j: no products
            a_root = R_j[:, int(k[0])] * float(a_local[k[0]]) if len(k) == 1 else R_j @ ca.DM(a_local)
            axes[j] = (motion, R_ww @ a_root, R_ww @ p_j + t_ww)
        return axes[j]

    A_cols = [[(int(j), float(A[j, c])) for j in np.flatnonzero(A[:, c])] for c in range(m)]

    def block(fid: int, column_of) -> ca.SX:
        support = {model.joints[j].idx_q: j for j in model.supports[model.frames[fid].parentJoint][1:]}
        out = ca.SX(3, m)
        for c, entries in enumerate(A_cols):
            acc = None
            for j_q, coef in entries:
                col = column_of(support[j_q]) if j_q in support else None
                if col is not None:
                    term = col if coef == 1.0 else coef * col
                    acc = term if acc is None else acc + term
            if acc is not None:
                out[:, c] = acc
        return out

    def angular(j: int):
        motion, a, _ = world_axis(j)
        return a if motion == "revolute" else None

    J_rows = [block(fid, lambda j, p=p: point_jacobian_column_sx(*world_axis(j), p)) for fid, p in points]
    Jw_rows = [block(fid, angular) for fid in orientation_frames]
    return J_rows, Jw_rows


def angular_jacobian_sx(R: ca.SX, x: ca.SX) -> ca.SX:
    """J_ω (3, n) of a rotation R(x): column j is vee(∂R/∂x_j · Rᵀ) (the skew part, averaged for rounding)."""
    dvec = ca.jacobian(ca.vec(R), x)  # vec is column-major: entry r + 3c
    cols = []
    for j in range(x.numel()):
        S = ca.reshape(dvec[:, j], 3, 3) @ R.T
        cols.append(0.5 * ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]))
    return ca.horzcat(*cols) if cols else ca.SX(3, 0)


def batch_call(fn: ca.Function, X: np.ndarray, *params, parallelization: str = "serial",
               cache: dict | None = None) -> list[np.ndarray]:
    """Evaluate ``fn(x, *params)`` for every row of X (N, n) at once with ``Function.map``.

    ``params`` are shared by all rows (broadcast). Returns one array (N, rows_i, cols_i) per output.
    ``parallelization`` is CasADi's: "serial" (default; measured fastest for these kernels on a shared
    2-core machine, see bench/RESULTS.md) or "thread"/"openmp". ``cache`` (a dict) keeps the mapped
    Functions between calls, keyed by (name, N, parallelization).
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != fn.size1_in(0) * fn.size2_in(0):
        raise InputError(f"{fn.name()}: batched input must be (N, {fn.nnz_in(0)}), got {X.shape}")
    n = X.shape[0]
    key = (fn.name(), n, parallelization)
    mapped = cache.get(key) if cache is not None else None
    if mapped is None:
        mapped = fn.map(n, parallelization)
        if cache is not None:
            cache[key] = mapped
    outs = mapped.call([X.T, *params])
    # mapped outputs are concatenated horizontally: (rows, N·cols)
    return [np.asarray(o).reshape(fn.size1_out(i), n, fn.size2_out(i)).transpose(1, 0, 2)
            for i, o in enumerate(outs)]


# ---------------------------------------------------------------------------------------------- numerics
def _skew_np(v) -> np.ndarray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def compose_wrist_pose(T_ref: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Numeric T_world_wrist for wrist increments delta = [δt (3), δθ (3)] around T_ref (see module doc).

    Use it to re-base the free-wrist parametrisation after a solver step (T_ref ← compose_wrist_pose(T_ref, δ)).
    """
    T_ref = _check_T(T_ref, "T_ref")
    d = np.asarray(delta, dtype=float)
    if d.shape != (6,) or not np.all(np.isfinite(d)):
        raise InputError(f"wrist increment must be finite with shape (6,) = [δt (3), δθ (3)], got shape {d.shape}")
    T = np.eye(4)
    T[:3, :3] = pin.exp3(d[3:]) @ T_ref[:3, :3]
    T[:3, 3] = T_ref[:3, 3] + d[:3]
    return T


def _check_T(T, name: str) -> np.ndarray:
    """A checked (4,4) pose; None means the identity."""
    return np.eye(4) if T is None else check_pose(T, name)


def _c_identifier(s: str) -> str:
    s = re.sub(r"[^0-9A-Za-z_]", "_", s)
    return s if s and not s[0].isdigit() else "h_" + s


# ---------------------------------------------------------------------------------------------- the object
@dataclass(frozen=True)
class FramePoint:
    """A point rigidly attached to a frame: p_frame_point (metres, in the frame's axes)."""

    frame: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _as_points(points) -> list[FramePoint]:
    if isinstance(points, (str, FramePoint)):
        points = [points]
    out = []
    for i, pt in enumerate(points):
        if isinstance(pt, FramePoint):
            frame, off = pt.frame, pt.offset
        elif isinstance(pt, str):
            frame, off = pt, (0.0, 0.0, 0.0)
        elif isinstance(pt, (tuple, list)) and len(pt) == 2 and isinstance(pt[0], str):
            frame, off = pt
        else:
            raise InputError(f"point {i} must be a frame name, (frame, offset (3,)) or FramePoint, got {pt!r}")
        off = np.asarray(off, dtype=float)
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise InputError(f"offset of point {i} (frame {frame!r}) must be 3 finite numbers, got {off!r}")
        if np.linalg.norm(off) > _MAX_OFFSET_M:
            raise InputError(
                f"offset of point {i} (frame {frame!r}) is {np.linalg.norm(off):.3g} m long; offsets are in "
                "metres (did you pass millimetres?)"
            )
        out.append(FramePoint(frame, tuple(float(v) for v in off)))
    return out


class SymbolicFK:
    """CasADi SX kinematics of points and frames of one hand. Build with :func:`symbolic_fk`.

    Attributes
    - ``x`` (SX n_var), ``T`` (SX 4×4): the symbols (see the module doc); ``p``, ``J``, ``R``, ``J_w``: the SX
      expressions; ``T_world_wrist``: the SX wrist pose (R, t) in terms of x and T.
    - ``positions_fn(x, T) -> p``, ``jacobian_fn(x, T) -> (p, J)``, ``orientations_fn(x, T) -> (R, J_w)``:
      casadi.Function (SX) for use inside CasADi problems and as the reference.
    - ``variable_names``, ``points``, ``orientation_frames``, ``wrist``, ``independent``, ``n_var``.
    - :meth:`compile` gives the compiled C kernel (fast path, cached on disk).
    """

    def __init__(self, model: pin.Model, points: Sequence[FramePoint], orientation_frames: Sequence[str], *,
                 A: np.ndarray, b: np.ndarray, joint_names: Sequence[str], name: str, wrist: str,
                 frame_id, independent: bool):
        self.model = model
        self.name = name
        self.points = tuple(points)
        self.orientation_frames = tuple(orientation_frames)
        self.wrist = wrist
        self.independent = independent
        self.joint_variable_names: tuple[str, ...] = tuple(joint_names)
        self.variable_names: tuple[str, ...] = self.joint_variable_names + (
            WRIST_VARIABLE_NAMES if wrist == "free" else ()
        )
        nq = len(joint_names)
        self.n_q = nq
        self.n_var = len(self.variable_names)
        self.n_points = len(self.points)
        self.n_frames = len(self.orientation_frames)
        self.A, self.b = read_only(A), read_only(b)

        self.x = ca.SX.sym("x", self.n_var)
        # T enters through a row-major flat symbol so that a C-ordered NumPy (4,4) is the compiled input as is.
        self.T_flat = ca.SX.sym("T", 16)
        self.T = ca.reshape(self.T_flat, 4, 4).T
        q_full = coupled_joints_sx(self.x[:nq], A, b)
        if wrist == "free":
            R_ww, t_ww = wrist_pose_sx(self.T, self.x[nq:nq + 3], self.x[nq + 3:nq + 6])
        else:
            R_ww, t_ww = self.T[:3, :3], self.T[:3, 3]
        self.T_world_wrist = (R_ww, t_ww)

        pt_ids = [frame_id(pt.frame) for pt in self.points]
        or_ids = [frame_id(f) for f in self.orientation_frames]
        tree = KinematicTreeSX(model, q_full)
        ps, Rs = [], []
        for pt, fid in zip(self.points, pt_ids):
            R_wf, p_wf = tree.frame_pose(fid)
            p_wrist_point = p_wf + R_wf @ ca.DM(pt.offset) if any(pt.offset) else p_wf
            ps.append(R_ww @ p_wrist_point + t_ww)
        for fid in or_ids:
            Rs.append(R_ww @ tree.frame_pose(fid)[0])
        self.p = ca.vertcat(*ps) if ps else ca.SX(0, 1)
        self.R = ca.vertcat(*Rs) if Rs else ca.SX(0, 3)

        # Joint columns from the joint axes (geometric Jacobian), not AD of p: about 3x fewer operations.
        J_rows, Jw_rows = joint_jacobians_sx(tree, (R_ww, t_ww), A, list(zip(pt_ids, ps)), or_ids)
        J_q = ca.vertcat(*J_rows) if J_rows else ca.SX(0, nq)
        Jw_q = ca.vertcat(*Jw_rows) if Jw_rows else ca.SX(0, nq)
        if wrist == "free":
            # wrist columns: ω = J_l δθ̇ with J_l the angular Jacobian of Exp(δθ) (SO(3)'s left Jacobian, one
            # 3x3 for every point and frame: R_ref and the hand's own rotations are constant in δθ), and a point
            # moves by ṗ = δṫ + ω × (p − t_wrist). The same values as differentiating each point and frame
            # through Exp, in a fraction of the operations (the generated kernels shrank ~2x).
            dtheta = self.x[nq + 3:nq + 6]
            Jl = angular_jacobian_sx(so3_exp_sx(dtheta), dtheta)
            wcols = [ca.horzcat(ca.SX.eye(3), -skew_sx(pi - t_ww) @ Jl) for pi in ps]
            J_q = ca.horzcat(J_q, ca.vertcat(*wcols) if wcols else ca.SX(0, 6))
            Jw_q = ca.horzcat(Jw_q, ca.SX(Jw_q.size1(), 3), ca.vertcat(*[Jl] * len(Rs)) if Rs else ca.SX(0, 3))
        self.J = J_q
        self.J_w = Jw_q

        tag, inputs, names_in = _c_identifier(name), [self.x, self.T], ["x", "T"]
        self.positions_fn = ca.Function(f"{tag}_positions", inputs, [ca.densify(self.p)], names_in, ["p"])
        self.jacobian_fn = ca.Function(f"{tag}_positions_jacobian", inputs,
                                       [ca.densify(self.p), ca.densify(self.J)], names_in, ["p", "J"])
        self.orientations_fn = ca.Function(f"{tag}_orientations", inputs,
                                           [ca.densify(self.R), ca.densify(self.J_w)], names_in, ["R", "J_w"])
        self._maps: dict[tuple[str, int, str], ca.Function] = {}

    # ---------------------------------------------------------------- the kernel (what codegen compiles)
    @cached_property
    def kernel_fn(self) -> ca.Function:
        """One function computing everything, laid out for C-ordered NumPy buffers.

        Inputs x (n_var), T_flat (16, row-major T); outputs p (3k), J (3k·n_var, row-major J), R (9m,
        row-major R blocks), J_w (3m·n_var, row-major). (CasADi is column-major, hence the transposes.)
        """
        return ca.Function(
            f"{_c_identifier(self.name)}_kernel", [self.x, self.T_flat],
            [ca.densify(self.p), ca.densify(ca.vec(self.J.T)), ca.densify(ca.vec(self.R.T)),
             ca.densify(ca.vec(self.J_w.T))],
            ["x", "T"], ["p", "J", "R", "J_w"],
        )

    def compile(self, *, cache_dir=None, compiler: str | None = None, fallback: bool = True):
        """The compiled C kernel (:class:`hands.kinematics.codegen.CompiledKinematics`), cached on disk.

        Without a working C compiler it falls back to the SX functions when ``fallback`` (warning, and
        ``.backend == "sx"`` with ``.fallback_reason``), else raises CodegenError.
        """
        return CompiledKinematics(self, cache_dir=cache_dir, compiler=compiler, fallback=fallback)

    # ---------------------------------------------------------------- numeric evaluation (reference path)
    def check_x(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.n_var,) or x.ndim > 2:
            raise InputError(
                f"x must have shape ({self.n_var},) or (N, {self.n_var}) = [{', '.join(self.variable_names)}], "
                f"got shape {x.shape}"
            )
        if not np.all(np.isfinite(x)):
            raise InputError("x contains NaN or inf")
        return x

    def x_from_q(self, q, wrist_delta=None) -> np.ndarray:
        """Assemble x from a joint vector (independent or full, as this object was built) and wrist increments."""
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (self.n_q,):
            raise InputError(
                f"joint vector must end in dimension {self.n_q} ({', '.join(self.joint_variable_names)}), "
                f"got shape {q.shape}"
            )
        if self.wrist == "fixed":
            if wrist_delta is not None:
                raise InputError("wrist_delta given but this kinematics has wrist='fixed'")
            return q.copy()
        d = np.zeros(q.shape[:-1] + (6,)) if wrist_delta is None else np.asarray(wrist_delta, dtype=float)
        if d.shape != q.shape[:-1] + (6,):
            raise InputError(f"wrist_delta must have shape {q.shape[:-1] + (6,)}, got {d.shape}")
        return np.concatenate([q, d], axis=-1)

    def _call(self, fn: ca.Function, x, T_world_wrist, parallelization: str):
        x = self.check_x(x)
        T = _check_T(T_world_wrist, "T_world_wrist")
        if x.ndim == 1:
            return [np.asarray(o) for o in fn.call([x, T])]
        return batch_call(fn, x, T, parallelization=parallelization, cache=self._maps)

    def positions(self, x, T_world_wrist=None, *, parallelization: str = "serial") -> np.ndarray:
        """World positions (k,3) of the points; batched x (N, n_var) -> (N,k,3) via Function.map. ``T_world_wrist``
        (4,4): the wrist pose ("fixed" wrist) or the reference the increments move about ("free"); None: identity."""
        (p,) = self._call(self.positions_fn, x, T_world_wrist, parallelization)
        return read_only(p.reshape(p.shape[:-2] + (self.n_points, 3)))

    def positions_jacobian(self, x, T_world_wrist=None, *, parallelization: str = "serial"
                           ) -> tuple[np.ndarray, np.ndarray]:
        """(p (k,3), J (k,3,n_var)); batched x (N, n_var) -> (N,k,3), (N,k,3,n_var); ``T_world_wrist`` as in
        :meth:`positions`."""
        p, J = self._call(self.jacobian_fn, x, T_world_wrist, parallelization)
        lead = p.shape[:-2]
        return read_only(p.reshape(lead + (self.n_points, 3))), read_only(J.reshape(lead + (self.n_points, 3, self.n_var)))

    def orientations(self, x, T_world_wrist=None, *, parallelization: str = "serial"
                     ) -> tuple[np.ndarray, np.ndarray]:
        """(R_world_frame (m,3,3), J_w (m,3,n_var)) of the orientation frames; batched as positions."""
        R, Jw = self._call(self.orientations_fn, x, T_world_wrist, parallelization)
        lead = R.shape[:-2]
        return read_only(R.reshape(lead + (self.n_frames, 3, 3))), read_only(Jw.reshape(lead + (self.n_frames, 3, self.n_var)))

    @property
    def n_ops(self) -> int:
        """Elementary operations of the kernel (size of the computation, for benchmarks)."""
        return int(self.kernel_fn.n_instructions())

    def __repr__(self) -> str:
        return (f"SymbolicFK({self.name!r}, points={self.n_points}, orientation_frames={self.n_frames}, "
                f"wrist={self.wrist!r}, independent={self.independent}, n_var={self.n_var})")


def symbolic_fk(
    hand_or_model,
    points=(),
    *,
    orientation_frames: Sequence[str] | str = (),
    independent: bool = True,
    wrist: str = "fixed",
    coupling=None,
    name: str | None = None,
) -> SymbolicFK:
    """Build the CasADi kinematics of ``points`` (and the orientation of ``orientation_frames``).

    hand_or_model: a :class:`hands.robot.Hand` (its coupling is used) or a bare ``pinocchio.Model`` (optionally
        with ``coupling=`` a :class:`hands.robot.Coupling`; identity otherwise).
    points: frame names, ``(frame, offset)`` pairs (offset p_frame_point in metres) or :class:`FramePoint`.
    orientation_frames: frames whose world rotation and angular Jacobian are wanted (e.g. the wrist/palm frame).
    independent: variable q = independent joints (q_full = A q + b inside), else the full joint vector.
    wrist: "fixed" (the parameter T_world_wrist is the wrist pose) or "free" (x gets [δt, δθ], the parameter
        T_world_wrist is T_ref; module doc).
    """
    if wrist not in WRIST_MODES:
        raise UnknownNameError("wrist mode", wrist, WRIST_MODES, "symbolic_fk")
    if isinstance(orientation_frames, str):
        orientation_frames = [orientation_frames]
    pts = _as_points(points)
    if not pts and not orientation_frames:
        raise InputError("symbolic_fk needs at least one point or orientation frame")
    if isinstance(hand_or_model, Hand):
        hand = hand_or_model
        if coupling is not None:
            raise InputError("coupling= is only for a bare pinocchio.Model; a Hand brings its own coupling")
        model, coupling, frame_id = hand.model, hand.coupling, hand.frame_id
        label = name or hand.name
    elif isinstance(hand_or_model, pin.Model):
        model = hand_or_model
        frames = [f.name for f in model.frames]

        def frame_id(f: str) -> int:
            if not model.existFrame(f):
                raise UnknownNameError("frame", f, frames, f"model {model.name!r}")
            return model.getFrameId(f)

        label = name or model.name or "model"
    else:
        raise InputError(f"symbolic_fk takes a Hand or a pinocchio.Model, got {type(hand_or_model).__name__}")
    bad = [f"{model.names[i]!r} ({model.joints[i].shortname()})" for i in range(1, model.njoints)
           if model.joints[i].shortname() not in SUPPORTED_JOINTS]
    if bad:
        raise ModelError(
            f"{label}: joint types not supported by the symbolic kinematics: {', '.join(bad)}; supported: "
            f"{', '.join(SUPPORTED_JOINTS)}"
        )
    full_names = tuple(model.names[i] for i in range(1, model.njoints))
    if model.nq != len(full_names) or any(model.joints[i].idx_q != i - 1 for i in range(1, model.njoints)):
        raise ModelError(f"{label}: expected one configuration entry per joint in tree order (nq={model.nq}, "
                         f"{len(full_names)} joints)")
    if coupling is not None and tuple(coupling.joint_names) != full_names:
        raise CouplingError(f"{label}: coupling joints {coupling.joint_names} differ from the model's {full_names}")
    if independent and coupling is not None:
        A, b, names = np.asarray(coupling.A), np.asarray(coupling.b), coupling.independent_names
    else:
        A, b, names = np.eye(model.nq), np.zeros(model.nq), full_names
    # The model's joints are in tree order with idx_q = their rank; A rows follow joint_names = that order.
    return SymbolicFK(model, pts, list(orientation_frames), A=A, b=b, joint_names=names, name=label,
                      wrist=wrist, frame_id=frame_id, independent=independent)
