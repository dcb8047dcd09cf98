// Batched capsule-capsule signed distances with gradients (kernel: include/segment_distance.hpp).
// The Python wrapper hands/collision.py validates input and names the problems; the checks here only
// keep a bad direct call from reading out of bounds.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstdint>
#include <initializer_list>
#include <stdexcept>
#include <string>

#include "numpy_array.hpp"
#include "retarget_core.hpp"
#include "segment_distance.hpp"

namespace nb = nanobind;

namespace retarget_core {
namespace {

using Segments = nb::ndarray<const double, nb::ndim<4>, nb::c_contig, nb::device::cpu>;  // (T, M, 2, 3)
using Radii = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;     // (M,)
using Pairs = nb::ndarray<const std::int64_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;  // (P, 2)



void check_segments(const Segments& seg, const char* name) {
    if (seg.shape(2) != 2 || seg.shape(3) != 3)
        throw std::invalid_argument(std::string(name) + " must have shape (T, M, 2, 3)");
}

struct Outputs {
    NumpyArray<double> distance, s, t, points, witness, normal, grad;
    NumpyArray<std::uint8_t> flags;
    double *p_distance, *p_s, *p_t, *p_points = nullptr, *p_witness = nullptr, *p_normal, *p_grad = nullptr;
    std::uint8_t* p_flags;

    // Points and gradients are optional: at T = 1000 the kernel is bound by writing its outputs.
    Outputs(size_t T, size_t P, bool with_gradient, bool with_points) {
        distance = new_array<double>({T, P}, p_distance);
        s = new_array<double>({T, P}, p_s);
        t = new_array<double>({T, P}, p_t);
        normal = new_array<double>({T, P, 3}, p_normal);
        flags = new_array<std::uint8_t>({T, P}, p_flags);
        if (with_points) {
            points = new_array<double>({T, P, 2, 3}, p_points);
            witness = new_array<double>({T, P, 2, 3}, p_witness);
        }
        if (with_gradient) grad = new_array<double>({T, P, 4, 3}, p_grad);
    }

    // Writes result number k (= config * P + pair).
    void store(size_t k, const SegmentPair& r, double ri, double rj) {
        p_distance[k] = r.dist - ri - rj;
        p_s[k] = r.s;
        p_t[k] = r.t;
        p_flags[k] = r.flags;
        double* nt = p_normal + 3 * k;
        for (int c = 0; c < 3; ++c) nt[c] = r.n[c];
        if (p_points) {
            double* pt = p_points + 6 * k;
            double* wt = p_witness + 6 * k;
            for (int c = 0; c < 3; ++c) {
                pt[c] = r.ci[c];
                pt[3 + c] = r.cj[c];
                wt[c] = r.ci[c] - ri * r.n[c];
                wt[3 + c] = r.cj[c] + rj * r.n[c];
            }
        }
        if (p_grad) {
            double* g = p_grad + 12 * k;
            const double w[4] = {1.0 - r.s, r.s, -(1.0 - r.t), -r.t};
            for (int q = 0; q < 4; ++q)
                for (int c = 0; c < 3; ++c) g[3 * q + c] = w[q] * r.n[c];
        }
    }

