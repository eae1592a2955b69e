// The arithmetic of one control tick, compiled: hqp_hybrid._kernels.
//
// One call each for the state's products (M's Cholesky factor, the tool twist), the references
// (errors, a_p, f*, the posture reference), each law, the wrench low-pass, the joint limits' q̈
// bounds, the rows of QP-D and QP-K, QP-D's q̈(τ) and the torque-margin push, instead of some forty numpy operations on
// vectors of 3 to 7 entries, whose call overhead is most of their cost. The math of the references and laws is the one documented in hqp_hybrid/laws.py:
//
//   e = (x_d − x, log(R_d Rᵀ)),  ė = (v_d, ω_d) − J q̇,  w_p = K_p e + K_d ė,  a_p = w_p + (a_d, 0)
//   ν padded to m, S_p = I − ν νᵀ, f* = f_d + k_f (f_d − f_n) + d_n ν·ẋ + I_f   (free: ν = 0,
//   S_p = I, f* = 0),  q̈₀ = k_q (q₀ − q) − d_q q̇ (+ push),  compensation = c_t S_p F_c
//
//   law K: τ = h + Jᵀ (S_p w_p − f* ν − comp − (J Jᵀ)⁻¹ J τ_post) + τ_post
//   law D: τ = h + Jᵀ (Λ (S_p a_p − J̇q̇ − J q̈₀) − f* ν − comp) + M q̈₀,  Λ⁻¹ = J M⁻¹ Jᵀ
//
// M⁻¹ comes from the tick's Cholesky factor when it has one; the symmetric positive definite
// solves fall back to LU (a singular system gives a non-finite τ, which the caller reports).
// The low-pass is a cascade of second-order sections in direct form II transposed, one sample
// at a time, its coefficients designed by scipy.signal (hqp_hybrid/sensing.py).
#include "numpy_views.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>

namespace nb = nanobind;
namespace nv = numpy_views;
using Eigen::Index;
using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using nb::handle;

