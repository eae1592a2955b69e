// The working-set certificate of the strict hierarchy, compiled: hqp_hybrid.qp._certificate.
//
// Given a working set W (hard rows held at one of their limits), the hierarchy with W added to
// the hard equalities is equality-constrained least squares, solved exactly by the null-space
// recursion (the minimum-norm solution at each level). Its point x_W is the lexicographic
// optimum of the inequality-constrained hierarchy when
//   - primal: x_W meets every hard row to tol (1 + |row value|), and
//   - dual, at every level k: with g_k = A_kᵀ (A_k x_W − b_k), N_k an orthonormal basis of
//     null([E; A_1; …; A_{k−1}]) and s_i = ±1 the side of each held row c_i, some λ ≥ 0 has
//     N_kᵀ (g_k + Σ_i s_i c_i λ_i) = 0 (a non-negative least-squares problem of |W| unknowns
//     whose residual must vanish, relative tol).
// The point is used only when it is unique ([E; A_1; …; A_L] of full column rank). A failed
// check proposes the next working set (primal-dual active-set step): the violated rows are
// added, or the held row with the most negative multiplier is released.
//
// Ranks, null spaces and minimum-norm solutions come from Householder QR with column pivoting
// (a pivot counts when above 1e-10 of the largest), the dense factorisation that is cheapest at
// these sizes (N ≤ 30, a few dozen rows).
#include "numpy_views.hpp"

#include <nanobind/nanobind.h>
#include <nanobind/stl/vector.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

namespace nb = nanobind;
using Eigen::Index;
using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
namespace nv = numpy_views;
using nb::handle;

