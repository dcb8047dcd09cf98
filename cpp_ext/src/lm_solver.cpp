// Box-constrained robust Levenberg–Marquardt over a CasADi-generated kernel plus run-time collision rows.
//
// The problem is written once in CasADi (retarget/mapping): a hand-only function f(x, p) -> (r0, J0, link poses,
// link Jacobians) with r0 the keypoint (and wrist regularisation) groups. CasADi's C code generator turns it into
// a shared library; Model adds the penetration and self-collision rows from the link poses with the object's
// planes and the sphere pairs as data (LMProblem), so no object, margin or pair set is ever compiled. This
// kernel dlopen()s the library and runs, per frame of a sequence, a projected LM on
//     F(x) = sum_g w_g * rho_g(||r_g(x, p_t)||)   subject to  lo <= x <= hi,
// with rho = squared (u^2), smoothed norm (sqrt(u^2 + eps^2) - eps) or Huber. Non-quadratic kernels enter a
// Gauss-Newton model through their IRLS weight for the first steps of a solve, then through their exact
// Hessian in r, with LM damping and a descent test on every step. Per-frame work (warm start from the previous converged frame, optional
// temporal smoothness) stays in C++ so that a frame costs a few tens of microseconds, and the GIL is released
// for the whole sequence. Where a frame's time goes (Shadow, 30 variables, 36 residuals): the compiled
// CasADi function costs ~0.6 us per call; the rest is the model and the damped solves, so this file keeps
// them allocation-free and exploits that J and H are mostly exact zeros (fingers do not couple).
#include <dlfcn.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "retarget_core.hpp"

namespace nb = nanobind;

namespace retarget_core {
namespace {

using casadi_int = long long int;
using EvalFn = int (*)(const double**, double**, casadi_int*, double*, int);
using WorkFn = int (*)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
using CountFn = casadi_int (*)(void);
using SparsityFn = const casadi_int* (*)(casadi_int);

enum Status : int {
    CONVERGED_GRADIENT = 0,
    CONVERGED_COST = 1,
    CONVERGED_STEP = 2,
    MAX_ITERATIONS = 3,
    NONFINITE = 4,
    LINESEARCH_FAILED = 5,
    SKIPPED_INPUT = 6,
};

// A loaded CasADi function with its work buffers. Not thread-safe: one per thread.
class CasadiFunction {
  public:
    CasadiFunction(const std::string& lib, const std::string& name) {
        handle_ = dlopen(lib.c_str(), RTLD_NOW | RTLD_LOCAL);
        if (!handle_) throw std::runtime_error("cannot load compiled CasADi library " + lib + ": " + dlerror());
        eval_ = reinterpret_cast<EvalFn>(dlsym(handle_, name.c_str()));
        auto work = reinterpret_cast<WorkFn>(dlsym(handle_, (name + "_work").c_str()));
        auto n_in = reinterpret_cast<CountFn>(dlsym(handle_, (name + "_n_in").c_str()));
        auto n_out = reinterpret_cast<CountFn>(dlsym(handle_, (name + "_n_out").c_str()));
        sparsity_out_ = reinterpret_cast<SparsityFn>(dlsym(handle_, (name + "_sparsity_out").c_str()));
        if (!eval_ || !work || !n_in || !n_out) {
            dlclose(handle_);
            throw std::runtime_error("library " + lib + " does not export CasADi function '" + name + "'");
        }
        if (n_in() != 2 || n_out() != 4) {
            dlclose(handle_);
            throw std::runtime_error("CasADi function '" + name +
                                     "' must have inputs (x, p) and outputs (r, J, frames, frame_jacobian)");
        }
        casadi_int sz_arg, sz_res, sz_iw, sz_w;
        work(&sz_arg, &sz_res, &sz_iw, &sz_w);
        arg_.assign(static_cast<size_t>(sz_arg), nullptr);
        res_.assign(static_cast<size_t>(sz_res), nullptr);
        iw_.assign(static_cast<size_t>(sz_iw), 0);
        w_.assign(static_cast<size_t>(sz_w), 0.0);
    }
    ~CasadiFunction() {
        if (handle_) dlclose(handle_);
    }
    CasadiFunction(const CasadiFunction&) = delete;
    CasadiFunction& operator=(const CasadiFunction&) = delete;

    int operator()(const double* x, const double* p, double* r, double* J, double* frames, double* frame_jac) {
        arg_[0] = x;
        arg_[1] = p;
        res_[0] = r;
        res_[1] = J;
        res_[2] = frames;
        res_[3] = frame_jac;
        return eval_(arg_.data(), res_.data(), iw_.data(), w_.data(), 0);
    }

    // Output i's pattern in CasADi's compressed form {nrow, ncol, colind (ncol + 1), row (nnz)}, or {nrow, ncol,
    // 1} when it is dense; null if the library does not say.
    const casadi_int* sparsity_out(int i) const { return sparsity_out_ ? sparsity_out_(i) : nullptr; }

  private:
    void* handle_ = nullptr;
    EvalFn eval_ = nullptr;
    SparsityFn sparsity_out_ = nullptr;
    std::vector<const double*> arg_;
    std::vector<double*> res_;
    std::vector<casadi_int> iw_;
    std::vector<double> w_;
};


// Everything about a problem that is not per frame: bounds, residual groups, restarts and the run-time terms.
// The run-time rows (penetration of the hand's spheres into the object's convex parts, self-collision of
// chosen sphere pairs) are computed here from the link poses and Jacobians the compiled function returns, so
// the compiled code depends on the hand and rule only (retarget/mapping/runtime_terms.py has the formulas and
// is this code's NumPy twin).
struct LMProblem {
    int n_var = 0;
    int n_generated = 0;  // rows of the compiled function's r (they come first)
    int n_residuals = 0;  // n_generated + penetration rows + self-collision groups
    std::vector<double> lower, upper, smooth;
    std::vector<int> group_sizes, group_kernels;
    std::vector<double> group_params, group_weights;
    std::vector<double> starts;  // restart points, row-major (n_starts, n_var)
    int n_links = 0;
    std::vector<int> sphere_link;
    std::vector<double> sphere_offset, sphere_radius;  // (S, 3) row-major, (S,)
    int penetration_rows = 0;  // S with an object, else 0
    double penetration_margin = 0.0;
    int object_param = -1;  // offset of T_object_world (16, row-major) in p
    std::vector<double> plane_normal, plane_offset;  // (F, 3) row-major, (F,): the object frame's planes
    std::vector<int> part_start;  // (n_parts + 1)
    std::vector<int> pair_a, pair_b, pair_group;  // grouped sphere pairs
    int n_pair_groups = 0;
    double self_margin = 0.0;
    // The contact refinement's rows (retarget/refinement/kernel.py), after the self-collision groups: per
    // intended contact link k the signed distance of its nearest sphere, min_j sd(c_j) - r_j over
    // contact_spheres[contact_first[k]:contact_first[k+1]]; then, with fc_rows = 6, the net wrench of the contacts
    // about fc_center (object frame), [sum e_k; sum (p_k - c) x n_k / fc_length] / K (Model::contact).
    int contact_rows = 0;
    std::vector<int> contact_first, contact_spheres;
    int fc_rows = 0;
    std::vector<double> fc_center;
    double fc_length = 0.1;
    // (n_var) or empty: the smoothness term pulls every frame towards anchor (the refinement's fidelity to the
    // mapped pose) instead of towards the previous frame's solution.
    std::vector<double> anchor;

