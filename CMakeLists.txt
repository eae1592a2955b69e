# The compiled part of hqp_hybrid: the working-set certificate of the QP layer.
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

if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

nanobind_add_module(_certificate NB_STATIC cpp/certificate.cpp)
target_compile_features(_certificate PRIVATE cxx_std_17)
target_include_directories(_certificate SYSTEM PRIVATE "${EIGEN_INCLUDE_DIR}")
target_compile_definitions(_certificate PRIVATE EIGEN_MPL2_ONLY)
install(TARGETS _certificate LIBRARY DESTINATION hqp_hybrid/qp)
