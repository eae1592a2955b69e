// The QP layer's input guard on its common case, compiled: hqp_hybrid.qp._guard.
//
// One call copies a tick's problem (hqp_hybrid.qp.problem.Problem) into a solver's stack
// (hqp_hybrid.qp.guards.Stack) when it needs no conversion and no message: every given array is
// already a float64 numpy array (exactly numpy.ndarray, native byte order) of the solver's
// shape, every number is finite, every level's weight is a finite number ≥ 0, every lower limit
// is ≤ its upper one (none +inf below, none −inf above) and the row names have the right
// lengths. Absent E and e (with no equality rows), C (with no inequality rows) and limits (∓inf)
// are allowed. Anything else returns None before or while copying, and the caller's full
// Python path converts, checks and names what is wrong (it refills the stack then).
#include "numpy_views.hpp"

#include <nanobind/nanobind.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

namespace nb = nanobind;
namespace nv = numpy_views;
using Eigen::Index;
using nb::handle;

namespace {

// `obj` as a float64 ndarray of exactly this shape (rows < 0: one dimension of `cols`
// entries), or nullptr.
PyArrayObject* exact(PyObject* obj, Index rows, Index cols) {
  if (!PyArray_CheckExact(obj)) return nullptr;
  PyArrayObject* a = reinterpret_cast<PyArrayObject*>(obj);
  if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISNOTSWAPPED(a) || !PyArray_ISALIGNED(a))
    return nullptr;
  const npy_intp* dims = PyArray_DIMS(a);
  if (rows < 0) return PyArray_NDIM(a) == 1 && dims[0] == cols ? a : nullptr;
  return PyArray_NDIM(a) == 2 && dims[0] == rows && dims[1] == cols ? a : nullptr;
}

// Copies the rows × cols (rows < 0: a vector) array `a` to `out` (row-major, `ld` doubles
// between rows); false when an entry is not finite.
bool copy_finite(PyArrayObject* a, Index rows, Index cols, double* out, Index ld) {
  const char* base = static_cast<const char*>(PyArray_DATA(a));
  const npy_intp* st = PyArray_STRIDES(a);
  const Index r = rows < 0 ? 1 : rows;
  const npy_intp s0 = rows < 0 ? 0 : st[0], s1 = rows < 0 ? st[0] : st[1];
  bool finite = true;
  for (Index i = 0; i < r; ++i) {
    const char* row = base + i * s0;
    for (Index j = 0; j < cols; ++j) {
      const double v = *reinterpret_cast<const double*>(row + j * s1);
      finite &= std::isfinite(v);
      out[i * ld + j] = v;
    }
  }
  return finite;
}

// The attribute `name` of `obj` (a new reference, or nullptr with the error cleared).
nb::object attribute(handle obj, const char* name) {
  PyObject* value = PyObject_GetAttrString(obj.ptr(), name);
  if (value == nullptr) {
    PyErr_Clear();
    return nb::object();
  }
  return nb::steal(value);
}

// Whether `names` is None or a sized object of `size` entries.
bool names_fit(const nb::object& names, Index size) {
  if (!names.is_valid()) return false;
  if (names.is_none()) return true;
  const Py_ssize_t n = PyObject_Length(names.ptr());
  if (n < 0) {
    PyErr_Clear();
    return false;
  }
  return static_cast<Index>(n) == size;
}