    void check() const {
        auto need = [](bool ok, const std::string& what) {
            if (!ok) throw std::invalid_argument("LMProblem: " + what);
        };
        const size_t n = static_cast<size_t>(n_var), S = sphere_radius.size();
        need(n_var > 0, "n_var must be > 0");
        need(lower.size() == n && upper.size() == n && smooth.size() == n, "lower, upper, smooth need n_var entries");
        const size_t G = group_sizes.size();
        need(group_kernels.size() == G && group_params.size() == G && group_weights.size() == G,
             "group_sizes, group_kernels, group_params, group_weights must have one length");
        int total = 0;
        for (size_t k = 0; k < G; ++k) {
            need(group_kernels[k] >= 0 && group_kernels[k] <= 2, "group kernel must be 0 (squared), 1 (norm) or 2 (huber)");
            need(group_sizes[k] > 0, "group sizes must be > 0");
            total += group_sizes[k];
        }
        need(total == n_residuals, "group sizes must add up to n_residuals");
        need(n_residuals == n_generated + penetration_rows + n_pair_groups + contact_rows + fc_rows,
             "n_residuals must be n_generated + penetration_rows + n_pair_groups + contact_rows + fc_rows");
        need(anchor.empty() || anchor.size() == n, "anchor must be empty or have n_var entries");
        need(contact_rows >= 0 && (fc_rows == 0 || fc_rows == 6), "contact_rows >= 0, fc_rows 0 or 6");
        if (contact_rows || fc_rows) {
            need(penetration_rows > 0, "contact rows need the object (penetration rows)");
            need(contact_rows > 0, "force-closure rows need contact rows");
            need(contact_first.size() == static_cast<size_t>(contact_rows) + 1 && contact_first.front() == 0 &&
                     contact_first.back() == static_cast<int>(contact_spheres.size()),
                 "contact_first must run from 0 to len(contact_spheres) with contact_rows + 1 entries");
            for (int k = 0; k < contact_rows; ++k)
                need(contact_first[k + 1] > contact_first[k], "every contact row needs at least one sphere");
            for (int j : contact_spheres) need(j >= 0 && j < static_cast<int>(S), "contact sphere out of range");
            need(fc_rows == 0 || (fc_center.size() == 3 && fc_length > 0), "fc_center (3) and fc_length > 0");
        }
        need(starts.size() % n == 0, "starts must hold whole rows of n_var");
        need(sphere_link.size() == S && sphere_offset.size() == 3 * S, "sphere_link, sphere_offset (S,3), sphere_radius (S)");
        for (int l : sphere_link) need(l >= 0 && l < n_links, "sphere_link out of range");
        need(penetration_rows == 0 || penetration_rows == static_cast<int>(S), "penetration_rows must be 0 or one per sphere");
        if (penetration_rows) {
            need(object_param >= 0, "an object needs object_param (offset of T_object_world in p)");
            need(plane_normal.size() == 3 * plane_offset.size(), "plane_normal must be (F, 3) for F offsets");
            need(part_start.size() >= 2 && part_start.front() == 0 &&
                     part_start.back() == static_cast<int>(plane_offset.size()),
                 "part_start must run from 0 to the number of planes");
            for (size_t k = 0; k + 1 < part_start.size(); ++k)
                need(part_start[k + 1] > part_start[k], "every convex part needs at least one plane");
        }
        need(pair_a.size() == pair_b.size() && pair_a.size() == pair_group.size(), "pair_a, pair_b, pair_group: one length");
        for (size_t i = 0; i < pair_a.size(); ++i) {
            need(pair_a[i] >= 0 && pair_a[i] < static_cast<int>(S) && pair_b[i] >= 0 && pair_b[i] < static_cast<int>(S),
                 "sphere pair index out of range");
            need(pair_group[i] >= 0 && pair_group[i] < n_pair_groups && (i == 0 || pair_group[i] >= pair_group[i - 1]),
                 "pair_group must be non-decreasing in [0, n_pair_groups)");
        }
    }
};


// The column-compressed pattern of a compiled output (nrow x ncol): its nonzeros' rows, column by column. The
// mapping's kernel returns its keypoint Jacobian and link Jacobians sparse (retarget/mapping/problem.py): about
// three quarters of their entries are structural zeros (a finger's points do not move with another finger's
// joints), which a dense output writes on every call. A dense output (a kernel built before) reads the same way.
struct Pattern {
    std::vector<int> colind, row;  // column c: entries colind[c]:colind[c+1], at rows row[k]

    Pattern(const CasadiFunction& f, int i, int nrow, int ncol, const char* what) {
        const casadi_int* sp = f.sparsity_out(i);
        if (sp && (sp[0] != nrow || sp[1] != ncol))
            throw std::invalid_argument(std::string("the compiled ") + what + " does not have the problem's shape");
        colind.resize(static_cast<size_t>(ncol) + 1);
        if (!sp || sp[2] == 1) {  // dense
            for (int c = 0; c <= ncol; ++c) colind[static_cast<size_t>(c)] = c * nrow;
            row.resize(static_cast<size_t>(nrow) * ncol);
            for (size_t k = 0; k < row.size(); ++k) row[k] = static_cast<int>(k % static_cast<size_t>(nrow));
        } else {
            for (int c = 0; c <= ncol; ++c) colind[static_cast<size_t>(c)] = static_cast<int>(sp[2 + c]);
            row.assign(sp + 3 + ncol, sp + 3 + ncol + colind.back());
        }
    }
    size_t nnz() const { return row.size(); }
};

// r(x, p) and J(x, p) of the whole problem: the compiled rows, then the run-time rows.
class Model {
  public:
    Model(CasadiFunction& f, const LMProblem& pr)
        : f_(f), pr_(pr), n_(pr.n_var), m0_(pr.n_generated), r0_(pr.n_generated),
          J0_pattern_(f, 1, pr.n_generated, pr.n_var, "keypoint Jacobian"),
          fjac_pattern_(f, 3, 6 * pr.n_links, pr.n_var, "link Jacobian"), J0_(J0_pattern_.nnz()),
          frames_(12 * static_cast<size_t>(pr.n_links)), fjac_(fjac_pattern_.nnz()), c_(3 * pr.sphere_radius.size()),
          a_(3 * pr.sphere_radius.size()) {
        link_columns();
        if (pr.penetration_rows) {  // every sphere starts each part's scan at the part's first plane
            const size_t nparts = pr.part_start.size() - 1;
            hint_.resize(pr.sphere_radius.size() * nparts);
            for (size_t j = 0; j < pr.sphere_radius.size(); ++j)
                for (size_t k = 0; k < nparts; ++k) hint_[j * nparts + k] = pr.part_start[k];
            // the spheres by link, and each link's reach B_l = max_j |o_j| + r_j (see penetration)
            link_first_.assign(static_cast<size_t>(pr.n_links) + 1, 0);
            for (int l : pr.sphere_link) ++link_first_[static_cast<size_t>(l) + 1];
            for (size_t l = 0; l < static_cast<size_t>(pr.n_links); ++l) link_first_[l + 1] += link_first_[l];
            link_spheres_.resize(pr.sphere_radius.size());
            std::vector<int> fill(link_first_.begin(), link_first_.end() - 1);
            link_reach_.assign(static_cast<size_t>(pr.n_links), 0.0);
            for (size_t j = 0; j < pr.sphere_radius.size(); ++j) {
                const int l = pr.sphere_link[j];
                link_spheres_[static_cast<size_t>(fill[static_cast<size_t>(l)]++)] = static_cast<int>(j);
                const double* o = pr.sphere_offset.data() + 3 * j;
                const double reach = std::sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2]) + pr.sphere_radius[j];
                link_reach_[static_cast<size_t>(l)] = std::max(link_reach_[static_cast<size_t>(l)], reach);
            }
            link_hint_.resize(static_cast<size_t>(pr.n_links) * nparts);
            for (size_t l = 0; l < static_cast<size_t>(pr.n_links); ++l)
                for (size_t k = 0; k < nparts; ++k) link_hint_[l * nparts + k] = pr.part_start[k];
        }
    }

    // r (m) and J (m x n, column-major, leading dimension m) at x.
    int operator()(const double* x, const double* p, double* r, double* J) {
        const int m = pr_.n_residuals;
        const int rc = f_(x, p, r0_.data(), J0_.data(), frames_.data(), fjac_.data());
        for (int i = 0; i < m0_; ++i) r[i] = r0_[i];
        // J's structural zeros are zero from clear_rows' first sight of the buffer: only the nonzeros are written
        clear_rows(J, m);
        const int* ci = J0_pattern_.colind.data();
        const int* rows = J0_pattern_.row.data();
        for (int j = 0; j < n_; ++j) {
            double* dst = J + static_cast<size_t>(j) * m;
            for (int k = ci[j]; k < ci[j + 1]; ++k) dst[rows[k]] = J0_[static_cast<size_t>(k)];
        }
        for (int i = m0_; i < m; ++i) r[i] = 0.0;
        if (m == m0_) return rc;
        // self-collision needs every centre; the penetration rows only those of links near the object
        if (pr_.n_pair_groups) centres(0, pr_.sphere_radius.size(), nullptr);
        if (pr_.penetration_rows) penetration(p, r, J, m, pr_.n_pair_groups == 0);
        if (pr_.n_pair_groups) self_collision(r, J, m);
        if (pr_.contact_rows) contact(p, r, J, m);
        return rc;
    }

