"""Contact refinement: close the mapped robot hand onto the object while staying near the mapped pose.

    min_x  Σ_l w_c² sd_l(x)²                                 intended contact links on the surface
         + Σ_j w_p² max(0, m_p − sd_j(x))²                   every collision sphere out of the object
         + Σ_(a,b) w_s² max(0, r_a + r_b + m_s − ‖c_a − c_b‖)²   self-collision (the mapping's sphere pairs)
         + w_f² ‖G c‖²                                       force-closure surrogate
         + Σ_j (L_q Δq_j)² + (L_t ‖Δt‖)² + (L_r ‖Δθ‖)²       functional fidelity: near the mapped pose
    (w_p soft first, then nearly hard: :meth:`ContactProblem.solve`)
    s.t.   q_lower ≤ q ≤ q_upper,  |Δt| ≤ 8 cm, |Δθ| ≤ 0.6 rad per axis

x = [q_independent; ξ], T_world_wrist(x) = Tr(p0) exp6(ξ) Tr(−p0) · T_mapped (ξ = [v; ω] in world axes about
the mapped wrist origin p0: the wrist turns in place). The robot is
the mapping's sphere cover (:class:`ContactProblem`): sd_j = sd_obj(c_j) − r_j of sphere j, sd_l the smallest over
link l's spheres, against the object's convex parts (:class:`retarget.mapping.problem.ConvexParts`, the geometry
the mapping keeps the hand out of: exact inside, a lower bound outside). ‖G c‖ is the net wrench of the intended contacts,
[Σ u_i; Σ (p_i − c) × n_i / L] / k (c the object's centre of mass, L = 0.1 m, n_i the inward face normal,
u_i = (c − p_i)/‖c − p_i‖): zero when the contacts surround the centre and their normals balance (a necessary
condition of force closure with frictionless contacts; the QP margin of
:func:`retarget.validation.force_closure.force_closure` is the verdict afterwards). The force part uses u_i
rather than n_i because face normals are constant per face (no gradient): u_i pulls the thumb round to the
side opposite the fingers, which the capture's own thumb often is not (DexMV).

Solved by a projected Levenberg–Marquardt with the analytic Jacobian, in one of two backends
(:meth:`ContactProblem.solve`):

* ``core`` (the default when a compiler is present): the C++ LM kernel of the mapping with these rows computed
  in C++ from the link poses of a small per-hand compiled kinematics library (:mod:`.kernel`; ~10 ms a grasp);
* ``numpy`` (:meth:`ContactProblem.solve_numpy`, the reference and the no-compiler fallback): Pinocchio frame
  Jacobians (``Hand.jacobians(independent=True, wrist=True)``) turned into point Jacobians J_p = J_v − [p − o]× J_ω,
  times the left Jacobian of exp6 for the wrist columns (tenths of a second a grasp).

Both use the same residuals, weights, bounds and stopping rule (λ / 3 after an accepted step, × 4 after a
rejected one); the wrist's local coordinates differ (module :mod:`.kernel`), so on this non-convex objective
they can end in different local minima. No per-object compile: the object is data to both.
"""
from __future__ import annotations

import time
import weakref
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hands.arrays import read_only
from retarget.errors import RetargetError
from retarget.mapping.geometry import hand_spheres
from retarget.mapping.problem import ConvexParts, independent_bounds
from retarget.mapping.self_collision import self_collision_pairs
from retarget.validation.hand_geometry import hand_geometry

from . import kernel as _kernel
from .errors import RefinementInputError
from .intent import ContactIntent


