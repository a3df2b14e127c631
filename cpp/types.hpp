// The C++ core's common Eigen types, declared once for every header and binding: the index,
// the dense double matrix (column-major; RowMatrix row-major, numpy's C order) and vector, the
// sparse matrix (CSC with int indices, scipy's csc_matrix layout) and the read-only views.
#pragma once
#include <Eigen/Dense>
#include <Eigen/SparseCore>

namespace shonan {

using Index = Eigen::Index;
using Matrix = Eigen::MatrixXd;
using Vector = Eigen::VectorXd;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using SparseMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
using ConstRef = Eigen::Ref<const Matrix>;
using ConstMatrixMap = Eigen::Map<const Matrix>;

}  // namespace shonan