  private:
    // The run-time rows of J are zero except the active ones: per output buffer (the solver alternates two),
    // remember which rows were written and clear only those (the whole of J the first time it is seen: the
    // compiled rows' structural zeros too, which are never written).
    void clear_rows(double* J, int m) {
        Dirty* d = nullptr;
        for (auto& e : dirty_)
            if (e.buffer == J) d = &e;
        if (!d) {
            dirty_.reserve(4);
            dirty_.push_back({J, {}});
            d = &dirty_.back();
            std::fill(J, J + static_cast<size_t>(n_) * m, 0.0);
        } else {
            for (int row : d->rows)
                for (int j = 0; j < n_; ++j) J[static_cast<size_t>(j) * m + row] = 0.0;
        }
        d->rows.clear();
        current_ = &d->rows;
    }

    // c_j = t_l + R_l o_j and the lever a_j = R_l o_j (frames_: per link t (3), R column-major (9)) of spheres
    // idx[b:e] (or b:e themselves when idx is null)
    void centres(size_t b, size_t e, const int* idx) {
        for (size_t q = b; q < e; ++q) {
            const size_t j = idx ? static_cast<size_t>(idx[q]) : q;
            const double* F = frames_.data() + 12 * static_cast<size_t>(pr_.sphere_link[j]);
            const double* o = pr_.sphere_offset.data() + 3 * j;
            for (int i = 0; i < 3; ++i) {
                const double ai = F[3 + i] * o[0] + F[6 + i] * o[1] + F[9 + i] * o[2];
                a_[3 * j + i] = ai;
                c_[3 * j + i] = F[i] + ai;
            }
        }
    }

    // y = R_ow c + t_ow: world point c in the object frame (T row-major T_object_world)
    static void object_point(const double* T, const double* c, double* y) {
        for (int i = 0; i < 3; ++i) y[i] = T[4 * i] * c[0] + T[4 * i + 1] * c[1] + T[4 * i + 2] * c[2] + T[4 * i + 3];
    }

    // Per link, the columns where its Jacobian (rows 6l:6l+6 of the frame Jacobian) has a nonzero, and for each
    // the six entries' places in fjac_ (-1: a structural zero).
    void link_columns() {
        const size_t L = static_cast<size_t>(pr_.n_links);
        link_col_first_.assign(L + 1, 0);
        std::vector<std::vector<int>> cols(L), offs(L);
        std::vector<int> at(6 * L, -1);
        std::vector<size_t> touched;
        for (int c = 0; c < n_; ++c) {
            touched.clear();
            for (int k = fjac_pattern_.colind[static_cast<size_t>(c)]; k < fjac_pattern_.colind[static_cast<size_t>(c) + 1]; ++k) {
                const size_t r = static_cast<size_t>(fjac_pattern_.row[static_cast<size_t>(k)]), l = r / 6;
                if (touched.empty() || touched.back() != l) touched.push_back(l);
                at[r] = k;
            }
            for (size_t l : touched) {
                cols[l].push_back(c);
                for (size_t i = 0; i < 6; ++i) {
                    offs[l].push_back(at[6 * l + i]);
                    at[6 * l + i] = -1;
                }
            }
        }
        for (size_t l = 0; l < L; ++l) {
            link_col_first_[l + 1] = link_col_first_[l] + static_cast<int>(cols[l].size());
            link_cols_.insert(link_cols_.end(), cols[l].begin(), cols[l].end());
            link_offs_.insert(link_offs_.end(), offs[l].begin(), offs[l].end());
        }
    }

    // J[row, :] += s * u^T J_j = s * (u^T Jv_l + (a_j x u)^T Jw_l)   (J_j = Jv_l - [a_j]x Jw_l, u^T [a]x = (u x a)^T).
    // Only the link's nonzero columns: in another one the sum is a zero, and adding it leaves J's entry as it is
    // (J's entries are never -0: they start at +0 and only sums are added).
    void add_direction_row(size_t j, const double* u, double s, double* J, int m, int row) {
        const double* a = a_.data() + 3 * j;
        const double w[3] = {a[1] * u[2] - a[2] * u[1], a[2] * u[0] - a[0] * u[2], a[0] * u[1] - a[1] * u[0]};
        if (current_->empty() || current_->back() != row) current_->push_back(row);
        const size_t l = static_cast<size_t>(pr_.sphere_link[j]);
        for (int q = link_col_first_[l]; q < link_col_first_[l + 1]; ++q) {
            const int* o = link_offs_.data() + 6 * static_cast<size_t>(q);
            double col[6];
            for (int i = 0; i < 6; ++i) col[i] = o[i] >= 0 ? fjac_[static_cast<size_t>(o[i])] : 0.0;
            const double v = u[0] * col[0] + u[1] * col[1] + u[2] * col[2] + (w[0] * col[3] + w[1] * col[4] + w[2] * col[5]);
            J[static_cast<size_t>(link_cols_[static_cast<size_t>(q)]) * m + row] += s * v;
        }
    }

    // sd = min over parts of max over faces (n_f . y - d_f), y = R_ow c + t_ow: exact inside a part, a lower
    // bound of the distance outside (so the penalty is conservative). Row g = m + r - sd where positive.
    // A link far from the object is skipped whole: with y_l its origin in the object frame, a plane of part k
    // with n.y_l - d >= m + B_l keeps every sphere of the link at a part value >= m + r_j (n.y_j >= n.y_l -
    // |o_j|), so none of its rows is active; 1 nm of slack covers the rounding of this bound against the
    // spheres' own values (exactly the same rows). Each (link, part) remembers its separating plane.
    void penetration(const double* p, double* r, double* J, int m, bool need_centres) {
        const double* T = p + pr_.object_param;  // row-major 4x4
        const size_t nparts = pr_.part_start.size() - 1;
        const double* N = pr_.plane_normal.data();
        const double* D = pr_.plane_offset.data();
        for (size_t l = 0; l + 1 < link_first_.size(); ++l) {
            const size_t b = static_cast<size_t>(link_first_[l]), e = static_cast<size_t>(link_first_[l + 1]);
            if (b == e) continue;
            const double* F = frames_.data() + 12 * l;
            double yl[3];
            object_point(T, F, yl);
            const double need = pr_.penetration_margin + link_reach_[l] + 1e-9;
            bool far = true;
            for (size_t k = 0; k < nparts && far; ++k) {
                int& h = link_hint_[l * nparts + k];
                if (N[3 * h] * yl[0] + N[3 * h + 1] * yl[1] + N[3 * h + 2] * yl[2] - D[h] >= need) continue;
                far = false;
                for (int f = pr_.part_start[k]; f < pr_.part_start[k + 1]; ++f)
                    if (N[3 * f] * yl[0] + N[3 * f + 1] * yl[1] + N[3 * f + 2] * yl[2] - D[f] >= need) {
                        h = f;
                        far = true;
                        break;
                    }
            }
            if (far) continue;
            if (need_centres) centres(b, e, link_spheres_.data());
            for (size_t q = b; q < e; ++q) sphere_penetration(static_cast<size_t>(link_spheres_[q]), T, r, J, m);
        }
    }

    // Sphere j's row (when active) against every part, scanned from its hints (part_sd).
    void sphere_penetration(size_t j, const double* T, double* r, double* J, int m) {
        const double* N = pr_.plane_normal.data();
        const double* c = c_.data() + 3 * j;
        double y[3];
        object_point(T, c, y);
        int best_f = 0;
        const double tau = pr_.penetration_margin + pr_.sphere_radius[j];  // the row is active iff sd < tau
        const double best = part_sd(j, y, tau, &best_f);
        const double g = tau - best;
        if (!(g > 0.0)) return;
        const int row = m0_ + static_cast<int>(j);
        r[row] = g;
        // d sd/dx = n*^T R_ow J_j: the world direction u = R_ow^T n*
        const double* nf = N + 3 * best_f;
        double u[3];
        for (int i = 0; i < 3; ++i) u[i] = T[i] * nf[0] + T[4 + i] * nf[1] + T[8 + i] * nf[2];
        add_direction_row(j, u, -1.0, J, m, row);
    }