namespace {

constexpr double kRankTol = 1e-10;

// Copies of a 2-D and a 1-D float64 array (read through numpy's C API: cpp/numpy_views.hpp).
Mat matrix_of(handle a, const char* name) { return nv::matrix(a, -1, -1, name); }

Vec vector_of(handle a, const char* name) { return nv::vector(a, -1, name); }

double max_abs(const Mat& m) { return m.size() ? m.cwiseAbs().maxCoeff() : 0.0; }

// M (m × d) = Π R1ᵀ Q1ᵀ from a pivoted QR of Mᵀ: its rank r, the minimum-norm least-squares
// solution of M z ≈ c, and an orthonormal basis of null(M) (the last d − r columns of Q).
struct Split {
  Index rank = 0;
  Vec z;
  Mat null;
};

// With ``c`` null, only the rank and the null space (z left empty: the same factorisation, the
// solve skipped).
Split split(const Mat& M, const Vec* c) {
  const Index d = M.cols();
  Split out;
  if (M.rows() == 0) {
    if (c) out.z = Vec::Zero(d);
    out.null = Mat::Identity(d, d);
    return out;
  }
  Eigen::ColPivHouseholderQR<Mat> qr(M.transpose());
  qr.setThreshold(kRankTol);
  const Index r = qr.rank();
  out.rank = r;
  const Mat Q = qr.householderQ();
  out.null = Q.rightCols(d - r);
  if (!c) return out;
  if (r == 0) {
    out.z = Vec::Zero(d);
    return out;
  }
  // M Q1 = Π R1ᵀ (m × r, full column rank): y = argmin ‖Π R1ᵀ y − c‖, z = Q1 y
  const Mat R1t =
      qr.matrixR().topRows(r).template triangularView<Eigen::Upper>().toDenseMatrix().transpose();
  const Vec pc = qr.colsPermutation().transpose() * (*c);
  Vec y;
  if (r == M.rows()) {
    y = R1t.topRows(r).template triangularView<Eigen::Lower>().solve(pc);
  } else {
    y = R1t.householderQr().solve(pc);
  }
  out.z = Q.leftCols(r) * y;
  return out;
}

// The minimum-norm least-squares solution of M y = r.
Vec min_norm(const Mat& M, const Vec& r) {
  Eigen::CompleteOrthogonalDecomposition<Mat> cod(M);
  cod.setThreshold(kRankTol);
  return cod.solve(r);
}

// Lawson–Hanson non-negative least squares: min ‖B λ − c‖ over λ ≥ 0, the residual's norm.
// Every iterate is feasible (λ ≥ 0), so the norm returned at the iteration limit is still the
// residual of a valid multiplier: an upper bound of the minimum, never an optimistic one.
double nnls_residual(const Mat& B, const Vec& c) {
  const Index n = B.cols();
  Vec lam = Vec::Zero(n);
  if (n == 0 || B.rows() == 0) return c.norm();
  std::vector<char> passive(static_cast<size_t>(n), 0);
  const double norm_b = B.cwiseAbs().colwise().sum().maxCoeff();
  const double eps = 10.0 * std::numeric_limits<double>::epsilon() *
                     static_cast<double>(std::max<Index>(B.rows(), n)) * std::max(norm_b, 1e-300);
  const int limit = static_cast<int>(3 * n + 3);
  Vec s(n);
  auto solve_passive = [&]() {
    std::vector<Index> idx;
    for (Index j = 0; j < n; ++j)
      if (passive[static_cast<size_t>(j)]) idx.push_back(j);
    Mat Bp(B.rows(), static_cast<Index>(idx.size()));
    for (size_t k = 0; k < idx.size(); ++k) Bp.col(static_cast<Index>(k)) = B.col(idx[k]);
    const Vec sp = Bp.colPivHouseholderQr().solve(c);
    s.setZero();
    for (size_t k = 0; k < idx.size(); ++k) s(idx[k]) = sp(static_cast<Index>(k));
  };
  for (int outer = 0; outer < limit; ++outer) {
    const Vec fit = B * lam;
    const Vec w = B.transpose() * (c - fit);
    // the gradient's rounding grows with the sizes of c and of B λ
    const double tiny =
        eps * std::max({1.0, c.cwiseAbs().maxCoeff(), fit.cwiseAbs().maxCoeff()});
    Index t = -1;
    double best = tiny;
    for (Index j = 0; j < n; ++j)
      if (!passive[static_cast<size_t>(j)] && w(j) > best) best = w(j), t = j;
    if (t < 0) break;
    passive[static_cast<size_t>(t)] = 1;
    for (int inner = 0; inner < limit; ++inner) {
      solve_passive();
      if (!s.allFinite()) return (B * lam - c).norm();
      double alpha = 2.0;
      for (Index j = 0; j < n; ++j)
        if (passive[static_cast<size_t>(j)] && s(j) <= 0.0)
          alpha = std::min(alpha, lam(j) / (lam(j) - s(j)));
      if (alpha > 1.0) break;  // every passive entry positive
      lam += alpha * (s - lam);
      const double zero = 1e-15 * lam.cwiseAbs().maxCoeff();  // the entry the step reached 0 at
      for (Index j = 0; j < n; ++j)
        if (passive[static_cast<size_t>(j)] && lam(j) <= zero) {
          passive[static_cast<size_t>(j)] = 0;
          lam(j) = 0.0;
        }
    }
    for (Index j = 0; j < n; ++j)
      lam(j) = passive[static_cast<size_t>(j)] ? std::max(s(j), 0.0) : 0.0;
  }
  return (B * lam - c).norm();
}

struct WorkingSet {
  std::vector<std::int64_t> rows;
  std::vector<bool> upper;
};

enum class Outcome { kCertified, kNext, kGiveUp };

class Hierarchy {
 public:
  Hierarchy(Mat E, Vec e, std::vector<Mat> A, std::vector<Vec> b, Mat G0, Vec lo, Vec hi)
      : E_(std::move(E)), e_(std::move(e)), A_(std::move(A)), b_(std::move(b)),
        G0_(std::move(G0)), lo_(std::move(lo)), hi_(std::move(hi)), n_(G0_.cols()) {}