namespace {

// A⁻¹ b for a symmetric A expected positive definite: Cholesky, else LU.
template <class B>
Mat spd_solve(const Mat& a, const B& b) {
  Eigen::LLT<Mat> llt(a);
  if (llt.info() == Eigen::Success) return llt.solve(b);
  return Eigen::PartialPivLU<Mat>(a).solve(b);
}

// log of a rotation matrix: the rotation vector θ u (rad), through the unit quaternion (accurate
// near 0 and near π).
Eigen::Vector3d log3(const Eigen::Matrix3d& R) {
  Eigen::Quaterniond quat(R);
  if (quat.w() < 0.0) quat.coeffs() = -quat.coeffs();
  const Eigen::Vector3d v = quat.vec();
  const double s = v.norm();
  if (s < 1e-12) return 2.0 * v / quat.w();  // θ u = 2 v (1 + O(θ²))
  return (2.0 * std::atan2(s, quat.w()) / s) * v;
}

template <class V>
void clamp_norm(V&& e, double limit) {
  const double norm = e.norm();
  if (norm > limit) e *= limit / norm;
}

// (nu, S_p, w_p, damping, a_p, f_star, posture, compensation) of one tick; m = size of twist.
nb::tuple reference(handle position, handle rotation, handle twist, handle q, handle v,
                    handle x_d, handle v_d, handle a_d, handle R_d, handle w_d, handle normal,
                    handle wrench, double f_d, double f_n, double integral, handle kp, handle kd,
                    handle q_posture, double kq, double dq, double kf, double dn, double ct,
                    double max_error, double max_rotation_error, handle push) {
  const auto tw = nv::vector(twist, -1, "twist");
  const Index m = tw.size();
  if (m != 3 && m != 6) throw nb::value_error("twist must have 3 or 6 entries");
  const auto qv = nv::vector(q, -1, "q");
  const Index n = qv.size();
  const auto x = nv::vector(position, 3, "position");
  const auto R = nv::matrix(rotation, 3, 3, "rotation");
  const auto vv = nv::vector(v, n, "v");
  const auto xd = nv::vector(x_d, 3, "x_d");
  const auto vd = nv::optional_vector(v_d, 3, "v_d");
  const auto ad = nv::optional_vector(a_d, 3, "a_d");
  const auto wd = nv::optional_vector(w_d, 3, "w_d");
  const auto nrm = nv::optional_vector(normal, 3, "normal");
  const auto F_c = nv::vector(wrench, m, "wrench");
  const auto Kp = nv::vector(kp, m, "kp");
  const auto Kd = nv::vector(kd, m, "kd");
  const auto q0 = nv::vector(q_posture, n, "q_posture");
  const auto pushed = nv::optional_vector(push, n, "push");

  Vec e(m);
  e.head<3>() = xd - x;
  Vec edot = -tw;
  if (vd) edot.head<3>() += *vd;
  if (m == 6) {
    const auto Rd = nv::optional_matrix(R_d, 3, 3, "R_d");
    if (!Rd) throw nb::value_error("R_d is required with m = 6");
    e.tail<3>() = log3(*Rd * R.transpose());
    if (wd) edot.tail<3>() += *wd;
    clamp_norm(e.tail<3>(), max_rotation_error);
  }
  clamp_norm(e.head<3>(), max_error);
  auto [w_p_obj, w_p] = nv::new_vector(m);
  auto [damping_obj, damping] = nv::new_vector(m);
  auto [a_p_obj, a_p] = nv::new_vector(m);
  auto [nu_obj, nu] = nv::new_vector(m);
  auto [S_p_obj, S_p] = nv::new_matrix(m, m);
  auto [posture_obj, posture] = nv::new_vector(n);
  auto [comp_obj, compensation] = nv::new_vector(m);
  w_p = Kp.cwiseProduct(e) + Kd.cwiseProduct(edot);
  damping = -Kd.cwiseProduct(tw);
  a_p = w_p;
  if (ad) a_p.head<3>() += *ad;
  nu.setZero();
  S_p.setIdentity();
  double f_star = 0.0;
  if (nrm) {
    nu.head<3>() = *nrm;
    S_p.noalias() -= nu * nu.transpose();
    f_star = f_d + kf * (f_d - f_n) + dn * nrm->dot(tw.head<3>()) + integral;
  }
  posture = kq * (q0 - qv) - dq * vv;
  if (pushed) posture += *pushed;
  compensation.noalias() = ct * (S_p * F_c);
  return nb::make_tuple(nu_obj, S_p_obj, w_p_obj, damping_obj, a_p_obj, f_star, posture_obj,
                        comp_obj);
}

// M⁻¹ X through the upper Cholesky factor U of M = Uᵀ U when there is one, else by LU of M.
template <class Chol, class Matrix>
Mat solve_M(const std::optional<Chol>& chol, const Matrix& M, Mat X) {
  if (chol) {
    chol->template triangularView<Eigen::Upper>().transpose().solveInPlace(X);
    chol->template triangularView<Eigen::Upper>().solveInPlace(X);
    return X;
  }
  return Eigen::PartialPivLU<Mat>(Mat(M)).solve(X);
}

nb::object law_k(handle J_, handle h_, handle S_p_, handle w_p_, double f_star, handle nu_,
                 handle compensation_, handle posture_) {
  const auto J = nv::matrix(J_, -1, -1, "J");
  const Index m = J.rows(), n = J.cols();
  const auto h = nv::vector(h_, n, "h");
  const auto posture = nv::vector(posture_, n, "posture");
  const auto S_p = nv::matrix(S_p_, m, m, "S_p");
  Vec F = S_p * nv::vector(w_p_, m, "w_p") - f_star * nv::vector(nu_, m, "nu") -
          nv::vector(compensation_, m, "compensation");
  const Mat JJt = J * J.transpose();
  F -= spd_solve(JJt, J * posture);
  auto [out, tau] = nv::new_vector(n);
  tau = h + J.transpose() * F + posture;
  return out;
}

nb::object law_d(handle J_, handle M_, handle M_chol_, handle h_, handle dJv_, handle S_p_,
                 handle a_p_, double f_star, handle nu_, handle compensation_, handle posture_) {
  const auto J = nv::matrix(J_, -1, -1, "J");
  const Index m = J.rows(), n = J.cols();
  const auto M = nv::matrix(M_, n, n, "M");
  const auto chol = nv::optional_matrix(M_chol_, n, n, "M_chol");
  const auto posture = nv::vector(posture_, n, "posture");
  const Mat lam_inv = J * solve_M(chol, M, Mat(J.transpose()));  // J M⁻¹ Jᵀ
  const Vec r = nv::matrix(S_p_, m, m, "S_p") * nv::vector(a_p_, m, "a_p") -
                nv::vector(dJv_, m, "dJv") - J * posture;
  Vec F = spd_solve(lam_inv, r);
  F -= f_star * nv::vector(nu_, m, "nu");
  F -= nv::vector(compensation_, m, "compensation");
  auto [out, tau] = nv::new_vector(n);
  tau = J.transpose() * F + nv::vector(h_, n, "h") + M * posture;
  return out;
}

// (M, U, J q̇, h, x, R): copies of the joint-space inertia M, the bias torque h and the tool's
// position x and rotation R (pinocchio's buffers are reused by its next call), the upper
// Cholesky factor U of M (M = Uᵀ U, zeros below the diagonal; read-only, None when M is not
// positive definite) and the tool twist J q̇.
nb::tuple state_products(handle M_, handle J_, handle v_, handle h_, handle x_, handle R_) {
  const auto J = nv::matrix(J_, -1, -1, "J");
  const Index n = J.cols();
  const auto M_in = nv::matrix(M_, n, n, "M");
  auto [M_obj, M] = nv::new_matrix(n, n);
  M = M_in;
  auto [twist_obj, twist] = nv::new_vector(J.rows());
  twist.noalias() = J * nv::vector(v_, n, "v");
  auto [h_obj, h] = nv::new_vector(n);
  h = nv::vector(h_, n, "h");
  auto [x_obj, x] = nv::new_vector(3);
  x = nv::vector(x_, 3, "x");
  auto [R_obj, R] = nv::new_matrix(3, 3);
  R = nv::matrix(R_, 3, 3, "R");
  const nb::object U_obj = nv::upper_cholesky(M);
  return nb::make_tuple(M_obj, U_obj, twist_obj, h_obj, x_obj, R_obj);
}

// Whether every entry of each float64 array in `arrays` is finite (None entries are skipped):
// the tick's input checks in one call instead of a conversion to floats per array.
bool all_finite(nb::args arrays) {
  for (handle obj : arrays) {
    if (obj.is_none()) continue;
    PyArrayObject* a = nv::float_array(obj, -1, "array");
    PyArrayObject* c = PyArray_GETCONTIGUOUS(a);  // a new reference (a copy when strided)
    if (c == nullptr) throw nb::python_error();
    const double* data = static_cast<const double*>(PyArray_DATA(c));
    const npy_intp n = PyArray_SIZE(c);
    bool ok = true;
    for (npy_intp i = 0; i < n && ok; ++i) ok = std::isfinite(data[i]);
    Py_DECREF(c);
    if (!ok) return false;
  }
  return true;
}

// Whether (q, v) follows the previous tick: max |q − predicted| ≤ tolerance, with `has` whether
// there is a previous tick; writes q + v dt into predicted (the next tick's prediction). A NaN
// anywhere makes the answer False.
bool continuity(handle q_, handle v_, handle predicted_, bool has, double dt, double tolerance) {
  const auto q = nv::vector(q_, -1, "q");
  const Index n = q.size();
  const auto v = nv::vector(v_, n, "v");
  auto predicted = nv::out_vector(predicted_, n, "predicted");
  bool ok = has;
  for (Index i = 0; i < n; ++i) {
    ok = ok && std::abs(q[i] - predicted[i]) <= tolerance;
    predicted[i] = q[i] + v[i] * dt;
  }
  return ok;
}

// min over joints of 1 − |gᵢ| / τ_max,i (hqp_hybrid.margin.gravity_margin).
double gravity_margin(handle g_, handle limits_) {
  const auto g = nv::vector(g_, -1, "g");
  const auto limits = nv::vector(limits_, g.size(), "limits");
  double worst = -INFINITY;
  for (Index i = 0; i < g.size(); ++i) worst = std::max(worst, std::abs(g[i]) / limits[i]);
  return 1.0 - worst;
}

// max(a, b) and min(a, b) as numpy's maximum and minimum: NaN when either is NaN.
double nan_max(double a, double b) { return std::isnan(a) || std::isnan(b) ? NAN : (a < b ? b : a); }
double nan_min(double a, double b) { return std::isnan(a) || std::isnan(b) ? NAN : (b < a ? b : a); }

// The joint-limit flags of one tick (hqp_hybrid.controller): bit 0 when some |vᵢ| > v_max,i,
// bit 1 when some qᵢ < q_min,i or qᵢ > q_max,i. A NaN compares false: never flagged (an
// infinite limit never binds).
std::int64_t joint_flags(handle q_, handle v_, handle q_min_, handle q_max_, handle v_max_) {
  const auto q = nv::vector(q_, -1, "q");
  const auto v = nv::vector(v_, -1, "v");
  const auto q_min = nv::vector(q_min_, q.size(), "q_min");
  const auto q_max = nv::vector(q_max_, q.size(), "q_max");
  const auto v_max = nv::vector(v_max_, v.size(), "v_max");
  std::int64_t flags = 0;
  for (Index i = 0; i < v.size(); ++i)
    if (std::abs(v[i]) > v_max[i]) flags |= 1;
  for (Index i = 0; i < q.size(); ++i)
    if (q[i] < q_min[i] || q[i] > q_max[i]) flags |= 2;
  return flags;
}

// min(max(tau, lo), hi), entry by entry, as a new array (hqp_hybrid.bounds.Bounds.clip).
nb::object clip(handle tau_, handle lo_, handle hi_) {
  const auto tau = nv::vector(tau_, -1, "tau");
  const Index n = tau.size();
  const auto lo = nv::vector(lo_, n, "lo");
  const auto hi = nv::vector(hi_, n, "hi");
  auto [out_obj, out] = nv::new_vector(n);
  for (Index i = 0; i < n; ++i) out[i] = nan_min(nan_max(tau[i], lo[i]), hi[i]);
  return out_obj;
}

// C x + offset as a new array, the products summed in column order (a QP-D tick's torque of
// its solution, hqp_hybrid.formulation.qp_d.DTick.torque_of).
nb::object affine(handle C_, handle x_, handle offset_) {
  const auto C = nv::matrix(C_, -1, -1, "C");
  const auto x = nv::vector(x_, C.cols(), "x");
  const auto offset = nv::vector(offset_, C.rows(), "offset");
  auto [out_obj, out] = nv::new_vector(C.rows());
  for (Index i = 0; i < C.rows(); ++i) {
    double sum = 0.0;
    for (Index j = 0; j < C.cols(); ++j) sum += C(i, j) * x[j];
    out[i] = sum + offset[i];
  }
  return out_obj;
}

// A QP solution x decoded in one call (hqp_hybrid.formulation.base.TickProblem.decode): the
// torque τ = C x + offset (C None: x's first len(lo) entries; offset None: none) clipped to
// [lo, hi] as `clip` does, the model's normal force f (force_index ≥ 0: x[force_index]; else
// with a: f0 − Σⱼ aⱼ xⱼ, summed in order from 0; else 0) and the motion scale
// s = min(1, max(0, x[-1] / unit)) with Python's min and max (a NaN ratio gives 0).
nb::tuple decode(handle x_, handle C_, handle offset_, Index force_index, handle a_, double f0,
                 double unit, handle lo_, handle hi_) {
  const auto x = nv::vector(x_, -1, "x");
  const auto lo = nv::vector(lo_, -1, "lo");
  const Index n = lo.size();
  const auto hi = nv::vector(hi_, n, "hi");
  if (x.size() < 1 || (C_.is_none() && x.size() < n))
    throw nb::value_error("x is too short for the torque it decodes");
  auto [tau_obj, tau] = nv::new_vector(n);
  if (C_.is_none()) {
    for (Index i = 0; i < n; ++i) tau[i] = x[i];
  } else {
    const auto C = nv::matrix(C_, n, x.size(), "C");
    for (Index i = 0; i < n; ++i) {
      double sum = 0.0;
      for (Index j = 0; j < C.cols(); ++j) sum += C(i, j) * x[j];
      tau[i] = sum;
    }
  }
  if (!offset_.is_none()) {
    const auto offset = nv::vector(offset_, n, "offset");
    for (Index i = 0; i < n; ++i) tau[i] += offset[i];
  }
  for (Index i = 0; i < n; ++i) tau[i] = nan_min(nan_max(tau[i], lo[i]), hi[i]);
  double f = 0.0;
  if (force_index >= 0) {
    if (force_index >= x.size()) throw nb::value_error("force_index is outside x");
    f = x[force_index];
  } else if (!a_.is_none()) {
    const auto a = nv::vector(a_, x.size(), "a");
    double sum = 0.0;
    for (Index j = 0; j < x.size(); ++j) sum += a[j] * x[j];
    f = f0 - sum;
  }
  const double ratio = x[x.size() - 1] / unit;
  const double at_least_0 = ratio > 0.0 ? ratio : 0.0;
  const double s = at_least_0 < 1.0 ? at_least_0 : 1.0;
  return nb::make_tuple(tau_obj, f, s);
}

// The names of the levels (objects with .name, .A, .b) whose residual (residuals[name]) exceeds
// ‖A x_ref − b‖ by more than 1e-6 (1 + ‖b‖) (hqp_hybrid.formulation.base.TickProblem
// .short_levels); a level met to 1e-6 is never short, whatever ‖b‖ is.
nb::tuple short_levels(nb::sequence levels, nb::dict residuals, handle x_ref_) {
  const auto x_ref = nv::vector(x_ref_, -1, "x_ref");
  nb::list short_names;
  for (handle level : levels) {
    nb::object name = level.attr("name");
    const double r = nb::cast<double>(residuals[name]);
    if (!(r > 1e-6)) continue;
    const nb::object a_obj = level.attr("A"), b_obj = level.attr("b");  // alive while viewed
    const auto a = nv::matrix(a_obj, -1, x_ref.size(), "A");
    const auto b = nv::vector(b_obj, a.rows(), "b");
    const double tol = 1e-6 * (1.0 + b.norm());
    if (r > tol && r > (a * x_ref - b).norm() + tol) short_names.append(name);
  }
  return nb::tuple(short_names);
}

// One second-order section's coefficients (a0 = 1).
struct Section {
  double b0, b1, b2, a1, a2;
};

// Runs the sample x (a float, or a 1-D array of one entry per channel) through a cascade of
// sections, channel by channel: coef (k × 6: b0 b1 b2 a0 a1 a2 per section), state (its delay
// lines z₀, z₁: k × 2 × channels, C-contiguous, writable, updated in place), and
// update(section, x, z₀, z₁) the section's output, given its input. Returns the last output.
template <class F>
nb::object through_sections(handle coef_, handle state_, handle x_, F&& update) {
  const auto coef = nv::matrix(coef_, -1, 6, "coef");
  PyArrayObject* st = nv::float_array(state_, 3, "state");
  const Index k = coef.rows(), c = static_cast<Index>(PyArray_DIMS(st)[2]);
  if (static_cast<Index>(PyArray_DIMS(st)[0]) != k || PyArray_DIMS(st)[1] != 2 ||
      !PyArray_IS_C_CONTIGUOUS(st) || !PyArray_ISWRITEABLE(st))
    throw nb::value_error("state must be a writable C-contiguous sections x 2 x channels array");
  double* z = static_cast<double*>(PyArray_DATA(st));
  const auto run = [&](double* y) {
    for (Index j = 0; j < k; ++j) {
      const Section sec{coef(j, 0), coef(j, 1), coef(j, 2), coef(j, 4), coef(j, 5)};
      double* z0 = z + (2 * j) * c;
      double* z1 = z0 + c;
      for (Index i = 0; i < c; ++i) y[i] = update(sec, y[i], z0[i], z1[i]);
    }
  };
  if (PyFloat_Check(x_.ptr())) {
    if (c != 1) throw nb::value_error("a float sample needs a one-channel state");
    double y = PyFloat_AS_DOUBLE(x_.ptr());
    run(&y);
    return nb::float_(y);
  }
  auto [out, y] = nv::new_vector(c);
  y = nv::vector(x_, c, "x");
  run(y.data());
  return out;
}

// One sample y of the cascade (direct form II transposed), the delay lines updated in place.
nb::object sos_step(handle coef, handle state, handle x) {
  return through_sections(coef, state, x,
                          [](const Section& s, double x_i, double& z0, double& z1) {
                            const double y = s.b0 * x_i + z0;
                            z0 = s.b1 * x_i - s.a1 * y + z1;
                            z1 = s.b2 * x_i - s.a2 * y;
                            return y;
                          });
}

// The delay lines of the steady state at x (the output equals x while x stays); returns x.
nb::object sos_reset(handle coef, handle state, handle x) {
  return through_sections(coef, state, x,
                          [](const Section& s, double x_i, double& z0, double& z1) {
                            const double gain = (s.b0 + s.b1 + s.b2) / (1.0 + s.a1 + s.a2);
                            const double y = gain * x_i;  // the section's output at 0 Hz
                            z1 = s.b2 * x_i - s.a2 * y;
                            z0 = s.b1 * x_i - s.a1 * y + z1;
                            return y;
                          });
}

// Joint position and velocity limits as q̈ bounds (see hqp_hybrid.limits.JointLimits), in
// numpy's order of operations: v_lo = (−v_max − q̇)/T_v (T_v: the speed rows' horizon),
// p_lo = 2 (q_min − q − q̇ H)/H², the tighter used unless the joint is beyond its position
// limit. Returns (lo, hi, lo_mask, hi_mask), bit i of a mask set where joint i uses its
// position row.
nb::tuple joint_bounds(handle q_, handle v_, handle v_max_, handle q_min_, handle q_max_,
                       double T_v, double H, double H2) {
  const auto q = nv::vector(q_, -1, "q");
  const Index n = q.size();
  if (n > 63) throw nb::value_error("joint_bounds: at most 63 joints");
  const auto v = nv::vector(v_, n, "v");
  const auto v_max = nv::vector(v_max_, n, "v_max");
  const auto q_min = nv::vector(q_min_, n, "q_min");
  const auto q_max = nv::vector(q_max_, n, "q_max");
  auto [lo_obj, lo] = nv::new_vector(n);
  auto [hi_obj, hi] = nv::new_vector(n);
  std::uint64_t lo_mask = 0, hi_mask = 0;
  for (Index i = 0; i < n; ++i) {
    const double v_lo = (-v_max[i] - v[i]) / T_v, v_hi = (v_max[i] - v[i]) / T_v;
    const double p_lo = 2.0 * (q_min[i] - q[i] - v[i] * H) / H2;
    const double p_hi = 2.0 * (q_max[i] - q[i] - v[i] * H) / H2;
    const bool beyond = std::max(v_lo, p_lo) > std::min(v_hi, p_hi);
    const bool use_lo = p_lo >= v_lo && !beyond, use_hi = p_hi <= v_hi && !beyond;
    lo[i] = use_lo ? p_lo : v_lo;
    hi[i] = use_hi ? p_hi : v_hi;
    lo_mask |= static_cast<std::uint64_t>(use_lo) << i;
    hi_mask |= static_cast<std::uint64_t>(use_hi) << i;
  }
  return nb::make_tuple(lo_obj, hi_obj, lo_mask, hi_mask);
}

// The torque-margin push −k_m ∇U(q), ∇U = (∂g/∂q)ᵀ (max(0, u − ρ) sign(g) / τ_max) with
// uᵢ = |gᵢ| / τ_max,i (see hqp_hybrid.margin).
nb::object margin_push(handle g_, handle dg_, handle limits_, double threshold, double gain) {
  const auto g = nv::vector(g_, -1, "g");
  const Index n = g.size();
  const auto dg = nv::matrix(dg_, n, n, "dg");
  const auto limits = nv::vector(limits_, n, "limits");
  Vec w(n);
  for (Index i = 0; i < n; ++i) {
    const double excess = std::abs(g[i]) / limits[i] - threshold;
    const double sign = (g[i] > 0.0) - (g[i] < 0.0);
    w[i] = excess > 0.0 ? excess * sign / limits[i] : 0.0;
  }
  auto [out, push] = nv::new_vector(n);
  push.noalias() = -gain * (dg.transpose() * w);
  return out;
}

// (q̈, f) that τ produces against the model's rigid surface (QP-D, hqp_hybrid.formulation.qp_d):
// f = −(νᵀJ̇q̇ + νᵀJ M⁻¹ (τ − τ_b)) / (νᵀJ M⁻¹ Jᵀν), q̈ = M⁻¹ (τ − τ_b + Jᵀν f); in free mode
// (ν None) f = 0. With ``scale`` (σ, not None) the array returned is QP-D's variables
// x = (q̈, f, σ) in contact, (q̈, σ) in free mode, instead of q̈.
nb::tuple response(handle J_, handle M_, handle M_chol_, handle dJv_, handle tau_b_, handle nu_,
                   handle tau_, handle scale_) {
  const auto J = nv::matrix(J_, -1, -1, "J");
  const Index m = J.rows(), n = J.cols();
  const auto M = nv::matrix(M_, n, n, "M");
  const auto chol = nv::optional_matrix(M_chol_, n, n, "M_chol");
  const auto nu = nv::optional_vector(nu_, m, "nu");
  const Vec rhs = nv::vector(tau_, n, "tau") - nv::vector(tau_b_, n, "tau_b");
  const bool as_x = !scale_.is_none();
  const double scale = as_x ? nb::cast<double>(scale_) : 0.0;
  auto [out_obj, out] = nv::new_vector(n + (as_x ? (nu ? 2 : 1) : 0));
  if (as_x) out[out.size() - 1] = scale;
  if (!nu) {
    out.head(n) = solve_M(chol, M, rhs);
    return nb::make_tuple(out_obj, 0.0);
  }
  Mat X(n, 2);
  X.col(0) = J.transpose() * *nu;
  X.col(1) = rhs;
  const Mat Mi = solve_M(chol, M, X);  // (M⁻¹ Jᵀν, M⁻¹ (τ − τ_b))
  const double f =
      -(nu->dot(nv::vector(dJv_, m, "dJv")) + Mi.col(0).dot(rhs)) / X.col(0).dot(Mi.col(0));
  out.head(n) = Mi.col(1) + Mi.col(0) * f;
  if (as_x) out[n] = f;
  return nb::make_tuple(out_obj, f);
}

// The motion scale's column of a QP's motion level, divided in place by −c with c its norm (1
// below 1e-9: a negligible reference), so that the scale's variable σ = c s has a unit column;
// returns c.
template <class Column>
double scale_column(Column&& column) {
  double c = column.norm();
  if (!(c > 1e-9)) c = 1.0;
  column /= -c;
  return c;
}

// Q = [T, ν] (m × m, orthonormal) of hqp_hybrid.selection.tangent_basis, with ν the first three
// entries of ``nu`` (ν padded to m): v = ν + sign(ν₀) e₀ and the Householder reflector
// H = I − (2 / vᵀv) v vᵀ, whose last two columns span ν⊥ exactly, are T's first two; for m = 6
// T's rotation block is the identity; Q's last column is ``nu``. I in free mode (no ``nu``).
// The same arithmetic, in the same order, as the Python function.
using Basis = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6>;

Basis task_basis(const std::optional<nv::VectorView>& nu, Index m) {
  Basis Q = Basis::Identity(m, m);
  if (!nu) return Q;
  const double n0 = (*nu)[0], n1 = (*nu)[1], n2 = (*nu)[2];
  const double v[3] = {n0 + (n0 >= 0.0 ? 1.0 : -1.0), n1, n2};
  const double c = 2.0 / (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  Q.topLeftCorner(3, 3).setZero();
  for (Index i = 0; i < 3; ++i)
    for (Index j = 1; j < 3; ++j) Q(i, j - 1) = (i == j ? 1.0 : 0.0) - c * (v[i] * v[j]);
  if (m == 6) {
    Q.block(3, 3, 3, 3).setZero();
    Q.block(3, 2, 3, 3).setIdentity();
  }
  Q.col(m - 1) = *nu;
  return Q;
}

// τ_b = h − Jᵀ comp (N·m), QP-D's torque offset: τ(x) = M q̈ − Jᵀ ν f + τ_b (comp = c_t S_p F_c).
Vec qp_d_offset(const nv::VectorView& h, const nv::MatrixView& J, const nv::VectorView& comp) {
  return h - J.transpose() * comp;
}

nb::object qp_d_bias(handle h_, handle J_, handle comp_) {
  const auto J = nv::matrix(J_, -1, -1, "J");
  auto [out, tau_b] = nv::new_vector(J.cols());
  tau_b = qp_d_offset(nv::vector(h_, J.cols(), "h"), J, nv::vector(comp_, J.rows(), "compensation"));
  return out;
}

// QP-D's rows of one tick (hqp_hybrid.formulation.qp_d), written into the formulation's arrays,
// with Q = task_basis(ν) (I in free mode, ``nu`` None):
//   [A_motion | b_motion] = the first ``rows`` rows of Qᵀ [J, 0, a_p − a_d, a_d − J̇q̇] (m × (N +
//         1), N unknowns; the zero column is f's, in contact), its scale column divided by −c,
//         c the norm of those ``rows`` entries (1 below 1e-9);
//   posture (strict priorities; skipped when A_post is None): [U, 0] and U q̈₀, M = Uᵀ U;
//   C = [M, −Jᵀν] (in contact; M in free mode), E = [νᵀJ, 0] and e = −νᵀ J̇q̇ (in contact), νᵀJ
//         being the product's last row (Q's last column is ν);
//   l = τ_lo − τ_b, u = τ_hi − τ_b with τ_b = h − Jᵀ comp;
//   the scale level's target c and the scale's upper bound c (σ = c s ≤ c: the last entry of
//         ub), and the force level's target f* (in contact).
// Returns (c, τ_b).
nb::tuple qp_d_rows(handle J_, handle M_, handle U_, handle dJv_, handle a_p_, handle damping_,
                    handle qdd0_, handle h_, handle comp_, handle nu_, handle tau_lo_,
                    handle tau_hi_, std::int64_t rows, handle A_motion_, handle b_motion_,
                    handle A_post_, handle b_post_, handle C_, handle E_, handle e_, handle l_,
                    handle u_, handle b_scale_, handle b_force_, handle ub_, double f_star) {
  const auto J = nv::matrix(J_, -1, -1, "J");
  const Index m = J.rows(), n = J.cols();
  if (m > 6) throw nb::value_error("J must have at most 6 rows (the task's dimension)");
  const auto nu = nv::optional_vector(nu_, m, "nu");
  const Index n_var = n + (nu ? 2 : 1);
  if (rows < 0 || rows > m) throw nb::value_error("rows must lie in [0, m]");
  const Basis Q = task_basis(nu, m);
  const auto dJv = nv::vector(dJv_, m, "dJv");
  const auto damping = nv::vector(damping_, m, "damping");
  auto A_motion = nv::out_matrix(A_motion_, rows, n_var, "A_motion");
  auto b_motion = nv::out_vector(b_motion_, rows, "b_motion");
  nv::RowMajor out(m, n_var + 1);
  out.leftCols(n).noalias() = Q.transpose() * J;
  if (nu) out.col(n).setZero();
  out.col(n_var - 1).noalias() = Q.transpose() * (nv::vector(a_p_, m, "a_p") - damping);
  out.col(n_var).noalias() = Q.transpose() * (damping - dJv);
  const double c = scale_column(out.col(n_var - 1).head(rows));
  A_motion = out.topLeftCorner(rows, n_var);
  b_motion = out.col(n_var).head(rows);
  if (!A_post_.is_none()) {
    auto A_post = nv::out_matrix(A_post_, n, n_var, "A_post");
    const auto U = nv::matrix(U_, n, n, "U");
    A_post.leftCols(n) = U;
    nv::out_vector(b_post_, n, "b_post").noalias() = U * nv::vector(qdd0_, n, "qdd0");
  }
  auto C = nv::out_matrix(C_, n, n_var, "C");
  C.leftCols(n) = nv::matrix(M_, n, n, "M");
  if (nu) {
    auto E = nv::out_matrix(E_, 1, n_var, "E");
    E.row(0).head(n) = out.row(m - 1).head(n);
    C.col(n) = -out.row(m - 1).head(n).transpose();
    nv::out_vector(e_, 1, "e")[0] = -nu->dot(dJv);
  }
  auto [tau_b_obj, tau_b] = nv::new_vector(n);
  tau_b = qp_d_offset(nv::vector(h_, n, "h"), J, nv::vector(comp_, m, "compensation"));
  nv::out_vector(l_, n, "l") = nv::vector(tau_lo_, n, "tau_lo") - tau_b;
  nv::out_vector(u_, n, "u") = nv::vector(tau_hi_, n, "tau_hi") - tau_b;
  nv::out_vector(b_scale_, 1, "b_scale")[0] = c;
  nv::out_vector(ub_, n_var, "ub")[n_var - 1] = c;
  if (nu) nv::out_vector(b_force_, 1, "b_force")[0] = f_star;
  return nb::make_tuple(c, tau_b_obj);
}

// The arithmetic of qp_k_rows, its work matrices of at most ``MaxCols`` columns (n + 3; m ≤ 6
// rows) so that nothing is allocated (Eigen::Dynamic: any n).
template <int MaxCols>
std::optional<std::pair<double, double>> qp_k_fill(
    const nv::MatrixView& J, const nv::VectorView& h, const nv::VectorView& w_p,
    const nv::VectorView& damping, const nv::VectorView& comp, const Basis& Q,
    const nv::VectorView& posture, Index rows, nv::MatrixOut& A_motion, nv::VectorOut& b_motion,
    std::optional<nv::MatrixOut>& A_post, std::optional<nv::VectorOut>& b_post,
    std::optional<nv::MatrixOut>& contact_row) {
  using Work = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, MaxCols>;
  using Square = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 6, 6>;
  const Index m = J.rows(), n = J.cols();
  Eigen::LLT<Square> llt(Square(J * J.transpose()));
  if (llt.info() != Eigen::Success) return std::nullopt;
  Work task(m, n + 3);
  task.col(0).noalias() = J * h;
  task.middleCols(1, n) = J;
  llt.solveInPlace(task.leftCols(n + 1));
  task.col(n + 1) = w_p - damping;
  task.col(n + 2) = task.col(0) + damping - comp;
  if (!task.allFinite()) return std::nullopt;
  Work out(m, n + 3);
  out.noalias() = Q.transpose() * task;
  const double c = scale_column(out.col(n + 1).head(rows));
  A_motion = out.block(0, 1, rows, n + 1);
  b_motion = out.col(n + 2).head(rows);
  if (A_post) {
    A_post->leftCols(n).noalias() = -J.transpose() * task.middleCols(1, n);
    A_post->leftCols(n).diagonal().array() += 1.0;
    b_post->noalias() = A_post->leftCols(n) * (h + posture);
  }
  double nu_Wh = 0.0;
  if (contact_row) {
    contact_row->row(0).head(n) = out.row(m - 1).segment(1, n);
    nu_Wh = out(m - 1, 0);
  }
  return std::make_pair(c, nu_Wh);
}

// QP-K's rows of one tick (hqp_hybrid.formulation.qp_k), written into the formulation's
// arrays, or None when J Jᵀ is not positive definite (the tool Jacobian lost rank), with
// Q = task_basis(ν) (I in free mode, ``nu`` None):
//   [W h, W] = (J Jᵀ)⁻¹ [J h, J] (Cholesky), W the wrench map of τ;
//   [A_motion | b_motion] = the first ``rows`` rows of Qᵀ [W h, W, w_p − w_d, W h + w_d − comp]
//         (m × (n + 3)) without its first column, its scale column divided by −c, c the norm of
//         those ``rows`` entries (1 below 1e-9);
//   posture (n > m; skipped when A_post is None): N_K = I − Jᵀ W and N_K (h + τ_post);
//   the contact row (``contact_row`` given: its first n entries; also ``contact_C``'s, when
//         given) νᵀ W, the product's last row (Q's last column is ν);
//   the scale level's target c and the scale's upper bound c (σ = c s ≤ c: entry n of ub);
//   with the contact row and ``b_force`` given: the force level's target νᵀ W h − f*, and the
//         contact row's limits l = νᵀ W h − f_max, u = νᵀ W h (one entry each).
// Returns (c, νᵀ W h) (the second 0 without a contact row).
nb::object qp_k_rows(handle J_, handle h_, handle w_p_, handle damping_, handle comp_,
                     handle nu_, handle posture_, std::int64_t rows, handle A_motion_,
                     handle b_motion_, handle A_post_, handle b_post_, handle contact_row_,
                     handle contact_C_, handle b_scale_, handle ub_, handle b_force_,
                     handle l_, handle u_, double f_star, double f_max) {
  const auto J = nv::matrix(J_, -1, -1, "J");
  const Index m = J.rows(), n = J.cols();
  if (m > 6) throw nb::value_error("J must have at most 6 rows (the task's dimension)");
  if (rows < 0 || rows > m) throw nb::value_error("rows must lie in [0, m]");
  const auto h = nv::vector(h_, n, "h");
  const auto damping = nv::vector(damping_, m, "damping");
  const Basis Q = task_basis(nv::optional_vector(nu_, m, "nu"), m);
  auto A_motion = nv::out_matrix(A_motion_, rows, n + 1, "A_motion");
  auto b_motion = nv::out_vector(b_motion_, rows, "b_motion");
  const auto w_p = nv::vector(w_p_, m, "w_p");
  const auto comp = nv::vector(comp_, m, "compensation");
  const auto posture = nv::vector(posture_, n, "posture");
  std::optional<nv::MatrixOut> A_post, contact_row;
  std::optional<nv::VectorOut> b_post;
  if (!A_post_.is_none()) {
    A_post.emplace(nv::out_matrix(A_post_, n, n + 1, "A_post"));
    b_post.emplace(nv::out_vector(b_post_, n, "b_post"));
  }
  if (!contact_row_.is_none())
    contact_row.emplace(nv::out_matrix(contact_row_, 1, n + 1, "contact_row"));
  const auto found =
      n + 3 <= 16 ? qp_k_fill<16>(J, h, w_p, damping, comp, Q, posture, rows, A_motion, b_motion,
                                  A_post, b_post, contact_row)
                  : qp_k_fill<Eigen::Dynamic>(J, h, w_p, damping, comp, Q, posture, rows,
                                              A_motion, b_motion, A_post, b_post, contact_row);
  if (!found) return nb::none();
  const auto [c, nu_Wh] = *found;
  if (contact_row) {
    if (!contact_C_.is_none()) {
      auto C_row = nv::out_matrix(contact_C_, 1, n + 1, "contact_C");
      C_row.row(0).head(n) = contact_row->row(0).head(n);
    }
    if (!b_force_.is_none()) {
      nv::out_vector(b_force_, 1, "b_force")[0] = nu_Wh - f_star;
      nv::out_vector(l_, 1, "l")[0] = nu_Wh - f_max;  // (l, u: the contact row's alone)
      nv::out_vector(u_, 1, "u")[0] = nu_Wh;
    }
  }
  if (!b_scale_.is_none()) nv::out_vector(b_scale_, 1, "b_scale")[0] = c;
  if (!ub_.is_none()) nv::out_vector(ub_, n + 1, "ub")[n] = c;
  return nb::make_tuple(c, nu_Wh);
}

}  // namespace

NB_MODULE(_kernels, mod) {
  nv::import_numpy();
  mod.doc() = "The arithmetic of one control tick (see hqp_hybrid.state, .laws, .sensing).";
  mod.def("state_products", &state_products, nb::arg("M"), nb::arg("J"), nb::arg("v"),
          nb::arg("h"), nb::arg("x"), nb::arg("R"),
          "(M, its upper Cholesky factor (read-only) or None, J v, h, x, R) of one state, "
          "M, h, x and R copied.");
  mod.def("all_finite", &all_finite,
          "Whether every entry of the float64 arrays given is finite (None skipped).");
  mod.def("continuity", &continuity, nb::arg("q"), nb::arg("v"), nb::arg("predicted"),
          nb::arg("has"), nb::arg("dt"), nb::arg("tolerance"),
          "Whether q is within tolerance of predicted (and has); predicted = q + v dt after.");
  mod.def("gravity_margin", &gravity_margin, nb::arg("g"), nb::arg("limits"),
          "min over joints of 1 - |g_i| / limits_i.");
  mod.def("joint_flags", &joint_flags, nb::arg("q"), nb::arg("v"), nb::arg("q_min"),
          nb::arg("q_max"), nb::arg("v_max"),
          "Bit 0: some |v_i| > v_max_i; bit 1: some q_i outside [q_min_i, q_max_i] (NaN never).");
  mod.def("clip", &clip, nb::arg("tau"), nb::arg("lo"), nb::arg("hi"),
          "min(max(tau, lo), hi) entry by entry (numpy's NaN rules), a new array.");
  mod.def("affine", &affine, nb::arg("C"), nb::arg("x"), nb::arg("offset"),
          "C x + offset, a new array.");
  mod.def("decode", &decode, nb::arg("x"), nb::arg("C").none(), nb::arg("offset").none(),
          nb::arg("force_index"), nb::arg("a").none(), nb::arg("f0"), nb::arg("unit"),
          nb::arg("lo"), nb::arg("hi"),
          "(tau clipped to [lo, hi], f, s) of a QP solution x: tau = C x + offset, f = "
          "x[force_index] or f0 - a.x, s = min(1, max(0, x[-1] / unit)).");
  mod.def("short_levels", &short_levels, nb::arg("levels"), nb::arg("residuals"),
          nb::arg("x_ref"), "Names of the levels whose residual exceeds the one at x_ref.");
  mod.def("sos_step", &sos_step, nb::arg("coef"), nb::arg("state"), nb::arg("x"),
          "One sample through a cascade of second-order sections (state updated in place).");
  mod.def("joint_bounds", &joint_bounds, nb::arg("q"), nb::arg("v"), nb::arg("v_max"),
          nb::arg("q_min"), nb::arg("q_max"), nb::arg("T_v"), nb::arg("H"), nb::arg("H2"),
          "(lo, hi, lo_mask, hi_mask): the joint limits' q̈ bounds and which use position.");
  mod.def("response", &response, nb::arg("J"), nb::arg("M"), nb::arg("M_chol").none(),
          nb::arg("dJv"), nb::arg("tau_b"), nb::arg("nu").none(), nb::arg("tau"),
          nb::arg("scale").none() = nb::none(),
          "(q̈, f) that τ produces against the rigid surface of QP-D's model; with scale, "
          "(x, f), x = (q̈, f, scale) in contact, (q̈, scale) in free mode.");
  mod.def("qp_d_rows", &qp_d_rows, nb::arg("J"), nb::arg("M"), nb::arg("U"), nb::arg("dJv"),
          nb::arg("a_p"), nb::arg("damping"), nb::arg("qdd0"), nb::arg("h"),
          nb::arg("compensation"), nb::arg("nu").none(), nb::arg("tau_lo"), nb::arg("tau_hi"),
          nb::arg("rows"), nb::arg("A_motion"), nb::arg("b_motion"), nb::arg("A_post").none(),
          nb::arg("b_post").none(), nb::arg("C"), nb::arg("E"), nb::arg("e"), nb::arg("l"),
          nb::arg("u"), nb::arg("b_scale"), nb::arg("b_force").none(), nb::arg("ub"),
          nb::arg("f_star"),
          "QP-D's rows of one tick written in place; returns (c, tau_b).");
  mod.def("qp_k_rows", &qp_k_rows, nb::arg("J"), nb::arg("h"), nb::arg("w_p"),
          nb::arg("damping"), nb::arg("compensation"), nb::arg("nu").none(), nb::arg("posture"),
          nb::arg("rows"), nb::arg("A_motion"), nb::arg("b_motion"), nb::arg("A_post").none(),
          nb::arg("b_post").none(), nb::arg("contact_row").none(),
          nb::arg("contact_C").none() = nb::none(), nb::arg("b_scale").none() = nb::none(),
          nb::arg("ub").none() = nb::none(), nb::arg("b_force").none() = nb::none(),
          nb::arg("l").none() = nb::none(), nb::arg("u").none() = nb::none(),
          nb::arg("f_star") = 0.0, nb::arg("f_max") = 0.0,
          "QP-K's rows of one tick written in place; (c, nu^T W h), or None (J J^T singular).");
  mod.def("qp_d_bias", &qp_d_bias, nb::arg("h"), nb::arg("J"), nb::arg("compensation"),
          "QP-D's torque offset tau_b = h - J^T compensation (N·m).");
  mod.def("margin_push", &margin_push, nb::arg("g"), nb::arg("dg"), nb::arg("limits"),
          nb::arg("threshold"), nb::arg("gain"), "The torque-margin push −k_m ∇U(q).");
  mod.def("sos_reset", &sos_reset, nb::arg("coef"), nb::arg("state"), nb::arg("x"),
          "The cascade's delay lines at the steady state of sample x.");
  mod.def("reference", &reference, nb::arg("position"), nb::arg("rotation"), nb::arg("twist"),
          nb::arg("q"), nb::arg("v"), nb::arg("x_d"), nb::arg("v_d").none(),
          nb::arg("a_d").none(), nb::arg("R_d").none(), nb::arg("w_d").none(),
          nb::arg("normal").none(), nb::arg("wrench"), nb::arg("f_d"), nb::arg("f_n"),
          nb::arg("integral"), nb::arg("kp"), nb::arg("kd"), nb::arg("q_posture"),
          nb::arg("kq"), nb::arg("dq"), nb::arg("kf"), nb::arg("dn"), nb::arg("ct"),
          nb::arg("max_error"), nb::arg("max_rotation_error"), nb::arg("push").none(),
          "(nu, S_p, w_p, damping, a_p, f_star, posture, compensation) of one tick.");
  mod.def("law_k", &law_k, nb::arg("J"), nb::arg("h"), nb::arg("S_p"), nb::arg("w_p"),
          nb::arg("f_star"), nb::arg("nu"), nb::arg("compensation"), nb::arg("posture"),
          "Law K's torque (N·m).");
  mod.def("law_d", &law_d, nb::arg("J"), nb::arg("M"), nb::arg("M_chol").none(), nb::arg("h"),
          nb::arg("dJv"), nb::arg("S_p"), nb::arg("a_p"), nb::arg("f_star"), nb::arg("nu"),
          nb::arg("compensation"), nb::arg("posture"), "Law D's torque (N·m).");
}