    // One row per group: its deepest pair's overlap r_a + r_b + m - |c_a - c_b| (first maximum on ties).
    void self_collision(double* r, double* J, int m) {
        const size_t P = pr_.pair_a.size();
        size_t i = 0;
        while (i < P) {
            const int grp = pr_.pair_group[i];
            double best = -std::numeric_limits<double>::infinity();
            size_t bi = i;
            double bd[3] = {0, 0, 0};
            for (; i < P && pr_.pair_group[i] == grp; ++i) {
                const size_t a = pr_.pair_a[i], b = pr_.pair_b[i];
                double d[3];
                for (int k = 0; k < 3; ++k) d[k] = c_[3 * a + k] - c_[3 * b + k];
                const double dist = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + 1e-18);
                const double g = pr_.sphere_radius[a] + pr_.sphere_radius[b] + pr_.self_margin - dist;
                if (g > best) {
                    best = g;
                    bi = i;
                    for (int k = 0; k < 3; ++k) bd[k] = d[k];
                }
            }
            if (!(best > 0.0)) continue;
            const int row = m0_ + pr_.penetration_rows + grp;
            r[row] = best;
            const double inv = 1.0 / std::sqrt(bd[0] * bd[0] + bd[1] * bd[1] + bd[2] * bd[2] + 1e-18);
            const double u[3] = {bd[0] * inv, bd[1] * inv, bd[2] * inv};
            add_direction_row(pr_.pair_a[bi], u, -1.0, J, m, row);
            add_direction_row(pr_.pair_b[bi], u, 1.0, J, m, row);
        }
    }

    // sd(y) = min over parts of max over faces (n_f . y - d_f), exact where it is below cutoff, else some value >=
    // cutoff; *face the attaining plane. A part's value is a max: once a partial max reaches min(best, cutoff) the
    // part can neither be the minimum nor matter below cutoff, so the rest of its planes is skipped
    // (decompositions put each part's bounding box first, ConvexParts.from_meshes(box_planes=True)). The plane
    // that ended sphere j's scan of the part last time is tried first: between LM steps and frames a sphere moves
    // little, so it usually ends the scan again at once.
    double part_sd(size_t j, const double* y, double cutoff, int* face) {
        const size_t nparts = pr_.part_start.size() - 1;
        const double* N = pr_.plane_normal.data();
        const double* D = pr_.plane_offset.data();
        int* hint = hint_.data() + j * nparts;
        double best = std::numeric_limits<double>::infinity();
        for (size_t k = 0; k < nparts; ++k) {
            double mx = -std::numeric_limits<double>::infinity();
            int fk = pr_.part_start[k];
            const double cut = std::min(best, cutoff);
            const int h = hint[k];
            const double vh = N[3 * h] * y[0] + N[3 * h + 1] * y[1] + N[3 * h + 2] * y[2] - D[h];
            if (vh >= cut) {
                if (vh < best) {
                    best = vh;
                    *face = h;
                }
                continue;
            }
            for (int f = pr_.part_start[k]; f < pr_.part_start[k + 1]; ++f) {
                const double v = N[3 * f] * y[0] + N[3 * f + 1] * y[1] + N[3 * f + 2] * y[2] - D[f];
                if (v > mx) {
                    mx = v;
                    fk = f;
                    if (mx >= cut) break;
                }
            }
            hint[k] = fk;
            if (mx < best) {
                best = mx;
                *face = fk;
            }
        }
        return best;
    }

    // The contact rows, then the force-closure rows (LMProblem). Row k: the nearest sphere j_k of link k,
    // sd(c_j) - r_j, with d/dx = u^T J_j (u = R_ow^T n*, the attaining face's outward world normal). Wrench of
    // the contacts (p_k = c_j - r_j u the sphere's point towards the object, n_k = -u inward, d_k = c - p_k,
    // e_k = d_k / |d_k|): rows [sum e_k; sum (p_k - c) x n_k / L] / K; the face normals are constant per face, so
    // d e_k/dx = -(I - e e^T) J_p / |d_k| and d[(p_k - c) x n_k]/dx = -[n_k]x J_p, J_p = J_j (retarget/refinement/optimise.py
    // is the NumPy original of these formulas).
    void contact(const double* p, double* r, double* J, int m) {
        const double* T = p + pr_.object_param;
        const double* N = pr_.plane_normal.data();
        const int K = pr_.contact_rows;
        const int row0 = m0_ + pr_.penetration_rows + pr_.n_pair_groups;
        centres(0, pr_.contact_spheres.size(), pr_.contact_spheres.data());
        best_j_.resize(static_cast<size_t>(K));
        best_u_.resize(3 * static_cast<size_t>(K));
        for (int k = 0; k < K; ++k) {
            double best = std::numeric_limits<double>::infinity();
            int bj = -1, bf = 0;
            for (int q = pr_.contact_first[k]; q < pr_.contact_first[k + 1]; ++q) {
                const size_t j = static_cast<size_t>(pr_.contact_spheres[q]);
                double y[3];
                object_point(T, c_.data() + 3 * j, y);
                const double rj = pr_.sphere_radius[j];
                int f = 0;
                const double sd = part_sd(j, y, best + rj, &f) - rj;
                if (bj < 0 || sd < best) {
                    best = sd;
                    bj = static_cast<int>(j);
                    bf = f;
                }
            }
            double* u = best_u_.data() + 3 * k;
            const double* nf = N + 3 * bf;
            for (int i = 0; i < 3; ++i) u[i] = T[i] * nf[0] + T[4 + i] * nf[1] + T[8 + i] * nf[2];
            best_j_[static_cast<size_t>(k)] = bj;
            r[row0 + k] = best;
            add_direction_row(static_cast<size_t>(bj), u, 1.0, J, m, row0 + k);
        }
        if (!pr_.fc_rows) return;
        const int fc0 = row0 + K;
        const double* co = pr_.fc_center.data();
        double cw[3];  // the centre in the world: R_ow^T (c_o - t_ow)
        for (int i = 0; i < 3; ++i)
            cw[i] = T[i] * (co[0] - T[3]) + T[4 + i] * (co[1] - T[7]) + T[8 + i] * (co[2] - T[11]);
        const double inv_k = 1.0 / K, inv_lk = 1.0 / (pr_.fc_length * K);
        double force[3] = {0, 0, 0}, torque[3] = {0, 0, 0};
        fc_e_.resize(3 * static_cast<size_t>(K));
        fc_dist_.resize(static_cast<size_t>(K));
        for (int k = 0; k < K; ++k) {
            const size_t j = static_cast<size_t>(best_j_[static_cast<size_t>(k)]);
            const double* u = best_u_.data() + 3 * k;
            const double* c = c_.data() + 3 * j;
            const double rj = pr_.sphere_radius[j];
            double pk[3], d[3];
            for (int i = 0; i < 3; ++i) {
                pk[i] = c[i] - rj * u[i];
                d[i] = cw[i] - pk[i];
            }
            const double dist = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) + 1e-9;
            double* e = fc_e_.data() + 3 * k;
            for (int i = 0; i < 3; ++i) {
                e[i] = d[i] / dist;
                force[i] += e[i];
            }
            fc_dist_[static_cast<size_t>(k)] = dist;
            const double a[3] = {pk[0] - cw[0], pk[1] - cw[1], pk[2] - cw[2]};  // a x n, n = -u
            torque[0] -= a[1] * u[2] - a[2] * u[1];
            torque[1] -= a[2] * u[0] - a[0] * u[2];
            torque[2] -= a[0] * u[1] - a[1] * u[0];
        }
        for (int i = 0; i < 3; ++i) {
            r[fc0 + i] = force[i] * inv_k;
            r[fc0 + 3 + i] = torque[i] * inv_lk;
        }
        for (int i = 0; i < 3; ++i) {
            for (int k = 0; k < K; ++k) {
                const size_t j = static_cast<size_t>(best_j_[static_cast<size_t>(k)]);
                const double* e = fc_e_.data() + 3 * k;
                const double* u = best_u_.data() + 3 * k;
                const double s = -1.0 / fc_dist_[static_cast<size_t>(k)];
                // force row i: -(e_i - e e_i)/|d| (the symmetric projector's row i)
                const double v[3] = {s * ((i == 0) - e[0] * e[i]), s * ((i == 1) - e[1] * e[i]),
                                     s * ((i == 2) - e[2] * e[i])};
                add_direction_row(j, v, inv_k, J, m, fc0 + i);
                // torque row i: e_i^T (-[n]x) J_p = (n x e_i)^T J_p, n = -u; (n x e_i)_{i+1} = n_{i+2},
                // (n x e_i)_{i+2} = -n_{i+1}
                double vt[3] = {0, 0, 0};
                const int i1 = (i + 1) % 3, i2 = (i + 2) % 3;
                vt[i1] = -u[i2];
                vt[i2] = u[i1];
                add_direction_row(j, vt, inv_lk, J, m, fc0 + 3 + i);
            }
        }
    }

    struct Dirty {
        double* buffer;
        std::vector<int> rows;
    };
    CasadiFunction& f_;
    const LMProblem& pr_;
    int n_, m0_;
    std::vector<double> r0_;
    Pattern J0_pattern_, fjac_pattern_;
    std::vector<double> J0_, frames_, fjac_, c_, a_;  // J0_, fjac_: the nonzeros of J0_pattern_, fjac_pattern_
    std::vector<int> link_col_first_, link_cols_, link_offs_;  // see link_columns
    std::vector<int> hint_;  // (S, n_parts): per sphere and part, the plane that ended the last scan
    std::vector<int> link_first_, link_spheres_;  // the spheres of link l: link_spheres_[link_first_[l]:link_first_[l+1]]
    std::vector<double> link_reach_;  // (n_links,) B_l
    std::vector<int> link_hint_;  // (n_links, n_parts): a plane that last kept the link's spheres clear
    std::vector<int> best_j_;  // contact rows: per row its nearest sphere, the face normal (world), the wrench terms
    std::vector<double> best_u_, fc_e_, fc_dist_;
    std::vector<Dirty> dirty_;
    std::vector<int>* current_ = nullptr;
};

