"""The penetration and self-collision rows of a mapping problem, evaluated at run time from link poses.

The compiled part of a problem (``MappingProblem.kernel_fn``) depends on the hand and the rule only: it returns
the keypoint rows and, for every link that carries collision spheres, its pose (t_l, R_l) and geometric
Jacobian (Jv_l, Jω_l). The rows below are computed from those, with the object and the sphere pairs as data,
so a new object, margin or weight needs no compiler. The C++ kernel (cpp_ext/src/lm_solver.cpp, ``Model``)
computes exactly this; :func:`evaluate` is its NumPy twin (reference and no-compiler fallback).

Per sphere j on link l (offset o_j, radius r_j): c_j = t_l + R_l o_j, and for a world direction u
    uᵀ J_j = uᵀ Jv_l + (R_l o_j × u)ᵀ Jω_l        (J_j = Jv_l − [R_l o_j]× Jω_l; uᵀ[a]× = (u × a)ᵀ)
Penetration (object pose T_object_world in p; part k = {y : N_k y ≤ d_k}):
    sd_j = min_k max_f (n_f · y_j − d_f),  y_j = R_ow c_j + t_ow;   g_j = m + r_j − sd_j
    row:  max(0, g_j),  ∂/∂x = −(R_owᵀ n*)ᵀ J_j where g_j > 0   (n* the attaining face's normal)
Self-collision, per frame pair group G (retarget.mapping.self_collision.link_pair_groups):
    g_G = max_(a,b)∈G r_a + r_b + m − ‖c_a − c_b‖   (first maximum on ties)
    row:  max(0, g_G),  ∂/∂x = −uᵀ (J_a − J_b),  u = (c_a − c_b)/‖c_a − c_b‖ at the deepest pair
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hands.arrays import read_only


@dataclass(frozen=True, eq=False)
class RuntimeTerms:
    """Data of the run-time rows. Sphere j sits on link ``sphere_link[j]`` (index into ``links``)."""

    links: tuple[str, ...]
    sphere_link: np.ndarray  # (S,) int
    sphere_offset: np.ndarray  # (S, 3)
    sphere_radius: np.ndarray  # (S,)
    n_generated: int  # rows of the compiled part (they come first)
    penetration_rows: int  # S with an object, else 0
    penetration_margin: float
    object_param: int  # offset of T_object_world (16, row-major) in p; -1 without an object
    plane_normal: np.ndarray  # (F, 3) all parts' planes, object frame
    plane_offset: np.ndarray  # (F,)
    part_start: np.ndarray  # (n_parts + 1,) part k's planes are rows part_start[k]:part_start[k+1]
    pair_a: np.ndarray  # (P,) sphere pairs, grouped
    pair_b: np.ndarray
    pair_group: np.ndarray  # (P,) row of the group (0..n_groups-1), non-decreasing
    n_pair_groups: int
    self_margin: float

    @classmethod
    def build(cls, spheres, links, n_generated, penetration_rows, parts, penetration_margin, object_param,
              selection, self_margin) -> "RuntimeTerms":
        spheres = tuple(spheres)
        link = [links.index(s.frame) for s in spheres]
        if parts is not None:
            normals, offsets, starts = parts.stacked_planes
        else:
            normals, offsets, starts = np.zeros((0, 3)), np.zeros(0), np.zeros(1, int)
        a, b, grp = [], [], []
        if selection is not None and len(selection.pairs):
            from .self_collision import link_pair_groups  # deferred: trimesh, casadi, pinocchio

            for k, members in enumerate(link_pair_groups(spheres, selection.pairs).values()):
                for i, j in members:
                    a.append(i)
                    b.append(j)
                    grp.append(k)
        return cls(
            links=tuple(links), sphere_link=read_only(link, np.int32), sphere_offset=read_only([s.offset for s in spheres]).reshape(-1, 3),
            sphere_radius=read_only([s.radius for s in spheres]), n_generated=int(n_generated),
            penetration_rows=int(penetration_rows), penetration_margin=float(penetration_margin),
            object_param=int(object_param), plane_normal=read_only(normals), plane_offset=read_only(offsets),
            part_start=read_only(starts, np.int32), pair_a=read_only(a, np.int32), pair_b=read_only(b, np.int32),
            pair_group=read_only(grp, np.int32), n_pair_groups=(max(grp) + 1) if grp else 0, self_margin=float(self_margin),
        )

    @property
    def n_rows(self) -> int:
        return self.penetration_rows + self.n_pair_groups


def sphere_centres(rt: RuntimeTerms, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World centres c (S, 3) and lever arms a = R_l o (S, 3) from the kernel's ``frames`` output (12 L)."""
    F = np.asarray(frames, float).reshape(-1, 12)
    t = F[:, :3]
    R = F[:, 3:].reshape(-1, 3, 3).transpose(0, 2, 1)  # CasADi column-major blocks
    a = np.einsum("sij,sj->si", R[rt.sphere_link], rt.sphere_offset)
    return t[rt.sphere_link] + a, a


def evaluate(rt: RuntimeTerms, p: np.ndarray, frames: np.ndarray, frame_jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The run-time rows (n_rows,) and their Jacobian (n_rows, n) at one point (the module's formulas)."""
    n = frame_jac.shape[1]
    r = np.zeros(rt.n_rows)
    J = np.zeros((rt.n_rows, n))
    if not rt.n_rows:
        return r, J
    c, a = sphere_centres(rt, frames)
    Jf = np.asarray(frame_jac, float).reshape(-1, 6, n)

    def u_row(j, u):  # uᵀ J_j
        l = rt.sphere_link[j]
        return u @ Jf[l, :3] + np.cross(a[j], u) @ Jf[l, 3:]

    if rt.penetration_rows:
        T_ow = np.asarray(p[rt.object_param:rt.object_param + 16], float).reshape(4, 4)
        y = c @ T_ow[:3, :3].T + T_ow[:3, 3]
        s = y @ rt.plane_normal.T - rt.plane_offset  # (S, F)
        best_sd = np.full(len(c), np.inf)
        best_f = np.zeros(len(c), int)
        for k in range(len(rt.part_start) - 1):
            lo, hi = rt.part_start[k], rt.part_start[k + 1]
            f = lo + np.argmax(s[:, lo:hi], axis=1)
            sd = s[np.arange(len(c)), f]
            better = sd < best_sd
            best_sd, best_f = np.where(better, sd, best_sd), np.where(better, f, best_f)
        g = rt.penetration_margin + rt.sphere_radius - best_sd
        for j in np.flatnonzero(g > 0):
            r[j] = g[j]
            J[j] = -u_row(j, T_ow[:3, :3].T @ rt.plane_normal[best_f[j]])
    off = rt.penetration_rows
    for k in range(rt.n_pair_groups):
        idx = np.flatnonzero(rt.pair_group == k)
        ia, ib = rt.pair_a[idx], rt.pair_b[idx]
        diff = c[ia] - c[ib]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff) + 1e-18)
        g = rt.sphere_radius[ia] + rt.sphere_radius[ib] + rt.self_margin - d
        w = int(np.argmax(g))  # the first maximum, as the SX term's strict comparison
        if g[w] > 0:
            u = diff[w] / np.sqrt(diff[w] @ diff[w] + 1e-18)
            r[off + k] = g[w]
            J[off + k] = -(u_row(ia[w], u) - u_row(ib[w], u))
    return r, J
