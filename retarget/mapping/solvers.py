"""Solvers for a built :class:`~retarget.mapping.problem.MappingProblem`. They only read the problem.

- ``"lm"`` (default, the fast path): box-constrained robust Levenberg–Marquardt over the problem's
  residual/Jacobian: the hand-only kernel (``problem.kernel_fn``, compiled to C by CasADi's code generator, one
  library per hand, rule and wrist mode) and the penetration / self-collision rows computed at run time from
  it (``problem.runtime``), run frame after frame in the C++ core (``retarget._core.lm_solve_sequence``) with
  warm start and an optional temporal smoothness term. Without a C compiler the same algorithm and rows run
  in NumPy (:func:`evaluate_problem`; slower; reported in ``backend`` and ``fallback_reason``).
- ``"ipopt"``: the same objective, cold-started per frame through CasADi's nlpsol (IPOPT), for offline data and
  as a reference. ``IpoptSolver(penetration_constraint=True)`` turns the signed penetration rows
  m + r_j − sd(c_j) ≤ 0 into hard constraints and accepts one start per frame (e.g. the penalty solution). It is
  experimental and not exposed by the Retargeter: on DexMV frames 40–79 (Shadow, rule C, started from the LM
  penalty solution) 15 of 40 frames reached IPOPT's optimality test within 200 iterations, at 1.4 s per frame,
  and the error rose from 6.9 to 27 mm; the penalty (weight 1e4) already holds the sphere model's penetration
  to 0.4 mm.
"""
from __future__ import annotations

import ctypes
import threading
import time
import warnings
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

import retarget._core as _core
from hands.kinematics.codegen import CodegenError, compile_library

from ..errors import RetargetError
from .costs import kernel_value
from .problem import MappingProblem
from .runtime_terms import evaluate

SOLVERS = ("lm", "ipopt")


@dataclass(frozen=True)
class SolverOptions:
    max_iterations: int = 300  # hard object frames need ~200 from a warm start (DexMV 49, Shadow); most take < 30
    gradient_tolerance: float = 1e-9
    cost_tolerance: float = 1e-5  # stop when an accepted step lowers the objective by less than this·(F + 1)
    step_tolerance: float = 1e-9
    initial_damping: float = 1e-3
    warm_start: bool = True
    smoothness: float = 0.0  # weight on ‖x_t − x_{t−1}‖² (rad², m²) between consecutive converged frames
    restarts: int = 8  # extra deterministic starting points (mid-range, quasi-random) tried on cold frames
    restart_every_frame: bool = False  # also on warm-started frames (for independent poses)
    # 0: the robust kernels enter the Gauss-Newton model by their exact Hessian in r. k > 0: on warm-started
    # frames the first k accepted steps use their IRLS weight w·rho'(u)/u instead (the quadratic touching rho
    # from above: far fewer rejected steps), convergence being declared only in the exact phase; cold starts and
    # restarts stay exact (an IRLS start from far away picks other basins). See cpp_ext/src/lm_solver.cpp,
    # Solver::objective. None: the retargeter's choice, OBJECT_IRLS_ITERATIONS with an object (its frames take
    # ~25 % fewer iterations, with the retry of every unconverged frame converging as many or more frames on
    # all five built-in hands, bench/RESULTS.md), 0 without (object-free mapping as measured before); solve_lm
    # reads None as 0.
    irls_iterations: int | None = None

    def __post_init__(self) -> None:
        if self.irls_iterations is not None and self.irls_iterations < 0:
            raise RetargetError(f"irls_iterations must be >= 0, got {self.irls_iterations}")
        if self.max_iterations < 1:
            raise RetargetError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if self.smoothness < 0:
            raise RetargetError(f"smoothness must be >= 0, got {self.smoothness}")


# SolverOptions.irls_iterations=None with an object (see there)
OBJECT_IRLS_ITERATIONS = 2


@dataclass(frozen=True)
class RawSolution:
    """What a solver returns per frame, before the retargeter turns it into results."""

    x: np.ndarray  # (T, n_var)
    residuals: np.ndarray  # (T, n_residuals)
    cost: np.ndarray  # (T,)
    iterations: np.ndarray  # (T,)
    status: np.ndarray  # (T,) STATUS_NAMES index
    seconds: np.ndarray  # (T,)
    backend: str


