// Shortest translations out of an object's convex parts (retarget/mapping/contact.py, palm_shift): for spheres
// c_i that must reach sd >= goal_i and unit directions u, the smallest alpha(u) >= 0 with sd(c_i + alpha u) >=
// goal_i for every sphere. sd of a part is a max of planes, so per part and sphere
//     alpha_ik(u) = min over faces f of part k with n_f.u > 0 of (goal_i - (n_f.c_i - d_f)) / (n_f.u), clipped at 0,
// 0 where the sphere already clears the part, and alpha(u) = max over spheres and parts. The NumPy original
// (contact._shift_lengths_numpy) is the reference; this loop skips the parts every sphere already clears.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <vector>

#include "numpy_array.hpp"
#include "retarget_core.hpp"

namespace nb = nanobind;

namespace retarget_core {
namespace {

using CArr1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using CArr2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using IArr1 = nb::ndarray<const std::int32_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

NumpyArray<double> shift_lengths(CArr2 c, CArr1 goal, CArr2 normals, CArr1 offsets, IArr1 part_start, CArr2 U,
                                 bool prune) {
    const size_t N = c.shape(0), F = normals.shape(0), D = U.shape(0), K = part_start.shape(0);
    if (c.shape(1) != 3 || normals.shape(1) != 3 || U.shape(1) != 3)
        throw std::invalid_argument("c, normals and U must be (.., 3)");
    if (goal.shape(0) != N) throw std::invalid_argument("goal must have one entry per sphere");
    if (offsets.shape(0) != F) throw std::invalid_argument("offsets must have one entry per plane");
    if (K < 2 || part_start(0) != 0 || part_start(K - 1) != static_cast<std::int32_t>(F))
        throw std::invalid_argument("part_start must run from 0 to the number of planes");
    for (size_t k = 0; k + 1 < K; ++k)
        if (part_start(k + 1) <= part_start(k)) throw std::invalid_argument("every part needs a plane");
    double* out;
    NumpyArray<double> alpha = new_array<double>({D}, out);
    std::vector<double> s(N * F), nu(F);
    for (size_t i = 0; i < N; ++i)
        for (size_t f = 0; f < F; ++f)
            s[i * F + f] = normals(f, 0) * c(i, 0) + normals(f, 1) * c(i, 1) + normals(f, 2) * c(i, 2) - offsets(f);
    // inside[k * N + i]: sphere i does not yet clear part k (only those parts and spheres constrain alpha)
    std::vector<char> inside((K - 1) * N);
    std::vector<size_t> active_parts;
    for (size_t k = 0; k + 1 < K; ++k) {
        bool any = false;
        for (size_t i = 0; i < N; ++i) {
            bool clears = false;
            for (int f = part_start(k); f < part_start(k + 1) && !clears; ++f) clears = s[i * F + f] >= goal(i);
            inside[k * N + i] = !clears;
            any = any || !clears;
        }
        if (any) active_parts.push_back(k);
    }
    const double inf = std::numeric_limits<double>::infinity();
    double best_dir = inf;  // the smallest alpha so far (prune: a direction stops once it cannot beat it)
    for (size_t d = 0; d < D; ++d) {
        double a = 0.0;
        for (size_t k : active_parts) {
            const int f0 = part_start(k), f1 = part_start(k + 1);
            for (int f = f0; f < f1; ++f) nu[f] = normals(f, 0) * U(d, 0) + normals(f, 1) * U(d, 1) + normals(f, 2) * U(d, 2);
            for (size_t i = 0; i < N; ++i) {
                if (!inside[k * N + i]) continue;
                double best = inf;
                for (int f = f0; f < f1; ++f)
                    if (nu[f] > 1e-9) best = std::min(best, (goal(i) - s[i * F + f]) / nu[f]);
                a = std::max(a, std::max(best, 0.0));
                if (prune && a >= best_dir) break;
            }
            if (prune && a >= best_dir) break;
        }
        out[d] = a;
        best_dir = std::min(best_dir, a);
    }
    return alpha;
}

// sd_i = min over parts k of max over faces f of part k of (n_f.p_i - d_f) and the normal of the attaining face:
// ConvexParts.distance_and_normal (retarget/mapping/problem.py, its NumPy reference) for the refinement's
// thousands of points per evaluation, without the (N, F) intermediate.
nb::tuple distance_and_normal(CArr2 p, CArr2 normals, CArr1 offsets, IArr1 part_start) {
    const size_t N = p.shape(0), F = normals.shape(0), K = part_start.shape(0);
    if (p.shape(1) != 3 || normals.shape(1) != 3) throw std::invalid_argument("p and normals must be (.., 3)");
    if (offsets.shape(0) != F) throw std::invalid_argument("offsets must have one entry per plane");
    if (K < 2 || part_start(0) != 0 || part_start(K - 1) != static_cast<std::int32_t>(F))
        throw std::invalid_argument("part_start must run from 0 to the number of planes");
    for (size_t k = 0; k + 1 < K; ++k)
        if (part_start(k + 1) <= part_start(k)) throw std::invalid_argument("every part needs a plane");
    double *sd, *nrm;
    NumpyArray<double> sd_arr = new_array<double>({N}, sd);
    NumpyArray<double> n_arr = new_array<double>({N, 3}, nrm);
    const double inf = std::numeric_limits<double>::infinity();
    for (size_t i = 0; i < N; ++i) {
        const double x = p(i, 0), y = p(i, 1), z = p(i, 2);
        double best = inf;
        int best_f = 0;
        for (size_t k = 0; k + 1 < K; ++k) {
            double m = -inf;
            int mf = part_start(k);
            for (int f = part_start(k); f < part_start(k + 1); ++f) {
                const double s = normals(f, 0) * x + normals(f, 1) * y + normals(f, 2) * z - offsets(f);
                if (s > m) {
                    m = s;
                    mf = f;
                }
                if (m >= best) break;  // this part cannot beat the best one any more
            }
            if (m < best) {
                best = m;
                best_f = mf;
            }
        }
        sd[i] = best;
        for (int a = 0; a < 3; ++a) nrm[3 * i + a] = normals(best_f, a);
    }
    return nb::make_tuple(sd_arr, n_arr);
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
    m.def("convex_distance_and_normal", &distance_and_normal, nb::arg("p"), nb::arg("normals"), nb::arg("offsets"),
          nb::arg("part_start"),
          "(sd (N,), normal (N,3)): per point p (N,3) the min over convex parts of the max over the part's planes\n"
          "(rows part_start[k]:part_start[k+1] of normals (F,3), offsets (F,)) of n.p - d, and the unit normal\n"
          "of the attaining plane (exact inside, a lower bound outside).");
}

}  // namespace retarget_core
