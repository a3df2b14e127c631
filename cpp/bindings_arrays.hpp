// Array types and helpers shared by the bindings (cpp/bindings*.cpp): C-contiguous float64 /
// int64 inputs, column-major matrix views, shape messages, numpy outputs that own their
// buffers.
#pragma once
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstdint>
#include <initializer_list>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace shonan::bindings {

namespace nb = nanobind;

using EdgeArray = nb::ndarray<const std::int64_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Array1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Array2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Array3 = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using Numpy = nb::ndarray<nb::numpy, double, nb::c_contig>;
// A read-only column-major float64 matrix from numpy, viewed without a copy (nanobind
// converts arrays of another layout or dtype first).
using MatrixArg = nb::ndarray<const double, nb::ndim<2>, nb::f_contig, nb::device::cpu>;

inline std::string shape_text(std::initializer_list<std::size_t> dims) {
  std::string s = "(";
  for (std::size_t v : dims) s += std::to_string(v) + ", ";
  s.resize(s.size() - 2);
  return s + ")";
}

// Q must be a stack (n, p, p) for the solver's n and p.
inline void check_stack(const Array3& Q, std::size_t n, std::size_t p, const char* name) {
  if (Q.shape(0) != n || Q.shape(1) != p || Q.shape(2) != p)
    throw std::invalid_argument(std::string(name) + " must have shape " + shape_text({n, p, p}) +
                                ", got " + shape_text({Q.shape(0), Q.shape(1), Q.shape(2)}));
}

// Storage with a valid data pointer even when empty (numpy needs one).
template <class T>
void ensure_storage(std::vector<T>& values) {
  if (values.empty()) values.reserve(1);
}
template <class Other>
void ensure_storage(Other&) {}

// A numpy array owning `values` (moved: a std::vector or an Eigen matrix), with the given
// shape and the element type of the storage.
template <class Owned>
auto to_numpy(Owned&& values, std::initializer_list<std::size_t> shape) {
  using Stored = std::decay_t<Owned>;
  using T = std::remove_cv_t<std::remove_pointer_t<decltype(std::declval<Stored&>().data())>>;
  auto* owned = new Stored(std::forward<Owned>(values));
  ensure_storage(*owned);
  nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<Stored*>(p); });
  return nb::ndarray<nb::numpy, T, nb::c_contig>(owned->data(), shape.size(), shape.begin(),
                                                  owner);
}

}  // namespace shonan::bindings
