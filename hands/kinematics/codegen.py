"""Compiling CasADi functions to C (CodeGenerator + gcc), cached on disk, and calling them fast.

The cache key is the SHA-256 of the generated C source (which contains the CasADi version) together with the
compiler's identity and flags, so a changed model, point set, CasADi or compiler gives a new library and an
unchanged one is loaded without compiling. The cache is ``$RETARGET_CACHE_DIR`` or ``~/.cache/retarget``
(sub-folder ``casadi``); libraries are written under a temporary name and renamed, so processes that
compile the same function at once do not see half-written files.

Two ways to call the result:
- ``casadi.external`` Functions: drop-in replacements for the SX functions inside CasADi graphs, ``map`` etc.
- :class:`CKernel`: a ctypes caller of one generated function with preallocated buffers (a few µs per call)
  and a C loop over many configurations (``batch``) appended to the generated source.

No compiler (or a failing one) is never hidden: :class:`CompiledKinematics` warns and reports
``backend == "sx"`` with ``fallback_reason``, or raises :class:`CodegenError` when ``fallback=False``.
"""
from __future__ import annotations

import ctypes
import fcntl
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from hands.fileio import cache_root

from ..arrays import read_only
from ..errors import HandsError, InputError, UnknownNameError

CFLAGS: tuple[str, ...] = ("-O3", "-shared", "-fPIC")
# Generated kernels are one long straight-line function, and gcc's dominator optimisation ("tree SSA incremental"
# updates) grows faster than linearly in its length: on Shadow's 292 kB object-aware kernel -O3 takes ~13 s of CPU,
# -O1 ~15 s, -O1 -fno-tree-dominator-opts ~3 s, the kernel then running ~1.35x slower (2.9 -> 3.7-3.9 us per call,
# ~8 % more time per object-aware solve, whose time is mostly the C++ core's; bench/RESULTS.md, stop 6). Small kernels (every object-free one) compile in about a
# second at -O3 and keep it; from LARGE_SOURCE_BYTES of C on, the fast-compiling flags are used.
LARGE_SOURCE_BYTES = 150_000
CFLAGS_LARGE: tuple[str, ...] = ("-O1", "-fno-tree-dominator-opts", "-shared", "-fPIC")
COMPILE_TIMEOUT_S = 900.0
_CG_OPTIONS = {"with_header": False, "casadi_int": "long long int", "casadi_real": "double"}


class CodegenError(HandsError):
    """C code generation or compilation failed (no compiler, compiler error, unwritable cache)."""


def cache_dir(path: str | os.PathLike | None = None) -> Path:
    """Where compiled libraries live: :func:`hands.fileio.cache_root` (``path`` when given) + /casadi."""
    return cache_root(path) / "casadi"


def find_compiler(compiler: str | None = None) -> str | None:
    """Path of the C compiler: ``compiler``, else $RETARGET_CC, $CC, gcc, cc (None when none exists)."""
    cands = [compiler] if compiler else [os.environ.get("RETARGET_CC"), os.environ.get("CC"), "gcc", "cc"]
    for c in cands:
        if c:
            found = shutil.which(c)
            if found:
                return found
    return None