@dataclass(frozen=True)
class OptimiseOptions:
    """Weights (residuals in metres), margins and limits of the contact refinement (module doc)."""

    contact_weight: float = 1.0
    penetration_weight: float = 3.0  # first stage: soft, so fingers captured inside the object can wrap round it
    final_penetration_weight: float = 50.0  # second stage: 1 mm inside costs a 5 cm gap, the hull (nearly) hard
    final_evaluations: int = 15
    penetration_margin_m: float = 0.0003
    self_collision_weight: float = 3.0
    self_collision_margin_m: float = 0.001
    fc_weight: float = 0.3  # metres per unit of net wrench: a one-sided grasp (‖Σu‖/k = 1) costs a 30 cm gap
    joint_fidelity_m_per_rad: float = 0.001  # 1 rad of joint change costs as much as a 1 mm contact gap
    wrist_fidelity_translation: float = 0.05  # 1 cm of wrist shift costs as much as a 0.5 mm gap
    wrist_fidelity_m_per_rad: float = 0.002
    max_wrist_shift_m: float = 0.08
    max_wrist_turn_rad: float = 0.6
    max_evaluations: int = 40  # Jacobian evaluations (LM iterations)
    surface_spacing_m: float = 0.004
    surface_reach_m: float = 0.05
    max_surface_points: int = 1500
    contact_tolerance_m: float = 0.003  # an intended link this close (or touching) counts as in contact

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not (np.isfinite(v) and v >= 0):
                raise RefinementInputError(f"OptimiseOptions.{k} must be a finite non-negative number, got {v!r}")
        if self.max_evaluations < 2:
            raise RefinementInputError("OptimiseOptions.max_evaluations must be at least 2")


@dataclass(frozen=True)
class OptimiseResult:
    """The refined pose and why the solver stopped. ``contact_gaps_m`` per intended link (``links``), min signed
    distance of its samples (negative: inside); ``max_penetration_m`` over every sample (≥ 0);
    ``self_overlap_m`` the deepest sphere-pair overlap (≥ 0); ``net_wrench`` ‖G c‖."""

    q: np.ndarray
    q_independent: np.ndarray
    T_world_wrist: np.ndarray
    links: tuple[str, ...]
    contact_gaps_m: np.ndarray
    max_penetration_m: float
    self_overlap_m: float
    net_wrench: float
    cost: float
    iterations: int
    seconds: float
    solver_status: int
    solver_message: str
    backend: str = "numpy"  # "core": the C++ kernel (retarget.refinement.kernel); "numpy": ContactProblem.solve_numpy

    @property
    def contacts_made(self) -> int:
        return int(np.sum(self.contact_gaps_m <= OptimiseOptions.contact_tolerance_m))


_SETUP_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
BACKENDS = ("auto", "core", "numpy")


def hand_model(hand):
    """(spheres, self-collision sphere pairs (n,2)) of a hand, built once per Hand: the mapping's sphere cover
    (:func:`retarget.mapping.geometry.hand_spheres`) and its pair selection
    (:func:`retarget.mapping.self_collision.self_collision_pairs`, seconds to tens of seconds per hand)."""
    if hand not in _SETUP_CACHE:
        fingers = hand.description.fingers if hand.description is not None else None
        spheres = hand_spheres(hand, fingers)
        pairs = np.asarray(self_collision_pairs(hand, spheres).pairs, int).reshape(-1, 2)
        _SETUP_CACHE[hand] = (spheres, pairs)
    return _SETUP_CACHE[hand]


