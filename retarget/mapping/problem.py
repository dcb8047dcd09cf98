"""The keypoint-mapping problem, written once in CasADi and inspectable before it is solved.

    min_x  Σ_i w_i ρ(‖v_R,i(x) − v̂_H,i‖) + Σ_j w_pen max(0, m_pen − sd_obj(c_j(x)) + r_j)²
                                        + Σ_(l,l') w_self max(0, max_(a∈l,b∈l') r_a + r_b + m_self − ‖c_a(x) − c_b(x)‖)²
                                        + w_wrist ‖δ_wrist‖²
    s.t.   q_lower ≤ q ≤ q_upper           (independent joints; coupled joints follow q_full = A q + b)

x = [q_independent; δ_wrist (6, free wrist only)]. The parameter vector p of one frame is
[v̂_H (3K, the scaled human targets in the world frame); T (16, row-major: the wrist pose for a fixed wrist,
the reference pose for a free wrist); T_object_world (16, row-major, only with an object)].

Robot collision geometry enters as spheres (centre c_j attached to a link, radius r_j): capsules become sphere
chains, boxes sphere grids, meshes vertex samples with r = 0 (see :mod:`retarget.mapping.geometry`). The object
enters through its convex parts (its convex hull, or a convex decomposition): inside a convex part the signed
distance is exactly max_f (n_f·p − d_f), and the union's is the min over parts; outside, that value is a lower
bound of the distance, so the penalty is conservative.
"""
from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np
import trimesh

import hands._core as _core
from hands.arrays import read_only
from hands.kinematics import WRIST_MODES, symbolic_fk
from hands.kinematics.symbolic import FramePoint, skew_sx

from ..errors import RetargetError
from .costs import HingeCost, KeypointCost, RegularisationCost, ResidualGroup, Terms, kernel_code, kernel_value
from .geometry import Sphere
from .rules import Correspondence
from .runtime_terms import RuntimeTerms
from .self_collision import link_pair_overlap, self_collision_pairs