class CompiledProblem:
    """A problem's hand-only kernel (``problem.kernel_fn``) compiled to a shared library (cached on disk).

    The library depends on the hand, the rule and the wrist mode only: objects, margins, weights and
    self-collision pairs are run-time data (``problem.runtime``), so a new object compiles nothing. Without a
    compiler (or when gcc fails) the mapping runs the NumPy twin; that is said once per problem as a
    RuntimeWarning and in every result's ``backend`` / ``fallback_reason``.
    """

    def __init__(self, problem: MappingProblem, *, compiler: str | None = None):
        self.problem = problem
        fn = problem.kernel_fn
        self.name = fn.name()
        try:
            self.library = compile_library([fn], self.name, compiler=compiler)
            self.backend = "compiled"
            self.fallback_reason = ""
            # Keep the library mapped for the life of this object: the C++ kernel's dlopen per call is then a
            # reference-count increment, not a fresh load (which costs milliseconds).

            self._keepalive = ctypes.CDLL(str(self.library.path))
        except CodegenError as exc:
            self.library = None
            self.backend = "numpy"
            self.fallback_reason = str(exc)
            warnings.warn(f"{problem.hand_name}: mapping runs without compiled code (slower): {exc}",
                          RuntimeWarning, stacklevel=2)
        # per (smoothness, restarts): a retargeter alternates two (the sequence, then its retry of failed frames),
        # and building one copies every plane and pair (~5 ms with an object)
        self._core_problems: dict[tuple[float, int], object] = {}

    def core_problem(self, lo, hi, smooth, starts):
        """The C++ kernel's LMProblem (bounds, groups, run-time terms), built once per problem."""
        pr, rt = self.problem, self.problem.runtime
        sizes, kernels, gparams, weights = pr.group_arrays()
        c = _core.LMProblem()
        c.n_var, c.n_generated, c.n_residuals = pr.n_var, rt.n_generated, pr.n_residuals
        c.lower, c.upper, c.smooth = lo.tolist(), hi.tolist(), smooth.tolist()
        c.group_sizes, c.group_kernels = sizes.tolist(), kernels.tolist()
        c.group_params, c.group_weights = gparams.tolist(), weights.tolist()
        c.starts = np.asarray(starts, float).ravel().tolist()
        c.n_links = len(rt.links)
        c.sphere_link, c.sphere_offset = rt.sphere_link.tolist(), rt.sphere_offset.ravel().tolist()
        c.sphere_radius = rt.sphere_radius.tolist()
        c.penetration_rows, c.penetration_margin = rt.penetration_rows, rt.penetration_margin
        c.object_param = rt.object_param
        c.plane_normal, c.plane_offset = rt.plane_normal.ravel().tolist(), rt.plane_offset.tolist()
        c.part_start = rt.part_start.tolist()
        c.pair_a, c.pair_b, c.pair_group = rt.pair_a.tolist(), rt.pair_b.tolist(), rt.pair_group.tolist()
        c.n_pair_groups, c.self_margin = rt.n_pair_groups, rt.self_margin
        c.check()
        return c


def start_compile(kernel_fn) -> threading.Thread:
    """Compile a problem's kernel in a background thread and return it (started). gcc runs as a process of its
    own, so the caller's Python work meanwhile (the self-collision pair sampling, ~2 s cold) shares the two
    cores with it instead of queueing behind it. :class:`CompiledProblem` then finds the library in the cache, or
    waits on its build lock (:func:`hands.kinematics.codegen.compile_library`) while it is being built. This
    thread reports nothing: a failed build is built again by CompiledProblem, which says why."""

    def build():
        try:
            compile_library([kernel_fn], kernel_fn.name())
        except Exception:  # noqa: BLE001 - CompiledProblem repeats the build and reports its error
            pass

    thread = threading.Thread(target=build, name=f"compile {kernel_fn.name()}", daemon=True)
    thread.start()
    return thread