class ContactProblem:
    """The residuals and Jacobian of one grasp (hand, intent, object parts at a pose, mapped start).

    Robot geometry: the mapping's spheres (centre c_j on a link, radius r_j; a mesh link's vertex samples have
    r = 0), so sd_j = sd_obj(c_j) − r_j; sd_l of a link is the smallest over its spheres. The spheres enclose
    the links (fitted capsules are fatter than boxes), so touching spheres leave the real link at most a few
    millimetres off the surface (the closed-loop execution closes that) and never put it inside."""

    WRENCH_LENGTH_M = 0.1  # L of the force-closure surrogate's torque rows (module doc); the C++ kernel's too

    def __init__(self, hand, intent: ContactIntent, parts: ConvexParts, T_world_object, q0, T_world_wrist0,
                 center_world, options: OptimiseOptions | None = None):
        self.hand, self.intent, self.parts = hand, intent, parts
        self.opt = options or OptimiseOptions()
        self.T_wo = np.asarray(T_world_object, float)
        self.T0 = np.asarray(T_world_wrist0, float)
        self.center = np.asarray(center_world, float)
        # the independent joints' range that keeps every coupled joint inside its own limits (the mapping's):
        # FK past a coupled joint's limit would be clipped afterwards, away from the pose the solver optimised
        try:
            self.q_lo, self.q_hi = independent_bounds(hand)
        except RetargetError:  # a joint coupled to several independent ones: their own limits (clipped after)
            self.q_lo, self.q_hi = np.asarray(hand.lower_independent), np.asarray(hand.upper_independent)
        self.q_ind0 = np.clip(hand.coupling.reduce(np.asarray(q0, float))[0], self.q_lo, self.q_hi)
        self.n = hand.n_independent
        self.links = intent.unique_links
        spheres, self.pairs = hand_model(hand)
        # The cover's mesh links are only vertex samples (r = 0): surface samples of every link near the object
        # join them as points (penetration rows only, never pairs), so a mesh face cannot slip into the object
        # between its vertices. The cover comes first (the pairs index it), then the samples: ``sphere_frame``,
        # ``off``, ``radii`` describe both; ``cover`` is the cover's Sphere tuple.
        self.cover = tuple(spheres)
        s_links, s_off = self._surface_points(q0, T_world_wrist0)
        self.sphere_frame = [s.frame for s in spheres] + list(s_links)
        self.radii = np.r_[[s.radius for s in spheres], np.zeros(len(s_links))]
        self.off = np.vstack([np.array([s.offset for s in spheres], float).reshape(-1, 3), s_off])
        self.frames = sorted(set(self.sphere_frame))
        where = {f: i for i, f in enumerate(self.frames)}
        self.frame_idx = np.array([where[f] for f in self.sphere_frame], int)
        cover_link = np.array([s.link for s in spheres] + [""] * len(s_links))
        frame_arr = np.array(self.sphere_frame)
        self.link_spheres = {l: np.flatnonzero((cover_link == l) | (frame_arr == l)) for l in self.links}
        missing = [l for l, g in self.link_spheres.items() if not len(g)]
        if missing:
            raise RefinementInputError(f"intended contact links without collision geometry: {missing}")
        self._cache_x = None
        self._w_pen = self.opt.penetration_weight

    def _surface_points(self, q0, T0) -> tuple[tuple[str, ...], np.ndarray]:
        """Surface samples (``surface_spacing_m``) of the collision geometry of links within ``surface_reach_m``
        of the object at the mapped pose (at most ``max_surface_points``): their links and offsets (N,3) in those
        links' frames, radius-0 spheres of the problem."""
        o = self.opt
        if o.max_surface_points <= 0:
            return (), np.zeros((0, 3))
        h = self.hand
        q0 = np.clip(np.asarray(q0, float), h.lower, h.upper)
        geo = hand_geometry(h, o.surface_spacing_m)
        pts, gid = geo.surface_points(geo.poses(q0, T0))
        R, t = self.T_wo[:3, :3], self.T_wo[:3, 3]
        sd = self.parts.signed_distance((pts - t) @ R)
        link_id = geo.shape_link[gid]
        idx = np.flatnonzero(np.isin(link_id, np.unique(link_id[sd < o.surface_reach_m])))
        if len(idx) > o.max_surface_points:
            idx = idx[np.linspace(0, len(idx) - 1, o.max_surface_points).astype(int)]
        if not len(idx):
            return (), np.zeros((0, 3))
        uniq = sorted({geo.link_names[k] for k in link_id[idx]})
        T_links = h.fk(q0, uniq, T0)
        which = np.searchsorted(uniq, np.array(geo.link_names)[link_id[idx]])
        T = T_links[which]
        off = np.einsum("kji,kj->ki", T[:, :3, :3], pts[idx] - T[:, :3, 3])  # R_lᵀ (p − t_l)
        return tuple(uniq[k] for k in which), off

    # ------------------------------------------------------------------ variables
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        o = self.opt
        w = np.r_[[o.max_wrist_shift_m] * 3, [o.max_wrist_turn_rad] * 3]
        return np.r_[self.q_lo, -w], np.r_[self.q_hi, w]

    def x0(self) -> np.ndarray:
        return np.r_[self.q_ind0, np.zeros(6)]

    def _world_twist(self, x) -> np.ndarray:
        """ξ_world = Ad ξ: the wrist twist ξ = [v; ω] (about the mapped wrist origin p0) as a twist about the world
        origin, [v + p0 × ω; ω]; exp6(ξ_world) = Tr(p0) exp6(ξ) Tr(−p0), so rotations turn the hand in place."""
        v, w = x[self.n:self.n + 3], x[self.n + 3:]
        return np.r_[v + np.cross(self.T0[:3, 3], w), w]

    def pose(self, x) -> tuple[np.ndarray, np.ndarray]:
        h = self.hand
        q = np.clip(h.coupling.expand(x[:self.n]), h.lower, h.upper)
        xi = self._world_twist(x)
        T = pin.exp6(pin.Motion(xi[:3], xi[3:])).homogeneous @ self.T0
        return q, T

    # ------------------------------------------------------------------ evaluation
    def _evaluate(self, x):
        if self._cache_x is not None and np.array_equal(x, self._cache_x):
            return self._cache
        q, T = self.pose(x)
        self._cache_x = x.copy()
        self._cache = self._at_pose(q, T)
        return self._cache

    def _at_pose(self, q, T):
        """(q, T, sphere centres, sd per sphere, outward world normals, nearest sphere per intended link)."""
        F = self.hand.fk(q, self.frames, T)[self.frame_idx]
        c = np.einsum("kij,kj->ki", F[:, :3, :3], self.off) + F[:, :3, 3]
        R, t = self.T_wo[:3, :3], self.T_wo[:3, 3]
        sd_c, n_obj = self.parts.distance_and_normal((c - t) @ R)
        sd = sd_c - self.radii
        nrm = n_obj @ R.T  # outward world normals
        link_sp = np.array([g[np.argmin(sd[g])] for g in (self.link_spheres[l] for l in self.links)], int)
        return q, T, c, sd, nrm, link_sp

    def _point_jacobians(self, q, T, frames, points) -> np.ndarray:
        """(k,3,n+6) Jacobians of world points rigidly attached to ``frames`` w.r.t. [q_ind; world twist]."""
        if not len(frames):
            return np.zeros((0, 3, self.n + 6))
        uniq = sorted(set(frames))
        J = self.hand.jacobians(q, uniq, T, independent=True, wrist=True)
        O = self.hand.positions(q, uniq, T)
        k = np.array([uniq.index(f) for f in frames])
        r = points - O[k]
        return J[k, :3] - np.cross(r[:, :, None], J[k, 3:], axis=1)

    def residuals(self, x) -> np.ndarray:
        return self._assemble(x, jac=False)[0]

    def jacobian(self, x) -> np.ndarray:
        return self._assemble(x, jac=True)[1]

    def _assemble(self, x, jac: bool):
        o = self.opt
        q, T, c, sd, nrm, c_idx = self._evaluate(x)
        rows = []
        rows.append(o.contact_weight * sd[c_idx])  # intended links on the surface
        viol = o.penetration_margin_m - sd  # every sphere out of the object
        rows.append(self._w_pen * np.maximum(viol, 0.0))
        wrench, (k, L, n_in, u, dist_c) = self._wrench(c, nrm, c_idx)
        rows.append(o.fc_weight * wrench)
        sc_r, sc_data = self._self_collision(q, T, c)
        rows.append(o.self_collision_weight * sc_r)
        rows.append(o.joint_fidelity_m_per_rad * (x[:self.n] - self.q_ind0))  # near the mapped pose
        rows.append(np.r_[o.wrist_fidelity_translation * x[self.n:self.n + 3],
                          o.wrist_fidelity_m_per_rad * x[self.n + 3:]])
        r = np.concatenate(rows)
        if not jac:
            return r, None
        m = self.n + 6
        Jl = np.eye(m)  # wrist columns: d(world twist)/dξ = Jexp6(−ξ_world) (left Jacobian of exp6) · Ad
        xi = self._world_twist(x)
        Ad = np.eye(6)
        p0 = self.T0[:3, 3]
        Ad[:3, 3:] = np.array([[0, -p0[2], p0[1]], [p0[2], 0, -p0[0]], [-p0[1], p0[0], 0]])
        Jl[self.n:, self.n:] = pin.Jexp6(pin.Motion(-xi[:3], -xi[3:])) @ Ad
        act = np.flatnonzero(viol > 0)
        used = np.unique(np.r_[c_idx, act]).astype(int)
        Jp = np.zeros((len(self.sphere_frame), 3, m))
        Jp[used] = self._point_jacobians(q, T, [self.sphere_frame[i] for i in used], c[used])
        Jc = o.contact_weight * np.einsum("ki,kin->kn", nrm[c_idx], Jp[c_idx])
        Jg = np.zeros((len(self.sphere_frame), m))
        Jg[act] = -self._w_pen * np.einsum("ki,kin->kn", nrm[act], Jp[act])
        # d/dx Σ (p_i − c) × n_i = Σ −[n_i]× J_p,i (normals constant per face)
        Jt = -np.cross(n_in[:, :, None], Jp[c_idx], axis=1).sum(0) / (L * k)
        # d u/dp = −(I − u uᵀ)/‖c − p‖ (the sphere's contact point moves with its centre)
        P_u = (np.eye(3)[None] - u[:, :, None] * u[:, None, :]) / dist_c[:, :, None]
        Jforce = -np.einsum("kij,kjn->in", P_u, Jp[c_idx]) / k
        Jfc = o.fc_weight * np.vstack([Jforce, Jt])
        Jsc = o.self_collision_weight * self._self_collision_jac(q, T, sc_data)
        Jf = np.zeros((self.n + 6, m))
        Jf[:self.n, :self.n] = o.joint_fidelity_m_per_rad * np.eye(self.n)
        Jf[self.n:self.n + 3, self.n:self.n + 3] = o.wrist_fidelity_translation * np.eye(3)
        Jf[self.n + 3:, self.n + 3:] = o.wrist_fidelity_m_per_rad * np.eye(3)
        J = np.vstack([Jc, Jg, Jfc, Jsc]) @ Jl
        return r, np.vstack([J, Jf])

    def _wrench(self, c, nrm, c_idx):
        """The force-closure surrogate: the net wrench of unit inward normals at the intended contacts (module doc),
        and what its Jacobian needs."""
        k = max(len(c_idx), 1)
        L = self.WRENCH_LENGTH_M
        n_in = -nrm[c_idx]
        p_c = c[c_idx] + self.radii[c_idx, None] * n_in  # the sphere's point towards the object
        d_c = self.center - p_c
        dist_c = np.linalg.norm(d_c, axis=1, keepdims=True) + 1e-9
        u = d_c / dist_c  # unit directions to the centre of mass: a smooth stand-in for the inward normals
        wrench = np.r_[u.sum(0), np.cross(p_c - self.center, n_in).sum(0) / L] / k
        return wrench, (k, L, n_in, u, dist_c)

    def _self_collision(self, q, T, c):
        if not len(self.pairs):
            return np.zeros(0), None
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        d = c[a] - c[b]
        dist = np.linalg.norm(d, axis=1)
        viol = self.radii[a] + self.radii[b] + self.opt.self_collision_margin_m - dist
        return np.maximum(viol, 0.0), (c, d, dist, viol)

    def _self_collision_jac(self, q, T, data) -> np.ndarray:
        m = self.n + 6
        if data is None:
            return np.zeros((0, m))
        c, d, dist, viol = data
        J = np.zeros((len(self.pairs), m))
        act = np.flatnonzero(viol > 0)
        if not len(act):
            return J
        a, b = self.pairs[act, 0], self.pairs[act, 1]
        used = np.unique(np.r_[a, b])
        Jp = dict(zip(used.tolist(), self._point_jacobians(q, T, [self.sphere_frame[s] for s in used], c[used])))
        u = d[act] / np.maximum(dist[act], 1e-9)[:, None]
        for row, i, j, uu in zip(act, a, b, u):
            J[row] = -uu @ (Jp[int(i)] - Jp[int(j)])
        return J

    # ------------------------------------------------------------------ solve
    def stages(self) -> tuple[tuple[float, int], ...]:
        """(penetration weight, iterations) of the two stages: soft so the hand can wrap, then nearly hard."""
        o = self.opt
        return ((o.penetration_weight, o.max_evaluations), (o.final_penetration_weight, o.final_evaluations))

    def solve(self, backend: str = "auto") -> OptimiseResult:
        """The refinement (two penetration-weight stages, :meth:`stages`) in the C++ kernel (``backend`` "core",
        :mod:`.kernel`) or in NumPy ("numpy", :meth:`solve_numpy`); "auto": the kernel when it is compiled."""
        if backend not in BACKENDS:
            raise RefinementInputError(f"unknown refinement backend {backend!r}; valid: {', '.join(BACKENDS)}")
        if backend != "numpy":
            kernel = _kernel.refinement_kernel(self.hand, self.cover)  # compiled on first use per hand
            if kernel.available:
                t0 = time.perf_counter()
                sol = _kernel.KernelProblem(self, kernel).solve(self.stages())
                return self._result_at(sol.q_independent, sol.q, sol.T_world_wrist, sol.cost, sol.iterations,
                                       time.perf_counter() - t0, sol.status, sol.message, "core")
            if backend == "core":
                raise RefinementInputError(f"{self.hand.name}: no compiled refinement kernel "
                                           f"({kernel.compiled.fallback_reason}); valid backends: numpy, auto")
        return self.solve_numpy()

    def solve_numpy(self) -> OptimiseResult:
        """Two projected Levenberg–Marquardt stages (penetration weight soft, then final): steps from (JᵀJ + λ diag(JᵀJ)) δ = −Jᵀr clipped into the bounds, λ
        lowered after a step that decreases the cost and raised until one does. The normal equations are
        (n+6)² whatever the number of residual rows (hundreds of sphere and pair hinges)."""
        t0 = time.perf_counter()
        lo, hi = self.bounds()
        x = np.clip(self.x0(), lo, hi)
        nfev = 0
        for w_pen, iters in self.stages():
            self._w_pen = w_pen
            x, cost, n, status, message = self._lm(x, lo, hi, iters)
            nfev += n
        return self.result(x, cost, nfev, time.perf_counter() - t0, status, message)

    def _lm(self, x, lo, hi, iterations):
        r = self.residuals(x)
        cost, lam, nfev = 0.5 * float(r @ r), 1e-3, 1
        status, message = 0, "max_iterations"
        for _ in range(iterations):
            J = self.jacobian(x)
            g = J.T @ r
            free = ~(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)))  # a bound holding against the gradient
            if np.abs(g[free]).max(initial=0.0) < 1e-10:
                status, message = 1, "converged_gradient"
                break
            H = J.T @ J
            accepted = False
            while lam < 1e8:
                dx = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), -g)
                x_new = np.clip(x + dx, lo, hi)
                r_new = self.residuals(x_new)
                nfev += 1
                c_new = 0.5 * float(r_new @ r_new)
                if c_new < cost:
                    accepted = True
                    break
                lam *= 4.0
            if not accepted:
                status, message = 3, "no_descent_step"
                break
            decrease = cost - c_new
            x, r, cost, lam = x_new, r_new, c_new, max(lam / 3.0, 1e-9)
            if decrease <= 1e-6 * cost or np.abs(dx).max() < 1e-7:
                status, message = 2, "converged_cost"
                break
        return x, cost, nfev, status, message

    def result(self, x, cost, nfev, seconds, status, message) -> OptimiseResult:
        x = np.asarray(x, float)
        q, T = self.pose(x)
        return self._result_at(x[:self.n], q, T, cost, nfev, seconds, status, message, "numpy")

    def _result_at(self, q_ind, q, T, cost, nfev, seconds, status, message, backend) -> OptimiseResult:
        _, _, c, sd, nrm, c_idx = self._at_pose(q, T)
        sc, _ = self._self_collision(q, T, c)
        wrench, _ = self._wrench(c, nrm, c_idx)
        return OptimiseResult(
            q=read_only(q), q_independent=read_only(q_ind), T_world_wrist=read_only(T), links=self.links,
            contact_gaps_m=read_only(sd[c_idx]), max_penetration_m=float(max(0.0, -sd.min())),
            self_overlap_m=float(max(0.0, sc.max(initial=0.0) - self.opt.self_collision_margin_m)),
            net_wrench=float(np.linalg.norm(wrench)), cost=float(cost), iterations=int(nfev), seconds=float(seconds),
            solver_status=int(status), solver_message=str(message), backend=backend,
        )


def refine_contacts(hand, q, T_world_wrist, intent: ContactIntent, parts: ConvexParts, T_world_object,
                    center_world, options: OptimiseOptions | None = None, backend: str = "auto") -> OptimiseResult:
    """Solve the contact refinement of one grasp from the mapped (q, T_world_wrist) (module doc; ``backend`` as
    :meth:`ContactProblem.solve`)."""
    return ContactProblem(hand, intent, parts, T_world_object, q, T_world_wrist, center_world, options).solve(backend)