struct Options {
    int max_iter = 50;
    double gtol = 1e-8;
    double ftol = 1e-10;
    double xtol = 1e-10;
    double lambda0 = 1e-4;
    int max_rejects = 12;
    double stall_gtol = 1e-5;
    int irls_iterations = 0;  // warm-started solves: the first accepted steps use the IRLS model (Solver::objective)
    // 0: Nielsen's gain-ratio update of the damping (the mapping); 1: Marquardt's fixed factors, lambda / 3 after an
    // accepted step and x 4 after a rejected one (the contact refinement: its hinge walls and nearest-sphere
    // switches make the quadratic model's gain ratio a poor guide, and the gain-ratio update then damps to a halt
    // on a slope the fixed factors keep descending).
    int damping = 0;
};

// lm_solve_sequence's settings: the per-solve options and how frames start.
struct LMSettings : Options {
    bool warm_start = true;
    int restart = 0;  // 0 never, 1 cold frames, 2 every frame
};

struct Groups {
    std::vector<int> start, size, kernel;
    std::vector<char> hinge;  // a run-time hinge group: a row with r_i = 0 has a zero Jacobian row (Model)
    std::vector<double> param, weight;
};

// rho(u) and the IRLS weight rho'(u)/u of each kernel.
inline void kernel_eval(int kernel, double u2, double c, double& rho, double& omega) {
    switch (kernel) {
        case 0:  // squared
            rho = u2;
            omega = 2.0;
            break;
        case 1: {  // smoothed norm: sqrt(u^2 + c^2) - c
            double s = std::sqrt(u2 + c * c);
            rho = s - c;
            omega = 1.0 / s;
            break;
        }
        default: {  // Huber with threshold c: u^2 / (2c) inside, u - c/2 outside (continuous, slope 1)
            double u = std::sqrt(u2);
            if (u <= c) {
                rho = u2 / (2.0 * c);
                omega = 1.0 / c;
            } else {
                rho = u - 0.5 * c;
                omega = 1.0 / u;
            }
        }
    }
}

// The radial term b of d2rho/dr2 = omega I - b r r^T (0 for the squared kernel and inside Huber's threshold).
inline double kernel_radial(int kernel, double u2, double c) {
    if (kernel == 1) {
        double s2 = u2 + c * c;
        return 1.0 / (s2 * std::sqrt(s2));
    }
    if (kernel == 2) {
        double u = std::sqrt(u2);
        return u <= c ? 0.0 : 1.0 / (u2 * u);
    }
    return 0.0;
}

// Solve A x = b in place (b becomes x) for symmetric positive definite A (n x n, column-major, leading dimension
// ld, lower triangle read and overwritten by its Cholesky factor L). Left-looking, every inner loop runs down a
// contiguous column, and columns whose multiplier is exactly zero are skipped: H couples two fingers only
// through the wrist, so the factor of the free block is mostly structural zeros. At n <= ~40 this is several
// times faster than Eigen's dynamic-size LLT (whose time there goes into per-column kernel calls). A pivot
// that is not positive (not PD to rounding) makes x NaN, so the caller's descent test rejects the step.
inline void cholesky_solve(double* A, int ld, int n, double* b) {
    for (int j = 0; j < n; ++j) {
        double* cj = A + static_cast<size_t>(j) * ld;
        for (int k = 0; k < j; ++k) {
            const double* ck = A + static_cast<size_t>(k) * ld;
            const double l = ck[j];
            if (l == 0.0) continue;  // structural zero: no update (most of them: fingers do not couple)
            for (int i = j; i < n; ++i) cj[i] -= ck[i] * l;
        }
        const double piv = cj[j];
        const double djj = piv > 0.0 ? std::sqrt(piv) : std::numeric_limits<double>::quiet_NaN();
        const double inv = 1.0 / djj;
        cj[j] = djj;
        for (int i = j + 1; i < n; ++i) cj[i] *= inv;
    }
    for (int j = 0; j < n; ++j) {  // L y = b
        const double* cj = A + static_cast<size_t>(j) * ld;
        const double y = b[j] / cj[j];
        b[j] = y;
        for (int i = j + 1; i < n; ++i) b[i] -= cj[i] * y;
    }
    for (int j = n - 1; j >= 0; --j) {  // L^T x = y, by rows of L: independent updates, no serial dot product
        const double xj = b[j] / A[static_cast<size_t>(j) * ld + j];
        b[j] = xj;
        if (xj == 0.0) continue;
        for (int i = 0; i < j; ++i) b[i] -= A[static_cast<size_t>(i) * ld + j] * xj;
    }
}

// All work arrays are sized once per sequence (n variables, m residuals): an iteration allocates nothing.
class Solver {
  public:
    Solver(Model& f, int n, int m, const Groups& g, const Options& o, const double* smooth_w)
        : f_(f), n_(n), m_(m), g_(g), o_(o), r_(m), J_(m, n), rt_(m), Jt_(m, n), smooth_(n), grad_(n), H_(n, n),
          A_(n, n), rhs_(n), step_(n), xt_(n), sx_(n), Hs_(n) {
        for (int i = 0; i < n; ++i) smooth_[i] = smooth_w ? smooth_w[i] : 0.0;
        int gmax = 0;
        for (int s : g_.size) gmax = std::max(gmax, s);
        W_.resize(static_cast<size_t>(gmax) * n);
        cols_.resize(n);
        degree_.resize(n);
        order_.resize(n);
        for (int i = 0; i < n; ++i) order_[i] = i;
        free_.reserve(n);
        fr_.reserve(n);
        keep_.reserve(n);
        pinned_.reserve(n);
    }

    // A keypoint moves with the wrist and its own finger only: most columns of J_g are exactly zero. Keep the
    // others (tested per evaluation, so never a structural guess) as W_g's columns in W_ (indices in cols_),
    // add a J_g^T r_g to grad_, and return their number. SZ > 0: the group size known at compile time (the
    // 3-row keypoint groups), else sz.
    template <int SZ>
    int compact_group(const double* Jd, int s0, const double* rg, double a, double sa, double coef, double inv_u,
                      int sz = SZ) {
        if (SZ > 0) sz = SZ;
        int nk = 0;
        double* W = W_.data();
        for (int j = 0; j < n_; ++j) {
            const double* c = Jd + static_cast<size_t>(j) * m_ + s0;
            bool nz = false;
            for (int i = 0; i < sz; ++i) nz |= c[i] != 0.0;
            if (!nz) continue;
            double rj = 0.0;
            for (int i = 0; i < sz; ++i) rj += rg[i] * c[i];
            grad_[j] += a * rj;
            double* wj = W + static_cast<size_t>(nk) * sz;
            if (coef != 0.0) {
                const double t = coef * rj * inv_u;
                for (int i = 0; i < sz; ++i) wj[i] = sa * c[i] - t * rg[i];
            } else {
                for (int i = 0; i < sz; ++i) wj[i] = sa * c[i];
            }
            cols_[nk++] = j;
        }
        return nk;
    }

