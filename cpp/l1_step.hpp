// The residual pass of tangent-space L1 rotation averaging (Chatterjee & Govindu, ICCV 2013,
// Sec. 3-4; shonan_gtsam.robust.l1_rotations) on unit quaternions in (x, y, z, w) order.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>

namespace shonan {

// Hamilton product p q of quaternions (x, y, z, w), each sum formed left to right.
inline void quaternion_product(const double* p, const double* q, double* out) {
  const double a = p[0], b = p[1], c = p[2], w = p[3];
  const double x = q[0], y = q[1], z = q[2], v = q[3];
  out[0] = w * x + v * a + b * z - c * y;
  out[1] = w * y + v * b + c * x - a * z;
  out[2] = w * z + v * c + a * y - b * x;
  out[3] = w * v - a * x - b * y - c * z;
}

// For each edge e = (i, j) the world-frame residual b_e = log(q_i m_e q_j^*) (a rotation
// vector of angle theta_e = 2 atan2(|v|, |w|) in [0, pi], either sign of the quaternion), its
// weight w_e = kappa_e / max(theta_e, delta), and rhs = -A^T diag(w) b (A the (m, n) incidence,
// +1 at i, -1 at j): rhs_i -= w_e b_e, rhs_j += w_e b_e, in edge order. rhs (n, 3) is zero on
// entry.
inline void l1_residuals(std::int64_t m, const std::int64_t* edges, const double* measured,
                         const double* q, const double* kappa, double delta, double* weight,
                         double* rhs) {
  for (std::int64_t e = 0; e < m; ++e) {
    const std::int64_t i = edges[2 * e], j = edges[2 * e + 1];
    double left[4], r[4];
    quaternion_product(q + 4 * i, measured + 4 * e, left);
    const double conjugate[4] = {-q[4 * j], -q[4 * j + 1], -q[4 * j + 2], q[4 * j + 3]};
    quaternion_product(left, conjugate, r);
    const double sine = std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
    const double theta = 2 * std::atan2(sine, std::abs(r[3]));
    const double scale = (r[3] < 0 ? -1.0 : 1.0) * (sine > 0 ? theta / sine : 2.0);
    const double w = kappa[e] / std::max(theta, delta);
    weight[e] = w;
    for (int k = 0; k < 3; ++k) {
      const double wb = w * (r[k] * scale);
      rhs[3 * i + k] -= wb;
      rhs[3 * j + k] += wb;
    }
  }
}

}  // namespace shonan
