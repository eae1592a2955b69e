// numpy arrays in and out of the compiled modules, through numpy's own C API.
//
// nanobind's ndarray and Eigen casters cost about 0.7 µs per array argument and 3 µs per
// returned array here; reading the array header through numpy's C API costs a few dozen ns.
// On a tick that passes two dozen small arrays, that difference is most of the call.
//
// Include this header from one source file per module only (it defines numpy's API table for
// that module), and call import_numpy() first thing in NB_MODULE.
#pragma once

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <nanobind/nanobind.h>
#include <numpy/arrayobject.h>

#include <Eigen/Dense>

#include <optional>
#include <string>
#include <utility>

namespace numpy_views {

namespace nb = nanobind;
using Eigen::Index;
using Strides = Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>;
using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using MatrixView = Eigen::Map<const RowMajor, 0, Strides>;
using VectorView = Eigen::Map<const Eigen::VectorXd, 0, Eigen::InnerStride<Eigen::Dynamic>>;
using MatrixOut = Eigen::Map<RowMajor>;
using VectorOut = Eigen::Map<Eigen::VectorXd>;

inline void import_numpy() {
  if (_import_array() < 0) throw nb::python_error();
}

// The float64 ndarray behind `obj` with `ndim` dimensions (-1: any); TypeError naming `name`
// otherwise.
inline PyArrayObject* float_array(nb::handle obj, int ndim, const char* name) {
  PyObject* o = obj.ptr();
  PyArrayObject* a = reinterpret_cast<PyArrayObject*>(o);
  if (!PyArray_Check(o) || PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISALIGNED(a) ||
      (ndim >= 0 && PyArray_NDIM(a) != ndim))
    throw nb::type_error((std::string(name) + " must be an aligned float64 array" +
                          (ndim >= 0 ? " with " + std::to_string(ndim) + " dimension(s)" : ""))
                             .c_str());
  return a;
}

inline Index stride_of(PyArrayObject* a, int axis, const char* name) {
  const npy_intp bytes = PyArray_STRIDES(a)[axis];
  if (bytes % static_cast<npy_intp>(sizeof(double)) != 0)
    throw nb::value_error((std::string(name) + ": strides must be whole float64s").c_str());
  return static_cast<Index>(bytes / static_cast<npy_intp>(sizeof(double)));
}

// A read-only view of a 1-D float64 array (any stride) of `size` entries (-1: any).
inline VectorView vector(nb::handle obj, Index size, const char* name) {
  PyArrayObject* a = float_array(obj, 1, name);
  const Index n = static_cast<Index>(PyArray_DIMS(a)[0]);
  if (size >= 0 && n != size)
    throw nb::value_error((std::string(name) + " must have " + std::to_string(size) +
                           " entries, got " + std::to_string(n))
                              .c_str());
  return VectorView(static_cast<const double*>(PyArray_DATA(a)), n,
                    Eigen::InnerStride<Eigen::Dynamic>(stride_of(a, 0, name)));
}

// A read-only view of a 2-D float64 array (any strides), rows × cols (-1: any).
inline MatrixView matrix(nb::handle obj, Index rows, Index cols, const char* name) {
  PyArrayObject* a = float_array(obj, 2, name);
  const Index r = static_cast<Index>(PyArray_DIMS(a)[0]);
  const Index c = static_cast<Index>(PyArray_DIMS(a)[1]);
  if ((rows >= 0 && r != rows) || (cols >= 0 && c != cols))
    throw nb::value_error((std::string(name) + " must be " + std::to_string(rows) + "x" +
                           std::to_string(cols) + ", got " + std::to_string(r) + "x" +
                           std::to_string(c))
                              .c_str());
  return MatrixView(static_cast<const double*>(PyArray_DATA(a)), r, c,
                    Strides(stride_of(a, 0, name), stride_of(a, 1, name)));
}

// A writable view of a C-contiguous float64 array with `size` entries in all (any shape).
inline double* out_data(nb::handle obj, Index size, const char* name) {
  PyArrayObject* a = float_array(obj, -1, name);
  if (!PyArray_IS_C_CONTIGUOUS(a) || !PyArray_ISWRITEABLE(a))
    throw nb::type_error((std::string(name) + " must be a writable C-contiguous array").c_str());
  if (static_cast<Index>(PyArray_SIZE(a)) != size)
    throw nb::value_error((std::string(name) + " must have " + std::to_string(size) +
                           " entries, got " + std::to_string(PyArray_SIZE(a)))
                              .c_str());
  return static_cast<double*>(PyArray_DATA(a));
}

// A writable rows × cols view of a C-contiguous float64 array (written in place).
inline MatrixOut out_matrix(nb::handle obj, Index rows, Index cols, const char* name) {
  return MatrixOut(out_data(obj, rows * cols, name), rows, cols);
}

// A writable view of a C-contiguous float64 array of `size` entries (written in place).
inline VectorOut out_vector(nb::handle obj, Index size, const char* name) {
  return VectorOut(out_data(obj, size, name), size);
}

inline std::optional<VectorView> optional_vector(nb::handle obj, Index size, const char* name) {
  if (obj.is_none()) return std::nullopt;
  return vector(obj, size, name);
}

inline std::optional<MatrixView> optional_matrix(nb::handle obj, Index rows, Index cols,
                                                 const char* name) {
  if (obj.is_none()) return std::nullopt;
  return matrix(obj, rows, cols, name);
}

// The entries of a 1-D array of numpy type `type` (C type T, e.g. NPY_INT64 and std::int64_t,
// NPY_BOOL and bool), contiguous; TypeError naming `name` otherwise.
template <class T>
std::pair<const T*, Index> typed_vector(nb::handle obj, int type, const char* name) {
  PyObject* o = obj.ptr();
  if (!PyArray_Check(o)) throw nb::type_error((std::string(name) + " must be an array").c_str());
  PyArrayObject* a = reinterpret_cast<PyArrayObject*>(o);
  if (PyArray_TYPE(a) != type || PyArray_NDIM(a) != 1 || !PyArray_IS_C_CONTIGUOUS(a) ||
      !PyArray_ISALIGNED(a) || PyArray_ITEMSIZE(a) != static_cast<npy_intp>(sizeof(T)))
    throw nb::type_error(
        (std::string(name) + " must be a contiguous 1-D array of the expected dtype").c_str());
  return {static_cast<const T*>(PyArray_DATA(a)), static_cast<Index>(PyArray_DIMS(a)[0])};
}

// A new 1-D array of `n` entries of numpy type `type` (C type T), and its data.
template <class T>
std::pair<nb::object, T*> new_typed_vector(Index n, int type) {
  npy_intp dims[1] = {static_cast<npy_intp>(n)};
  PyObject* out = PyArray_SimpleNew(1, dims, type);
  if (out == nullptr) throw nb::python_error();
  return {nb::steal(out), static_cast<T*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(out)))};
}