// The problem copied into the stack's ``products`` ([E; A_1; …; A_L; C; I], its first n_eq +
// Σ r_k + p rows written), ``rhs`` ([e; b_1; …; b_L]) and ``limits`` ((2, p + N): l, lb; u,
// ub), with the levels' row counts ``level_rows``: the levels' weights as a tuple, or None (the
// stack then holds a partial copy, which the full path overwrites).
nb::object fill_stack(handle problem, handle products_, handle rhs_, handle limits_,
                      std::int64_t n_eq, std::int64_t n_ineq,
                      const std::vector<std::int64_t>& level_rows) {
  const Index k = static_cast<Index>(n_eq), p = static_cast<Index>(n_ineq);
  Index m = 0;
  for (const std::int64_t r : level_rows) m += static_cast<Index>(r);
  const Index n_rows = k + m;
  PyArrayObject* P = nv::float_array(products_, 2, "products");
  const Index N = static_cast<Index>(PyArray_DIMS(P)[1]);
  double* prod = nv::out_data(products_, (n_rows + p + N) * N, "products");
  double* rhs = nv::out_data(rhs_, n_rows, "rhs");
  double* lim = nv::out_data(limits_, 2 * (p + N), "limits");
  double *lo = lim, *hi = lim + p + N;

  const nb::object levels = attribute(problem, "levels");
  if (!levels.is_valid()) return nb::none();
  PyObject* seq = PySequence_Fast(levels.ptr(), "levels");
  if (seq == nullptr) {
    PyErr_Clear();
    return nb::none();
  }
  const nb::object owner = nb::steal(seq);
  if (PySequence_Fast_GET_SIZE(seq) != static_cast<Py_ssize_t>(level_rows.size()))
    return nb::none();
  PyObject* weights = PyTuple_New(static_cast<Py_ssize_t>(level_rows.size()));
  if (weights == nullptr) throw nb::python_error();
  const nb::object out = nb::steal(weights);
  Index row = k;
  for (size_t i = 0; i < level_rows.size(); ++i) {
    handle level(PySequence_Fast_GET_ITEM(seq, static_cast<Py_ssize_t>(i)));
    const Index r = static_cast<Index>(level_rows[i]);
    const nb::object A = attribute(level, "A"), b = attribute(level, "b");
    const nb::object w = attribute(level, "weight");
    if (!A.is_valid() || !b.is_valid() || !w.is_valid()) return nb::none();
    PyArrayObject* a = exact(A.ptr(), r, N);
    PyArrayObject* bv = exact(b.ptr(), -1, r);
    if (a == nullptr || bv == nullptr) return nb::none();
    const double weight = PyFloat_AsDouble(w.ptr());
    if (weight == -1.0 && PyErr_Occurred()) {
      PyErr_Clear();
      return nb::none();
    }
    if (!(weight >= 0.0 && weight < std::numeric_limits<double>::infinity())) return nb::none();
    PyTuple_SET_ITEM(weights, static_cast<Py_ssize_t>(i), PyFloat_FromDouble(weight));
    if (!copy_finite(a, r, N, prod + row * N, N) || !copy_finite(bv, -1, r, rhs + row, 1))
      return nb::none();
    row += r;
  }

  const nb::object E = attribute(problem, "E"), e = attribute(problem, "e");
  const nb::object C = attribute(problem, "C");
  if (!E.is_valid() || !e.is_valid() || !C.is_valid()) return nb::none();
  if (!(E.is_none() && e.is_none() && k == 0)) {
    PyArrayObject* Ea = exact(E.ptr(), k, N);
    PyArrayObject* ea = exact(e.ptr(), -1, k);
    if (Ea == nullptr || ea == nullptr) return nb::none();
    if (!copy_finite(Ea, k, N, prod, N) || !copy_finite(ea, -1, k, rhs, 1)) return nb::none();
  }
  if (!(C.is_none() && p == 0)) {
    PyArrayObject* Ca = exact(C.ptr(), p, N);
    if (Ca == nullptr || !copy_finite(Ca, p, N, prod + n_rows * N, N)) return nb::none();
  }
  // the limits: l, u over the first p entries, lb, ub over the last N (∓inf when absent)
  const char* names[4] = {"l", "u", "lb", "ub"};
  for (int j = 0; j < 4; ++j) {
    const nb::object value = attribute(problem, names[j]);
    if (!value.is_valid()) return nb::none();
    const Index size = j < 2 ? p : N;
    double* to = (j % 2 == 0 ? lo : hi) + (j < 2 ? 0 : p);
    if (value.is_none()) {
      const double fill = j % 2 == 0 ? -std::numeric_limits<double>::infinity()
                                     : std::numeric_limits<double>::infinity();
      for (Index i = 0; i < size; ++i) to[i] = fill;
      continue;
    }
    PyArrayObject* arr = exact(value.ptr(), -1, size);
    if (arr == nullptr) return nb::none();
    copy_finite(arr, -1, size, to, 1);  // (±inf allowed here; NaN fails the test below)
  }
  if (!names_fit(attribute(problem, "ineq_names"), p) ||
      !names_fit(attribute(problem, "bound_names"), N))
    return nb::none();
  // every lower limit ≤ its upper one (NaN fails the comparison), none +inf below, −inf above
  const double inf = std::numeric_limits<double>::infinity();
  for (Index i = 0; i < p + N; ++i)
    if (!(lo[i] <= hi[i]) || lo[i] == inf || hi[i] == -inf) return nb::none();
  return out;
}

// The same checks on a stack's own numbers, where they are (a problem the stack owns: its
// arrays are the stack's views): the rows [E; A_1; …; A_L; C] (``products``' first rows, as many
// as ``rhs`` has entries plus ``n_ineq``) and ``rhs`` finite, and the limits as fill_stack
// checks them. The identity block of G0 is the stack's own constant.
bool check_stack(handle products_, handle rhs_, handle limits_, std::int64_t n_ineq) {
  PyArrayObject* P = nv::float_array(products_, 2, "products");
  const Index N = static_cast<Index>(PyArray_DIMS(P)[1]);
  const Index n_rows = static_cast<Index>(PyArray_SIZE(nv::float_array(rhs_, 1, "rhs")));
  const Index p = static_cast<Index>(n_ineq);
  const Index rows = static_cast<Index>(PyArray_DIMS(P)[0]);
  if (p < 0 || n_rows + p + N != rows)
    throw nb::value_error("check_stack: products must have the stack's rows");
  const double* prod = nv::out_data(products_, rows * N, "products");
  const double* rhs = nv::out_data(rhs_, n_rows, "rhs");
  const double* lim = nv::out_data(limits_, 2 * (p + N), "limits");
  bool finite = true;
  for (Index i = 0; i < (n_rows + p) * N; ++i) finite &= std::isfinite(prod[i]);
  for (Index i = 0; i < n_rows; ++i) finite &= std::isfinite(rhs[i]);
  if (!finite) return false;
  const double inf = std::numeric_limits<double>::infinity();
  const double *lo = lim, *hi = lim + p + N;
  for (Index i = 0; i < p + N; ++i)
    if (!(lo[i] <= hi[i]) || lo[i] == inf || hi[i] == -inf) return false;
  return true;
}

}  // namespace

NB_MODULE(_guard, m) {
  nv::import_numpy();
  m.doc() = "The QP layer's input guard on its common case (see hqp_hybrid.qp.guards).";
  m.def("fill_stack", &fill_stack, nb::arg("problem"), nb::arg("products"), nb::arg("rhs"),
        nb::arg("limits"), nb::arg("n_eq"), nb::arg("n_ineq"), nb::arg("level_rows"),
        "The problem copied into a solver's stack: the levels' weights, or None (the full "
        "path decides).");
  m.def("check_stack", &check_stack, nb::arg("products"), nb::arg("rhs"), nb::arg("limits"),
        nb::arg("n_ineq"),
        "Whether the numbers of a stack's own problem pass fill_stack's checks where they are.");
}