    nb::tuple as_tuple() const {
        return nb::make_tuple(distance, s, t, p_points ? nb::object(nb::cast(points)) : nb::none(),
                              p_witness ? nb::object(nb::cast(witness)) : nb::none(), normal, flags,
                              p_grad ? nb::object(nb::cast(grad)) : nb::none());
    }
};

nb::tuple capsule_pair_distances(const Segments& seg, const Radii& radii, const Pairs& pairs,
                                 bool with_gradient, bool with_points) {
    check_segments(seg, "segments");
    const size_t T = seg.shape(0), M = seg.shape(1), P = pairs.shape(0);
    if (radii.shape(0) != M) throw std::invalid_argument("radii must have shape (M,) matching segments");
    if (pairs.shape(1) != 2) throw std::invalid_argument("pairs must have shape (P, 2)");
    const std::int64_t* pr = pairs.data();
    for (size_t p = 0; p < 2 * P; ++p)
        if (pr[p] < 0 || static_cast<size_t>(pr[p]) >= M)
            throw std::out_of_range("pair index " + std::to_string(pr[p]) + " outside [0, " +
                                    std::to_string(M) + ")");
    Outputs out(T, P, with_gradient, with_points);
    const double* X = seg.data();
    const double* R = radii.data();
    {
        nb::gil_scoped_release release;
        for (size_t c = 0; c < T; ++c) {
            const double* Xc = X + c * M * 6;
            for (size_t p = 0; p < P; ++p) {
                const size_t i = static_cast<size_t>(pr[2 * p]), j = static_cast<size_t>(pr[2 * p + 1]);
                const double* si = Xc + 6 * i;
                const double* sj = Xc + 6 * j;
                out.store(c * P + p, closest_segment_segment(si, si + 3, sj, sj + 3), R[i], R[j]);
            }
        }
    }
    return out.as_tuple();
}

// All pairs (i in set a, j in set b), result k = i * Mb + j. A set with T = 1 is shared by every
// configuration of the other (e.g. a fixed obstacle against a moving hand).
nb::tuple capsule_cross_distances(const Segments& seg_a, const Radii& radii_a, const Segments& seg_b,
                                  const Radii& radii_b, bool with_gradient, bool with_points) {
    check_segments(seg_a, "segments_a");
    check_segments(seg_b, "segments_b");
    const size_t Ta = seg_a.shape(0), Ma = seg_a.shape(1), Tb = seg_b.shape(0), Mb = seg_b.shape(1);
    if (radii_a.shape(0) != Ma || radii_b.shape(0) != Mb)
        throw std::invalid_argument("radii_a / radii_b must match the capsule counts of their sets");
    if (Ta != Tb && Ta != 1 && Tb != 1)
        throw std::invalid_argument("segments_a and segments_b need equal configuration counts, or one of 1");
    const size_t T = Ta > Tb ? Ta : Tb, P = Ma * Mb;
    Outputs out(T, P, with_gradient, with_points);
    const double *XA = seg_a.data(), *XB = seg_b.data(), *RA = radii_a.data(), *RB = radii_b.data();
    {
        nb::gil_scoped_release release;
        for (size_t c = 0; c < T; ++c) {
            const double* Xa = XA + (Ta == 1 ? 0 : c) * Ma * 6;
            const double* Xb = XB + (Tb == 1 ? 0 : c) * Mb * 6;
            for (size_t i = 0; i < Ma; ++i) {
                const double* si = Xa + 6 * i;
                for (size_t j = 0; j < Mb; ++j) {
                    const double* sj = Xb + 6 * j;
                    out.store(c * P + i * Mb + j, closest_segment_segment(si, si + 3, sj, sj + 3), RA[i], RB[j]);
                }
            }
        }
    }
    return out.as_tuple();
}

}  // namespace

void bind_capsules(nb::module_& m) {
    m.attr("CAPSULE_FLAG_PARALLEL") = static_cast<int>(kFlagParallel);
    m.attr("CAPSULE_FLAG_DEGENERATE") = static_cast<int>(kFlagDegenerate);
    m.attr("CAPSULE_FLAG_AXES_MEET") = static_cast<int>(kFlagAxesMeet);
    m.attr("CAPSULE_DEGENERATE_REL") = kDegenerateRel;
    m.attr("CAPSULE_PARALLEL_REL") = kParallelRel;
    m.def("capsule_pair_distances", &capsule_pair_distances, nb::arg("segments"), nb::arg("radii"),
          nb::arg("pairs"), nb::arg("with_gradient") = true, nb::arg("with_points") = true,
          "Signed capsule distances for listed pairs. segments (T,M,2,3) float64, radii (M,), pairs (P,2) "
          "int64. Returns (distance (T,P), s (T,P), t (T,P), axis points (T,P,2,3) or None, witness points "
          "(T,P,2,3) or None, normal (T,P,3), flags (T,P) uint8, gradient (T,P,4,3) or None). Use "
          "hands.collision for validated input.");
    m.def("capsule_cross_distances", &capsule_cross_distances, nb::arg("segments_a"), nb::arg("radii_a"),
          nb::arg("segments_b"), nb::arg("radii_b"), nb::arg("with_gradient") = true,
          nb::arg("with_points") = true,
          "Signed capsule distances for all pairs between two sets (pair k = i * Mb + j); same outputs "
          "as capsule_pair_distances. A set with T = 1 is shared by all configurations.");
}

}  // namespace retarget_core
