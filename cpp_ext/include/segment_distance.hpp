#pragma once
// Closest points between two 3-D segments and the signed distance between the two capsules built on them.
//
// Pure C++ (no Python): the nanobind layer in src/capsules.cpp only loops over pairs and configurations.
// hands/collision.py holds a NumPy transcription of exactly these operations, in the same order, so the
// two agree to rounding (the tests ask for 1e-12); change both together.
//
// Segment i is A_i + s (B_i - A_i), s in [0, 1]; segment j is A_j + t (B_j - A_j), t in [0, 1].
// The closest-point parameters (s, t) minimise |c_i(s) - c_j(t)|^2 over the unit square; the capsule
// signed distance is d = |c_i - c_j| - r_i - r_j (negative = penetration depth).
//
// How (s, t) is found (the minimiser of a convex quadratic over a box):
//  * both segments proper and not parallel: the unconstrained line-line optimum, written with cross
//    products (s* = ((A_j - A_i) x d_j) . n / |n|^2, n = d_i x d_j) rather than with the Gram determinant
//    a e - b^2, because |d_i x d_j|^2 keeps its accuracy for nearly parallel segments where a e - b^2
//    cancels catastrophically; then t* = (b s* + f) / e, the optimum on line j for that s*. If (s*, t*)
//    lies in the square it is the minimum; otherwise the minimum is on an edge of the square, i.e. it is
//    one of the four endpoint-to-segment distances, and we take the smallest (ties: first of s=0, s=1,
//    t=0, t=1). Every candidate is a feasible pair, so rounding can only make d slightly too large.
//  * parallel (sin^2 of the angle <= kParallelRel): every point of the overlap is a minimiser; we take
//    the middle of the overlap (symmetric in i <-> j and A <-> B), or the nearest endpoints when the
//    projections do not overlap.
//  * degenerate (a segment shorter than 1e-12 of the pair's length scale): the segment is its midpoint
//    (s or t = 1/2, so swapping A and B of a sphere-like capsule changes nothing).
//
// Gradient (envelope theorem / Danskin): with n = (c_i - c_j) / |c_i - c_j| and (s, t) held fixed,
//   dd/dA_i = (1 - s) n,  dd/dB_i = s n,  dd/dA_j = -(1 - t) n,  dd/dB_j = -t n   (and dd/dr = -1).
// It is the exact gradient wherever the minimiser is unique and |c_i - c_j| > 0. Where it is not, it is
// one element of the (Clarke) subdifferential and the pair is flagged:
//  * kFlagParallel: the minimiser is a whole interval; the gradient is the one at its midpoint.
//  * kFlagDegenerate: a point-like segment; its endpoints share the gradient half and half.
//  * kFlagAxesMeet: the axes touch (|c_i - c_j| = 0) so n is undefined; we use n = unit(d_i x d_j) (the
//    common normal of the two lines, oriented by the pair order), or, for parallel/degenerate axes, a unit
//    vector perpendicular to the longer segment, or e_x when both are points.
#include <cmath>
#include <cstdint>

namespace retarget_core {

// |d|^2 <= kDegenerateRel (|d_i|^2 + |d_j|^2): the segment is shorter than 1e-12 of the pair's scale.
constexpr double kDegenerateRel = 1e-24;
// |d_i x d_j|^2 <= kParallelRel |d_i|^2 |d_j|^2: sin(angle) <= 1e-13, where choosing the mid-overlap
// point instead of the true minimiser costs at most 5e-14 of the segment length.
constexpr double kParallelRel = 1e-26;

enum : std::uint8_t { kFlagParallel = 1, kFlagDegenerate = 2, kFlagAxesMeet = 4 };

struct SegmentPair {
    double s, t;         // closest-point parameters on segment i and j
    double ci[3], cj[3]; // closest points on the two axes
    double n[3];         // unit vector from c_j to c_i
    double dist;         // |c_i - c_j| (axis distance, unsigned)
    std::uint8_t flags;
};

namespace detail {
// Written out (not Eigen) so the summation order is fixed and equals the NumPy reference.
inline double dot3(const double* x, const double* y) { return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]; }
inline void cross3(const double* x, const double* y, double* out) {
    out[0] = x[1] * y[2] - x[2] * y[1];
    out[1] = x[2] * y[0] - x[0] * y[2];
    out[2] = x[0] * y[1] - x[1] * y[0];
}
inline double clamp01(double x) { return x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x); }
inline double squared_gap(const double* Ai, const double* di, double s, const double* Aj, const double* dj,
                          double t) {
    double g[3];
    for (int k = 0; k < 3; ++k) g[k] = (Ai[k] + s * di[k]) - (Aj[k] + t * dj[k]);
    return dot3(g, g);
}
}  // namespace detail

