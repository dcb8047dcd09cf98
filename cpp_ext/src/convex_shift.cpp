// Shortest translations out of an object's convex parts (retarget/mapping/contact.py, palm_shift): for spheres
// c_i that must reach sd >= goal_i and unit directions u, the smallest alpha(u) >= 0 with sd(c_i + alpha u) >=
// goal_i for every sphere. sd of a part is a max of planes, so per part and sphere
//     alpha_ik(u) = min over faces f of part k with n_f.u > 0 of (goal_i - (n_f.c_i - d_f)) / (n_f.u), clipped at 0,
// 0 where the sphere already clears the part, and alpha(u) = max over spheres and parts. The NumPy original
// (contact._shift_lengths_numpy) is the reference; this loop skips the parts every sphere already clears.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <vector>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "numpy_array.hpp"
#include "retarget_core.hpp"

namespace nb = nanobind;

namespace retarget_core {
namespace {

using CArr1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using CArr2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using IArr1 = nb::ndarray<const std::int32_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

struct Planes {
    const double* n;  // (F, 3) row-major
    const double* d;  // (F,)
    const std::int32_t* start;  // (K,): part k is rows start[k]:start[k+1]
    size_t F, K;
};

Planes check_planes(CArr2 normals, CArr1 offsets, IArr1 part_start) {
    const size_t F = normals.shape(0), K = part_start.shape(0);
    if (normals.shape(1) != 3) throw std::invalid_argument("normals must be (F, 3)");
    if (offsets.shape(0) != F) throw std::invalid_argument("offsets must have one entry per plane");
    if (K < 2 || part_start(0) != 0 || part_start(K - 1) != static_cast<std::int32_t>(F))
        throw std::invalid_argument("part_start must run from 0 to the number of planes");
    for (size_t k = 0; k + 1 < K; ++k)
        if (part_start(k + 1) <= part_start(k)) throw std::invalid_argument("every part needs a plane");
    return {normals.data(), offsets.data(), part_start.data(), F, K};
}

// The spheres c (N,3) that must reach sd >= goal (N,), prepared once for any number of direction sets
// (palm_shift evaluates three per frame): num[i * F + f] = goal_i - (n_f.c_i - d_f), the length still to go
// along the face normal, which parts each sphere is inside, and the spheres' order of evaluation.
class ShiftSpheres {
  public:
    void prepare(const double* c, const double* goal, size_t N, const Planes& P) {
        const size_t F = P.F, K = P.K;
        N_ = N;
        num_.resize(N * F);
        nu_.resize(F);
        nu_up_.resize(F);
        for (size_t i = 0; i < N; ++i)
            for (size_t f = 0; f < F; ++f)
                num_[i * F + f] = goal[i] - (P.n[3 * f] * c[3 * i] + P.n[3 * f + 1] * c[3 * i + 1] +
                                             P.n[3 * f + 2] * c[3 * i + 2] - P.d[f]);
        // inside_[k * N + i]: sphere i does not yet clear part k (only those parts and spheres constrain alpha)
        inside_.assign((K - 1) * N, 0);
        active_parts_.clear();
        deficit_.assign(N, 0.0);
        for (size_t k = 0; k + 1 < K; ++k) {
            bool any = false;
            for (size_t i = 0; i < N; ++i) {
                double least = std::numeric_limits<double>::infinity();  // goal - max_f s: > 0 iff inside
                for (int f = P.start[k]; f < P.start[k + 1]; ++f) least = std::min(least, num_[i * F + f]);
                const bool in = least > 0.0;
                inside_[k * N + i] = in;
                if (in) deficit_[i] = std::max(deficit_[i], least);
                any = any || in;
            }
            if (any) active_parts_.push_back(k);
        }
        // the deepest spheres first: they usually set alpha, so a pruned direction stops after fewer spheres
        // (alpha is a max over spheres, so their order changes no value, nor the exact minimum's first index)
        order_.resize(N);
        for (size_t i = 0; i < N; ++i) order_[i] = i;
        std::stable_sort(order_.begin(), order_.end(), [&](size_t x, size_t y) { return deficit_[x] > deficit_[y]; });
    }