    // The squared kernel over run-time hinge rows: a row with r_i = 0 has a zero Jacobian row and adds nothing
    // (not even a look at its strided Jacobian row, which cost more than the rest of the model).
    void hinge_rows(const double* Jd, int s0, const double* rg, double a, int sz) {
        double* W = W_.data();
        for (int i = 0; i < sz; ++i) {
            if (rg[i] == 0.0) continue;
            int nk = 0;
            for (int j = 0; j < n_; ++j) {
                const double v = Jd[static_cast<size_t>(j) * m_ + s0 + i];
                if (v == 0.0) continue;
                W[nk] = v;
                cols_[nk++] = j;
            }
            if (nk == 0) continue;
            const double ri = rg[i];
            for (int q = 0; q < nk; ++q) {
                grad_[cols_[q]] += a * ri * W[q];
                const double wq = a * W[q];
                for (int p = q; p < nk; ++p) H_(cols_[p], cols_[q]) += wq * W[p];
            }
        }
    }

    // Elimination order of the variables for the factorisation: fewest couplings in H first. The wrist
    // joints and wrist pose couple with every finger; eliminated last they cause no fill-in, and the factor
    // of H keeps its block-arrow pattern (fingers do not couple with each other). Only the order changes:
    // the step is the same up to rounding.
    void fill_reducing_order() {
        for (int j = 0; j < n_; ++j) {
            int c = 0;
            for (int i = 0; i < n_; ++i) c += H_(i, j) != 0.0;
            degree_[j] = c;
        }
        for (int j = 0; j < n_; ++j) order_[j] = j;
        std::stable_sort(order_.begin(), order_.end(), [&](int a, int b) { return degree_[a] < degree_[b]; });
    }

    // Damped Newton step on the free variables (free_); a variable the step would carry past a bound is put on
    // that bound and the step re-solved for the rest (active-set passes), so the step is not merely clipped.
    // Reads H_, grad_; writes step_.
    void damped_step(const Eigen::VectorXd& x, const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
                     double lambda) {
        fr_.assign(free_.begin(), free_.end());
        pinned_.clear();
        step_.setZero();
        for (int pass = 0; pass <= n_; ++pass) {
            const int nf = static_cast<int>(fr_.size());
            if (nf == 0) break;
            // Only the lower triangle: cholesky_solve reads nothing else.
            for (int b = 0; b < nf; ++b)
                for (int a = b; a < nf; ++a) A_(a, b) = H_(fr_[a], fr_[b]);
            for (int a = 0; a < nf; ++a) {
                const int i = fr_[a];
                double v = -grad_[i];
                for (int j : pinned_) v -= H_(i, j) * step_[j];
                rhs_[a] = v;
                A_(a, a) += lambda * std::max(H_(i, i), 1e-12) + 1e-12;
            }
            cholesky_solve(A_.data(), static_cast<int>(A_.rows()), nf, rhs_.data());
            auto d = rhs_.head(nf);
            keep_.clear();
            bool clipped = false;
            for (int a = 0; a < nf; ++a) {
                const int i = fr_[a];
                const double v = x[i] + d[a];
                if (v < lo[i] || v > hi[i]) {
                    step_[i] = (v < lo[i] ? lo[i] : hi[i]) - x[i];
                    pinned_.push_back(i);
                    clipped = true;
                } else {
                    step_[i] = d[a];
                    keep_.push_back(i);
                }
            }
            if (!clipped) break;
            fr_.swap(keep_);
        }
    }

    // F(x) from residuals and, with need_grad, its gradient grad_ and Gauss-Newton Hessian H_. Returns false if
    // F is not finite.
    bool objective(const Eigen::VectorXd& r, const Eigen::MatrixXd& J, const Eigen::VectorXd& x,
                   const Eigen::VectorXd* xprev, double& F, bool need_grad, bool exact = true) {
        F = 0.0;
        if (need_grad) {
            grad_.setZero();
            H_.setZero();
        }
        const double* Jd = J.data();  // column-major, leading dimension m
        for (size_t k = 0; k < g_.size.size(); ++k) {
            const int s0 = g_.start[k], sz = g_.size[k];
            const double* rg = r.data() + s0;
            double u2 = 0.0;
            for (int i = 0; i < sz; ++i) u2 += rg[i] * rg[i];
            double rho, omega;
            kernel_eval(g_.kernel[k], u2, g_.param[k], rho, omega);
            F += g_.weight[k] * rho;
            if (!need_grad) continue;
            // Gauss-Newton model H_g = J_g^T M_g J_g; the gradient is a J_g^T r_g with a = w omega.
            // Exact: M_g = w d2rho/dr2 = a (I - kappa rhat rhat^T), kappa = w b |r|^2 / a in [0, 1]
            // (d2rho/dr2 = omega I - b r r^T). Its square root scales J_g: W_g = sqrt(a) (J_g - gamma
            // rhat (rhat^T J_g)), gamma = 1 - sqrt(1 - kappa); then H_g = W_g^T W_g.
            // IRLS (!exact): M_g = a I, the curvature of the quadratic that touches rho at |r_g| and lies above
            // it (rho is concave in |r|^2 for the norm and Huber kernels). Far from the minimum, with |r| >> the
            // kernel's parameter, the exact M_g is almost flat along r_g: its undamped step overshoots and LM
            // rejects and damps for several iterations, where the IRLS model's step is accepted. Near the
            // minimum the exact model converges much faster (IRLS is only linear: its small steps would pass
            // the cost test early). Hence IRLS for the first steps of a solve, the exact model to finish.
            const double a = g_.weight[k] * omega;
            if (g_.hinge[k]) {
                // A hinge group (penetration, self-collision): one row per sphere or link pair, nearly all of
                // them inactive (r = 0 and a zero Jacobian row). H_g = a sum_i J_i^T J_i over the active rows.
                hinge_rows(Jd, s0, rg, a, sz);
                continue;
            }
            const double b = exact ? kernel_radial(g_.kernel[k], u2, g_.param[k]) : 0.0;
            const double sa = std::sqrt(a);
            double coef = 0.0, inv_u = 0.0;
            if (b != 0.0 && u2 > 0.0) {
                const double kappa = std::min(1.0, std::max(0.0, g_.weight[k] * b * u2 / a));
                const double gamma = 1.0 - std::sqrt(1.0 - kappa);
                inv_u = 1.0 / std::sqrt(u2);
                coef = sa * gamma * inv_u;
            }
            const int nk = sz == 3 ? compact_group<3>(Jd, s0, rg, a, sa, coef, inv_u)
                                   : compact_group<0>(Jd, s0, rg, a, sa, coef, inv_u, sz);
            const double* W = W_.data();
            for (int q = 0; q < nk; ++q) {
                const double* wq = W + static_cast<size_t>(q) * sz;
                for (int p = q; p < nk; ++p) {
                    const double* wp = W + static_cast<size_t>(p) * sz;
                    double h = 0.0;
                    if (sz == 3) {
                        h = wp[0] * wq[0] + wp[1] * wq[1] + wp[2] * wq[2];
                    } else {
                        for (int i = 0; i < sz; ++i) h += wp[i] * wq[i];
                    }
                    H_(cols_[p], cols_[q]) += h;  // cols_ ascending: (p >= q) is the lower triangle
                }
            }
        }
        if (xprev) {
            for (int i = 0; i < n_; ++i) {
                double d = x[i] - (*xprev)[i];
                F += smooth_[i] * d * d;
                if (need_grad) {
                    grad_[i] += 2.0 * smooth_[i] * d;
                    H_(i, i) += 2.0 * smooth_[i];
                }
            }
        }
        if (need_grad)
            for (int j = 1; j < n_; ++j)
                for (int i = 0; i < j; ++i) H_(i, j) = H_(j, i);
        return std::isfinite(F);
    }

