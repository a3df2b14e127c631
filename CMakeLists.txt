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

nanobind_add_module(_core NB_STATIC NOMINSIZE cpp/bindings.cpp cpp/bindings_averaging.cpp)  # -O3, not -Os
target_include_directories(_core PRIVATE "${EIGEN3_INCLUDE_DIR}" cpp)
target_compile_definitions(_core PRIVATE EIGEN_MPL2_ONLY)
# cpp/margin.hpp's error-free transformations (TwoSum, TwoProduct) must not be fused into
# FMAs by the compiler: their exactness is what makes the certificate's margin rigorous.
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(_core PRIVATE -ffp-contract=off)
endif()
install(TARGETS _core LIBRARY DESTINATION shonan_gtsam)