// A new C-contiguous float64 array of `n` entries, and a writable view of it.
inline std::pair<nb::object, VectorOut> new_vector(Index n) {
  npy_intp dims[1] = {static_cast<npy_intp>(n)};
  PyObject* out = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
  if (out == nullptr) throw nb::python_error();
  double* data = static_cast<double*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(out)));
  return {nb::steal(out), VectorOut(data, n)};
}

// A new C-contiguous float64 array of rows × cols, and a writable view of it.
inline std::pair<nb::object, MatrixOut> new_matrix(Index rows, Index cols) {
  npy_intp dims[2] = {static_cast<npy_intp>(rows), static_cast<npy_intp>(cols)};
  PyObject* out = PyArray_SimpleNew(2, dims, NPY_DOUBLE);
  if (out == nullptr) throw nb::python_error();
  double* data = static_cast<double*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(out)));
  return {nb::steal(out), MatrixOut(data, rows, cols)};
}

// The upper Cholesky factor U of the symmetric matrix M (M = Uᵀ U, zeros below the diagonal,
// Eigen's LLT) as a new read-only array, or None when M is not positive definite: the tick's
// factor, shared read-only by the laws and QP-D's posture level.
template <class Matrix>
nb::object upper_cholesky(const Matrix& M) {
  Eigen::LLT<Eigen::MatrixXd> llt(M);
  if (llt.info() != Eigen::Success) return nb::none();
  auto [obj, U] = new_matrix(M.rows(), M.cols());
  U = llt.matrixU();
  PyArray_CLEARFLAGS(reinterpret_cast<PyArrayObject*>(obj.ptr()), NPY_ARRAY_WRITEABLE);
  return obj;
}

}  // namespace numpy_views
