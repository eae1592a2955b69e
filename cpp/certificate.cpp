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
#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

namespace nb = nanobind;
using Eigen::Index;
using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using IndexVec = Eigen::Matrix<std::int64_t, Eigen::Dynamic, 1>;
using BoolVec = Eigen::Matrix<bool, Eigen::Dynamic, 1>;
using Matrix2D = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Vector1D = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

namespace {

constexpr double kRankTol = 1e-10;

Mat matrix_of(const Matrix2D& a) {
  return Eigen::Map<const RowMajor>(a.data(), static_cast<Index>(a.shape(0)),
                                    static_cast<Index>(a.shape(1)));
}

Vec vector_of(const Vector1D& a) {
  return Eigen::Map<const Vec>(a.data(), static_cast<Index>(a.shape(0)));
}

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

using Certified = std::optional<std::tuple<Vec, IndexVec, BoolVec>>;
using Rows1D = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Sides1D = nb::ndarray<const bool, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

Hierarchy hierarchy_of(const Matrix2D& E, const Vector1D& e, const std::vector<Matrix2D>& A,
                       const std::vector<Vector1D>& b, const Matrix2D& G0, const Vector1D& lo,
                       const Vector1D& hi) {
  std::vector<Mat> levels;
  std::vector<Vec> targets;
  for (size_t i = 0; i < A.size(); ++i) {
    levels.push_back(matrix_of(A[i]));
    targets.push_back(vector_of(b[i]));
  }
  return Hierarchy(matrix_of(E), vector_of(e), std::move(levels), std::move(targets),
                   matrix_of(G0), vector_of(lo), vector_of(hi));
}

// Up to ``rounds`` working sets from ``ws``: the first certified one with its point.
Certified run(Hierarchy& hierarchy, WorkingSet ws, double tol, int rounds) {
  Vec x;
  for (int round = 0; round < rounds; ++round) {
    const Outcome outcome = hierarchy.attempt(ws, tol, x);
    if (outcome == Outcome::kNext) continue;
    if (outcome == Outcome::kGiveUp) return std::nullopt;
    IndexVec out_rows(static_cast<Index>(ws.rows.size()));
    BoolVec out_upper(static_cast<Index>(ws.rows.size()));
    for (size_t i = 0; i < ws.rows.size(); ++i) {
      out_rows(static_cast<Index>(i)) = ws.rows[i];
      out_upper(static_cast<Index>(i)) = ws.upper[i];
    }
    return std::make_tuple(std::move(x), std::move(out_rows), std::move(out_upper));
  }
  return std::nullopt;
}

Certified certify(const Matrix2D& E, const Vector1D& e, const std::vector<Matrix2D>& A,
                  const std::vector<Vector1D>& b, const Matrix2D& G0, const Vector1D& lo,
                  const Vector1D& hi, const Rows1D& rows, const Sides1D& upper, double tol,
                  int rounds) {
  Hierarchy hierarchy = hierarchy_of(E, e, A, b, G0, lo, hi);
  WorkingSet ws;
  ws.rows.assign(rows.data(), rows.data() + rows.shape(0));
  ws.upper.assign(upper.data(), upper.data() + upper.shape(0));
  return run(hierarchy, std::move(ws), tol, rounds);
}

// The hierarchy of a solver's stack (hqp_hybrid.qp.guards.Stack): ``products`` = [E; A_1; …;
// A_L; G0] (the first ``rhs`` rows with their targets ``rhs`` = [e; b_1; …; b_L]), ``limits`` the
// (2, rows of G0) lower and upper limits, E its first ``n_eq`` rows, and the levels given by
// ``spans`` = (first row, rows) pairs, flat. The same copies as hierarchy_of, from three arrays.
Hierarchy hierarchy_of_stack(const Matrix2D& products, const Vector1D& rhs, const Matrix2D& limits,
                             std::int64_t n_eq, const std::vector<std::int64_t>& spans) {
  const Index total = static_cast<Index>(products.shape(0));
  const Index n = static_cast<Index>(products.shape(1));
  const Index n_rows = static_cast<Index>(rhs.shape(0));
  const Index m = total - n_rows;
  if (m < 0 || limits.shape(0) != 2 || static_cast<Index>(limits.shape(1)) != m || n_eq < 0 ||
      n_eq > n_rows || spans.size() % 2 != 0)
    throw nb::value_error("certify_stack: the stack's arrays do not match");
  const Eigen::Map<const RowMajor> P(products.data(), total, n);
  const Eigen::Map<const Vec> r(rhs.data(), n_rows);
  const Eigen::Map<const RowMajor> L(limits.data(), 2, m);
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
Certified certify_stack(const Matrix2D& products, const Vector1D& rhs, const Matrix2D& limits,
                        std::int64_t n_eq, const std::vector<std::int64_t>& spans,
                        const Rows1D& rows, const Sides1D& upper, double tol, int rounds) {
  Hierarchy hierarchy = hierarchy_of_stack(products, rhs, limits, n_eq, spans);
  WorkingSet ws;
  ws.rows.assign(rows.data(), rows.data() + rows.shape(0));
  ws.upper.assign(upper.data(), upper.data() + upper.shape(0));
  return run(hierarchy, std::move(ws), tol, rounds);
}

// The working set guessed from a point x0: the rows within at_tol (1 + |G0_i x0|) of a limit,
// or beyond it; a row at both limits is held at its lower one.
WorkingSet guessed(const Mat& G0, const Vector1D& x0, double at_tol, const double* lo,
                   const double* hi) {
  const Vec v = G0 * vector_of(x0);
  WorkingSet ws;
  for (Index i = 0; i < v.size(); ++i) {
    const double band = at_tol * (1.0 + std::abs(v(i)));
    const bool at_lo = v(i) <= lo[i] + band, at_hi = v(i) >= hi[i] - band;
    if (at_lo || at_hi) {
      ws.rows.push_back(i);
      ws.upper.push_back(!at_lo);
    }
  }
  return ws;
}

// The working set guessed from x0, certified.
Certified certify_at(const Vector1D& x0, double at_tol, const Matrix2D& E, const Vector1D& e,
                     const std::vector<Matrix2D>& A, const std::vector<Vector1D>& b,
                     const Matrix2D& G0, const Vector1D& lo, const Vector1D& hi, double tol,
                     int rounds) {
  Hierarchy hierarchy = hierarchy_of(E, e, A, b, G0, lo, hi);
  WorkingSet ws = guessed(matrix_of(G0), x0, at_tol, lo.data(), hi.data());
  return run(hierarchy, std::move(ws), tol, rounds);
}

// certify_at on a solver's stack (see hierarchy_of_stack): three arrays to pass instead of a
// dozen.
Certified certify_at_stack(const Vector1D& x0, double at_tol, const Matrix2D& products,
                           const Vector1D& rhs, const Matrix2D& limits, std::int64_t n_eq,
                           const std::vector<std::int64_t>& spans, double tol, int rounds) {
  Hierarchy hierarchy = hierarchy_of_stack(products, rhs, limits, n_eq, spans);
  const Index n_rows = static_cast<Index>(rhs.shape(0));
  const Index total = static_cast<Index>(products.shape(0));
  const Index n = static_cast<Index>(products.shape(1));
  if (static_cast<Index>(x0.shape(0)) != n)
    throw nb::value_error("certify_at_stack: x0 does not match the stack");
  const Mat G0 = Eigen::Map<const RowMajor>(products.data(), total, n).bottomRows(total - n_rows);
  const double* lo = limits.data();
  WorkingSet ws = guessed(G0, x0, at_tol, lo, lo + (total - n_rows));
  return run(hierarchy, std::move(ws), tol, rounds);
}

// One byte per row: bit 0 set at its lower limit (v <= lo + tol (1 + |v|)), bit 1 at its upper
// one (v >= hi − tol (1 + |v|)), bit 2 when a row at a limit lies beyond one (v < lo or v > hi).
nb::bytes sides(const Vector1D& v, const Vector1D& lo, const Vector1D& hi, double tol) {
  const size_t m = v.shape(0);
  if (lo.shape(0) != m || hi.shape(0) != m)
    throw nb::value_error("sides: v, lo and hi must have the same length");
  std::string out(m, '\0');
  const double* pv = v.data();
  const double* pl = lo.data();
  const double* ph = hi.data();
  for (size_t i = 0; i < m; ++i) {
    const double vi = pv[i];
    const double band = tol * (1.0 + std::abs(vi));
    const bool at_lo = vi <= pl[i] + band, at_hi = vi >= ph[i] - band;
    const bool beyond = (at_lo || at_hi) && (vi < pl[i] || vi > ph[i]);
    out[i] = static_cast<char>((at_lo ? 1 : 0) | (at_hi ? 2 : 0) | (beyond ? 4 : 0));
  }
  return nb::bytes(out.data(), m);
}

}  // namespace

NB_MODULE(_certificate, m) {
  m.doc() = "The working-set certificate of a strict hierarchy (see hqp_hybrid.qp.active_set).";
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
  m.def(
      "nnls_residual",
      [](const Matrix2D& B, const Vector1D& c) {
        return nnls_residual(matrix_of(B), vector_of(c));
      },
      nb::arg("B"), nb::arg("c"),
      "min ‖B λ − c‖ over λ ≥ 0 (Lawson–Hanson).");
}