  // One working set: x_W certified (kCertified, in x), the next set to try (kNext, in ws), or
  // nothing to gain (kGiveUp).
  Outcome attempt(WorkingSet& ws, double tol, Vec& x) {
    const Index w = static_cast<Index>(ws.rows.size());
    Mat G(w, n_);
    Vec limits(w);
    for (Index i = 0; i < w; ++i) {
      const Index row = static_cast<Index>(ws.rows[static_cast<size_t>(i)]);
      G.row(i) = G0_.row(row);
      limits(i) = ws.upper[static_cast<size_t>(i)] ? hi_(row) : lo_(row);
    }
    Mat K(E_.rows() + w, n_);
    K << E_, G;
    Vec k(E_.rows() + w);
    k << e_, limits;
    if (!point(K, k, x)) return Outcome::kGiveUp;
    const Vec v = G0_ * x;
    bool violated = false;
    for (Index i = 0; i < v.size(); ++i) {
      const double band = tol * (1.0 + std::abs(v(i)));
      const bool over = v(i) - hi_(i) > band, under = lo_(i) - v(i) > band;
      if (!(over || under)) continue;
      violated = true;
      if (std::find(ws.rows.begin(), ws.rows.end(), i) == ws.rows.end()) {
        ws.rows.push_back(i);
        ws.upper.push_back(over);
      }
    }
    if (violated) return Outcome::kNext;
    if (!null_spaces()) return Outcome::kGiveUp;
    Mat signed_rows = G;
    Vec norms(w);
    for (Index i = 0; i < w; ++i) {
      if (!ws.upper[static_cast<size_t>(i)]) signed_rows.row(i) *= -1.0;
      norms(i) = G.row(i).norm();
    }
    for (size_t level = 0; level < N_.size(); ++level) {
      const Vec r = A_[level] * x - b_[level];
      const Vec g = NtAt_[level] * r;
      const double scale = max_abs(NtAt_[level]) * (1.0 + r.cwiseAbs().maxCoeff());
      if (g.cwiseAbs().maxCoeff() <= tol * scale) continue;  // the level is met
      if (w == 0) return Outcome::kGiveUp;
      Mat B = (signed_rows * N_[level]).transpose();  // (d, |W|)
      // a held row with no component in the level's free directions cannot trade: its column
      // is rounding, which NNLS would scale by a huge multiplier to cancel any gradient
      for (Index j = 0; j < w; ++j)
        if (B.col(j).norm() <= kRankTol * norms(j)) B.col(j).setZero();
      if (!(nnls_residual(B, -g) <= tol * scale)) {
        const Vec lam = min_norm(B, -g);
        if (!lam.allFinite()) return Outcome::kGiveUp;
        Index i = 0;
        const double least = lam.minCoeff(&i);
        if (least >= 0.0) return Outcome::kGiveUp;
        ws.rows.erase(ws.rows.begin() + i);
        ws.upper.erase(ws.upper.begin() + i);
        return Outcome::kNext;
      }
    }
    return Outcome::kCertified;
  }

  // The hard rows G0 and their limits (as given).
  const Mat& G0() const { return G0_; }
  const Vec& lo() const { return lo_; }
  const Vec& hi() const { return hi_; }

 private:
  // The equality hierarchy's point with K x = k hard; false if K x = k has no solution or the
  // point is not finite.
  bool point(const Mat& K, const Vec& k, Vec& x) const {
    Split first = split(K, &k);
    x = first.z;
    if (first.rank < K.rows()) {  // dependent rows: K x = k may have no solution
      const double scale = 1.0 + k.cwiseAbs().maxCoeff() + max_abs(K) * x.cwiseAbs().maxCoeff();
      if ((K * x - k).cwiseAbs().maxCoeff() > 1e-9 * scale) return false;
    }
    Mat Z = std::move(first.null);
    for (size_t level = 0; level < A_.size(); ++level) {
      if (Z.cols() == 0) break;
      const Mat AZ = A_[level] * Z;
      // a level that the rows above already decide: A Z is rounding, whose rank (relative
      // to itself) would take a step of any size in a direction no level asked for
      if (max_abs(AZ) <= kRankTol * max_abs(A_[level])) continue;
      const Vec rest = b_[level] - A_[level] * x;
      Split s = split(AZ, &rest);
      if (s.rank == 0) continue;
      x += Z * s.z;
      Z = Z * s.null;
    }
    return x.allFinite();
  }

  // N_k and N_kᵀ A_kᵀ of each level that still has free directions; whether the optimum is
  // unique. Computed once per call, on the first dual check.
  bool null_spaces() {
    if (unique_ >= 0) return unique_ == 1;
    unique_ = 0;
    Mat N = E_.rows() ? split(E_, nullptr).null : Mat::Identity(n_, n_);
    for (size_t level = 0; level < A_.size(); ++level) {
      if (N.cols() == 0) break;
      const Mat AN = A_[level] * N;
      N_.push_back(N);
      NtAt_.push_back(AN.transpose());
      if (max_abs(AN) <= kRankTol * max_abs(A_[level])) continue;  // no influence left
      N = N * split(AN, nullptr).null;
    }
    unique_ = N.cols() == 0 ? 1 : 0;
    return unique_ == 1;
  }

