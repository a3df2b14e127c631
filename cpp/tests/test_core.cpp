// C++ unit tests of the header-only SO(p) algebra (cpp/so.hpp), without Python: built with
// -DSHONAN_BUILD_TESTS=ON and run by ctest (tests/test_cpp.py does both). Exit status: the
// number of failed checks.
#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <set>
#include <utility>

#include "so.hpp"

namespace {

int failures = 0;

void check(bool ok, const char* what) {
  if (!ok) {
    std::printf("FAILED: %s\n", what);
    ++failures;
  }
}

using Mat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

// so_generators(p): p(p-1)/2 generators, one per unordered pair of distinct indices, so
// Hat(xi) is antisymmetric with xi's entries each once above or below the diagonal.
void generators_span_so_p() {
  for (int p = 2; p <= 6; ++p) {
    const auto gens = shonan::so_generators(p);
    std::set<std::pair<int, int>> pairs;
    for (const auto& g : gens) pairs.insert({std::min(g.row, g.col), std::max(g.row, g.col)});
    check(static_cast<int>(gens.size()) == shonan::so_dim(p), "so_generators(p) has p(p-1)/2");
    check(pairs.size() == gens.size(), "each generator fills its own pair of entries");
    const shonan::Vector xi = shonan::Vector::LinSpaced(shonan::so_dim(p), 1.0, 2.0);
    const shonan::Matrix X = shonan::so_hat(xi, p);
    check((X + X.transpose()).isZero(0.0), "Hat(xi) is antisymmetric");
    check(std::abs(X.squaredNorm() - 2.0 * xi.squaredNorm()) < 1e-12,
          "||Hat(xi)||_F^2 = 2 ||xi||^2");
  }
}

// polar_rotation3: the rotation of a positive multiple of a rotation, and no answer for a
// reflection (det M < 0).
void polar_factor_of_a_scaled_rotation() {
  const Mat3 R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Mat3 M = 2.5 * R;
  Mat3 out = Mat3::Zero();
  check(shonan::polar_rotation3(M.data(), out.data()), "polar_rotation3 settles on 2.5 R");
  check((out - R).cwiseAbs().maxCoeff() < 1e-14, "polar_rotation3(2.5 R) = R");
  const Mat3 reflection = -R;
  check(!shonan::polar_rotation3(reflection.data(), out.data()), "a reflection has no answer");
}

}  // namespace

int main() {
  generators_span_so_p();
  polar_factor_of_a_scaled_rotation();
  std::printf("%d failed\n", failures);
  return failures;
}
