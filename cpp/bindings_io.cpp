// Bindings of the pose-graph tokenizer (cpp/g2o_reader.hpp): bytes in, numpy arrays out.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <initializer_list>
#include <utility>

#include "g2o_reader.hpp"

namespace nb = nanobind;

namespace {

// A numpy array that owns the vector's storage (no copy).
template <class T>
nb::object to_numpy(std::vector<T>&& values, std::initializer_list<std::size_t> shape) {
  auto* owned = new std::vector<T>(std::move(values));
  if (owned->empty()) owned->reserve(1);  // a valid data pointer for empty arrays
  nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
  return nb::cast(nb::ndarray<nb::numpy, T>(owned->data(), shape.size(), shape.begin(), owner));
}

nb::dict records_to_dict(shonan::g2o::Records&& r) {
  using shonan::g2o::kEdgeWidth;
  using shonan::g2o::kVertexWidth;
  const std::size_t m = r.edge_line.size(), nv = r.vertex_line.size(), nf = r.fix_line.size();
  nb::dict out;
  out["d"] = r.d;
  out["error_line"] = r.error_line;
  out["error"] = r.error;
  out["edge_tag"] = to_numpy(std::move(r.edge_tag), {m});
  out["edge_has_information"] = to_numpy(std::move(r.edge_has_information), {m});
  out["edge_ids"] = to_numpy(std::move(r.edge_ids), {m, 2});
  out["edge_line"] = to_numpy(std::move(r.edge_line), {m});
  out["edge_values"] = to_numpy(std::move(r.edge_values), {m, std::size_t(kEdgeWidth)});
  out["vertex_tag"] = to_numpy(std::move(r.vertex_tag), {nv});
  out["vertex_id"] = to_numpy(std::move(r.vertex_id), {nv});
  out["vertex_line"] = to_numpy(std::move(r.vertex_line), {nv});
  out["vertex_values"] = to_numpy(std::move(r.vertex_values), {nv, std::size_t(kVertexWidth)});
  out["fix_id"] = to_numpy(std::move(r.fix_id), {nf});
  out["fix_line"] = to_numpy(std::move(r.fix_line), {nf});
  return out;
}

}  // namespace

void bind_io(nb::module_& m) {
  nb::list tags;
  for (const auto& spec : shonan::g2o::kTags)
    tags.append(nb::make_tuple(nb::str(spec.name.data(), spec.name.size()), spec.ids, spec.pose,
                               spec.information));
  m.attr("G2O_TAGS") = nb::tuple(tags);

  m.def("parse_g2o", [](nb::bytes text) {
        const std::string_view view(text.c_str(), text.size());
        shonan::g2o::Records records;
        {
          nb::gil_scoped_release release;  // bytes are immutable
          records = shonan::g2o::parse(view);
        }
        return records_to_dict(std::move(records));
      }, nb::arg("text"),
      "Tokenize pose-graph text (bytes) into records: a dict of d, error_line, error ('' when\n"
      "every line parsed) and numpy arrays edge_tag (codes into G2O_TAGS), edge_has_information,\n"
      "edge_ids (m, 2), edge_line, edge_values (m, 28: pose then information, NaN-padded),\n"
      "vertex_tag, vertex_id, vertex_line, vertex_values (nv, 7), fix_id, fix_line.");
}