  Mat E_;
  Vec e_;
  std::vector<Mat> A_;
  std::vector<Vec> b_;
  Mat G0_;
  Vec lo_, hi_;
  Index n_;
  std::vector<Mat> N_, NtAt_;
  int unique_ = -1;
};

// (x, rows, upper) of a certified optimum as numpy arrays (float64, int64, bool), or None.
using Certified = nb::object;

Hierarchy hierarchy_of(handle E, handle e, const std::vector<handle>& A,
                       const std::vector<handle>& b, handle G0, handle lo, handle hi) {
  if (A.size() != b.size()) throw nb::value_error("A and b must have one entry per level");
  std::vector<Mat> levels;
  std::vector<Vec> targets;
  for (size_t i = 0; i < A.size(); ++i) {
    levels.push_back(matrix_of(A[i], "A[k]"));
    targets.push_back(vector_of(b[i], "b[k]"));
  }
  return Hierarchy(matrix_of(E, "E"), vector_of(e, "e"), std::move(levels), std::move(targets),
                   matrix_of(G0, "G0"), vector_of(lo, "lo"), vector_of(hi, "hi"));
}

// The working set given as rows (int64) and sides (bool, True: upper).
WorkingSet working_set_of(handle rows, handle upper) {
  const auto [r, n] = nv::typed_vector<std::int64_t>(rows, NPY_INT64, "rows");
  const auto [u, m] = nv::typed_vector<npy_bool>(upper, NPY_BOOL, "upper");
  if (n != m) throw nb::value_error("rows and upper must have the same length");
  WorkingSet ws;
  ws.rows.assign(r, r + n);
  ws.upper.assign(u, u + m);
  return ws;
}

// Up to ``rounds`` working sets from ``ws``: the first certified one with its point.
Certified run(Hierarchy& hierarchy, WorkingSet ws, double tol, int rounds) {
  Vec x;
  for (int round = 0; round < rounds; ++round) {
    const Outcome outcome = hierarchy.attempt(ws, tol, x);
    if (outcome == Outcome::kNext) continue;
    if (outcome == Outcome::kGiveUp) return nb::none();
    const Index k = static_cast<Index>(ws.rows.size());
    auto [x_obj, x_out] = nv::new_vector(x.size());
    x_out = x;
    auto [rows_obj, rows] = nv::new_typed_vector<std::int64_t>(k, NPY_INT64);
    auto [upper_obj, upper] = nv::new_typed_vector<npy_bool>(k, NPY_BOOL);
    for (Index i = 0; i < k; ++i) {
      rows[i] = ws.rows[static_cast<size_t>(i)];
      upper[i] = ws.upper[static_cast<size_t>(i)] ? 1 : 0;
    }
    return nb::make_tuple(x_obj, rows_obj, upper_obj);
  }
  return nb::none();
}

Certified certify(handle E, handle e, const std::vector<handle>& A, const std::vector<handle>& b,
                  handle G0, handle lo, handle hi, handle rows, handle upper, double tol,
                  int rounds) {
  Hierarchy hierarchy = hierarchy_of(E, e, A, b, G0, lo, hi);
  return run(hierarchy, working_set_of(rows, upper), tol, rounds);
}

// The hierarchy of a solver's stack (hqp_hybrid.qp.guards.Stack): ``products`` = [E; A_1; …;
// A_L; G0] (the first ``rhs`` rows with their targets ``rhs`` = [e; b_1; …; b_L]), ``limits`` the
// (2, rows of G0) lower and upper limits, E its first ``n_eq`` rows, and the levels given by
// ``spans`` = (first row, rows) pairs, flat. The same copies as hierarchy_of, from three arrays.
Hierarchy hierarchy_of_stack(handle products_, handle rhs_, handle limits_, std::int64_t n_eq,
                             const std::vector<std::int64_t>& spans) {
  const auto P = nv::matrix(products_, -1, -1, "products");
  const auto r = nv::vector(rhs_, -1, "rhs");
  const Index total = P.rows(), n_rows = r.size(), m = total - n_rows;
  if (m < 0 || n_eq < 0 || n_eq > n_rows || spans.size() % 2 != 0)
    throw nb::value_error("certify_stack: the stack's arrays do not match");
  const auto L = nv::matrix(limits_, 2, m, "limits");
  std::vector<Mat> levels;
  std::vector<Vec> targets;
  for (size_t i = 0; i < spans.size(); i += 2) {
    const Index start = static_cast<Index>(spans[i]), rows = static_cast<Index>(spans[i + 1]);
    if (start < n_eq || rows < 0 || start + rows > n_rows)
      throw nb::value_error("certify_stack: a level's rows lie outside the stack's");
    levels.push_back(P.middleRows(start, rows));
    targets.push_back(r.segment(start, rows));
  }
  const Index k = static_cast<Index>(n_eq);
  return Hierarchy(P.topRows(k), r.head(k), std::move(levels), std::move(targets),
                   P.bottomRows(m), L.row(0).transpose(), L.row(1).transpose());
}

// certify on a solver's stack (see hierarchy_of_stack).
Certified certify_stack(handle products, handle rhs, handle limits, std::int64_t n_eq,
                        const std::vector<std::int64_t>& spans, handle rows, handle upper,
                        double tol, int rounds) {
  Hierarchy hierarchy = hierarchy_of_stack(products, rhs, limits, n_eq, spans);
  return run(hierarchy, working_set_of(rows, upper), tol, rounds);
}

// The working set guessed from a point x0: the rows within at_tol (1 + |G0_i x0|) of a limit,
// or beyond it; a row at both limits is held at its lower one.
WorkingSet guessed(const Mat& G0, const Vec& x0, double at_tol, const Vec& lo, const Vec& hi) {
  if (x0.size() != G0.cols()) throw nb::value_error("x0 does not match the hard rows");
  const Vec v = G0 * x0;
  WorkingSet ws;
  for (Index i = 0; i < v.size(); ++i) {
    const double band = at_tol * (1.0 + std::abs(v(i)));
    const bool at_lo = v(i) <= lo(i) + band, at_hi = v(i) >= hi(i) - band;
    if (at_lo || at_hi) {
      ws.rows.push_back(i);
      ws.upper.push_back(!at_lo);
    }
  }
  return ws;
}

// The working set guessed from x0, certified.
Certified certify_at(handle x0, double at_tol, handle E, handle e, const std::vector<handle>& A,
                     const std::vector<handle>& b, handle G0, handle lo, handle hi, double tol,
                     int rounds) {
  Hierarchy hierarchy = hierarchy_of(E, e, A, b, G0, lo, hi);
  WorkingSet ws = guessed(hierarchy.G0(), vector_of(x0, "x0"), at_tol, hierarchy.lo(),
                          hierarchy.hi());
  return run(hierarchy, std::move(ws), tol, rounds);
}

// certify_at on a solver's stack (see hierarchy_of_stack): three arrays to pass instead of a
// dozen.
Certified certify_at_stack(handle x0, double at_tol, handle products, handle rhs, handle limits,
                           std::int64_t n_eq, const std::vector<std::int64_t>& spans, double tol,
                           int rounds) {
  Hierarchy hierarchy = hierarchy_of_stack(products, rhs, limits, n_eq, spans);
  WorkingSet ws = guessed(hierarchy.G0(), vector_of(x0, "x0"), at_tol, hierarchy.lo(),
                          hierarchy.hi());
  return run(hierarchy, std::move(ws), tol, rounds);
}

// One row's byte: bit 0 set at its lower limit (v <= lo + tol (1 + |v|)), bit 1 at its upper
// one (v >= hi − tol (1 + |v|)), bit 2 when a row at a limit lies beyond one (v < lo or v > hi).
char side_of(double v, double lo, double hi, double tol) {
  const double band = tol * (1.0 + std::abs(v));
  const bool at_lo = v <= lo + band, at_hi = v >= hi - band;
  const bool beyond = (at_lo || at_hi) && (v < lo || v > hi);
  return static_cast<char>((at_lo ? 1 : 0) | (at_hi ? 2 : 0) | (beyond ? 4 : 0));
}

// One byte per row (side_of).
nb::bytes sides(handle v_, handle lo_, handle hi_, double tol) {
  const auto v = nv::vector(v_, -1, "v");
  const Index m = v.size();
  const auto lo = nv::vector(lo_, m, "lo");
  const auto hi = nv::vector(hi_, m, "hi");
  std::string out(static_cast<size_t>(m), '\0');
  for (Index i = 0; i < m; ++i) out[static_cast<size_t>(i)] = side_of(v[i], lo[i], hi[i], tol);
  return nb::bytes(out.data(), out.size());
}

// The strict equality-first step on a solver's stack (hqp_hybrid.qp.unconstrained): with S the
// stacked rows [E; A_1; …; A_L] (``products``' first rows, targets ``rhs``) and D = I on the
// rows of the last level with rows (``first``, ``rows``), 0 elsewhere, the x of
//   [ D   S ] [y]   [rhs]
//   [ Sᵀ  0 ] [x] = [ 0 ]
// i.e. min ‖A_L x − b_L‖ subject to H x = h, H every other row of S (held exactly). Solved by
// the null-space method, not by one LU of that (|S| + N)-square system (a third of the time at
// these sizes, measured):
//   1. a row of H with one nonzero entry a_ij fixes x_j = h_i / a_ij (exactly: a level such as
//      "s = 1" gives its variable its target to the last bit, at the bound it shares);
//   2. the other rows of H on the variables left free, H_F w = h − H_fixed x_fixed: an LU with
//      full pivoting of H_F gives a solution w₀ and a basis Z of null(H_F);
//   3. the last level in null(H): w = w₀ + Z z, z the least-squares solution of
//      A_F Z z ≈ b_L − A_L x_fixed − A_F w₀ (a pivoted QR).
// None when the system is singular: a row of H without a nonzero entry or two fixing one
// variable, H_F without full row rank, or A_F Z without full column rank (x not determined; a
// pivot at most 1e-10 of the largest counts as zero), or when x is not finite. ``Max`` bounds
// the sizes (N, the rows of H and of A_L) so that no matrix is allocated (Eigen::Dynamic: any).
template <int Max>
std::optional<Vec> null_space_x(const nv::MatrixView& P, const nv::VectorView& r, Index first,
                                Index rows) {
  using M = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, Max, Max>;
  using V = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, Max, 1>;
  using Indices = Eigen::Matrix<Index, Eigen::Dynamic, 1, 0, Max, 1>;
  const Index N = P.cols(), p = r.size();
  Vec x = Vec::Zero(N);
  Eigen::Matrix<char, Eigen::Dynamic, 1, 0, Max, 1> fixed = decltype(fixed)::Zero(N);
  Indices coupled(p - rows);  // rows of H with two nonzero entries or more
  Index h = 0;
  for (Index i = 0; i < p; ++i) {
    if (i == first) i += rows;
    if (i >= p) break;
    Index nonzero = 0, at = 0;
    for (Index j = 0; j < N; ++j)
      if (P(i, j) != 0.0) ++nonzero, at = j;
    if (nonzero == 0) return std::nullopt;
    if (nonzero > 1) {
      coupled[h++] = i;
      continue;
    }
    if (fixed[at]) return std::nullopt;
    fixed[at] = 1;
    x[at] = r[i] / P(i, at);
  }
  Indices free(N);
  Index d = 0;
  for (Index j = 0; j < N; ++j)
    if (!fixed[j]) free[d++] = j;
  if (h > d) return std::nullopt;
  // the rows' targets less the fixed variables' share
  auto target = [&](Index i) {
    double v = r[i];
    for (Index j = 0; j < N; ++j)
      if (fixed[j]) v -= P(i, j) * x[j];
    return v;
  };
  M HF(h, d);
  V rhs(h);
  for (Index k = 0; k < h; ++k) {
    rhs[k] = target(coupled[k]);
    for (Index c = 0; c < d; ++c) HF(k, c) = P(coupled[k], free[c]);
  }
  const Index dof = d - h;
  V w(d);
  M Z(d, dof);
  if (h > 0) {
    Eigen::FullPivLU<M> lu(HF);
    lu.setThreshold(kRankTol);
    if (lu.rank() < h) return std::nullopt;
    w = lu.solve(rhs);
    if (dof > 0) Z = lu.kernel();
  } else {
    w.setZero();
    Z.setIdentity();
  }
  if (dof > 0) {
    if (rows < dof) return std::nullopt;
    M AF(rows, d);
    V c(rows);
    for (Index k = 0; k < rows; ++k) {
      c[k] = target(first + k);
      for (Index col = 0; col < d; ++col) AF(k, col) = P(first + k, free[col]);
    }
    c.noalias() -= AF * w;
    const M B = AF * Z;
    Eigen::ColPivHouseholderQR<M> qr(B);
    qr.setThreshold(kRankTol);
    if (qr.rank() < dof) return std::nullopt;
    w.noalias() += Z * qr.solve(c);
  }
  for (Index c = 0; c < d; ++c) x[free[c]] = w[c];
  if (!x.allFinite()) return std::nullopt;
  return x;
}

// null_space_x without allocations up to 16 variables and 16 rows in H and in A_L (about 20 KiB
// of stack), else with them.
constexpr int kSmall = 16;

std::optional<Vec> augmented_x(const nv::MatrixView& P, const nv::VectorView& r,
                               std::int64_t first, std::int64_t rows) {
  const Index N = P.cols(), p = r.size();
  if (p > P.rows() || first < 0 || rows < 0 || first + rows > p)
    throw nb::value_error("augmented_solution: the last level's rows lie outside the stack's");
  if (N <= kSmall && p - rows <= kSmall && rows <= kSmall)
    return null_space_x<kSmall>(P, r, first, rows);
  return null_space_x<Eigen::Dynamic>(P, r, first, rows);
}

nb::object augmented_solution(handle products_, handle rhs_, std::int64_t first,
                              std::int64_t rows) {
  const auto P = nv::matrix(products_, -1, -1, "products");
  const auto r = nv::vector(rhs_, -1, "rhs");
  const std::optional<Vec> x = augmented_x(P, r, first, rows);
  if (!x) return nb::none();
  auto [x_obj, out] = nv::new_vector(P.cols());
  out = *x;
  return x_obj;
}

// One solution x of a solver's stack (see hierarchy_of_stack), in one pass: ‖A_k x − b_k‖ of
// each level (``level_rows``, after E's ``n_eq`` rows; 0 for a level without rows), and the
// bytes of sides() of the hard rows' values G0 x.
template <class X>
nb::tuple values_at(const nv::MatrixView& P, const nv::VectorView& r, handle limits_,
                    const X& x, std::int64_t n_eq, const std::vector<std::int64_t>& level_rows,
                    double tol) {
  const Index n_rows = r.size(), m = P.rows() - n_rows;
  const auto L = nv::matrix(limits_, 2, m, "limits");
  const Vec values = P * x;
  PyObject* residuals = PyTuple_New(static_cast<Py_ssize_t>(level_rows.size()));
  if (residuals == nullptr) throw nb::python_error();
  const nb::object out = nb::steal(residuals);
  Index start = static_cast<Index>(n_eq);
  for (size_t k = 0; k < level_rows.size(); ++k) {
    const Index rows = static_cast<Index>(level_rows[k]);
    if (rows < 0 || start + rows > n_rows)
      throw nb::value_error("level_values: the levels' rows lie outside the stack's");
    const double norm = (values.segment(start, rows) - r.segment(start, rows)).norm();
    PyTuple_SET_ITEM(residuals, static_cast<Py_ssize_t>(k), PyFloat_FromDouble(norm));
    start += rows;
  }
  std::string code(static_cast<size_t>(m), '\0');
  for (Index i = 0; i < m; ++i) code[static_cast<size_t>(i)] = side_of(values[n_rows + i], L(0, i), L(1, i), tol);
  return nb::make_tuple(out, nb::bytes(code.data(), code.size()));
}

nb::tuple level_values(handle products_, handle rhs_, handle limits_, handle x_,
                       std::int64_t n_eq, const std::vector<std::int64_t>& level_rows,
                       double tol) {
  const auto P = nv::matrix(products_, -1, -1, "products");
  const auto x = nv::vector(x_, P.cols(), "x");
  return values_at(P, nv::vector(rhs_, -1, "rhs"), limits_, x, n_eq, level_rows, tol);
}

// augmented_solution and level_values at its x in one call: (x, residuals, sides), or None
// when the augmented system is singular (the caller then takes the general equality-first
// step).
nb::object equality_first(handle products_, handle rhs_, handle limits_, std::int64_t n_eq,
                          const std::vector<std::int64_t>& level_rows, std::int64_t first,
                          std::int64_t rows, double tol) {
  const auto P = nv::matrix(products_, -1, -1, "products");
  const auto r = nv::vector(rhs_, -1, "rhs");
  const std::optional<Vec> x = augmented_x(P, r, first, rows);
  if (!x) return nb::none();
  const nb::tuple values = values_at(P, r, limits_, *x, n_eq, level_rows, tol);
  auto [x_obj, out] = nv::new_vector(P.cols());
  out = *x;
  return nb::make_tuple(x_obj, values[0], values[1]);
}

}  // namespace

