// Symmetric block-sparse matrices on a node graph, assembled directly in compressed sparse
// column form: the pattern of every edge's blocks, the connection Laplacian on it, and the
// positions of the diagonal blocks, so that C = L - BlockDiag(Lambda) and A - sigma I are
// copies of the values with n d^2 entries changed (no sparse sum, no new pattern).
//
// The pattern holds, for every node c, the full d x d block (c, c) and, for every edge
// (i, j), the full blocks (i, j) and (j, i), whatever their values: entries that cancel or
// vanish are stored as zeros, so every matrix of the graph shares one pattern (and one
// symbolic factorization). Row indices are sorted within each column.
#pragma once
#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace shonan::block_sparse {

// The node graph with self loops, by column: rows[ptr[c] .. ptr[c + 1]) are the sorted,
// distinct neighbours of c, c included.
struct NodeGraph {
  std::vector<std::int64_t> ptr, rows;

  std::int64_t nodes() const { return static_cast<std::int64_t>(ptr.size()) - 1; }
  std::int64_t degree(std::int64_t c) const { return ptr[c + 1] - ptr[c]; }
  // Index of row r within column c (r must be a neighbour of c).
  std::int64_t local(std::int64_t r, std::int64_t c) const {
    const auto first = rows.begin() + ptr[c], last = rows.begin() + ptr[c + 1];
    return std::lower_bound(first, last, r) - first;
  }
};

// edges: m pairs (i, j), row-major, 0 <= i, j < n.
inline NodeGraph node_graph(const std::int64_t* edges, std::size_t m, std::int64_t n) {
  if (n < 0) throw std::invalid_argument("the number of nodes must be nonnegative");
  std::vector<std::int64_t> count(n + 1, 1);
  count[0] = 0;
  for (std::size_t e = 0; e < 2 * m; ++e) {
    const std::int64_t v = edges[e];
    if (v < 0 || v >= n)
      throw std::invalid_argument("edge " + std::to_string(e / 2) + " names node " +
                                  std::to_string(v) + ", outside [0, " + std::to_string(n) + ")");
    ++count[v + 1];
  }
  std::vector<std::int64_t> start(n + 1, 0);
  for (std::int64_t c = 0; c < n; ++c) start[c + 1] = start[c] + count[c + 1];
  std::vector<std::int64_t> rows(start[n]), next(start.begin(), start.end() - 1);
  for (std::int64_t c = 0; c < n; ++c) rows[next[c]++] = c;
  for (std::size_t e = 0; e < m; ++e) {
    const std::int64_t i = edges[2 * e], j = edges[2 * e + 1];
    rows[next[j]++] = i;
    rows[next[i]++] = j;
  }
  NodeGraph g;
  g.ptr.assign(n + 1, 0);
  g.rows.reserve(rows.size());
  for (std::int64_t c = 0; c < n; ++c) {
    const auto first = rows.begin() + start[c], last = rows.begin() + start[c + 1];
    std::sort(first, last);
    g.rows.insert(g.rows.end(), first, std::unique(first, last));
    g.ptr[c + 1] = static_cast<std::int64_t>(g.rows.size());
  }
  return g;
}

// A CSC matrix of order n d on the node graph's blocks, values zero.
struct BlockMatrix {
  NodeGraph graph;
  std::int64_t d = 0;
  std::vector<std::int64_t> indptr, indices;
  std::vector<double> data;

  // Position in data of entry (row r d + t, column c d + s), for r a neighbour of c.
  std::int64_t at(std::int64_t r, std::int64_t t, std::int64_t c, std::int64_t s) const {
    return indptr[c * d + s] + graph.local(r, c) * d + t;
  }
};

inline BlockMatrix block_matrix(NodeGraph graph, std::int64_t d) {
  if (d < 1) throw std::invalid_argument("the block size must be positive");
  BlockMatrix A;
  const std::int64_t n = graph.nodes();
  A.d = d;
  A.indptr.assign(n * d + 1, 0);
  A.indices.resize(static_cast<std::size_t>(graph.rows.size() * d * d));
  for (std::int64_t c = 0; c < n; ++c) {
    const std::int64_t k = graph.degree(c);
    for (std::int64_t s = 0; s < d; ++s) {
      const std::int64_t first = d * d * graph.ptr[c] + s * k * d;
      A.indptr[c * d + s + 1] = first + k * d;
      for (std::int64_t q = 0; q < k; ++q)
        for (std::int64_t t = 0; t < d; ++t)
          A.indices[first + q * d + t] = graph.rows[graph.ptr[c] + q] * d + t;
    }
  }
  A.data.assign(A.indices.size(), 0.0);
  A.graph = std::move(graph);
  return A;
}

// The connection Laplacian L_ii = (sum of kappa over edges at i) I, L_ij = -kappa R_ij,
// L_ji = L_ij^T, summed over repeated edges in a fixed order (every (i, j) block in edge
// order, then every (j, i) block, then the degrees in edge order). R: m row-major d x d
// blocks.
inline BlockMatrix laplacian(const std::int64_t* edges, const double* R, const double* kappa,
                             std::size_t m, std::int64_t n, std::int64_t d) {
  BlockMatrix L = block_matrix(node_graph(edges, m, n), d);
  const std::int64_t dd = d * d;
  for (const bool transposed : {false, true})  // every (i, j) block, then every (j, i) block
    for (std::size_t e = 0; e < m; ++e) {
      const std::int64_t i = edges[2 * e], j = edges[2 * e + 1];
      const std::int64_t row = transposed ? j : i, col = transposed ? i : j;
      const double* block = R + e * dd;
      const std::int64_t q = L.graph.local(row, col);
      for (std::int64_t s = 0; s < d; ++s)
        for (std::int64_t t = 0; t < d; ++t)
          L.data[L.indptr[col * d + s] + q * d + t] +=
              -kappa[e] * (transposed ? block[s * d + t] : block[t * d + s]);
    }
  std::vector<double> degree(n, 0.0);
  for (std::size_t e = 0; e < m; ++e) {
    degree[edges[2 * e]] += kappa[e];
    degree[edges[2 * e + 1]] += kappa[e];
  }
  for (std::int64_t c = 0; c < n; ++c) {
    const std::int64_t q = L.graph.local(c, c);
    for (std::int64_t s = 0; s < d; ++s) L.data[L.indptr[c * d + s] + q * d + s] += degree[c];
  }
  return L;
}

// Positions in a CSC matrix (order n d, rows sorted within each column) of the entries of
// its n diagonal d x d blocks, block c's entry (t, s) at [c d^2 + t d + s]; -1 where the
// pattern lacks one.
template <class Index>
std::vector<std::int64_t> diagonal_block_positions(const Index* indptr, const Index* indices,
                                                   std::int64_t n, std::int64_t d) {
  std::vector<std::int64_t> out(static_cast<std::size_t>(n * d * d), -1);
  for (std::int64_t c = 0; c < n; ++c)
    for (std::int64_t s = 0; s < d; ++s) {
      const Index* first = indices + indptr[c * d + s];
      const Index* last = indices + indptr[c * d + s + 1];
      for (std::int64_t t = 0; t < d; ++t) {
        const Index row = static_cast<Index>(c * d + t);
        const Index* at = std::lower_bound(first, last, row);
        if (at < last && *at == row) out[(c * d + t) * d + s] = at - indices;
      }
    }
  return out;
}

}  // namespace shonan::block_sparse
