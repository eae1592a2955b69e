# The compiled parts of hqp_hybrid: the QP layer's input guard, working-set certificate and call
# of DAQP's hierarchical mode, the arithmetic of a tick (references, laws, QP-D's rows) and its
# pinocchio pass.
cmake_minimum_required(VERSION 3.18...3.31)
project(hqp_hybrid LANGUAGES CXX)

find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

# Eigen's headers from the cmeel-eigen wheel (a build requirement).
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import os, sys; print(next(os.path.join(p, 'cmeel.prefix', 'include', 'eigen3') for p in sys.path if os.path.isfile(os.path.join(p, 'cmeel.prefix', 'include', 'eigen3', 'Eigen', 'Dense'))))"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE EIGEN_INCLUDE_DIR
  RESULT_VARIABLE eigen_found)
if(NOT eigen_found EQUAL 0)
  message(FATAL_ERROR "Eigen's headers not found (the cmeel-eigen wheel provides them)")
endif()

# pinocchio's and Boost's headers from the libpinocchio and cmeel-boost wheels (build
# requirements): the tick's pinocchio pass instantiates pinocchio's templates itself.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import os, sys; print(next(os.path.join(p, 'cmeel.prefix', 'include') for p in sys.path if os.path.isfile(os.path.join(p, 'cmeel.prefix', 'include', 'pinocchio', 'fwd.hpp')) and os.path.isfile(os.path.join(p, 'cmeel.prefix', 'include', 'boost', 'variant.hpp'))))"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE PINOCCHIO_INCLUDE_DIR
  RESULT_VARIABLE pinocchio_found)
if(NOT pinocchio_found EQUAL 0)
  message(FATAL_ERROR "pinocchio's or Boost's headers not found (the libpinocchio wheel provides them)")
endif()

# numpy's C API headers (both modules read and make their arrays through it: cheaper per
# array than nanobind's casters).
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import numpy; print(numpy.get_include())"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE NUMPY_INCLUDE_DIR
  RESULT_VARIABLE numpy_found)
if(NOT numpy_found EQUAL 0)
  message(FATAL_ERROR "numpy's headers not found (numpy is a build requirement)")
endif()

if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# one nanobind module from one source, installed into a package folder; NOMINSIZE: nanobind
# otherwise compiles its modules with -Os, which took the certificate from 15 to 30 µs per call
# (Eigen's small factorisations) and the closed-form tick from 89-94 to 98-104 µs
function(hqp_module name source destination)
  nanobind_add_module(${name} NB_STATIC NOMINSIZE ${source})
  target_compile_features(${name} PRIVATE cxx_std_17)
  target_include_directories(${name} SYSTEM PRIVATE "${EIGEN_INCLUDE_DIR}" "${NUMPY_INCLUDE_DIR}")
  target_compile_definitions(${name} PRIVATE EIGEN_MPL2_ONLY)
  install(TARGETS ${name} LIBRARY DESTINATION ${destination})
endfunction()

hqp_module(_certificate cpp/certificate.cpp hqp_hybrid/qp)
hqp_module(_kernels cpp/kernels.cpp hqp_hybrid)
hqp_module(_native cpp/native.cpp hqp_hybrid/qp)
hqp_module(_guard cpp/guard.cpp hqp_hybrid/qp)
hqp_module(_dynamics cpp/dynamics.cpp hqp_hybrid)
target_include_directories(_dynamics SYSTEM PRIVATE "${PINOCCHIO_INCLUDE_DIR}")