NB_MODULE(_certificate, m) {
  nv::import_numpy();
  m.doc() = "The exact solves of a strict hierarchy: the working-set certificate (see "
            "hqp_hybrid.qp.active_set), the equality-first step, a solution's residuals and sides.";
  m.def("certify", &certify, nb::arg("E"), nb::arg("e"), nb::arg("A"), nb::arg("b"),
        nb::arg("G0"), nb::arg("lo"), nb::arg("hi"), nb::arg("rows"), nb::arg("upper"),
        nb::arg("tol"), nb::arg("rounds"),
        "(x, rows, upper) of the certified optimum and its working set, or None.");
  m.def("certify_at", &certify_at, nb::arg("x0"), nb::arg("at_tol"), nb::arg("E"), nb::arg("e"),
        nb::arg("A"), nb::arg("b"), nb::arg("G0"), nb::arg("lo"), nb::arg("hi"), nb::arg("tol"),
        nb::arg("rounds"),
        "certify() from the working set of the rows at a limit at x0 (within at_tol).");
  m.def("certify_stack", &certify_stack, nb::arg("products"), nb::arg("rhs"), nb::arg("limits"),
        nb::arg("n_eq"), nb::arg("spans"), nb::arg("rows"), nb::arg("upper"), nb::arg("tol"),
        nb::arg("rounds"), "certify() on a solver's stack (see certify_at_stack).");
  m.def("certify_at_stack", &certify_at_stack, nb::arg("x0"), nb::arg("at_tol"),
        nb::arg("products"), nb::arg("rhs"), nb::arg("limits"), nb::arg("n_eq"), nb::arg("spans"),
        nb::arg("tol"), nb::arg("rounds"),
        "certify_at() on a solver's stack: products = [E; A_1; ...; A_L; G0], rhs = [e; b_1; "
        "...; b_L], limits (2, rows of G0), E its first n_eq rows, the levels' (first row, "
        "rows) pairs flat in spans.");
  m.def("sides", &sides, nb::arg("v"), nb::arg("lo"), nb::arg("hi"), nb::arg("tol"),
        "One byte per row of v: 1 at its lower limit, 2 at its upper one (within tol "
        "(1 + |v|)), 4 beyond a limit it is at.");
  m.def("augmented_solution", &augmented_solution, nb::arg("products"), nb::arg("rhs"),
        nb::arg("first"), nb::arg("rows"),
        "x of the strict equality-first step's augmented system on a solver's stack, or None "
        "(singular).");
  m.def("equality_first", &equality_first, nb::arg("products"), nb::arg("rhs"),
        nb::arg("limits"), nb::arg("n_eq"), nb::arg("level_rows"), nb::arg("first"),
        nb::arg("rows"), nb::arg("tol"),
        "(x, residuals, sides) of augmented_solution and level_values at its x, or None "
        "(singular).");
  m.def("level_values", &level_values, nb::arg("products"), nb::arg("rhs"), nb::arg("limits"),
        nb::arg("x"), nb::arg("n_eq"), nb::arg("level_rows"), nb::arg("tol"),
        "(the levels' residuals ‖A_k x − b_k‖, sides() of the hard rows at x) on a solver's "
        "stack.");
  m.def(
      "nnls_residual",
      [](handle B, handle c) { return nnls_residual(matrix_of(B, "B"), vector_of(c, "c")); },
      nb::arg("B"), nb::arg("c"),
      "min ‖B λ − c‖ over λ ≥ 0 (Lawson–Hanson).");
}