    // alpha (D,) into out for directions U (D,3): see shift_lengths below. NU (D, F), if given, holds n_f.U[d],
    // NU_UP (D, F) up_scaled(NU) and TOP (D, K - 1) each part's face most aligned with U[d] (palm_shift computes
    // them once for its fixed grid, for a whole sequence); bound: prune against it from the start.
    void lengths(const Planes& P, const double* U, size_t D, bool prune, double* out, const double* NU = nullptr,
                 double bound = std::numeric_limits<double>::infinity(), const int* TOP = nullptr,
                 const double* NU_UP = nullptr) {
        const size_t F = P.F, N = N_;
        const double inf = std::numeric_limits<double>::infinity();
        double best_dir = bound;  // the smallest alpha so far (prune: a direction stops once it cannot beat it)
        for (size_t d = 0; d < D; ++d) {
            const double* nu = NU ? NU + d * F : nu_.data();
            const double* nu_up = NU ? NU_UP + d * F : nu_up_.data();
            if (!NU) {
                const double* u = U + 3 * d;
                for (size_t k : active_parts_)
                    for (int f = P.start[k]; f < P.start[k + 1]; ++f) {
                        nu_[f] = P.n[3 * f] * u[0] + P.n[3 * f + 1] * u[1] + P.n[3 * f + 2] * u[2];
                        nu_up_[f] = up_scaled(nu_[f]);
                    }
            }
            // the division-free tests below are only sure away from underflow
            const bool sure_bound = prune && best_dir >= 1e-200 && best_dir < inf;
            double a = 0.0;
            size_t hit = N;  // the position in order_ of the sphere that stopped this direction
            for (size_t k : active_parts_) {
                const int f0 = P.start[k], f1 = P.start[k + 1];
                // the face most aligned with u: its length bounds each sphere's alpha from above
                const int top = TOP ? TOP[d * (P.K - 1) + k] : top_face(nu, f0, f1);
                const bool bounded = nu[top] > 1e-9;
                const double nu_top_dn = nu[top] * (1.0 - 1e-15);
                for (size_t pos = 0; pos < N; ++pos) {
                    const size_t i = order_[pos];
                    if (!inside_[k * N + i]) continue;
                    const double* num = num_.data() + i * F;
                    // alpha_i is a min over faces that includes this quotient, so a sphere whose quotient does
                    // not exceed a cannot raise a (exactly: the same rounded quotient is in the min). First
                    // without dividing: num <= a * nu (1 - 1e-15), rounded, implies num / nu <= a exactly, and
                    // rounding the quotient keeps it <= a (a >= 0 is a double)
                    if (bounded && (a == 0.0 || a >= 1e-200) && num[top] <= a * nu_top_dn) continue;
                    if (bounded && num[top] / nu[top] <= a) continue;
                    // A sphere with num_f >= best_dir * up_scaled(nu_f) on every face it is bounded by (n_f.u >
                    // 0) has every rounded quotient, hence alpha_i, >= best_dir, so the scan below would stop
                    // the direction at this sphere: stop it without dividing (out[d] >= best_dir either way,
                    // which is all a pruned entry promises)
                    if (sure_bound) {
                        bool stops = true;
#if defined(__SSE2__)
                        const __m128d B = _mm_set1_pd(best_dir);
                        int f = f0;
                        for (; f + 1 < f1 && stops; f += 2)
                            stops = _mm_movemask_pd(_mm_cmpge_pd(_mm_loadu_pd(num + f),
                                                                 _mm_mul_pd(B, _mm_loadu_pd(nu_up + f)))) == 3;
                        for (; f < f1; ++f) stops &= num[f] >= best_dir * nu_up[f];
#else
                        for (int f = f0; f < f1; ++f) stops &= num[f] >= best_dir * nu_up[f];
#endif
                        if (stops) {
                            a = best_dir;
                            hit = pos;
                            break;
                        }
                    }
                    // ... and the scan of the faces stops once its partial min is at or below a (a >= 0: a is
                    // then unchanged); only a sphere that raises a is scanned to the end
                    double best = inf;
                    int f = f0;
#if defined(__SSE2__)
                    // two faces at a time (the same quotients, and a min does not depend on the order)
                    const __m128d eps = _mm_set1_pd(1e-9), none = _mm_set1_pd(inf);
                    for (; f + 1 < f1 && best > a; f += 2) {
                        const __m128d n2 = _mm_loadu_pd(nu + f), in2 = _mm_cmpgt_pd(n2, eps);
                        const __m128d q = _mm_div_pd(_mm_loadu_pd(num + f), n2);
                        const __m128d v = _mm_or_pd(_mm_and_pd(in2, q), _mm_andnot_pd(in2, none));
                        best = std::min(best, _mm_cvtsd_f64(_mm_min_sd(v, _mm_unpackhi_pd(v, v))));
                    }
#endif
                    for (; f < f1 && best > a; ++f)
                        if (nu[f] > 1e-9) best = std::min(best, num[f] / nu[f]);
                    a = std::max(a, std::max(best, 0.0));
                    if (prune && a >= best_dir) {
                        hit = pos;
                        break;
                    }
                }
                if (prune && a >= best_dir) break;
            }
            // move to front: the sphere that stopped one direction likely stops the next ones early too
            if (hit != N && hit > 0) std::rotate(order_.begin(), order_.begin() + hit, order_.begin() + hit + 1);
            out[d] = a;
            best_dir = std::min(best_dir, a);
        }
    }

