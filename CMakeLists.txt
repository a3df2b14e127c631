cmake_minimum_required(VERSION 3.18)
project(shonan_gtsam LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.9 COMPONENTS Interpreter Development.Module REQUIRED)

# nanobind and Eigen both come from PyPI (build requirements in pyproject.toml).
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
execute_process(COMMAND "${Python_EXECUTABLE}" -c
                "import cmeel.consts, pathlib, cmeel; print(pathlib.Path(cmeel.__file__).parents[1] / cmeel.consts.CMEEL_PREFIX)"
                OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE CMEEL_PREFIX)
find_package(nanobind CONFIG REQUIRED)
find_path(EIGEN3_INCLUDE_DIR Eigen/Dense PATHS "${CMEEL_PREFIX}/include/eigen3" NO_DEFAULT_PATH)
if(NOT EIGEN3_INCLUDE_DIR)
  message(FATAL_ERROR "Eigen headers not found under ${CMEEL_PREFIX} (build requirement cmeel-eigen)")
endif()

# METIS (nested dissection) from PyPI's cmeel-metis, a shared library also needed at run time:
# found there through an rpath to the cmeel prefix beside the installed package. GKlib is
# linked directly because libmetis's own runpath is broken ("$$ORIGIN").
find_path(METIS_INCLUDE_DIR metis.h PATHS "${CMEEL_PREFIX}/include" NO_DEFAULT_PATH)
find_library(METIS_LIBRARY metis PATHS "${CMEEL_PREFIX}/lib" NO_DEFAULT_PATH)
find_library(GKLIB_LIBRARY GKlib PATHS "${CMEEL_PREFIX}/lib" NO_DEFAULT_PATH)
if(NOT METIS_INCLUDE_DIR OR NOT METIS_LIBRARY OR NOT GKLIB_LIBRARY)
  message(FATAL_ERROR "METIS not found under ${CMEEL_PREFIX} (build requirement cmeel-metis)")
endif()

nanobind_add_module(_core NB_STATIC NOMINSIZE cpp/bindings.cpp cpp/bindings_averaging.cpp
                    cpp/bindings_cholesky.cpp
                    cpp/bindings_level.cpp cpp/bindings_poses.cpp cpp/bindings_io.cpp)  # -O3, not -Os
target_include_directories(_core PRIVATE "${EIGEN3_INCLUDE_DIR}" "${METIS_INCLUDE_DIR}" cpp)
target_link_options(_core PRIVATE "LINKER:--no-as-needed")
target_link_libraries(_core PRIVATE "${GKLIB_LIBRARY}" "${METIS_LIBRARY}")
set_target_properties(_core PROPERTIES INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib")
target_compile_definitions(_core PRIVATE EIGEN_MPL2_ONLY)
# The package is compiled on the machine that runs it (pip install from source), so its dense
# kernels (the supernodal Cholesky's fronts above all) may use that CPU's vector units: about
# 3x faster factorizations measured with AVX-512. -DSHONAN_NATIVE_ARCH=OFF builds portable
# code. Contraction to FMA stays off on every build: cpp/margin.hpp's error-free
# transformations (TwoSum, TwoProduct) must not be fused by the compiler, their exactness is
# what makes the certificate's margin rigorous.
option(SHONAN_NATIVE_ARCH "Optimize for the building machine's CPU (-march=native)" ON)
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag("-march=native" SHONAN_HAS_MARCH_NATIVE)
if(SHONAN_NATIVE_ARCH AND SHONAN_HAS_MARCH_NATIVE)
  target_compile_options(_core PRIVATE -march=native)
endif()
target_compile_options(_core PRIVATE -ffp-contract=off)
# AddressSanitizer + UndefinedBehaviorSanitizer build (README.md, "Sanitizers"): any finding
# aborts the process, so a clean test run means no finding. nonnull-attribute is left out:
# nanobind's Eigen caster (eigen/dense.h) memcpys 0 bytes from the null data pointer of an
# empty array, which that check reports.
option(SHONAN_SANITIZE "Build _core with -fsanitize=address,undefined" OFF)
if(SHONAN_SANITIZE)
  set(SANITIZE_FLAGS -fsanitize=address,undefined -fno-sanitize=nonnull-attribute
      -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g)
  target_compile_options(_core PRIVATE ${SANITIZE_FLAGS})
  target_link_options(_core PRIVATE ${SANITIZE_FLAGS})
endif()
# C++ unit tests (cpp/tests), off for the package's build: cmake -DSHONAN_BUILD_TESTS=ON, then
# ctest (tests/test_cpp.py builds and runs them).
option(SHONAN_BUILD_TESTS "Build the C++ unit tests" OFF)
if(SHONAN_BUILD_TESTS)
  enable_testing()
  add_executable(test_core cpp/tests/test_core.cpp)
  target_include_directories(test_core PRIVATE "${EIGEN3_INCLUDE_DIR}" cpp)
  target_compile_definitions(test_core PRIVATE EIGEN_MPL2_ONLY)
  add_test(NAME test_core COMMAND test_core)
endif()
install(TARGETS _core LIBRARY DESTINATION shonan_gtsam)