def solve_lm(
    problem: MappingProblem,
    params: np.ndarray,
    x0: np.ndarray,
    options: SolverOptions = SolverOptions(),
    compiled: CompiledProblem | None = None,
) -> RawSolution:
    """Run the projected robust LM frame by frame over ``params`` (T, n_params)."""
    params = np.ascontiguousarray(params, dtype=float)
    if params.ndim != 2 or params.shape[1] != problem.n_params:
        raise RetargetError(f"params must be (T, {problem.n_params}), got {params.shape}")
    x0 = np.ascontiguousarray(x0, dtype=float)
    if x0.shape != (problem.n_var,):
        raise RetargetError(f"x0 must be ({problem.n_var},), got {x0.shape}")
    if compiled is None:
        compiled = CompiledProblem(problem)
    if compiled.library is not None:
        key = (options.smoothness, options.restarts)
        core = compiled._core_problems.get(key)
        if core is None:
            core = compiled._core_problems[key] = compiled.core_problem(*_box_and_smoothness(problem, options),
                                                                        start_points(problem, options.restarts))
        st = _core.LMSettings()
        st.max_iter, st.gtol, st.ftol = options.max_iterations, options.gradient_tolerance, options.cost_tolerance
        st.xtol, st.lambda0, st.warm_start = options.step_tolerance, options.initial_damping, options.warm_start
        st.restart = 2 if options.restart_every_frame else 1
        st.irls_iterations = options.irls_iterations or 0
        X, R, cost, it, status, sec = _core.lm_solve_sequence(
            str(compiled.library.path), compiled.name, core, st, x0, params)
        return RawSolution(X, R, cost, it, status, sec, "compiled")
    return _solve_lm_numpy(problem, params, x0, *_box_and_smoothness(problem, options), options)


