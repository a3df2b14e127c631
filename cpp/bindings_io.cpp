// Bindings of the pose-graph reader (cpp/g2o_reader.hpp): bytes in, numpy arrays out.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <cmath>
#include <initializer_list>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "bindings_arrays.hpp"
#include "g2o_reader.hpp"

namespace nb = nanobind;

namespace {

using shonan::bindings::to_numpy;

nb::dict records_to_dict(shonan::g2o::Records&& r) {
  const std::size_t m = r.edge_line.size(), nv = r.vertex_line.size(), nf = r.fix_line.size();
  const std::size_t d = r.d, k = r.d == 2 ? 3 : 6;
  nb::dict out;
  out["d"] = r.d;
  out["error_line"] = r.error_line;
  out["error"] = r.error;
  out["edge_ids"] = to_numpy(std::move(r.edge_ids), {m, 2});
  out["edge_line"] = to_numpy(std::move(r.edge_line), {m});
  out["edge_rotation"] = to_numpy(std::move(r.edge_rotation), {m, d, d});
  out["edge_translation"] = to_numpy(std::move(r.edge_translation), {m, d});
  out["edge_information"] = to_numpy(std::move(r.edge_information), {m, k, k});
  out["edge_quaternion_norm"] = to_numpy(std::move(r.edge_quaternion_norm), {m});
  out["edge_has_information"] = to_numpy(std::move(r.edge_has_information), {m});
  out["vertex_id"] = to_numpy(std::move(r.vertex_id), {nv});
  out["vertex_line"] = to_numpy(std::move(r.vertex_line), {nv});
  out["vertex_rotation"] = to_numpy(std::move(r.vertex_rotation), {nv, d, d});
  out["vertex_translation"] = to_numpy(std::move(r.vertex_translation), {nv, d});
  out["fix_id"] = to_numpy(std::move(r.fix_id), {nf});
  out["fix_line"] = to_numpy(std::move(r.fix_line), {nf});
  return out;
}

using Blocks = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using Quaternions = nb::ndarray<const double, nb::shape<-1, 4>, nb::c_contig, nb::device::cpu>;

}  // namespace

void bind_io(nb::module_& m) {
  m.attr("G2O_QUATERNION_TOLERANCE") = shonan::g2o::kQuaternionTolerance;

  m.def("parse_g2o", [](nb::bytes text) {
        const std::string_view view(text.c_str(), text.size());
        shonan::g2o::Records records;
        bool signalled = false;
        {
          nb::gil_scoped_release release;  // bytes are immutable
          records = shonan::g2o::parse(view, [&signalled] {
            nb::gil_scoped_acquire acquire;  // Python's signal handlers run here (main thread)
            signalled = PyErr_CheckSignals() != 0;
            return signalled;
          });
        }
        if (signalled) throw nb::python_error();  // e.g. KeyboardInterrupt
        return records_to_dict(std::move(records));
      }, nb::arg("text"),
      "Read pose-graph text (bytes) into a dict: d, error_line and error ('' when every line\n"
      "parsed; the records before the malformed line are kept) and numpy arrays: edge_ids\n"
      "(m, 2), edge_line, edge_rotation (m, d, d), edge_translation (m, d), edge_information\n"
      "(m, k, k) in GTSAM order, edge_quaternion_norm (NaN without a quaternion),\n"
      "edge_has_information, vertex_id, vertex_line, vertex_rotation, vertex_translation,\n"
      "fix_id, fix_line. Signals are checked every 65536 lines: Ctrl-C raises\n"
      "KeyboardInterrupt within milliseconds.");

  m.def("quaternion_rotations", [](Quaternions q) {
        const std::size_t n = q.shape(0);
        std::vector<double> R(9 * n);
        for (std::size_t k = 0; k < n; ++k) {
          const double* a = q.data() + 4 * k;
          const double norm = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + a[3] * a[3]);
          if (!std::isfinite(norm) || norm == 0)
            throw std::invalid_argument("quaternion " + std::to_string(k) +
                                        " must be finite and non-zero");
          const double unit[4] = {a[0] / norm, a[1] / norm, a[2] / norm, a[3] / norm};
          shonan::g2o::quaternion_rotation(unit, R.data() + 9 * k);
        }
        return to_numpy(std::move(R), {n, 3, 3});
      }, nb::arg("q"),
      "Rotation matrices (n, 3, 3) of quaternions (n, 4) (x, y, z, w), each normalized first\n"
      "(the g2o reader's conversion); ValueError for a zero or non-finite quaternion.");

  m.def("rotation_precision", [](Blocks blocks) {
        const std::size_t n = blocks.shape(0), r = blocks.shape(1);
        if (blocks.shape(2) != r || (r != 1 && r != 3))
          throw std::invalid_argument("blocks must be (m, 1, 1) or (m, 3, 3)");
        std::vector<double> kappa(n);
        for (std::size_t e = 0; e < n; ++e) {
          const double* a = blocks.data() + e * r * r;
          for (std::size_t q = 0; q < r * r; ++q)
            if (!std::isfinite(a[q])) throw std::invalid_argument("blocks must be finite");
          for (std::size_t i = 0; i < r; ++i)
            for (std::size_t j = 0; j < i; ++j)
              if (a[i * r + j] != a[j * r + i]) throw std::invalid_argument("blocks must be symmetric");
          kappa[e] = shonan::g2o::rotation_precision(a, static_cast<int>(r));
        }
        return to_numpy(std::move(kappa), {n});
      }, nb::arg("blocks"),
      "kappa = r / tr(A^-1) of each symmetric block A of (m, r, r), r = 1 or 3; NaN where A is\n"
      "not numerically positive definite (the reader's test of rotation information).");
}