    // One frame. x is the warm start in, the solution out. The first irls_left accepted steps use the IRLS model.
    int solve(Eigen::VectorXd& x, const double* p, const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
              const Eigen::VectorXd* xprev, double& F, int& iters, Eigen::VectorXd& r_out, int irls_left) {
        x = x.cwiseMax(lo).cwiseMin(hi);
        f_(x.data(), p, r_.data(), J_.data());
        if (!objective(r_, J_, x, xprev, F, true, irls_left == 0)) {
            r_out = r_;
            iters = 0;
            return NONFINITE;
        }
        fill_reducing_order();
        double lambda = o_.lambda0, nu = 2.0;
        int status = MAX_ITERATIONS;
        iters = 0;
        for (; iters < o_.max_iter; ++iters) {
            // Projected gradient: zero where a bound is active and the gradient pushes outwards.
            double pg = 0.0;
            free_.clear();
            for (int i : order_) {
                bool at_lo = x[i] <= lo[i] && grad_[i] > 0.0;
                bool at_hi = x[i] >= hi[i] && grad_[i] < 0.0;
                if (!(at_lo || at_hi)) {
                    free_.push_back(i);
                    pg = std::max(pg, std::abs(grad_[i]));
                }
            }
            if (pg < o_.gtol) {
                status = CONVERGED_GRADIENT;
                break;
            }
            bool accepted = false;
            double Ft = F;
            for (int rej = 0; rej < o_.max_rejects; ++rej) {
                damped_step(x, lo, hi, lambda);
                xt_ = (x + step_).cwiseMax(lo).cwiseMin(hi);
                f_(xt_.data(), p, rt_.data(), Jt_.data());
                if (objective(rt_, Jt_, xt_, xprev, Ft, false) && Ft < F) {
                    accepted = true;
                    break;
                }
                if (o_.damping == 1) {
                    lambda *= 4.0;
                } else {
                    lambda *= nu;  // Nielsen's update: grow faster after repeated rejections
                    nu *= 2.0;
                }
            }
            if (!accepted) {
                // No descent even with heavy damping (tiny gradient steps): a stationary point to rounding
                // when the projected gradient is already small, a genuine failure otherwise.
                status = pg < o_.stall_gtol ? CONVERGED_STEP : LINESEARCH_FAILED;
                break;
            }
            double dF = F - Ft;
            sx_ = xt_ - x;
            Hs_.noalias() = H_ * sx_;
            double pred = -(grad_.dot(sx_) + 0.5 * sx_.dot(Hs_));
            double rho_gain = pred > 0.0 ? dF / pred : 0.0;
            double dx = sx_.norm();
            x = xt_;
            r_.swap(rt_);  // the trial point's residual and Jacobian become the current ones: no re-evaluation
            J_.swap(Jt_);
            F = Ft;
            if (o_.damping == 1) {
                lambda = std::max(lambda / 3.0, 1e-9);
            } else {
                double t = 2.0 * rho_gain - 1.0;
                lambda = std::max(lambda * std::max(1.0 / 3.0, 1.0 - t * t * t), 1e-12);
            }
            nu = 2.0;
            const bool small_cost = dF <= o_.ftol * (F + 1.0);
            const bool small_step = dx <= o_.xtol * (x.norm() + o_.xtol);
            if (irls_left > 0) {
                // A small IRLS step says the slow phase has done its work, not that F is minimal: switch.
                --irls_left;
                if (small_cost || small_step) irls_left = 0;
            } else if (small_cost || small_step) {
                status = small_cost ? CONVERGED_COST : CONVERGED_STEP;
                ++iters;
                break;
            }
            objective(r_, J_, x, xprev, F, true, irls_left == 0);
        }
        r_out = r_;
        return status;
    }

  private:
    Model& f_;
    int n_, m_;
    const Groups& g_;
    const Options& o_;
    Eigen::VectorXd r_;
    Eigen::MatrixXd J_;
    Eigen::VectorXd rt_;
    Eigen::MatrixXd Jt_;
    Eigen::VectorXd smooth_;
    Eigen::VectorXd grad_;
    Eigen::MatrixXd H_;   // Gauss-Newton Hessian (full, symmetric)
    Eigen::MatrixXd A_;   // damped free block, factorised in place
    Eigen::VectorXd rhs_, step_, xt_, sx_, Hs_;
    std::vector<double> W_;  // one group's square-root-weighted Jacobian, nonzero columns only
    std::vector<int> cols_;  // ... and their indices
    std::vector<int> free_, fr_, keep_, pinned_;
    std::vector<int> degree_, order_;  // see fill_reducing_order
};

using CArr1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using CArr2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

template <typename T, size_t D>
nb::ndarray<nb::numpy, T, nb::ndim<D>> owned(std::vector<T>* v, std::array<size_t, D> shape) {
    nb::capsule owner(v, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
    return nb::ndarray<nb::numpy, T, nb::ndim<D>>(v->data(), D, shape.data(), owner);
}

nb::tuple lm_solve_sequence(const std::string& lib, const std::string& name, const LMProblem& pr,
                            const LMSettings& settings, CArr1 x0, CArr2 params) {
    pr.check();
    const int n = static_cast<int>(x0.shape(0));
    const int T = static_cast<int>(params.shape(0));
    const int P = static_cast<int>(params.shape(1));
    const int m = pr.n_residuals;
    if (n != pr.n_var) throw std::invalid_argument("x0 must have n_var entries");
    if (pr.penetration_rows && pr.object_param + 16 > P)
        throw std::invalid_argument("params are too short for T_object_world at object_param");
    if (settings.restart < 0 || settings.restart > 2)
        throw std::invalid_argument("restart must be 0 (never), 1 (cold frames), 2 (every frame)");
    if (settings.irls_iterations < 0) throw std::invalid_argument("irls_iterations must be >= 0");
    if (settings.damping < 0 || settings.damping > 1)
        throw std::invalid_argument("damping must be 0 (Nielsen) or 1 (Marquardt's fixed factors)");
    if (settings.max_rejects < 1) throw std::invalid_argument("max_rejects must be >= 1");
    if (settings.max_iter < 1) throw std::invalid_argument("max_iter must be >= 1");
    Groups groups;
    int start = 0;
    for (size_t k = 0; k < pr.group_sizes.size(); ++k) {
        groups.start.push_back(start);
        groups.size.push_back(pr.group_sizes[k]);
        groups.kernel.push_back(pr.group_kernels[k]);
        groups.param.push_back(pr.group_params[k]);
        groups.weight.push_back(pr.group_weights[k]);
        groups.hinge.push_back(start >= pr.n_generated && pr.group_kernels[k] == 0);
        start += pr.group_sizes[k];
    }
    const Options opt = settings;
    const bool warm_start = settings.warm_start;
    const int restart = settings.restart;
    const size_t n_starts = pr.starts.size() / static_cast<size_t>(n);

    auto* X = new std::vector<double>(static_cast<size_t>(T) * n, std::numeric_limits<double>::quiet_NaN());
    auto* R = new std::vector<double>(static_cast<size_t>(T) * m, std::numeric_limits<double>::quiet_NaN());
    auto* cost = new std::vector<double>(T, std::numeric_limits<double>::quiet_NaN());
    auto* iters = new std::vector<int32_t>(T, 0);
    auto* status = new std::vector<int32_t>(T, SKIPPED_INPUT);
    auto* seconds = new std::vector<double>(T, 0.0);
    std::string error;
    {
        std::unique_ptr<CasadiFunction> f;
        try {
            f = std::make_unique<CasadiFunction>(lib, name);
        } catch (...) {
            delete X; delete R; delete cost; delete iters; delete status; delete seconds;
            throw;
        }
        nb::gil_scoped_release release;
        Eigen::Map<const Eigen::VectorXd> lo(pr.lower.data(), n), hi(pr.upper.data(), n);
        Eigen::VectorXd xlo = lo, xhi = hi;
        Model model(*f, pr);
        Solver solver(model, n, m, groups, opt, pr.smooth.data());
        Eigen::VectorXd x0v = Eigen::Map<const Eigen::VectorXd>(x0.data(), n);
        Eigen::VectorXd warm = x0v, x(n), r(m), prev(n);
        bool have_prev = false;
        const bool anchored = !pr.anchor.empty();
        Eigen::VectorXd anchor = anchored ? Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(pr.anchor.data(), n))
                                          : Eigen::VectorXd();
        for (int t = 0; t < T; ++t) {
            auto tic = std::chrono::steady_clock::now();
            const double* p = params.data() + static_cast<size_t>(t) * P;
            bool finite = true;
            for (int j = 0; j < P; ++j) finite = finite && std::isfinite(p[j]);
            if (!finite) {
                (*status)[t] = SKIPPED_INPUT;  // the frame is reported as failed; nothing is copied into it
                continue;
            }
            const bool cold = !warm_start || !have_prev;
            x = cold ? x0v : warm;
            double F;
            int it;
            // The IRLS opening only where the start is the previous frame's solution: from a cold start its long
            // first steps choose a different (on the real sequences often worse) basin than the exact model,
            // and the basin chosen on a cold frame is carried through the whole sequence.
            const Eigen::VectorXd* pull = anchored ? &anchor : have_prev ? &prev : nullptr;
            int st = solver.solve(x, p, xlo, xhi, pull, F, it, r, cold ? 0 : opt.irls_iterations);
            // Multi-start: from every row of `starts` too, keeping the lowest objective (restart 1: cold
            // frames only, i.e. the first frame or every frame without warm start; restart 2: every frame).
            if (restart == 2 || (restart == 1 && cold)) {
                Eigen::VectorXd xs(n), rs(m);
                for (size_t k = 0; k < n_starts; ++k) {
                    xs = Eigen::Map<const Eigen::VectorXd>(pr.starts.data() + k * n, n);
                    double Fs;
                    int its;
                    int sts = solver.solve(xs, p, xlo, xhi, pull, Fs, its, rs, 0);
                    it += its;
                    bool better = (sts <= CONVERGED_STEP && (st > CONVERGED_STEP || Fs < F)) ||
                                  (st > CONVERGED_STEP && sts > CONVERGED_STEP && Fs < F);
                    if (better) {
                        x = xs;
                        r = rs;
                        F = Fs;
                        st = sts;
                    }
                }
            }
            (*status)[t] = st;
            (*iters)[t] = it;
            (*cost)[t] = F;
            for (int i = 0; i < n; ++i) (*X)[static_cast<size_t>(t) * n + i] = x[i];
            for (int i = 0; i < m; ++i) (*R)[static_cast<size_t>(t) * m + i] = r[i];
            if (st <= CONVERGED_STEP) {
                warm = x;
                prev = x;
                have_prev = true;
            }
            (*seconds)[t] = std::chrono::duration<double>(std::chrono::steady_clock::now() - tic).count();
        }
    }
    size_t Ts = static_cast<size_t>(T);
    return nb::make_tuple(owned<double, 2>(X, {Ts, static_cast<size_t>(n)}),
                          owned<double, 2>(R, {Ts, static_cast<size_t>(m)}), owned<double, 1>(cost, {Ts}),
                          owned<int32_t, 1>(iters, {Ts}), owned<int32_t, 1>(status, {Ts}),
                          owned<double, 1>(seconds, {Ts}));
}

