"""The contact refinement on the C++ LM kernel: the objective of :mod:`.optimise`, solved in C++.

The mapping's kernel (``retarget.mapping.solvers``) is a compiled, hand-only CasADi function that returns the poses
and Jacobians of the links carrying collision spheres; the C++ core adds run-time rows from them (penetration of
spheres into convex parts, sphere-pair self-collision) with the object as data. The refinement's objective is those
rows plus two more the core computes for it (``LMProblem.contact_rows`` / ``fc_rows`` in cpp_ext/src/lm_solver.cpp):

* per intended contact link, the signed distance of its nearest sphere (to zero);
* the net wrench of those contacts about the object's centre of mass (the force-closure surrogate),

and the fidelity to the mapped pose as the solver's smoothness term pulled towards a fixed anchor. The residuals are
:class:`.optimise.ContactProblem`'s, weight for weight; only the wrist's local coordinates differ (the mapping's
free wrist, T = [Exp(δθ) R_ref, t_ref + δt]: also a turn about the mapped wrist origin, to first order the same as
the NumPy solver's twist). One small library per hand (about a second of gcc, cached on disk like the mapping's):
a new object compiles nothing.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

import retarget._core as _core
from hands.kinematics.symbolic import compose_wrist_pose
from retarget.mapping.problem import MappingProblem, ProblemOptions, build_problem
from retarget.mapping.rules import Correspondence
from retarget.mapping.solvers import CompiledProblem

# Residuals in metres give costs of 1e-6..1e-2: the kernel's tolerances are absolute, so the objective is in mm².
COST_SCALE = 1e6


@dataclass(frozen=True, eq=False)
class RefinementKernel:
    """One hand's compiled kernel for the refinement: ``problem`` (its groups: the generated rows, unused here)
    and ``compiled`` (``library`` None when no compiler could build it: ``compiled.fallback_reason`` says why)."""

    problem: MappingProblem
    compiled: CompiledProblem

    @property
    def available(self) -> bool:
        return self.compiled.library is not None

    @property
    def links(self) -> tuple[str, ...]:
        return self.problem.runtime.links


_KERNELS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def refinement_kernel(hand, spheres) -> RefinementKernel:
    """The kernel of ``hand`` whose link poses cover ``spheres`` (built and compiled once per hand and sphere set).

    Its one generated residual (a point on the first sphere link, weight 0 in the refinement) is only there
    because a mapping problem needs a correspondence; the kernel is the hand's kinematics of the sphere links."""
    per_hand = _KERNELS.setdefault(hand, {})
    key = tuple(sorted({s.frame for s in spheres}))
    if key not in per_hand:
        corr = (Correspondence("wrist", 0, key[0], (0.0, 0.0, 0.0), 1.0),)
        problem = build_problem(hand, corr, ProblemOptions(wrist="free"), spheres=tuple(spheres), link_poses=True)
        per_hand[key] = RefinementKernel(problem, CompiledProblem(problem))
    return per_hand[key]


@dataclass(frozen=True)
class KernelSolution:
    """What the C++ solve returned: the pose, the objective (the NumPy solver's units, ½‖r‖²), LM iterations over
    both stages, the last stage's status name."""

    q_independent: np.ndarray
    q: np.ndarray
    T_world_wrist: np.ndarray
    cost: float
    iterations: int
    status: int
    message: str