def _box_and_smoothness(problem: MappingProblem, options: SolverOptions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The solvers' bounds (infinite ones as ±1e30) and per-variable smoothness weights."""
    lo = np.ascontiguousarray(np.where(np.isfinite(problem.lower), problem.lower, -1e30))
    hi = np.ascontiguousarray(np.where(np.isfinite(problem.upper), problem.upper, 1e30))
    return lo, hi, np.full(problem.n_var, float(options.smoothness))


def evaluate_problem(problem: MappingProblem, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """r (m,) and J (m, n) as the LM solvers see them: the kernel's rows, then the run-time rows (NumPy)."""
    r0, J0, frames, fjac = problem.kernel_fn(x, p[:problem.kernel_fn.nnz_in(1)])
    r1, J1 = evaluate(problem.runtime, p, np.asarray(frames).ravel(), np.asarray(fjac))
    return np.concatenate([np.asarray(r0).ravel(), r1]), np.vstack([np.asarray(J0).reshape(-1, problem.n_var), J1])


_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79, 83, 89, 97, 101,
           103, 107, 109, 113, 127, 131, 137, 139, 149, 151)


@lru_cache(maxsize=64)
def _halton(n: int, d: int) -> np.ndarray:
    """First n points of the (unscrambled) Halton sequence in [0,1)^d: radical inverses in the first d primes."""
    if d > len(_PRIMES):
        raise RetargetError(f"restarts support at most {len(_PRIMES)} joints, got {d}")
    out = np.zeros((n, d))
    for j, b in enumerate(_PRIMES[:d]):
        for i in range(n):
            f, x, k = 1.0, 0.0, i
            while k:
                f /= b
                x += f * (k % b)
                k //= b
            out[i, j] = x
    out.setflags(write=False)  # cached: computed once per (n, d), shared by every call
    return out


def start_points(problem: MappingProblem, k: int) -> np.ndarray:
    """k deterministic starts: the middle of the joint ranges, then Halton points inside them (wrist δ = 0)."""
    n_q = problem.n_independent
    lo, hi = np.asarray(problem.lower[:n_q]), np.asarray(problem.upper[:n_q])
    pts = []
    if k > 0:
        pts.append(0.5 * (lo + hi))
    if k > 1:
        pts += list(lo + _halton(k, n_q)[1:] * (hi - lo))  # row 0 of the sequence is the origin corner
    out = np.zeros((len(pts), problem.n_var))
    if pts:
        out[:, :n_q] = pts
    return np.ascontiguousarray(out)


def _solve_lm_numpy(problem, params, x0, lo, hi, smooth, options) -> RawSolution:
    """The C++ kernel's algorithm in NumPy (reference and no-compiler fallback); see cpp_ext/src/lm_solver.cpp."""
    sizes, kernels, gparams, weights = problem.group_arrays()
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    T, n = params.shape[0], problem.n_var
    X = np.full((T, n), np.nan)
    Rs = np.full((T, problem.n_residuals), np.nan)
    cost = np.full(T, np.nan)
    iters = np.zeros(T, np.int32)
    status = np.full(T, 6, np.int32)
    secs = np.zeros(T)

    def objective(x, r, J, xprev, need_grad, exact=True):
        F, g, H = 0.0, np.zeros(n), np.zeros((n, n))
        for s, z, k, c, w in zip(starts, sizes, kernels, gparams, weights):
            rg = r[s:s + z]
            u2 = float(rg @ rg)
            if k == 0:
                rho, om, rad = u2, 2.0, 0.0
            elif k == 1:
                sq = np.sqrt(u2 + c * c)
                rho, om, rad = sq - c, 1.0 / sq, 1.0 / sq**3
            else:
                u = np.sqrt(u2)
                rho, om, rad = (u2 / (2 * c), 1.0 / c, 0.0) if u <= c else (u - 0.5 * c, 1.0 / u, 1.0 / u**3)
            F += w * rho
            if need_grad:
                Jg = J[s:s + z]
                v = Jg.T @ rg
                g += w * om * v
                H += w * om * (Jg.T @ Jg)
                if exact:  # the kernel's radial curvature; the IRLS model leaves it out (see SolverOptions)
                    H -= w * rad * np.outer(v, v)
        if xprev is not None:
            d = x - xprev
            F += float(np.sum(smooth * d * d))
            g += 2 * smooth * d
            H[np.diag_indices(n)] += 2 * smooth
        return F, g, H

    def ev(x, p):
        return evaluate_problem(problem, x, p)

    def frame(x, p, prev, irls_left):
        x = np.clip(x, lo, hi)
        r, J = ev(x, p)
        F, g, H = objective(x, r, J, prev, True, irls_left == 0)
        if not np.isfinite(F):
            return x, r, F, 0, 4
        lam, nu, st, it = options.initial_damping, 2.0, 3, 0
        while it < options.max_iterations:
            free = ~(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)))
            pg = np.max(np.abs(g[free]), initial=0.0)
            if pg < options.gradient_tolerance:
                st = 0
                break
            accepted = False
            for _ in range(12):
                step = _damped_step(H, g, x, lo, hi, free, lam)
                xt = np.clip(x + step, lo, hi)
                rt, Jt = ev(xt, p)
                Ft, _, _ = objective(xt, rt, Jt, prev, False)
                if np.isfinite(Ft) and Ft < F:
                    accepted = True
                    break
                lam *= nu  # Nielsen's update, as in the C++ kernel
                nu *= 2.0
            if not accepted:
                # as in the C++ kernel: stationary to rounding if the projected gradient is already small
                st = 2 if pg < 1e-5 else 5
                break
            sx = xt - x
            pred = -(g @ sx + 0.5 * sx @ (H @ sx))
            gain = (F - Ft) / pred if pred > 0 else 0.0
            dF, dx = F - Ft, np.linalg.norm(sx)
            x, r, J, F = xt, rt, Jt, Ft
            lam = max(lam * max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3), 1e-12)
            nu = 2.0
            it += 1
            small_cost = dF <= options.cost_tolerance * (F + 1.0)
            small_step = dx <= options.step_tolerance * (np.linalg.norm(x) + options.step_tolerance)
            if irls_left > 0:  # as in the C++ kernel: a small IRLS step ends the IRLS phase, not the solve
                irls_left = 0 if small_cost or small_step else irls_left - 1
            elif small_cost or small_step:
                st = 1 if small_cost else 2
                break
            F, g, H = objective(x, r, J, prev, True, irls_left == 0)
        return x, r, F, it, st

    restart_points = start_points(problem, options.restarts)
    warm, prev = x0.copy(), None
    for t in range(T):
        tic = time.perf_counter()
        p = params[t]
        if not np.all(np.isfinite(p)):
            continue
        cold = not options.warm_start or prev is None
        x, r, F, it, st = frame(x0 if cold else warm, p, prev if options.smoothness > 0 else None,
                                0 if cold else options.irls_iterations or 0)  # as in the C++ kernel
        if options.restart_every_frame or cold:
            for xs0 in restart_points:
                xs, rs, Fs, its, sts = frame(xs0, p, prev if options.smoothness > 0 else None, 0)
                it += its
                better = (sts <= 2 and (st > 2 or Fs < F)) or (st > 2 and sts > 2 and Fs < F)
                if better:
                    x, r, F, st = xs, rs, Fs, sts
        X[t], Rs[t], cost[t], iters[t], status[t] = x, r, F, it, st
        if st <= 2:
            warm, prev = x.copy(), x.copy()
        secs[t] = time.perf_counter() - tic
    return RawSolution(X, Rs, cost, iters, status, secs, "numpy")