@lru_cache(maxsize=8)
def _compiler_identity(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
        return f"{cc}\n{out.stdout.splitlines()[0] if out.stdout else ''}"
    except (OSError, subprocess.SubprocessError) as exc:
        raise CodegenError(f"C compiler {cc} does not run: {exc}") from None


def _batch_driver(fn: ca.Function) -> str:
    """C loop calling ``fn`` on n stacked input/output blocks (stride 0 broadcasts an input)."""
    name = fn.name()
    n_in, n_out = fn.n_in(), fn.n_out()
    sz_arg, sz_res = max(fn.sz_arg(), n_in), max(fn.sz_res(), n_out)
    return f"""
/* retarget: evaluate {name} on n blocks; input i of block k starts at arg0[i] + k*in_stride[i]. */
CASADI_SYMBOL_EXPORT int {name}_batch(const casadi_real** arg0, const casadi_int* in_stride, casadi_real** res0,
                                      const casadi_int* out_stride, casadi_int n, casadi_int* iw, casadi_real* w) {{
  const casadi_real* arg[{sz_arg}];
  casadi_real* res[{sz_res}];
  casadi_int i, k;
  for (i = 0; i < {sz_arg}; ++i) arg[i] = 0;
  for (i = 0; i < {sz_res}; ++i) res[i] = 0;
  for (k = 0; k < n; ++k) {{
    for (i = 0; i < {n_in}; ++i) arg[i] = arg0[i] + k * in_stride[i];
    for (i = 0; i < {n_out}; ++i) res[i] = res0[i] ? res0[i] + k * out_stride[i] : 0;
    if ({name}(arg, res, iw, w, 0)) return (int)(k + 1);
  }}
  return 0;
}}
"""


@dataclass(frozen=True)
class CompiledLibrary:
    """A shared library built from CasADi functions."""

    path: Path
    source: Path
    key: str
    function_names: tuple[str, ...]
    compiler: str
    compiled_now: bool  # False: loaded from the cache
    compile_seconds: float

    def external(self, name: str) -> ca.Function:
        if name not in self.function_names:
            raise UnknownNameError("function", name, self.function_names, str(self.path))
        return ca.external(name, str(self.path))


def compile_library(
    functions: Sequence[ca.Function],
    name: str,
    *,
    batch: Sequence[ca.Function] = (),
    cache_dir_: str | os.PathLike | None = None,
    compiler: str | None = None,
) -> CompiledLibrary:
    """Generate C for ``functions`` (+ a batch loop for each of ``batch``), compile, cache; CodegenError on failure."""
    cc = find_compiler(compiler)
    if cc is None:
        tried = compiler or "$RETARGET_CC, $CC, gcc, cc"
        raise CodegenError(f"no C compiler found (tried {tried}); install gcc (apt-get install gcc)")
    cg = ca.CodeGenerator(f"{name}.c", _CG_OPTIONS)
    for f in functions:
        cg.add(f)
    src = cg.dump() + "".join(_batch_driver(f) for f in batch)
    ident = _compiler_identity(cc)
    flags = compile_flags(len(src))
    key = hashlib.sha256("\n".join([src, ident, " ".join(flags)]).encode()).hexdigest()[:24]
    d = cache_dir(cache_dir_)
    lib = d / f"{name}_{key}.so"
    c_file = d / f"{name}_{key}.c"
    names = tuple(f.name() for f in functions)
    if lib.is_file() and _loads(lib, names):
        return CompiledLibrary(lib, c_file, key, names, cc, False, 0.0)
    lock_path = d / f".{name}_{key}.lock"
    try:
        d.mkdir(parents=True, exist_ok=True)
        lock = open(lock_path, "w")
    except OSError as exc:
        raise CodegenError(f"cannot write to the compile cache {d}: {exc} (set RETARGET_CACHE_DIR)") from None
    with lock:
        # One compiler per library: a second process (a test worker, a pool) waits here for the first one's
        # result instead of compiling the same source again.
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if lib.is_file():
                if _loads(lib, names):
                    return CompiledLibrary(lib, c_file, key, names, cc, False, 0.0)
                # a truncated or foreign file under the key's name (a crash, a full disk): rebuilt once, said
                warnings.warn(f"cached library {lib} is corrupt (it does not load or lacks {', '.join(names)}); "
                              "rebuilding it", RuntimeWarning, stacklevel=2)
                lib.unlink()
            out = _compile(src, name, key, d, lib, c_file, names, cc, flags)
            if not _loads(lib, names):
                raise CodegenError(f"{cc} built {lib} but it does not load or lacks {', '.join(names)}")
            return out
        finally:
            # No lock file left behind. A process still waiting on this (unlinked) file's lock finds the
            # library when it gets the lock; if the build failed it compiles itself (rename keeps that safe).
            try:
                lock_path.unlink()
            except OSError:
                pass


def _loads(lib: Path, names: Sequence[str]) -> bool:
    """The library is a loadable shared object exporting every function (a cheap integrity check)."""
    try:
        with open(lib, "rb") as fh:
            if fh.read(4) != b"\x7fELF":  # (dlopen alone would return a copy this process already has mapped)
                return False
        handle = ctypes.CDLL(str(lib))
        return all(hasattr(handle, n) for n in names)
    except OSError:
        return False


def compile_flags(source_bytes: int) -> tuple[str, ...]:
    """The gcc flags for a generated source of this size (see LARGE_SOURCE_BYTES)."""
    return CFLAGS_LARGE if source_bytes >= LARGE_SOURCE_BYTES else CFLAGS


def _compile(src, name, key, d, lib, c_file, names, cc, flags) -> CompiledLibrary:
    try:
        fd, tmp_c = tempfile.mkstemp(prefix=f".{name}_", suffix=".c", dir=d)
        with os.fdopen(fd, "w") as fh:
            fh.write(src)
        tmp_so = tmp_c[:-2] + ".so"
    except OSError as exc:
        raise CodegenError(f"cannot write to the compile cache {d}: {exc} (set RETARGET_CACHE_DIR)") from None
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([cc, *flags, "-o", tmp_so, tmp_c, "-lm"], capture_output=True, text=True,
                              timeout=COMPILE_TIMEOUT_S)
        if proc.returncode != 0:
            raise CodegenError(f"{cc} failed on {name}.c (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
        os.replace(tmp_so, lib)
        os.replace(tmp_c, c_file)
    except subprocess.TimeoutExpired:
        raise CodegenError(f"{cc} took longer than {COMPILE_TIMEOUT_S:g} s on {name}.c (not compiled)") from None
    finally:
        for t in (tmp_c, tmp_so):
            if os.path.exists(t):
                os.unlink(t)
    return CompiledLibrary(lib, c_file, key, names, cc, True, time.perf_counter() - t0)


class CKernel:
    """ctypes caller of one generated CasADi function with dense inputs/outputs and preallocated buffers.

    ``inputs[i]`` / ``outputs[j]`` are flat float64 buffers (CasADi column-major order of each argument).
    ``__call__`` copies the given inputs in, runs the C code and returns the output buffers themselves
    (overwritten by the next call); ``batch`` runs the appended C loop over N stacked configurations.
    Not thread-safe (one set of buffers per kernel).
    """

    def __init__(self, library: CompiledLibrary, fn: ca.Function):
        self.fn = fn
        self.name = fn.name()
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise CodegenError(f"{self.name}: input {fn.name_in(i)} is sparse; CKernel needs dense inputs")
        for j in range(fn.n_out()):
            if not fn.sparsity_out(j).is_dense():
                raise CodegenError(f"{self.name}: output {fn.name_out(j)} is sparse; densify it before compiling")
        self._lib = ctypes.CDLL(str(library.path))
        self._cfun = self._lib[self.name]
        self._cfun.restype = ctypes.c_int
        self._cbatch = getattr(self._lib, f"{self.name}_batch", None)
        self.in_sizes = tuple(fn.nnz_in(i) for i in range(fn.n_in()))
        self.out_sizes = tuple(fn.nnz_out(j) for j in range(fn.n_out()))
        self.inputs = [np.zeros(n) for n in self.in_sizes]
        self.outputs = [np.zeros(n) for n in self.out_sizes]
        self._iw = np.zeros(max(fn.sz_iw(), 1), dtype=np.int64)
        self._w = np.zeros(max(fn.sz_w(), 1))
        sz_arg, sz_res = max(fn.sz_arg(), fn.n_in()), max(fn.sz_res(), fn.n_out())
        self._arg = (ctypes.c_void_p * sz_arg)(*[a.ctypes.data for a in self.inputs])
        self._res = (ctypes.c_void_p * sz_res)(*[o.ctypes.data for o in self.outputs])
        self._iw_p = ctypes.c_void_p(self._iw.ctypes.data)
        self._w_p = ctypes.c_void_p(self._w.ctypes.data)
        self._mem = ctypes.c_int(0)

    def run(self) -> None:
        """Evaluate on the current contents of ``inputs`` into ``outputs``."""
        if self._cfun(self._arg, self._res, self._iw_p, self._w_p, self._mem):
            raise CodegenError(f"compiled {self.name} returned an error")

    def __call__(self, *inputs) -> list[np.ndarray]:
        for buf, a in zip(self.inputs, inputs):
            buf[:] = a
        self.run()
        return self.outputs

    def batch(self, inputs: Sequence[np.ndarray], n: int) -> list[np.ndarray]:
        """Inputs of shape (n, size_i) (or (size_i,) to broadcast); outputs (n, size_j), fresh arrays."""
        if self._cbatch is None:
            raise CodegenError(f"library has no batch loop for {self.name}")
        ins = []
        strides = (ctypes.c_longlong * len(self.in_sizes))()
        for i, (a, size) in enumerate(zip(inputs, self.in_sizes)):
            a = np.ascontiguousarray(a, dtype=float)
            if a.shape == (size,):
                strides[i] = 0
            elif a.shape == (n, size):
                strides[i] = size
            else:
                raise InputError(f"{self.name} batch input {i} must be ({size},) or ({n}, {size}), got {a.shape}")
            ins.append(a)
        outs = [np.empty((n, size)) for size in self.out_sizes]
        arg = (ctypes.c_void_p * len(ins))(*[a.ctypes.data for a in ins])
        res = (ctypes.c_void_p * len(outs))(*[o.ctypes.data for o in outs])
        ostr = (ctypes.c_longlong * len(outs))(*self.out_sizes)
        rc = self._cbatch(arg, strides, res, ostr, ctypes.c_longlong(n), self._iw_p, self._w_p)
        if rc:
            raise CodegenError(f"compiled {self.name} failed on batch entry {rc - 1}")
        return outs


class CompiledKinematics:
    """The compiled fast path of a :class:`hands.kinematics.symbolic.SymbolicFK`.

    - ``backend``: "compiled" (C via gcc, ``library`` says where) or "sx" (fallback; ``fallback_reason``).
    - ``positions_fn``, ``jacobian_fn``, ``orientations_fn``: casadi.external Functions (same signatures as
      the SX ones) or, in the fallback, the SX functions themselves.
    - ``__call__(x, T)`` -> (p (3k,), J (3k, n_var), R (m,3,3), J_w (3m, n_var)): one configuration, the
      per-frame solver's call. ``batch(X, T)`` -> the same with a leading N, computed by a C loop.
    """

    def __init__(self, sym, *, cache_dir=None, compiler: str | None = None, fallback: bool = True):
        self.sym = sym
        self.n_var, self.n_points, self.n_frames = sym.n_var, sym.n_points, sym.n_frames
        self.variable_names = sym.variable_names
        self.library: CompiledLibrary | None = None
        self.fallback_reason = ""
        kern = sym.kernel_fn
        try:
            self.library = compile_library(
                [sym.positions_fn, sym.jacobian_fn, sym.orientations_fn, kern],
                f"fk_{kern.name()}", batch=[kern], cache_dir_=cache_dir, compiler=compiler,
            )
            self._kernel = CKernel(self.library, kern)
            self.positions_fn = self.library.external(sym.positions_fn.name())
            self.jacobian_fn = self.library.external(sym.jacobian_fn.name())
            self.orientations_fn = self.library.external(sym.orientations_fn.name())
            self.backend = "compiled"
        except (CodegenError, OSError, RuntimeError) as exc:
            if not fallback:
                raise exc if isinstance(exc, CodegenError) else CodegenError(str(exc)) from None
            self.fallback_reason = str(exc)
            warnings.warn(
                f"compiled kinematics unavailable for {sym.name!r}, using the (slower) CasADi SX functions: {exc}",
                RuntimeWarning, stacklevel=3,
            )
            self._kernel = None
            self.positions_fn, self.jacobian_fn, self.orientations_fn = (
                sym.positions_fn, sym.jacobian_fn, sym.orientations_fn)
            self.backend = "sx"
        nk, nv, nm = 3 * self.n_points, self.n_var, self.n_frames
        self._shapes = ((nk,), (nk, nv), (nm, 3, 3), (3 * nm, nv))
        if self._kernel is not None:
            self._x_buf, self._T_buf = self._kernel.inputs
            self._T_mat = self._T_buf.reshape(4, 4)
            self._views = tuple(o.reshape(s) for o, s in zip(self._kernel.outputs, self._shapes))
            for v in self._views:
                v.setflags(write=False)
        self._eye = np.eye(4).ravel()

    def _check(self, x, T_world_wrist):
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_var,):
            raise InputError(
                f"x must have shape ({self.n_var},) = [{', '.join(self.variable_names)}], got {x.shape}"
            )
        if T_world_wrist is None:
            T = self._eye
        else:
            T = np.asarray(T_world_wrist, dtype=float)
            if T.shape != (4, 4):
                raise InputError(f"T_world_wrist must be a (4,4) homogeneous transform, got shape {T.shape}")
        return x, T

    def __call__(self, x, T_world_wrist=None, *, copy: bool = True, check: bool = True):
        """(p, J, R, J_w) at one configuration; T_world_wrist: the wrist pose (fixed) or T_ref (free), identity if
        None.

        ``check`` rejects NaN/inf (and absurd magnitudes > ~1e150, through one dot product); off, NaN in
        gives NaN out. ``copy=False`` returns read-only views of the kernel's buffers, valid until the next
        call (the solver's zero-copy path).
        """
        if self._kernel is None:
            x, T = self._check(x, T_world_wrist)
            if check and not (np.isfinite(x).all() and np.isfinite(T).all()):
                raise InputError("x or T_world_wrist contains NaN or inf")
            outs = [np.asarray(o).ravel() for o in self.sym.kernel_fn.call([x, T.ravel()])]
            return tuple(read_only(o.reshape(s), None, copy=False) for o, s in zip(outs, self._shapes))
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_var,):
            raise InputError(f"x must have shape ({self.n_var},) = [{', '.join(self.variable_names)}], got {x.shape}")
        self._x_buf[:] = x
        if T_world_wrist is None:
            self._T_buf[:] = self._eye
        else:
            T = np.asarray(T_world_wrist, dtype=float)
            if T.shape != (4, 4):
                raise InputError(f"T_world_wrist must be a (4,4) homogeneous transform, got shape {T.shape}")
            self._T_mat[:] = T
        if check and not math.isfinite(self._x_buf.dot(self._x_buf) + self._T_buf.dot(self._T_buf)):
            raise InputError("x or T_world_wrist contains NaN, inf or absurdly large values")
        self._kernel.run()
        if not copy:
            return self._views
        return tuple(read_only(v, None) if v.size else v for v in self._views)

    def batch(self, X, T_world_wrist=None):
        """(p (N,3k), J (N,3k,n_var), R (N,m,3,3), J_w (N,3m,n_var)) for X (N, n_var); one T_world_wrist for all."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_var:
            raise InputError(f"X must have shape (N, {self.n_var}), got {X.shape}")
        _, T = self._check(X[0] if len(X) else np.zeros(self.n_var), T_world_wrist)
        if not (np.isfinite(X).all() and np.isfinite(T).all()):
            raise InputError("X or T_world_wrist contains NaN or inf")
        n = X.shape[0]
        if self._kernel is None:
            mapped = self.sym.kernel_fn.map(n, "serial")
            outs = [np.asarray(o).T for o in mapped.call([X.T, T.ravel()])]
        else:
            outs = self._kernel.batch([X, T.ravel()], n)
        return tuple(read_only(o.reshape((n,) + s), None, copy=False) for o, s in zip(outs, self._shapes))

    def __repr__(self) -> str:
        where = self.library.path if self.library else f"fallback: {self.fallback_reason}"
        return f"CompiledKinematics({self.sym.name!r}, backend={self.backend!r}, {where})"