    // n_f.u scaled up by 1e-15 (rounded: B * up_scaled(nu) > B * nu exactly for B in [1e-200, inf)), or -inf
    // for a face the direction does not run into (n_f.u <= 1e-9: not in alpha's min; B * -inf passes any test)
    static double up_scaled(double nu) {
        return nu > 1e-9 ? nu * (1.0 + 1e-15) : -std::numeric_limits<double>::infinity();
    }

    // The first face of f0:f1 with the largest n_f.u (nu (F,)).
    static int top_face(const double* nu, int f0, int f1) {
        int top = f0;
        for (int f = f0 + 1; f < f1; ++f)
            if (nu[f] > nu[top]) top = f;
        return top;
    }

  private:
    size_t N_ = 0;
    std::vector<double> num_, nu_, nu_up_, deficit_;
    std::vector<char> inside_;
    std::vector<size_t> active_parts_, order_;
};

// min over parts of max over the part's planes of n.p - d (exact inside, a lower bound outside); the attaining
// plane's index in best_f. With a finite level, exact only where it is <= level: a part's scan also stops at its
// first plane above level, so elsewhere the value is some lower bound > level (convex_distance_below).
double part_distance(const Planes& P, const double* p, int* best_f = nullptr,
                     double level = std::numeric_limits<double>::infinity()) {
    const double x = p[0], y = p[1], z = p[2];
    double best = std::numeric_limits<double>::infinity();
    int bf = 0;
    for (size_t k = 0; k + 1 < P.K; ++k) {
        double m = -std::numeric_limits<double>::infinity();
        int mf = P.start[k];
        for (int f = P.start[k]; f < P.start[k + 1]; ++f) {
            const double s = P.n[3 * f] * x + P.n[3 * f + 1] * y + P.n[3 * f + 2] * z - P.d[f];
            if (s > m) {
                m = s;
                mf = f;
            }
            if (m >= best || m > level) break;  // this part cannot beat the best one, or it is above the level
        }
        if (m < best) {
            best = m;
            bf = mf;
        }
    }
    if (best_f) *best_f = bf;
    return best;
}

// sd(p) < goal, i.e. some part has every plane below goal (a part stops at its first plane at or above it).
bool inside_any_part(const Planes& P, const double* p, double goal) {
    for (size_t k = 0; k + 1 < P.K; ++k) {
        bool clears = false;
        for (int f = P.start[k]; f < P.start[k + 1] && !clears; ++f)
            clears = P.n[3 * f] * p[0] + P.n[3 * f + 1] * p[1] + P.n[3 * f + 2] * p[2] - P.d[f] >= goal;
        if (!clears) return true;
    }
    return false;
}

NumpyArray<double> shift_lengths(CArr2 c, CArr1 goal, CArr2 normals, CArr1 offsets, IArr1 part_start, CArr2 U,
                                 bool prune) {
    const size_t N = c.shape(0), D = U.shape(0);
    if (c.shape(1) != 3 || U.shape(1) != 3) throw std::invalid_argument("c and U must be (.., 3)");
    if (goal.shape(0) != N) throw std::invalid_argument("goal must have one entry per sphere");
    const Planes P = check_planes(normals, offsets, part_start);
    double* out;
    NumpyArray<double> alpha = new_array<double>({D}, out);
    ShiftSpheres w;
    w.prepare(c.data(), goal.data(), N, P);
    w.lengths(P, U.data(), D, prune, out);
    return alpha;
}

using CArr3 = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;

// contact.palm_shift over a whole sequence (its docstring has the method; _palm_shift_numpy is the reference):
// per frame the spheres that do not clear the object, the shortest clearing length over the directions U
// (the previous frame's direction first), then two rounds of local candidates u + spread * local, normalised.
NumpyArray<double> palm_shift(CArr3 c, CArr1 goal, CArr2 normals, CArr1 offsets, IArr1 part_start, CArr2 U,
                              CArr2 local, CArr1 spreads) {
    const size_t T = c.shape(0), N = c.shape(1), D = U.shape(0), L = local.shape(0);
    if (c.shape(2) != 3 || U.shape(1) != 3 || local.shape(1) != 3)
        throw std::invalid_argument("c must be (T, N, 3), U and local (.., 3)");
    if (goal.shape(0) != N) throw std::invalid_argument("goal must have one entry per sphere");
    if (D == 0) throw std::invalid_argument("U needs at least one direction");
    const Planes P = check_planes(normals, offsets, part_start);
    double* out;
    NumpyArray<double> delta = new_array<double>({T, 3}, out);
    const double nan = std::numeric_limits<double>::quiet_NaN();
    ShiftSpheres w;
    std::vector<double> ci, gi, alpha(D), V(3 * L), av(L), NU(D * P.F);
    std::vector<int> TOP(D * (P.K - 1));
    std::vector<double> NU_UP(D * P.F);
    for (size_t d = 0; d < D; ++d) {  // the grid's n_f.u and most aligned faces, once for the sequence
        for (size_t f = 0; f < P.F; ++f) {
            NU[d * P.F + f] = P.n[3 * f] * U(d, 0) + P.n[3 * f + 1] * U(d, 1) + P.n[3 * f + 2] * U(d, 2);
            NU_UP[d * P.F + f] = ShiftSpheres::up_scaled(NU[d * P.F + f]);
        }
        for (size_t k = 0; k + 1 < P.K; ++k)
            TOP[d * (P.K - 1) + k] = ShiftSpheres::top_face(NU.data() + d * P.F, P.start[k], P.start[k + 1]);
    }
    double u_prev[3] = {0.0, 0.0, 0.0};
    bool have_prev = false;
    for (size_t t = 0; t < T; ++t) {
        const double* ct = c.data() + 3 * N * t;
        bool finite = true;
        for (size_t i = 0; i < 3 * N; ++i) finite = finite && std::isfinite(ct[i]);
        if (!finite) {
            out[3 * t] = out[3 * t + 1] = out[3 * t + 2] = nan;
            continue;  // the previous direction is kept, as in the NumPy original
        }
        // spheres already clear are not followed (a push could bring them in; the penetration term sees that)
        ci.clear();
        gi.clear();
        for (size_t i = 0; i < N; ++i)
            if (inside_any_part(P, ct + 3 * i, goal(i))) {
                ci.insert(ci.end(), ct + 3 * i, ct + 3 * i + 3);
                gi.push_back(goal(i));
            }
        if (gi.empty()) {
            out[3 * t] = out[3 * t + 1] = out[3 * t + 2] = 0.0;
            continue;
        }
        w.prepare(ci.data(), gi.data(), gi.size(), P);
        // the previous frame's direction is tried first: consecutive frames shift alike, and its length bounds
        // (prunes) the search over the grid; an extra candidate can only shorten the shift
        // (the previous direction's length is the pruning bound of the grid: a grid direction must beat it)
        double u[3], a = std::numeric_limits<double>::infinity();
        if (have_prev) {
            w.lengths(P, u_prev, 1, true, &a);
            std::copy(u_prev, u_prev + 3, u);
        }
        w.lengths(P, U.data(), D, true, alpha.data(), NU.data(), a, TOP.data(), NU_UP.data());
        const size_t k = static_cast<size_t>(std::min_element(alpha.begin(), alpha.end()) - alpha.begin());
        if (!have_prev || alpha[k] < a) {
            std::copy(U.data() + 3 * k, U.data() + 3 * k + 3, u);
            a = alpha[k];
        }
        // refine around the best direction (the first grid is ~13 degrees apart): rounds of local candidates
        for (size_t r = 0; r < spreads.shape(0); ++r) {
            const double sp = spreads(r);
            for (size_t j = 0; j < L; ++j) {
                double v[3];
                for (int e = 0; e < 3; ++e) v[e] = u[e] + sp * local(j, e);
                const double nrm = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
                for (int e = 0; e < 3; ++e) V[3 * j + e] = v[e] / nrm;
            }
            w.lengths(P, V.data(), L, true, av.data());
            const size_t j = static_cast<size_t>(std::min_element(av.begin(), av.end()) - av.begin());
            if (av[j] < a) {
                for (int e = 0; e < 3; ++e) u[e] = V[3 * j + e];
                a = av[j];
            }
        }
        for (int e = 0; e < 3; ++e) out[3 * t + e] = a * u[e];
        have_prev = std::isfinite(a);
        if (have_prev) std::copy(u, u + 3, u_prev);
    }
    return delta;
}

// sd_i = min over parts k of max over faces f of part k of (n_f.p_i - d_f) and the normal of the attaining face:
// ConvexParts.distance_and_normal (retarget/mapping/problem.py, its NumPy reference) for the refinement's
// thousands of points per evaluation, without the (N, F) intermediate.
nb::tuple distance_and_normal(CArr2 p, CArr2 normals, CArr1 offsets, IArr1 part_start) {
    const size_t N = p.shape(0);
    if (p.shape(1) != 3) throw std::invalid_argument("p must be (N, 3)");
    const Planes P = check_planes(normals, offsets, part_start);
    double *sd, *nrm;
    NumpyArray<double> sd_arr = new_array<double>({N}, sd);
    NumpyArray<double> n_arr = new_array<double>({N, 3}, nrm);
    for (size_t i = 0; i < N; ++i) {
        int best_f = 0;
        sd[i] = part_distance(P, p.data() + 3 * i, &best_f);
        for (int a = 0; a < 3; ++a) nrm[3 * i + a] = P.n[3 * best_f + a];
    }
    return nb::make_tuple(sd_arr, n_arr);
}

// part_distance with a level: the same sd where it is <= level, and some value > level (a lower bound of sd)
// elsewhere; for points well outside a hull the scan stops at one of its first few planes. The checks that only
// look at distances up to a level (penetration: 0, contacts: their threshold) need no more.
NumpyArray<double> distance_below(CArr2 p, CArr2 normals, CArr1 offsets, IArr1 part_start, double level) {
    const size_t N = p.shape(0);
    if (p.shape(1) != 3) throw std::invalid_argument("p must be (N, 3)");
    const Planes P = check_planes(normals, offsets, part_start);
    double* sd;
    NumpyArray<double> sd_arr = new_array<double>({N}, sd);
    for (size_t i = 0; i < N; ++i) sd[i] = part_distance(P, p.data() + 3 * i, nullptr, level);
    return sd_arr;
}

}  // namespace

void bind_convex_shift(nb::module_& m) {
    m.def("shift_lengths", &shift_lengths, nb::arg("c"), nb::arg("goal"), nb::arg("normals"), nb::arg("offsets"),
          nb::arg("part_start"), nb::arg("U"), nb::arg("prune") = false,
          "alpha (D,): per direction U[d], the smallest translation length taking every sphere c (N,3) to\n"
          "sd >= goal (N,) of the union of convex parts {y : n_f.y <= d_f} (planes of part k: rows\n"
          "part_start[k]:part_start[k+1] of normals (F,3), offsets (F,)); inf where no such length exists.\n"
          "prune=True: only the minimum is wanted; a direction stops as soon as it cannot beat the smallest\n"
          "alpha before it, so entries above the minimum are lower bounds (argmin and min are exact).");
    m.def("palm_shift", &palm_shift, nb::arg("c"), nb::arg("goal"), nb::arg("normals"), nb::arg("offsets"),
          nb::arg("part_start"), nb::arg("U"), nb::arg("local"), nb::arg("spreads"),
          "delta (T,3): per frame the shortest translation found over directions U (then refined by rounds of\n"
          "u + spreads[r] * local, normalised) taking every sphere c[t] (N,3) that does not clear the parts to\n"
          "sd >= goal (N,); 0 where all clear, NaN for non-finite frames (retarget.mapping.contact.palm_shift).");
    m.def("convex_distance_below", &distance_below, nb::arg("p"), nb::arg("normals"), nb::arg("offsets"),
          nb::arg("part_start"), nb::arg("level"),
          "sd (N,): convex_distance_and_normal's distance where it is <= level, and a lower bound of it that is\n"
          "> level elsewhere (each part's scan stops at its first plane above level).");
    m.def("convex_distance_and_normal", &distance_and_normal, nb::arg("p"), nb::arg("normals"), nb::arg("offsets"),
          nb::arg("part_start"),
          "(sd (N,), normal (N,3)): per point p (N,3) the min over convex parts of the max over the part's planes\n"
          "(rows part_start[k]:part_start[k+1] of normals (F,3), offsets (F,)) of n.p - d, and the unit normal\n"
          "of the attaining plane (exact inside, a lower bound outside).");
}

}  // namespace retarget_core