def _damped_step(H, g, x, lo, hi, free, lam):
    """The C++ kernel's damped step with active-set passes (variables carried past a bound are pinned there)."""
    n = len(x)
    step = np.zeros(n)
    pinned = np.zeros(n, bool)
    fr = np.flatnonzero(free)
    for _ in range(n + 1):
        if not len(fr):
            break
        A = H[np.ix_(fr, fr)].copy()
        A[np.diag_indices(len(fr))] += lam * np.maximum(np.diag(A), 1e-12) + 1e-12
        rhs = -g[fr] - H[np.ix_(fr, np.flatnonzero(pinned))] @ step[pinned]
        d = np.linalg.solve(A, rhs)
        v = x[fr] + d
        out = (v < lo[fr]) | (v > hi[fr])
        step[fr] = np.where(v < lo[fr], lo[fr] - x[fr], np.where(v > hi[fr], hi[fr] - x[fr], d))
        if not out.any():
            break
        pinned[fr[out]] = True
        fr = fr[~out]
    return step


class IpoptSolver:
    """Cold per-frame IPOPT solves of the same objective (and optional hard penetration constraints)."""

    def __init__(self, problem: MappingProblem, *, max_iterations: int = 300, tolerance: float = 1e-10,
                 penetration_constraint: bool = False):
        self.problem = problem
        x = ca.SX.sym("x", problem.n_var)
        p = ca.SX.sym("p", problem.n_params)
        r = problem.residual_fn(x, p)
        f, k, g = 0, 0, []
        if penetration_constraint and problem.penetration_fn is None:
            raise RetargetError("penetration_constraint needs a problem built with an object")
        for grp in problem.groups:
            rg = r[k:k + grp.size]
            if penetration_constraint and grp.name == "penetration":
                g.append(problem.penetration_fn(x, p))  # m + r_j − sd(c_j) ≤ 0, the signed rows, not the hinge
            else:
                f = f + grp.weight * kernel_value(grp.kernel, ca.dot(rg, rg), grp.param)
            k += grp.size
        self.n_g = int(sum(gi.numel() for gi in g))
        nlp = {"x": x, "p": p, "f": f, "g": ca.vertcat(*g) if g else ca.SX(0, 1)}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": max_iterations,
                "ipopt.tol": tolerance, "ipopt.acceptable_tol": 1e-8, "ipopt.sb": "yes"}
        self.solver = ca.nlpsol("mapping_ipopt", "ipopt", nlp, opts)

    def solve(self, params: np.ndarray, x0: np.ndarray, warm_start: bool = False) -> RawSolution:
        pr = self.problem
        T = params.shape[0]
        X = np.full((T, pr.n_var), np.nan)
        R = np.full((T, pr.n_residuals), np.nan)
        cost = np.full(T, np.nan)
        iters = np.zeros(T, np.int32)
        status = np.full(T, 6, np.int32)
        secs = np.zeros(T)
        lbx = np.where(np.isfinite(pr.lower), pr.lower, -1e20)
        ubx = np.where(np.isfinite(pr.upper), pr.upper, 1e20)
        x0 = np.asarray(x0, float)
        per_frame = x0.ndim == 2  # (T, n_var): one start per frame (e.g. a penalty solution to polish)
        guess = x0[0] if per_frame else x0
        for t in range(T):
            tic = time.perf_counter()
            p = params[t]
            if per_frame:
                guess = x0[t]
            if not np.all(np.isfinite(p)) or not np.all(np.isfinite(guess)):
                continue
            sol = self.solver(x0=guess, p=p, lbx=lbx, ubx=ubx, lbg=-1e20 if self.n_g else [],
                              ubg=1e-9 if self.n_g else [])
            stats = self.solver.stats()
            X[t] = np.asarray(sol["x"]).ravel()
            R[t] = np.asarray(pr.residual_fn(X[t], p)).ravel()
            cost[t] = float(sol["f"])
            iters[t] = int(stats.get("iter_count", 0))
            status[t] = 0 if stats.get("success", False) else (3 if "Maximum" in stats.get("return_status", "") else 7)
            if warm_start and status[t] == 0:
                guess = X[t]
            secs[t] = time.perf_counter() - tic
        return RawSolution(X, R, cost, iters, status, secs, "ipopt")
