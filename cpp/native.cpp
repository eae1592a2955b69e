// A strict hierarchy in DAQP's own hierarchical mode, compiled: hqp_hybrid.qp._native.
//
// Two calls per solve, both on arrays the Python side allocates once:
//
//   fill      writes a solver's stack into DAQP's hierarchical form: the simple bounds, then the
//             rows E (equalities), C (hard inequalities), every level's rows, and x = 0 last;
//             each level's rows turned by Givens rotations so that they all have the same norm
//             (DAQP scales every row to unit norm: on rows of one norm that scales the level's
//             least squares uniformly, which leaves its minimiser as it is).
//   quadprog  calls DAQP's C entry point daqp_quadprog on them, given its address.
//
// The rotations: a level's rows a_i change as a U for an orthogonal U, so ‖A x − b‖ does not
// change (b turns with them). With t the mean of ‖a_i‖², a rotation in the plane of a row above
// t and one below it gives the first the norm² t exactly (the norm² moves continuously between
// the two as the angle goes from 0 to π/2); each rotation fixes one more row, so r rows take at
// most r − 1 (the Schur–Horn construction of a constant diagonal).
#include "numpy_views.hpp"

#include <nanobind/nanobind.h>
#include <nanobind/stl/vector.h>

#include <Eigen/Dense>

#include <cmath>
#include <cstdint>
#include <vector>

namespace nb = nanobind;
namespace nv = numpy_views;
using Eigen::Index;
using nb::handle;

