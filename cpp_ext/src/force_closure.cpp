// Batched force-closure kernels on wrench sets W (B, 6, N) (columns = primitive wrenches of one grasp).
//
//  fc_min_norm_batch     the QP  min ||W λ||²  s.t. λ >= 0, 1ᵀλ = 1  (distance from the origin to conv W),
//                        solved exactly by Wolfe's active-set min-norm-point algorithm (Wolfe 1976), the
//                        specialisation of an active-set QP to the simplex constraint.
//  fc_inner_radius_batch an upper bound on the Ferrari–Canny radius ε = min over facets of dist(0, facet) when
//                        the origin is inside: every y of the polar P° = {y : Wᵀy <= 1} gives the supporting
//                        hyperplane {x : yᵀx = 1} of conv W, at distance 1/||y|| >= ε; ε = 1 / max_{y∈P°} ||y||.
//                        We maximise ||y|| locally: a 6-variable LP (active set) along each of the best few of a
//                        fixed set of directions u gives a vertex of P°, then we climb to the adjacent vertex of
//                        largest norm while the norm grows (adjacent vertices of P° = adjacent facets of conv W).
// The Python wrapper (retarget/validation/force_closure.py) validates input; the checks here only keep a bad
// direct call from reading out of bounds.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <vector>

#include "numpy_array.hpp"
#include "retarget_core.hpp"

namespace nb = nanobind;