@dataclass(frozen=True)
class ConvexParts:
    """An object as a union of convex parts in its own frame: part k is {p : A_k p ≤ b_k} (unit normals)."""

    normals: tuple[np.ndarray, ...]  # each (F_k, 3)
    offsets: tuple[np.ndarray, ...]  # each (F_k,)
    method: str = "given"  # where the parts came from ("convex-hull", "sibling-vhacd", "coacd", ...)

    @classmethod
    def from_meshes(cls, meshes, max_faces: int = 32, *, convex: bool = False,
                    box_planes: bool = False) -> "ConvexParts":
        """Planes of the convex hull of each trimesh part, merged to at most ``max_faces`` distinct planes
        (with ``box_planes``, after the six planes of the part's axis-aligned bounding box).

        The box's half-spaces contain the hull, so they change nothing inside it (the depth stays exact) and only
        tighten the lower bound outside; as a part's first six planes they let the run-time kernel drop far parts
        after six products (cpp_ext/src/lm_solver.cpp), which matters for decompositions of many parts. Off by
        default: on one hull the tighter bound changes which frames converge (DexMV 40–79, rule C: Inspire 0.925 →
        0.825, LEAP 0.875 → 0.900, bench/RESULTS.md), so a single hull keeps the model of before."""
        normals, offsets = [], []
        for m in meshes:
            hull = m if convex else m.convex_hull  # convex: the meshes are hulls already (ConvexDecomposition.parts)
            n = np.asarray(hull.face_normals, float)
            d = np.einsum("ij,ij->i", n, hull.vertices[hull.faces[:, 0]])
            n, d = _merge_planes(n, d, max_faces, hull.vertices)
            if box_planes:
                lo, hi = hull.vertices.min(axis=0), hull.vertices.max(axis=0)
                n, d = np.vstack([np.eye(3), -np.eye(3), n]), np.concatenate([hi, -lo, d])
            normals.append(n)
            offsets.append(d)
        return cls(tuple(normals), tuple(offsets))

    @classmethod
    def from_parts(cls, parts, max_faces: int = 32, *, convex: bool = False, box_planes: bool = True) -> "ConvexParts":
        """From pieces given as (vertices (k,3), faces) pairs, e.g. ``ConvexDecomposition.parts`` (a decomposition:
        with bounding-box planes, see :meth:`from_meshes`); each piece's convex hull is taken unless ``convex``
        says they are hulls already."""
        meshes = [trimesh.Trimesh(np.asarray(v, float), np.asarray(f), process=False) for v, f in parts]
        return cls.from_meshes(meshes, max_faces=max_faces, convex=convex, box_planes=box_planes)

    @classmethod
    def from_object(cls, obj, *, decompose: str = "auto", max_faces: int = 32) -> "ConvexParts":
        """The planes of a :class:`~transfer.objects.ToolObject`'s convex parts: its real shape for the mapping
        (:meth:`~transfer.objects.ToolObject.convex_decomposition`, found once per object and kept on it: a
        given collision file, a ``collision_vhacd.stl`` beside the mesh, a mesh that is already convex pieces,
        CoACD, else the hull with a warning). A single hull fills every concavity: a finger could not enter a
        mug's handle."""
        geom = obj.convex_decomposition(decompose=decompose)
        for w in geom.warnings:
            warnings.warn(w, RuntimeWarning, stacklevel=2)
        out = cls.from_parts(geom.parts, max_faces=max_faces, convex=True)
        return cls(out.normals, out.offsets, geom.method)

    @property
    def n_parts(self) -> int:
        return len(self.normals)

    @cached_property
    def stacked_planes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All parts' planes as arrays for the C++ core: normals (F, 3), offsets (F,), part_start (n_parts + 1,)
        int32 (part k is rows part_start[k]:part_start[k+1]). Computed once, read-only."""
        n = read_only(np.vstack([np.asarray(a, float).reshape(-1, 3) for a in self.normals]))
        d = read_only(np.concatenate([np.asarray(a, float).ravel() for a in self.offsets]))
        s = read_only(np.concatenate([[0], np.cumsum([len(a) for a in self.offsets])]), np.int32)
        return n, d, s

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """NumPy version of the symbolic expression (exact inside, a lower bound outside)."""
        return self.distance_and_normal(p)[0]

    def distance_and_normal(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """sd (…,) = min over parts of max over faces (n_f·p − d_f), and the unit normal of the attaining face (the
        C++ core's ``convex_distance_and_normal``; :meth:`distance_and_normal_numpy` is its reference)."""
        p = np.asarray(p, float)
        flat = np.ascontiguousarray(p.reshape(-1, 3))
        sd, nrm = _core.convex_distance_and_normal(flat, *self.stacked_planes)
        return sd.reshape(p.shape[:-1]), nrm.reshape(p.shape)

    def distance_and_normal_numpy(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`distance_and_normal` in NumPy (the reference of the C++ loop)."""
        p = np.asarray(p, float)
        best_sd = np.full(p.shape[:-1], np.inf)
        best_n = np.zeros(p.shape)
        for n, d in zip(self.normals, self.offsets):
            s = p @ n.T - d  # (..., F)
            k = np.argmax(s, axis=-1)
            sd = np.take_along_axis(s, k[..., None], axis=-1)[..., 0]
            better = sd < best_sd
            best_sd = np.where(better, sd, best_sd)
            best_n = np.where(better[..., None], n[k], best_n)
        return best_sd, best_n

    def distance_function(self) -> ca.Function:
        """casadi.Function p (3) -> (sd, ∇sd): the signed distance and its gradient (the attaining face's
        normal), built once and called per sphere so the generated code does not repeat the planes' algebra."""
        p = ca.SX.sym("p", 3)
        sd = self.signed_distance_sx(p)
        return ca.Function("object_sd", [p], [sd, ca.jacobian(sd, p).T])

    def signed_distance_sx(self, p) -> ca.SX:
        vals = []
        for n, d in zip(self.normals, self.offsets):
            s = ca.mtimes(ca.DM(n), p) - ca.DM(d)
            vals.append(ca.mmax(s))
        out = vals[0]
        for v in vals[1:]:
            out = ca.fmin(out, v)
        return out



def _merge_planes(n: np.ndarray, d: np.ndarray, max_faces: int, vertices: np.ndarray):
    """Keep distinct planes; if still too many, keep a subset that loses the least depth (greedy).

    Dropping a plane of a convex polytope enlarges it; the greedy choice keeps the planes that most reduce the
    enclosed region, measured on the hull vertices pushed outward (a cheap proxy).
    """
    key = np.round(np.hstack([n, d[:, None]]), 6)
    _, idx = np.unique(key, axis=0, return_index=True)
    n, d = n[np.sort(idx)], d[np.sort(idx)]
    if len(n) <= max_faces:
        return n, d
    # Farthest-point sampling on normal directions keeps the polytope tight in every direction.
    chosen = [int(np.argmax(d))]
    dist = 1 - n @ n[chosen[0]]
    while len(chosen) < max_faces:
        k = int(np.argmax(dist))
        chosen.append(k)
        dist = np.minimum(dist, 1 - n @ n[k])
    return n[chosen], d[chosen]


@dataclass(frozen=True)
class ProblemOptions:
    """Everything that shapes the problem (not the solver). Immutable: building never changes it."""

    wrist: str = "fixed"
    keypoint_cost: KeypointCost = KeypointCost()
    wrist_regularisation: float = 1e-4  # weight on ‖δ_wrist‖² (free wrist), m² / rad²
    penetration_weight: float = 1e4
    penetration_margin: float = 5e-4  # m
    self_collision_weight: float = 1e3
    self_collision_margin: float = 1e-3  # m
    error_tolerance: float = 0.02  # m: mean keypoint error at or below which a solved frame counts as converged

    def __post_init__(self) -> None:
        if self.wrist not in WRIST_MODES:
            raise RetargetError(f"unknown wrist mode {self.wrist!r}; valid modes: {', '.join(WRIST_MODES)}")
        kernel_code(self.keypoint_cost.kernel)
        for name in ("penetration_weight", "self_collision_weight", "error_tolerance"):
            if not getattr(self, name) >= 0:
                raise RetargetError(f"{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True, eq=False)
class MappingProblem:
    """A built problem: its variables, parameters, residual groups and CasADi functions.

    Inspect it (``describe()``, ``groups``, ``residual_fn``) before solving; solvers only read it.
    """

    hand_name: str
    correspondences: tuple[Correspondence, ...]
    options: ProblemOptions
    variable_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    n_params: int
    param_layout: dict
    groups: tuple
    spheres: tuple[Sphere, ...] = ()
    self_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))
    has_object: bool = False
    n_independent: int = 0
    # what the LM solvers run: the compiled hand-only part (x, p) -> (r0, J0, link poses, link Jacobians) ...
    kernel_fn: ca.Function | None = None
    # ... and the rows computed from it at run time (penetration, self-collision), with their data
    runtime: "RuntimeTerms | None" = None
    symbolic: "Callable | None" = field(default=None, repr=False)  # -> (residual_fn, residual_jacobian_fn, penetration_fn)

    @cached_property
    def _symbolic_fns(self):
        return self.symbolic()

    @property
    def residual_fn(self) -> ca.Function:
        """(x, p) -> r: the whole objective's residuals in CasADi SX (never compiled; IPOPT, tests)."""
        return self._symbolic_fns[0]

    @property
    def residual_jacobian_fn(self) -> ca.Function:
        """(x, p) -> (r, J) in CasADi SX, the same rows as the LM solvers' (compiled kernel + run-time rows)."""
        return self._symbolic_fns[1]

    @property
    def penetration_fn(self) -> ca.Function | None:
        """(x, p) -> g, g_j = m + r_j − sd(c_j) per sphere (≤ 0: clear); None without an object."""
        return self._symbolic_fns[2]

    @property
    def n_var(self) -> int:
        return len(self.variable_names)

    @property
    def n_residuals(self) -> int:
        return sum(g.size for g in self.groups)

    @property
    def keypoint_names(self) -> tuple[str, ...]:
        return tuple(c.keypoint for c in self.correspondences)

    def group_arrays(self):
        sizes = np.array([g.size for g in self.groups], np.int32)
        kernels = np.array([kernel_code(g.kernel) for g in self.groups], np.int32)
        params = np.array([g.param for g in self.groups], float)
        weights = np.array([g.weight for g in self.groups], float)
        return sizes, kernels, params, weights

    def objective(self, r: np.ndarray) -> float:
        """Σ_g w_g ρ_g(‖r_g‖) for a residual vector r (what the solvers minimise, without smoothness)."""
        total, k = 0.0, 0
        for g in self.groups:
            u2 = float(np.dot(r[k:k + g.size], r[k:k + g.size]))
            total += g.weight * float(kernel_value(g.kernel, u2, g.param))
            k += g.size
        return total

    def describe(self) -> str:
        lines = [
            f"MappingProblem for {self.hand_name}: {self.n_var} variables, {self.n_params} parameters, "
            f"{len(self.groups)} residual groups ({self.n_residuals} rows)",
            f"  wrist: {self.options.wrist}; keypoint kernel: {self.options.keypoint_cost.kernel} "
            f"(param {self.options.keypoint_cost.epsilon:g}); object: {self.has_object}; "
            f"self-collision pairs: {len(self.self_pairs)}",
            "  variables: " + ", ".join(
                f"{n} [{lo:.3g}, {hi:.3g}]" for n, lo, hi in zip(self.variable_names, self.lower, self.upper)
            ),
            "  keypoints: " + ", ".join(
                f"{c.keypoint}->{c.frame}" + (f"+{c.offset}" if any(c.offset) else "") + f" (w={c.weight:g})"
                for c in self.correspondences
            ),
        ]
        counts: dict[str, int] = {}
        for g in self.groups:
            counts[g.name.split(":")[0]] = counts.get(g.name.split(":")[0], 0) + 1
        lines.append("  groups: " + ", ".join(f"{k} x{v}" for k, v in counts.items()))
        return "\n".join(lines)


def build_problem(
    hand,
    correspondences: Sequence[Correspondence],
    options: ProblemOptions = ProblemOptions(),
    *,
    spheres: Sequence[Sphere] = (),
    object_parts: ConvexParts | None = None,
    self_collision: bool = False,
    on_kernel: Callable[[ca.Function], object] | None = None,
    link_poses: bool = False,
) -> MappingProblem:
    """Compose the keypoint cost, penetration and self-collision penalties and the limits into a problem.

    Two views of the same objective are built. ``kernel_fn`` is what gets compiled: keypoint residuals, wrist
    regularisation and the poses and geometric Jacobians of the links that carry collision spheres — hand and
    rule only, small C code (about a second of gcc). The penetration and self-collision rows are evaluated at
    run time from those link poses (C++ kernel, or :mod:`retarget.mapping.runtime_terms` in NumPy) with the
    object's planes as data, so a new object, margin or weight compiles nothing. ``residual_fn`` /
    ``residual_jacobian_fn`` are the whole objective in CasADi SX (IPOPT, tests, finite differences); they are
    never compiled. ``on_kernel(kernel_fn)`` is called as soon as the kernel exists, before the self-collision
    pairs are sampled: the retargeter starts its compile there, so gcc and the sampling share the cores.
    ``link_poses``: the kernel outputs the poses and Jacobians of the links carrying ``spheres`` even without an
    object or self-collision term (the contact refinement adds run-time rows of its own on them).
    """
    corr = tuple(correspondences)
    if not corr:
        raise RetargetError("a mapping problem needs at least one keypoint correspondence")
    points = [FramePoint(c.frame, c.offset) for c in corr]
    spheres = tuple(spheres)
    use_spheres = bool(spheres) and (object_parts is not None or self_collision or link_poses)
    if object_parts is not None and not spheres:
        raise RetargetError("an object penetration term needs the hand's collision spheres (spheres=...)")
    # links carrying spheres: their origins are extra FK points and their rotations orientation frames; a
    # sphere centre is c_j = t_l + R_l o_j and its point Jacobian J_j = Jv_l − [R_l o_j]× Jω_l (chain rule)
    links = tuple(sorted({s.frame for s in spheres})) if use_spheres else ()
    points += [FramePoint(f, (0.0, 0.0, 0.0)) for f in links]
    sym = symbolic_fk(hand, points, orientation_frames=links, independent=True, wrist=options.wrist,
                      name=f"map_{hand.name}")
    x, T_flat = sym.x, sym.T_flat
    K = len(corr)
    targets = ca.SX.sym("targets", 3 * K)
    p_parts = [targets, T_flat]
    layout = {"targets": (0, 3 * K), "T": (3 * K, 3 * K + 16)}
    P = ca.reshape(sym.p, 3, -1).T  # (k, 3) rows of points
    terms = Terms()
    options.keypoint_cost.build(
        terms, [c.keypoint for c in corr], P[:K, :], ca.reshape(targets, 3, K).T, [c.weight for c in corr]
    )
    n_ind = hand.n_independent
    if options.wrist == "free":
        RegularisationCost(options.wrist_regularisation).build(terms, "wrist_regularisation", x[n_ind:], 0)
    # Keypoint residuals are point positions minus constants: their rows are the kinematics' own Jacobian
    # (geometric joint columns, cheaper than differentiating the expression); the other terms use AD.
    for i in range(K):
        terms.jacobians[i] = sym.J[3 * i:3 * i + 3, :]
    n_generated = sum(g.size for g in terms.groups)
    r0, J0 = terms.stacked(), terms.stacked_jacobian(x)
    L = len(links)
    frames_out = ca.vertcat(*[ca.vertcat(P[K + l, :].T, ca.vec(sym.R[3 * l:3 * l + 3, :])) for l in range(L)]) \
        if L else ca.SX(0, 1)
    frame_jac = ca.vertcat(*[ca.vertcat(sym.J[3 * (K + l):3 * (K + l) + 3, :], sym.J_w[3 * l:3 * l + 3, :])
                             for l in range(L)]) if L else ca.SX(0, x.numel())
    # Names that are the same in every process (str hashes are salted per process), so that the compiled
    # library's cache key, which includes the generated source, hits across runs. The kernel's name depends on
    # the hand, the rule, the wrist mode, the keypoint cost and which links carry spheres: nothing else.
    kernel_ident = repr((hand.name, hand.joint_names, corr, options.wrist, options.keypoint_cost,
                         options.wrist_regularisation, links))
    ktag = "mapk_" + hashlib.sha1(kernel_ident.encode()).hexdigest()[:10]
    # its parameter is p without T_object_world (which comes last): the same function with and without an object
    # The Jacobians keep their structural zeros out (a point moves with the wrist and its own finger's joints only:
    # ~75 % of their entries on every built-in hand); the C++ core reads the compressed columns (lm_solver.cpp,
    # Pattern), so the compiled code does not write the zeros on every call, ~35 % of its time.
    kernel_fn = ca.Function(ktag, [x, ca.vertcat(targets, T_flat)],
                            [ca.densify(r0), ca.sparsify(J0), ca.densify(frames_out), ca.sparsify(frame_jac)],
                            ["x", "p"], ["r", "J", "frames", "frame_jacobian"],
                            {"cse": True})  # shared subexpressions once: ~20 % fewer operations, smaller C
    if on_kernel is not None:
        on_kernel(kernel_fn)
    selection = None
    if self_collision and spheres:
        # only pairs that can collide where the validation looks, and that are clear at rest; one residual per
        # link pair, its deepest sphere overlap (rule, numbers and why in retarget.mapping.self_collision)
        selection = self_collision_pairs(hand, spheres, margin=options.self_collision_margin)
    pairs = np.asarray(selection.pairs) if selection is not None else np.zeros((0, 2), int)
    obj_at = 3 * K + 16
    runtime = RuntimeTerms.build(
        spheres if use_spheres else (), links, n_generated, len(spheres) if object_parts is not None else 0,
        object_parts, options.penetration_margin, obj_at if object_parts is not None else -1, selection,
        options.self_collision_margin,
    )
    groups = list(terms.groups)
    if runtime.penetration_rows:
        groups.append(ResidualGroup("penetration", runtime.penetration_rows, "squared", 0.0,
                                    float(options.penetration_weight)))
    if runtime.n_pair_groups:
        groups.append(ResidualGroup("self_collision", runtime.n_pair_groups, "squared", 0.0,
                                    float(options.self_collision_weight)))
    if object_parts is not None:
        p_parts.append(ca.SX.sym("T_object_world", 16))
        layout["T_object_world"] = (obj_at, obj_at + 16)
    p = ca.vertcat(*p_parts)
    def symbolic():
        """The whole objective in SX (built on first use: large for many spheres, parts and pairs)."""
        full = Terms(list(terms.residuals), list(terms.groups), list(terms.jacobians))
        centres, centre_jac = _sphere_centres_sx(spheres if use_spheres else (), links, frames_out, frame_jac)
        g_pen = None
        if object_parts is not None:
            T_ow = ca.reshape(p_parts[-1], 4, 4).T
            sdf = object_parts.distance_function()
            g, dg = [], []
            for j, sp in enumerate(spheres):
                c_obj = T_ow[:3, :3] @ centres[j, :].T + T_ow[:3, 3]
                sd, grad = sdf(c_obj)
                g.append(options.penetration_margin + sp.radius - sd)
                # d sd/dx = ∇sd(c_obj)ᵀ R_object_world J_c(x): the kinematics' point Jacobian, not AD through FK
                dg.append(-grad.T @ T_ow[:3, :3] @ centre_jac[3 * j:3 * j + 3, :])
            HingeCost(options.penetration_weight).build(full, "penetration", ca.vertcat(*g), ca.vertcat(*dg))
            g_pen = ca.vertcat(*g)
        if selection is not None:
            g, dg, _ = link_pair_overlap(spheres, selection, centres, centre_jac)
            if g.numel():
                HingeCost(options.self_collision_weight).build(full, "self_collision", g, dg)
        if [(q.name, q.size) for q in full.groups] != [(q.name, q.size) for q in groups]:
            raise RetargetError("internal: the symbolic objective's groups differ from the run-time layout")
        ident = repr((hand.name, hand.joint_names, corr, options, len(spheres), len(pairs), object_parts is not None))
        tag = "map_" + hashlib.sha1(ident.encode()).hexdigest()[:10]
        r, J = full.stacked(), full.stacked_jacobian(x)
        residual_fn = ca.Function(f"{tag}_r", [x, p], [ca.densify(r)], ["x", "p"], ["r"])
        rj_fn = ca.Function(f"{tag}_rJ", [x, p], [ca.densify(r), ca.densify(J)], ["x", "p"], ["r", "J"])
        # the penetration rows before the hinge, g_j = m + r_j − sd(c_j) (≤ 0: clear), for constraint solvers
        pen_fn = None if g_pen is None else ca.Function(f"{tag}_g", [x, p], [g_pen], ["x", "p"], ["g"])
        return residual_fn, rj_fn, pen_fn

    q_lo, q_hi = independent_bounds(hand)
    lower = np.concatenate([q_lo, np.full(x.numel() - n_ind, -np.inf)])
    upper = np.concatenate([q_hi, np.full(x.numel() - n_ind, np.inf)])
    return MappingProblem(
        hand_name=hand.name, correspondences=corr, options=options, variable_names=sym.variable_names,
        lower=read_only(lower), upper=read_only(upper), n_params=int(p.numel()), param_layout=layout,
        groups=tuple(groups), spheres=spheres if use_spheres else (), self_pairs=pairs,
        has_object=object_parts is not None, n_independent=n_ind, kernel_fn=kernel_fn, runtime=runtime,
        symbolic=symbolic,
    )


def _sphere_centres_sx(spheres, links, frames_out, frame_jac):
    """Sphere centres (S, 3) and point Jacobians (3S, n) in SX from the link poses the kernel outputs:
    c = t_l + R_l o, J = Jv_l − [R_l o]× Jω_l (the same algebra as the C++ kernel and the NumPy twin)."""
    if not spheres:
        return ca.SX(0, 3), ca.SX(0, frame_jac.shape[1])
    rows, jrows = [], []
    for s in spheres:
        l = links.index(s.frame)
        t = frames_out[12 * l:12 * l + 3]
        R = ca.reshape(frames_out[12 * l + 3:12 * l + 12], 3, 3)
        a = R @ ca.DM(s.offset)
        rows.append((t + a).T)
        jrows.append(frame_jac[6 * l:6 * l + 3, :] - skew_sx(a) @ frame_jac[6 * l + 3:6 * l + 6, :])
    return ca.vertcat(*rows), ca.vertcat(*jrows)


def independent_bounds(hand) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on the independent joints that keep every joint inside its own limits.

    A coupled joint driven by one source, q_j = a·q_s + b, adds [(lo_j − b)/a, (hi_j − b)/a] (swapped for a < 0)
    to its source's range; rows mixing several sources would need general linear constraints and raise.
    """
    A, b = np.asarray(hand.coupling.A), np.asarray(hand.coupling.b)
    lo, hi = np.array(hand.lower_independent, float), np.array(hand.upper_independent, float)
    for j in range(A.shape[0]):
        nz = np.flatnonzero(np.abs(A[j]) > 1e-15)
        if len(nz) == 0:
            continue
        if len(nz) > 1:
            raise RetargetError(
                f"{hand.name}: joint {hand.joint_names[j]!r} depends on several independent joints; "
                "the mapping supports one source per coupled joint"
            )
        s, a = int(nz[0]), float(A[j, nz[0]])
        l, h = sorted(((hand.lower[j] - b[j]) / a, (hand.upper[j] - b[j]) / a))
        lo[s], hi[s] = max(lo[s], l), min(hi[s], h)
    if np.any(lo > hi + 1e-12):
        bad = [hand.independent_names[i] for i in np.flatnonzero(lo > hi + 1e-12)]
        raise RetargetError(f"{hand.name}: coupled joint limits leave no feasible range for {bad}")
    return lo, np.maximum(hi, lo)