inline SegmentPair closest_segment_segment(const double* Ai, const double* Bi, const double* Aj,
                                           const double* Bj) {
    using namespace detail;
    SegmentPair out{};
    double di[3], dj[3], r[3], w[3];
    for (int k = 0; k < 3; ++k) {
        di[k] = Bi[k] - Ai[k];
        dj[k] = Bj[k] - Aj[k];
        r[k] = Ai[k] - Aj[k];
        w[k] = Aj[k] - Ai[k];
    }
    const double a = dot3(di, di), e = dot3(dj, dj), b = dot3(di, dj), c = dot3(di, r), f = dot3(dj, r);
    const double scale = a + e;
    const bool point_i = a <= kDegenerateRel * scale;
    const bool point_j = e <= kDegenerateRel * scale;
    double s, t;
    std::uint8_t flags = 0;
    if (point_i && point_j) {
        s = 0.5;
        t = 0.5;
        flags |= kFlagDegenerate;
    } else if (point_i) {
        s = 0.5;
        t = clamp01((f + 0.5 * b) / e);
        flags |= kFlagDegenerate;
    } else if (point_j) {
        t = 0.5;
        s = clamp01((0.5 * b - c) / a);
        flags |= kFlagDegenerate;
    } else {
        double n[3];
        cross3(di, dj, n);
        const double nn = dot3(n, n);
        if (nn <= kParallelRel * a * e) {
            flags |= kFlagParallel;
            const double t0 = f / e, t1 = (f + b) / e;
            const double lo = std::fmax(std::fmin(t0, t1), 0.0), hi = std::fmin(std::fmax(t0, t1), 1.0);
            t = clamp01(0.5 * (lo + hi));
            s = clamp01((t * b - c) / a);
        } else {
            double wj[3];
            cross3(w, dj, wj);
            s = dot3(wj, n) / nn;
            // t from s (projection onto line j), not from its own cross-product formula: for nearly
            // parallel lines s and t are each ill-conditioned along the lines, and independent errors
            // would pull c_i and c_j apart along them; t(s) keeps the pair on the valley of minima.
            t = (b * s + f) / e;
            if (!(s >= 0.0 && s <= 1.0 && t >= 0.0 && t <= 1.0)) {
                // The minimum lies on an edge of the (s, t) square: one of four point-segment distances.
                const double cand[4][2] = {{0.0, clamp01(f / e)},
                                           {1.0, clamp01((f + b) / e)},
                                           {clamp01(-c / a), 0.0},
                                           {clamp01((b - c) / a), 1.0}};
                double best = squared_gap(Ai, di, cand[0][0], Aj, dj, cand[0][1]);
                s = cand[0][0];
                t = cand[0][1];
                for (int q = 1; q < 4; ++q) {
                    const double g = squared_gap(Ai, di, cand[q][0], Aj, dj, cand[q][1]);
                    if (g < best) {
                        best = g;
                        s = cand[q][0];
                        t = cand[q][1];
                    }
                }
            }
        }
    }
    double gap[3];
    for (int k = 0; k < 3; ++k) {
        out.ci[k] = Ai[k] + s * di[k];
        out.cj[k] = Aj[k] + t * dj[k];
        gap[k] = out.ci[k] - out.cj[k];
    }
    const double dist = std::sqrt(dot3(gap, gap));
    if (dist > 0.0) {
        for (int k = 0; k < 3; ++k) out.n[k] = gap[k] / dist;
    } else {
        flags |= kFlagAxesMeet;
        double m[3];
        cross3(di, dj, m);
        const double mm = dot3(m, m);
        if (!(flags & (kFlagParallel | kFlagDegenerate)) && mm > 0.0) {
            const double inv = std::sqrt(mm);
            for (int k = 0; k < 3; ++k) out.n[k] = m[k] / inv;
        } else {
            const double* u = a >= e ? di : dj;
            const double uu = a >= e ? a : e;
            if (uu > 0.0) {
                // The coordinate axis least aligned with u gives a well-conditioned perpendicular.
                int kmin = 0;
                for (int k = 1; k < 3; ++k)
                    if (std::fabs(u[k]) < std::fabs(u[kmin])) kmin = k;
                double ek[3] = {0.0, 0.0, 0.0}, p[3];
                ek[kmin] = 1.0;
                cross3(u, ek, p);
                const double pn = std::sqrt(dot3(p, p));
                for (int k = 0; k < 3; ++k) out.n[k] = p[k] / pn;
            } else {
                out.n[0] = 1.0;
                out.n[1] = 0.0;
                out.n[2] = 0.0;
            }
        }
    }
    out.s = s;
    out.t = t;
    out.dist = dist;
    out.flags = flags;
    return out;
}

}  // namespace retarget_core