namespace {

// DAQP 0.11.0's structures (csrc/include/types.h and api.h of its source; c_float = double).
// The Python side passes the entry points only for that version (hqp_hybrid.qp.native).
struct DAQPProblem {
  int n, m, ms;
  double *H, *f, *A, *bupper, *blower;
  int* sense;
  int* break_points;
  int nh;
  int problem_type;
};

struct DAQPSettings {
  double primal_tol, dual_tol, zero_tol, pivot_tol, progress_tol;
  int cycle_tol, iter_limit;
  double fval_bound;
  double eps_prox, eta_prox;
  double rho_soft;
  double rel_subopt, abs_subopt;
  double sing_tol, refactor_tol, time_limit;
  double w_soft;
  int eq_reduction;
  int presolve;
};

struct DAQPResult {
  double* x;
  double* lam;
  double fval, soft_slack;
  int exitflag, iter, nodes;
  double solve_time, setup_time;
};

using Quadprog = void (*)(DAQPResult*, DAQPProblem*, DAQPSettings*);
using Defaults = void (*)(DAQPSettings*);

// Turns the r rows of A (row-major, n columns, contiguous) and their targets lo = hi (the same
// values, two arrays) to rows of one norm (see the file's comment).
void equalize(double* A, Index r, Index n, double* lo, double* hi) {
  if (r < 2) return;
  std::vector<double> norm2(static_cast<size_t>(r));
  double total = 0.0;
  for (Index i = 0; i < r; ++i) {
    double s = 0.0;
    for (Index c = 0; c < n; ++c) s += A[i * n + c] * A[i * n + c];
    norm2[static_cast<size_t>(i)] = s;
    total += s;
  }
  const double t = total / static_cast<double>(r);
  if (!(t > 0.0) || !std::isfinite(t)) return;
  const double close = 1e-12 * t;
  for (Index step = 0; step + 1 < r; ++step) {
    Index i = 0, j = 0;
    for (Index k = 1; k < r; ++k) {
      if (norm2[static_cast<size_t>(k)] > norm2[static_cast<size_t>(i)]) i = k;
      if (norm2[static_cast<size_t>(k)] < norm2[static_cast<size_t>(j)]) j = k;
    }
    const double ni = norm2[static_cast<size_t>(i)], nj = norm2[static_cast<size_t>(j)];
    if (ni - t <= close || t - nj <= close) break;
    double dot = 0.0;
    for (Index c = 0; c < n; ++c) dot += A[i * n + c] * A[j * n + c];
    // ‖c a_i + s a_j‖² = t with x = tan θ: (nj − t) x² + 2 dot x + (ni − t) = 0, whose
    // coefficients have opposite signs at the ends: two real roots; the smaller one, stably
    const double qa = nj - t, qb = 2.0 * dot, qc = ni - t;
    const double disc = std::sqrt(qb * qb - 4.0 * qa * qc);
    const double q = -0.5 * (qb + std::copysign(disc, qb));
    const double x = qc / q;
    const double cs = 1.0 / std::sqrt(1.0 + x * x), sn = x * cs;
    double row_i = 0.0, row_j = 0.0;
    for (Index c = 0; c < n; ++c) {
      const double ai = A[i * n + c], aj = A[j * n + c];
      A[i * n + c] = cs * ai + sn * aj;
      A[j * n + c] = -sn * ai + cs * aj;
      row_i += A[i * n + c] * A[i * n + c];
      row_j += A[j * n + c] * A[j * n + c];
    }
    const double bi = lo[i], bj = lo[j];
    lo[i] = hi[i] = cs * bi + sn * bj;
    lo[j] = hi[j] = -sn * bi + cs * bj;
    norm2[static_cast<size_t>(i)] = row_i;
    norm2[static_cast<size_t>(j)] = row_j;
  }
}

// A solver's stack (hqp_hybrid.qp.guards.Stack: ``products`` = [E; A_1; …; A_L; C; I],
// ``rhs`` = [e; b_1; …; b_L], ``limits`` the (2, p + N) lower and upper limits of [C; I])
// written into DAQP's hierarchical form: ``matrix`` ([E; C; A_1; …; A_L; I], N columns; its last
// N rows, the identity, are left as they are) and ``bounds`` (2, N + rows of matrix: the lower,
// then the upper limits, simple bounds first, x = 0 last). ``levels`` holds each level's rows.
void fill(handle products_, handle rhs_, handle limits_, std::int64_t n_eq, std::int64_t n_ineq,
          const std::vector<std::int64_t>& levels, handle matrix_, handle bounds_) {
  const auto P = nv::matrix(products_, -1, -1, "products");
  const Index n = P.cols(), k = static_cast<Index>(n_eq), p = static_cast<Index>(n_ineq);
  Index m = 0;
  for (const std::int64_t r : levels) {
    if (r < 0) throw nb::value_error("levels: a level's rows must not be negative");
    m += static_cast<Index>(r);
  }
  const Index n_rows = k + m;
  if (k < 0 || p < 0 || P.rows() != n_rows + p + n)
    throw nb::value_error("fill: products does not match n_eq, n_ineq and levels");
  const auto rhs = nv::vector(rhs_, n_rows, "rhs");
  const auto L = nv::matrix(limits_, 2, p + n, "limits");
  const Index rows = k + p + m + n, all = n + rows;
  double* M = nv::out_data(matrix_, rows * n, "matrix");
  double* B = nv::out_data(bounds_, 2 * all, "bounds");
  double *lo = B, *hi = B + all;
  auto copy_row = [&](Index from, Index to) {
    for (Index c = 0; c < n; ++c) M[to * n + c] = P(from, c);
  };
  for (Index i = 0; i < k; ++i) copy_row(i, i);                // E
  for (Index i = 0; i < p; ++i) copy_row(n_rows + i, k + i);   // C
  for (Index i = 0; i < m; ++i) copy_row(k + i, k + p + i);    // the levels
  for (Index i = 0; i < n; ++i) lo[i] = L(0, p + i), hi[i] = L(1, p + i);  // lb ≤ x ≤ ub
  for (Index i = 0; i < k; ++i) lo[n + i] = hi[n + i] = rhs[i];            // E x = e
  for (Index i = 0; i < p; ++i) lo[n + k + i] = L(0, i), hi[n + k + i] = L(1, i);
  for (Index i = 0; i < m; ++i) lo[n + k + p + i] = hi[n + k + p + i] = rhs[k + i];
  for (Index i = 0; i < n; ++i) lo[n + k + p + m + i] = hi[n + k + p + m + i] = 0.0;  // x = 0
  Index first = 0;
  for (const std::int64_t r : levels) {
    const Index at = k + p + first;
    equalize(M + at * n, static_cast<Index>(r), n, lo + n + at, hi + n + at);
    first += static_cast<Index>(r);
  }
}

// DAQP's point of the problem in ``matrix`` and ``bounds`` (see fill; ``sense`` and ``breaks``
// as DAQP takes them), through daqp_quadprog at ``entry`` (with daqp_default_settings at
// ``defaults``, then the settings given): (x or None when DAQP fails, exit flag, iterations).
nb::object quadprog(std::uintptr_t entry, std::uintptr_t defaults, handle matrix_,
                    handle bounds_, handle sense_, handle breaks_, int iter_limit,
                    double eps_prox, double primal_tol, double rho_soft) {
  if (entry == 0 || defaults == 0) throw nb::value_error("quadprog: no DAQP entry point");
  const auto [sense, m] = nv::typed_vector<int>(sense_, NPY_INT32, "sense");
  const auto [breaks, nh] = nv::typed_vector<int>(breaks_, NPY_INT32, "breaks");
  PyArrayObject* a = nv::float_array(matrix_, 2, "matrix");
  const Index rows = static_cast<Index>(PyArray_DIMS(a)[0]);
  const Index n = static_cast<Index>(PyArray_DIMS(a)[1]);
  if (!PyArray_IS_C_CONTIGUOUS(a)) throw nb::type_error("matrix must be C-contiguous");
  if (m != n + rows) throw nb::value_error("sense must have one entry per bound and row");
  double* B = nv::out_data(bounds_, 2 * m, "bounds");
  DAQPSettings settings;
  reinterpret_cast<Defaults>(defaults)(&settings);
  settings.iter_limit = iter_limit;
  settings.eps_prox = eps_prox;
  settings.primal_tol = primal_tol;
  settings.rho_soft = rho_soft;
  std::vector<int> flags(sense, sense + m);  // (DAQP's own copy: the caller's stays as it is)
  std::vector<int> points(breaks, breaks + nh);
  auto [x_obj, x] = nv::new_vector(n);
  std::vector<double> lam(static_cast<size_t>(m));
  DAQPProblem problem{static_cast<int>(n),
                      static_cast<int>(m),
                      static_cast<int>(n),
                      nullptr,
                      nullptr,
                      static_cast<double*>(PyArray_DATA(a)),
                      B + m,
                      B,
                      flags.data(),
                      points.data(),
                      static_cast<int>(nh),
                      0};
  DAQPResult result{x.data(), lam.data(), 0.0, 0.0, 0, 0, 0, 0.0, 0.0};
  reinterpret_cast<Quadprog>(entry)(&result, &problem, &settings);
  const bool ok = result.exitflag == 1 || result.exitflag == 2;
  return nb::make_tuple(ok ? x_obj : nb::none(), result.exitflag, result.iter);
}

}  // namespace

NB_MODULE(_native, m) {
  nv::import_numpy();
  m.doc() = "A strict hierarchy in DAQP's hierarchical mode (see hqp_hybrid.qp.native).";
  m.def("fill", &fill, nb::arg("products"), nb::arg("rhs"), nb::arg("limits"),
        nb::arg("n_eq"), nb::arg("n_ineq"), nb::arg("levels"), nb::arg("matrix"),
        nb::arg("bounds"),
        "A solver's stack in DAQP's hierarchical form, each level's rows of one norm.");
  m.def("quadprog", &quadprog, nb::arg("entry"), nb::arg("defaults"), nb::arg("matrix"),
        nb::arg("bounds"), nb::arg("sense"), nb::arg("breaks"), nb::arg("iter_limit"),
        nb::arg("eps_prox"), nb::arg("primal_tol"), nb::arg("rho_soft"),
        "(x or None, exit flag, iterations) of DAQP's daqp_quadprog on the arrays of fill.");
}