// r (m,) and J (m, n) of the whole problem at one point, as the solver sees them (tests: finite differences,
// the NumPy twins).
nb::tuple lm_evaluate(const std::string& lib, const std::string& name, const LMProblem& pr, CArr1 x, CArr1 p) {
    pr.check();
    const int n = pr.n_var, m = pr.n_residuals;
    if (static_cast<int>(x.shape(0)) != n) throw std::invalid_argument("x must have n_var entries");
    if (pr.penetration_rows && pr.object_param + 16 > static_cast<int>(p.shape(0)))
        throw std::invalid_argument("p is too short for T_object_world at object_param");
    CasadiFunction f(lib, name);
    Model model(f, pr);
    auto* r = new std::vector<double>(static_cast<size_t>(m), 0.0);
    std::vector<double> Jc(static_cast<size_t>(m) * n, 0.0);
    model(x.data(), p.data(), r->data(), Jc.data());
    auto* J = new std::vector<double>(static_cast<size_t>(m) * n);
    for (int i = 0; i < m; ++i)
        for (int j = 0; j < n; ++j) (*J)[static_cast<size_t>(i) * n + j] = Jc[static_cast<size_t>(j) * m + i];
    return nb::make_tuple(owned<double, 1>(r, {static_cast<size_t>(m)}),
                          owned<double, 2>(J, {static_cast<size_t>(m), static_cast<size_t>(n)}));
}

}  // namespace

// .def_rw of each (name, member) pair, for the plain structs Python fills in before a solve; FIELD(S, f) gives
// the pair of S::f under its own name.
#define FIELD(S, f) #f, &S::f
template <class C>
void def_fields(C&) {}
template <class C, class M, class... Rest>
void def_fields(C& c, const char* name, M member, Rest... rest) {
    c.def_rw(name, member);
    def_fields(c, rest...);
}

void bind_lm_solver(nb::module_& m) {
    auto problem = nb::class_<LMProblem>(
        m, "LMProblem",
        "What the LM kernel needs of a mapping problem besides its compiled function: bounds,\n"
        "residual groups, restart points and the run-time penetration / self-collision data\n"
        "(retarget/mapping/runtime_terms.py). Set the fields, then pass it to lm_solve_sequence.");
    problem.def(nb::init<>());
    def_fields(problem,
               FIELD(LMProblem, n_var), FIELD(LMProblem, n_generated), FIELD(LMProblem, n_residuals),
               FIELD(LMProblem, lower), FIELD(LMProblem, upper), FIELD(LMProblem, smooth),
               FIELD(LMProblem, group_sizes), FIELD(LMProblem, group_kernels), FIELD(LMProblem, group_params),
               FIELD(LMProblem, group_weights), FIELD(LMProblem, starts), FIELD(LMProblem, n_links),
               FIELD(LMProblem, sphere_link), FIELD(LMProblem, sphere_offset), FIELD(LMProblem, sphere_radius),
               FIELD(LMProblem, penetration_rows), FIELD(LMProblem, penetration_margin),
               FIELD(LMProblem, object_param), FIELD(LMProblem, plane_normal), FIELD(LMProblem, plane_offset),
               FIELD(LMProblem, part_start), FIELD(LMProblem, pair_a), FIELD(LMProblem, pair_b),
               FIELD(LMProblem, pair_group), FIELD(LMProblem, n_pair_groups), FIELD(LMProblem, self_margin),
               FIELD(LMProblem, contact_rows), FIELD(LMProblem, contact_first), FIELD(LMProblem, contact_spheres),
               FIELD(LMProblem, fc_rows), FIELD(LMProblem, fc_center), FIELD(LMProblem, fc_length),
               FIELD(LMProblem, anchor));
    problem.def("check", &LMProblem::check, "Raise ValueError naming the first inconsistent field.");
    auto settings = nb::class_<LMSettings>(m, "LMSettings", "Solver settings of lm_solve_sequence.");
    settings.def(nb::init<>());
    def_fields(settings,
               FIELD(LMSettings, max_iter), FIELD(LMSettings, gtol), FIELD(LMSettings, ftol),
               FIELD(LMSettings, xtol), FIELD(LMSettings, lambda0), FIELD(LMSettings, warm_start),
               FIELD(LMSettings, restart), FIELD(LMSettings, irls_iterations), FIELD(LMSettings, damping),
               FIELD(LMSettings, max_rejects));
    m.def("lm_solve_sequence", &lm_solve_sequence, nb::arg("lib"), nb::arg("name"), nb::arg("problem"),
          nb::arg("settings"), nb::arg("x0"), nb::arg("params"),
          "Projected robust Levenberg-Marquardt per frame over a compiled CasADi function\n"
          "(x, p) -> (r, J, frames, frame_jacobian) plus the problem's run-time rows (LMProblem).\n"
          "Returns (X (T,n), residuals (T,m), cost (T,), iterations (T,), status (T,), seconds (T,)).\n"
          "status: 0 converged (gradient), 1 converged (cost), 2 converged (step), 3 max iterations,\n"
          "4 non-finite residual, 5 no descent step found, 6 skipped (non-finite parameters).\n"
          "problem.starts (S,n): extra initial points tried on cold frames (settings.restart=1: first frame, or\n"
          "all without warm start) or on every frame (restart=2); the lowest objective among converged runs is\n"
          "kept (iterations add up). settings.irls_iterations: on warm-started solves, the first accepted steps\n"
          "use the robust kernels' IRLS weight w rho'(u)/u in the Gauss-Newton model, the rest their exact\n"
          "Hessian in r; convergence is only declared in the exact phase.");
    m.def("lm_evaluate", &lm_evaluate, nb::arg("lib"), nb::arg("name"), nb::arg("problem"), nb::arg("x"),
          nb::arg("p"), "(r (m,), J (m, n)): the problem's residuals and Jacobian at x for parameters p (one frame).");
    m.attr("LM_STATUS") = nb::make_tuple("converged_gradient", "converged_cost", "converged_step", "max_iterations",
                                         "nonfinite_residual", "no_descent_step", "skipped_nonfinite_input");
}

}  // namespace retarget_core