class KernelProblem:
    """The :class:`~.optimise.ContactProblem` ``cp`` as the C++ kernel's LMProblem (module doc). ``core`` is the
    built LMProblem, inspectable before :meth:`solve`; :meth:`evaluate` gives its residuals and Jacobian."""

    def __init__(self, cp, kernel: RefinementKernel):
        self.cp, self.kernel = cp, kernel
        o = cp.opt
        links = kernel.links
        index = {f: i for i, f in enumerate(links)}
        missing = sorted({f for f in cp.sphere_frame if f not in index})
        if missing:  # the cover's links are the kernel's; surface samples come from the same collision links
            raise ValueError(f"refinement kernel: spheres on links without a pose output: {missing}")
        n = cp.n
        pr = kernel.problem
        sizes, kinds, params, _ = pr.group_arrays()
        S, P, K = len(cp.sphere_frame), len(cp.pairs), len(cp.links)
        fc = o.fc_weight > 0
        c = _core.LMProblem()
        c.n_var, c.n_generated = n + 6, pr.runtime.n_generated
        lo, hi = cp.bounds()
        c.lower, c.upper = lo.tolist(), hi.tolist()
        L = np.r_[[o.joint_fidelity_m_per_rad] * n, [o.wrist_fidelity_translation] * 3, [o.wrist_fidelity_m_per_rad] * 3]
        c.smooth = (COST_SCALE * L ** 2).tolist()
        c.anchor = np.clip(cp.x0(), lo, hi).tolist()
        # the run-time row groups after the kernel's generated ones (weight 0 here): (name, rows, weight)
        run_time = [("penetration", S, o.penetration_weight), ("self_collision", P, o.self_collision_weight),
                    ("contact", K, o.contact_weight)] + ([("force_closure", 6, o.fc_weight)] if fc else [])
        run_time = [g for g in run_time if g[1]]
        self.rows, at = {}, pr.runtime.n_generated
        for name, rows, _ in run_time:
            self.rows[name] = (at, rows)
            at += rows
        self._pen_group = len(sizes)  # penetration is the first run-time group (S > 0: the cover is never empty)
        c.group_sizes = sizes.tolist() + [g[1] for g in run_time]
        c.group_kernels = kinds.tolist() + [0] * len(run_time)
        c.group_params = params.tolist() + [0.0] * len(run_time)
        c.group_weights = [0.0] * len(sizes) + [COST_SCALE * g[2] ** 2 for g in run_time]
        c.n_residuals = at
        c.starts = []
        c.n_links = len(links)
        c.sphere_link = [index[f] for f in cp.sphere_frame]
        c.sphere_offset = cp.off.ravel().tolist()
        c.sphere_radius = cp.radii.tolist()
        c.penetration_rows, c.penetration_margin = S, o.penetration_margin_m
        targets_end, self.object_param = pr.param_layout["T"]  # T_object_world follows the wrist pose
        c.object_param = self.object_param
        nrm, off, start = cp.parts.stacked_planes
        c.plane_normal, c.plane_offset, c.part_start = nrm.ravel().tolist(), off.tolist(), start.tolist()
        c.pair_a, c.pair_b = cp.pairs[:, 0].tolist(), cp.pairs[:, 1].tolist()
        c.pair_group, c.n_pair_groups, c.self_margin = list(range(P)), P, o.self_collision_margin_m
        groups = [np.asarray(cp.link_spheres[l], int) for l in cp.links]
        c.contact_rows = K
        c.contact_first = np.r_[0, np.cumsum([len(g) for g in groups])].astype(int).tolist()
        c.contact_spheres = np.concatenate(groups).tolist()
        c.fc_rows = 6 if fc else 0
        R, t = cp.T_wo[:3, :3], cp.T_wo[:3, 3]
        c.fc_center = (R.T @ (cp.center - t)).tolist()
        c.fc_length = cp.WRENCH_LENGTH_M
        c.check()
        self.core = c
        T_ow = np.linalg.inv(cp.T_wo)
        self.params = np.concatenate([np.zeros(targets_end), cp.T0.ravel(), T_ow.ravel()])

    def set_penetration_weight(self, w: float) -> None:
        weights = list(self.core.group_weights)
        weights[self._pen_group] = COST_SCALE * w ** 2
        self.core.group_weights = weights

    def pose(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(q (n_joints,), T_world_wrist) of a kernel variable x = [q_independent; δt; δθ]."""
        h, n = self.cp.hand, self.cp.n
        q = np.clip(h.coupling.expand(np.asarray(x[:n], float)), h.lower, h.upper)
        return q, compose_wrist_pose(self.cp.T0, np.asarray(x[n:], float))

    def evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(r, J) of the kernel at x (all rows: the generated ones first, then those of ``rows``)."""
        lib = self.kernel.compiled
        return _core.lm_evaluate(str(lib.library.path), lib.name, self.core, np.ascontiguousarray(x, float),
                                 self.params)

    def solve(self, stages) -> KernelSolution:
        """One LM solve per (penetration weight, iterations) stage, each from the last one's solution."""
        lib = self.kernel.compiled
        x = np.asarray(self.core.anchor, float)
        total, status = 0, 3
        cost = float("nan")
        st = _core.LMSettings()
        st.gtol, st.ftol, st.xtol = 1e-9, 1e-7, 1e-10
        st.lambda0, st.warm_start, st.restart, st.irls_iterations = 1e-3, False, 0, 0
        st.damping, st.max_rejects = 1, 16  # the NumPy solver's update: lambda / 3, x 4 up to ~1e8
        for w_pen, iters in stages:
            self.set_penetration_weight(w_pen)
            st.max_iter = max(int(iters), 1)
            X, _, F, it, stat, _ = _core.lm_solve_sequence(str(lib.library.path), lib.name, self.core, st, x,
                                                          self.params[None])
            if np.all(np.isfinite(X[0])):
                x = X[0]
            total += int(it[0])
            status, cost = int(stat[0]), float(F[0]) / (2 * COST_SCALE)
        q, T = self.pose(x)
        return KernelSolution(x[:self.cp.n].copy(), q, T, cost, total, status, str(_core.LM_STATUS[status]))