namespace retarget_core {
namespace {

using Wrenches = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;  // (B, 6, N)
using Counts = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;  // (B,)
using Dirs = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;  // (D, 6)

using Mat6X = Eigen::Matrix<double, 6, Eigen::Dynamic>;
using Vec6 = Eigen::Matrix<double, 6, 1>;


// Grasp b's first `n` columns, copied column-major (the input is row-major (6, N)).
Mat6X load_grasp(const double* base, size_t N, size_t b, size_t n) {
    Mat6X P(6, n);
    const double* src = base + b * 6 * N;
    for (size_t r = 0; r < 6; ++r)
        for (size_t c = 0; c < n; ++c) P(r, c) = src[r * N + c];
    return P;
}

size_t grasp_count(const Counts& counts, size_t b, size_t N) {
    std::int64_t n = counts(b);
    if (n < 1 || static_cast<size_t>(n) > N) throw std::invalid_argument("counts must be in 1..N");
    return static_cast<size_t>(n);
}

// ---------------------------------------------------------------------------------------------------------
// Wolfe's minimum-norm point of conv{p_i}. Returns the number of minor cycles; status 0 converged, 1 limit.
struct MnpOut {
    double distance = 0.0;
    int iterations = 0;
    int status = 0;
};

MnpOut wolfe_min_norm(const Mat6X& P, double* lam_out, int max_iter) {
    const int n = static_cast<int>(P.cols());
    const double scale = P.colwise().squaredNorm().maxCoeff();
    // Tolerances of Wolfe's paper (Z1 optimality, Z2 positivity), relative to the largest squared norm.
    const double z1 = 1e-13 * scale, z2 = 1e-12;
    std::vector<int> S;
    std::vector<double> w;
    int j0 = 0;
    P.colwise().squaredNorm().minCoeff(&j0);
    S.push_back(j0);
    w.push_back(1.0);
    Vec6 x = P.col(j0);
    MnpOut out;
    Eigen::MatrixXd M;
    Eigen::VectorXd v;
    bool done = false;
    while (!done) {
        // Major cycle: the point most opposite to x; stop when no point improves on x (Wolfe's test).
        Eigen::RowVectorXd dots = x.transpose() * P;
        int j = 0;
        double dmin = dots.minCoeff(&j);
        if (dmin > x.squaredNorm() - z1) break;
        if (std::find(S.begin(), S.end(), j) != S.end()) break;  // rounding: no progress possible
        if (S.size() >= 7) break;  // affine hull is already R^6: x is the origin up to rounding
        S.push_back(j);
        w.push_back(0.0);
        while (true) {  // minor cycle
            if (++out.iterations > max_iter) {
                out.status = 1;
                done = true;
                break;
            }
            const int s = static_cast<int>(S.size());
            // Affine minimiser of aff(S): (e eᵀ + P_Sᵀ P_S) u = e, v = u / eᵀu (Wolfe, step 2).
            Mat6X PS(6, s);
            for (int i = 0; i < s; ++i) PS.col(i) = P.col(S[i]);
            M = PS.transpose() * PS;
            M.array() += 1.0;
            v = M.ldlt().solve(Eigen::VectorXd::Ones(s));
            double sv = v.sum();
            if (!std::isfinite(sv) || std::abs(sv) < 1e-300) {
                v = M.completeOrthogonalDecomposition().solve(Eigen::VectorXd::Ones(s));
                sv = v.sum();
            }
            v /= sv;
            if ((v.array() > z2).all()) {
                for (int i = 0; i < s; ++i) w[i] = v[i];
                break;
            }
            // Step back to the boundary of the current simplex and drop the points whose weight vanished.
            double theta = 1.0;
            for (int i = 0; i < s; ++i)
                if (v[i] <= z2) {
                    double den = w[i] - v[i];
                    if (den > 0) theta = std::min(theta, w[i] / den);
                }
            std::vector<int> S2;
            std::vector<double> w2;
            for (int i = 0; i < s; ++i) {
                double wi = theta * v[i] + (1.0 - theta) * w[i];
                if (wi > z2) {
                    S2.push_back(S[i]);
                    w2.push_back(wi);
                }
            }
            if (S2.empty()) {  // rounding drove every weight to zero: keep the largest
                int k = static_cast<int>(std::max_element(w.begin(), w.end()) - w.begin());
                S2.push_back(S[k]);
                w2.push_back(1.0);
            }
            double tot = std::accumulate(w2.begin(), w2.end(), 0.0);
            for (double& wi : w2) wi /= tot;
            S.swap(S2);
            w.swap(w2);
        }
        x.setZero();
        for (size_t i = 0; i < S.size(); ++i) x += w[i] * P.col(S[i]);
    }
    std::fill(lam_out, lam_out + n, 0.0);
    for (size_t i = 0; i < S.size(); ++i) lam_out[S[i]] = w[i];
    out.distance = x.norm();
    return out;
}

// ---------------------------------------------------------------------------------------------------------
// max cᵀy  s.t.  W[:, i]ᵀ y <= 1, by a primal active-set method from a feasible (y, S) (warm start).
// Returns 0 optimal, 1 unbounded (a ray of P°: the origin is not strictly inside), 2 iteration limit.
using Mat6S = Eigen::Matrix<double, 6, Eigen::Dynamic, 0, 6, 6>;
using MatS = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6>;
using VecS = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 6, 1>;

struct Polar {
    const Mat6X& W;
    Eigen::VectorXd wnorm;  // column norms, for scale-free tolerances
    Eigen::VectorXd slack;  // 1 − W[:, i]ᵀ y, kept in step with y
    std::vector<char> active;
    explicit Polar(const Mat6X& W_) : W(W_), wnorm(W_.colwise().norm().transpose()), active(W_.cols(), 0) {}
    void reset(Vec6& y, std::vector<int>& S) {
        y.setZero();
        S.clear();
        slack.setOnes(W.cols());
        std::fill(active.begin(), active.end(), 0);
    }
    // Largest step t along direction e before an inactive constraint becomes tight; -1 if none (a ray).
    int ratio_test(const Vec6& e, double& t) const {
        const Eigen::VectorXd ae = W.transpose() * e;
        const double en = e.norm();
        t = std::numeric_limits<double>::infinity();
        int ib = -1;
        for (int i = 0; i < ae.size(); ++i) {
            if (active[i] || ae[i] <= 1e-12 * wnorm[i] * en) continue;
            const double ti = std::max(0.0, slack[i]) / ae[i];
            if (ti < t) {
                t = ti;
                ib = i;
            }
        }
        return ib;
    }
    void move(Vec6& y, const Vec6& e, double t) {
        y += t * e;
        slack.noalias() -= t * (W.transpose() * e);
    }
};

// max cᵀy  s.t.  W[:, i]ᵀ y <= 1, by a primal active-set method from y = 0.
// Returns 0 optimal, 1 unbounded (a ray of P°: the origin is not strictly inside), 2 iteration limit.
int polar_lp(Polar& P, const Vec6& c, Vec6& y, std::vector<int>& S, int max_iter, int& iters) {
    const double cn = c.norm();
    for (int it = 0; it < max_iter; ++it) {
        ++iters;
        const int s = static_cast<int>(S.size());
        Vec6 p = c;
        VecS mu(s);
        if (s > 0) {
            // Projection of c on the null space of the active normals and its multipliers, from the Gram
            // system (A is 6×s, s <= 6, full column rank by construction).
            Mat6S A(6, s);
            for (int i = 0; i < s; ++i) A.col(i) = P.W.col(S[i]);
            MatS G = A.transpose() * A;
            mu = G.ldlt().solve(A.transpose() * c);
            p = c - A * mu;
        }
        if (s < 6 && p.norm() > 1e-11 * cn) {  // six independent normals leave no null space: p is rounding
            double t;
            const int ib = P.ratio_test(p, t);
            if (ib < 0) return 1;
            P.move(y, p, t);
            S.push_back(ib);
            P.active[ib] = 1;
            continue;
        }
        if (s == 0) return 0;  // c = 0
        // c = A μ: optimal iff μ >= 0, else release the most negative.
        int k = 0;
        if (mu.minCoeff(&k) >= -1e-12 * cn) return 0;
        P.active[S[k]] = 0;
        S.erase(S.begin() + k);
    }
    return 2;
}

// From a vertex y of P° (6 tight constraints S), move to the adjacent vertex of largest norm while the norm
// grows (a local search on the facet graph of conv W: adjacent vertices of P° = adjacent facets).
// Returns 0 local maximum, 1 unbounded edge (origin not strictly inside), 2 step limit.
int vertex_ascent(Polar& P, Vec6& y, std::vector<int>& S, int max_steps, int& iters) {
    if (S.size() != 6) return 0;
    for (int step = 0; step < max_steps; ++step) {
        ++iters;
        Eigen::Matrix<double, 6, 6> A;  // rows: active normals
        for (int i = 0; i < 6; ++i) A.row(i) = P.W.col(S[i]).transpose();
        const Eigen::Matrix<double, 6, 6> E = -A.partialPivLu().inverse();  // column j: edge leaving constraint j
        double best2 = y.squaredNorm() * (1.0 + 1e-12), tb = 0.0;
        int jb = -1, ib = -1;
        for (int j = 0; j < 6; ++j) {
            double t;
            const int i = P.ratio_test(E.col(j), t);
            if (i < 0) return 1;
            const double n2 = (y + t * E.col(j)).squaredNorm();
            if (n2 > best2) {
                best2 = n2;
                jb = j;
                ib = i;
                tb = t;
            }
        }
        if (jb < 0) return 0;
        P.move(y, E.col(jb), tb);
        P.active[S[jb]] = 0;
        S[jb] = ib;
        P.active[ib] = 1;
    }
    return 2;
}

struct InnerOut {
    double radius = 0.0;
    int lp_iterations = 0;
    int status = 0;  // 0 ok, 1 unbounded polar (origin on the boundary), 2 an iteration limit was hit
};

InnerOut inner_radius(const Mat6X& W, const Eigen::MatrixXd& U, int n_starts, int max_lp_iter, int max_steps) {
    InnerOut out;
    const int D = static_cast<int>(U.rows());
    // Support function h(u) = max_i uᵀw_i on the fixed directions: each is an upper bound on ε.
    const Eigen::VectorXd h = (U * W).rowwise().maxCoeff();
    std::vector<int> order(D);
    std::iota(order.begin(), order.end(), 0);
    const int ns = std::min(n_starts, D);
    std::partial_sort(order.begin(), order.begin() + ns, order.end(), [&](int a, int b) { return h[a] < h[b]; });
    out.radius = h[order[0]];
    if (out.radius <= 0.0) {
        out.status = 1;
        return out;
    }
    Polar P(W);
    std::vector<int> S;
    std::vector<std::vector<int>> seen;  // LP vertices already climbed from (the climb would repeat itself)
    Vec6 y;
    for (int st = 0; st < ns; ++st) {
        P.reset(y, S);
        int rc = polar_lp(P, U.row(order[st]).transpose(), y, S, max_lp_iter, out.lp_iterations);
        if (rc == 0 && S.size() == 6) {
            std::vector<int> key(S);
            std::sort(key.begin(), key.end());
            if (std::find(seen.begin(), seen.end(), key) != seen.end()) continue;
            seen.push_back(key);
            rc = vertex_ascent(P, y, S, max_steps, out.lp_iterations);
        }
        if (rc == 1) {
            out.radius = 0.0;
            out.status = 1;
            return out;
        }
        if (rc == 2) out.status = 2;
        const double ny = y.norm();
        if (ny > 0) out.radius = std::min(out.radius, 1.0 / ny);
    }
    return out;
}

// The batch's shapes: W (B, 6, N) and counts (B,); throws naming the one that is off.
void check_batch(const Wrenches& W, const Counts& counts) {
    if (W.shape(1) != 6) throw std::invalid_argument("wrenches must have shape (B, 6, N)");
    if (counts.shape(0) != W.shape(0)) throw std::invalid_argument("counts must have shape (B,)");
}

// solve(b, P) for every grasp b of the batch, P its first counts[b] wrenches (6, n), without the GIL.
template <class Solve>
void for_each_grasp(const Wrenches& W, const Counts& counts, Solve&& solve) {
    const size_t B = W.shape(0), N = W.shape(2);
    nb::gil_scoped_release release;
    for (size_t b = 0; b < B; ++b) solve(b, load_grasp(W.data(), N, b, grasp_count(counts, b, N)));
}

nb::tuple fc_min_norm_batch(const Wrenches& W, const Counts& counts, int max_iter) {
    check_batch(W, counts);
    const size_t B = W.shape(0), N = W.shape(2);
    double *dist, *lam;
    std::int64_t *iters, *status;
    auto a_dist = new_array<double>({B}, dist);
    auto a_lam = new_array<double>({B, N}, lam);
    auto a_it = new_array<std::int64_t>({B}, iters);
    auto a_st = new_array<std::int64_t>({B}, status);
    for_each_grasp(W, counts, [&](size_t b, const Mat6X& P) {
        std::fill(lam + b * N, lam + (b + 1) * N, 0.0);
        MnpOut r = wolfe_min_norm(P, lam + b * N, max_iter);
        dist[b] = r.distance;
        iters[b] = r.iterations;
        status[b] = r.status;
    });
    return nb::make_tuple(a_dist, a_lam, a_it, a_st);
}

nb::tuple fc_inner_radius_batch(const Wrenches& W, const Counts& counts, const Dirs& dirs, int n_starts,
                                int max_lp_iter, int max_steps) {
    check_batch(W, counts);
    if (dirs.shape(1) != 6 || dirs.shape(0) < 1) throw std::invalid_argument("directions must be (D, 6), D >= 1");
    const size_t B = W.shape(0), D = dirs.shape(0);
    Eigen::MatrixXd U(D, 6);
    for (size_t i = 0; i < D; ++i)
        for (size_t j = 0; j < 6; ++j) U(i, j) = dirs(i, j);
    double* radius;
    std::int64_t *iters, *status;
    auto a_r = new_array<double>({B}, radius);
    auto a_it = new_array<std::int64_t>({B}, iters);
    auto a_st = new_array<std::int64_t>({B}, status);
    for_each_grasp(W, counts, [&](size_t b, const Mat6X& P) {
        InnerOut r = inner_radius(P, U, n_starts, max_lp_iter, max_steps);
        radius[b] = r.radius;
        iters[b] = r.lp_iterations;
        status[b] = r.status;
    });
    return nb::make_tuple(a_r, a_it, a_st);
}

}  // namespace

void bind_force_closure(nb::module_& m) {
    m.def("fc_min_norm_batch", &fc_min_norm_batch, nb::arg("wrenches"), nb::arg("counts"), nb::arg("max_iter") = 1000,
          "Distance from the origin to conv W per grasp (Wolfe's min-norm point QP): (distance (B,), lambda (B,N), "
          "iterations (B,), status (B,): 0 converged, 1 iteration limit).");
    m.def("fc_inner_radius_batch", &fc_inner_radius_batch, nb::arg("wrenches"), nb::arg("counts"),
          nb::arg("directions"), nb::arg("n_starts") = 4, nb::arg("max_lp_iter") = 200, nb::arg("max_steps") = 200,
          "Upper bound on the Ferrari-Canny radius per grasp (polar local search): (radius (B,), lp_iterations (B,), "
          "status (B,): 0 ok, 1 origin on/outside the boundary, 2 an LP hit its iteration limit).");
}

}  // namespace retarget_core
