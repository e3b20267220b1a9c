// The independent references of the C++ tests that need Eigen's heaviest
// decompositions (the general eigensolver, the Jacobi SVD, the self-adjoint
// eigensolver).  They are compiled once, in reference.cpp (the static
// library onlinekf_test_reference), instead of being instantiated again in
// each test file: EigenSolver alone adds seconds to every file that uses it.
// They are Eigen's algorithms, not the library's (which has its own, in
// onlinekf/detail/linalg.hpp), so a test that compares the two still
// compares independent computations.
#pragma once

#include <Eigen/Core>

#include <complex>

namespace onlinekf_test {

/// Dynamic matrix of long double (the extended-precision references).
using LdMatrix = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
/// Dynamic vector of long double.
using LdVector = Eigen::Matrix<long double, Eigen::Dynamic, 1>;

/// Eigenvalues of the square matrix A, by Eigen's EigenSolver.
Eigen::VectorXcd eigen_solver_eigenvalues(const Eigen::MatrixXd& A);

/// Eigenvalues and eigenvectors of a square matrix.
struct EigenPairs {
  Eigen::VectorXcd values;   ///< eigenvalues
  Eigen::MatrixXcd vectors;  ///< column j is the eigenvector of values(j)
};
/// Eigenvalues and eigenvectors of A, by Eigen's EigenSolver.
EigenPairs eigen_solver_pairs(const Eigen::MatrixXd& A);

/// Singular values of M, descending, by Eigen's JacobiSVD.
Eigen::VectorXd jacobi_singular_values(const Eigen::MatrixXd& M);

/// An upper-triangular d x d factor R with the singular values `sigma` (d
/// entries): the R of Householder QR of U diag(sigma) W^T, where U and W are
/// the Q factors of the d x d matrices X and Z (Gaussian ones give a random
/// orientation).  The test matrices of the condition estimates.
Eigen::MatrixXd triangular_factor_with_singular_values(const Eigen::MatrixXd& X, const Eigen::MatrixXd& Z,
                                                       const Eigen::VectorXd& sigma);
/// Singular values of the complex matrix M, descending, by Eigen's JacobiSVD of its real
/// representation [Re M, -Im M; Im M, Re M] (each of them twice there).
Eigen::VectorXd jacobi_singular_values(const Eigen::MatrixXcd& M);

/// Eigenvalues of the symmetric matrix M (its lower triangle), ascending, by
/// Eigen's SelfAdjointEigenSolver.
Eigen::VectorXd self_adjoint_eigenvalues(const Eigen::MatrixXd& M);
/// The same in long double.
LdVector self_adjoint_eigenvalues(const LdMatrix& M);

/// Eigenvalues (ascending) and orthonormal eigenvectors of a symmetric matrix.
struct SymmetricEigenPairs {
  Eigen::VectorXd values;   ///< eigenvalues, ascending
  Eigen::MatrixXd vectors;  ///< column j is the eigenvector of values(j)
};
/// Eigenvalues and eigenvectors of the symmetric M, by SelfAdjointEigenSolver.
SymmetricEigenPairs self_adjoint_pairs(const Eigen::MatrixXd& M);

/// Spectral radius max |lambda_i(M)| of a square matrix, by Eigen's
/// EigenSolver (not the library's routine).
template <typename D>
double spectral_radius_of(const Eigen::MatrixBase<D>& M) {
  return eigen_solver_eigenvalues(M.template cast<double>()).cwiseAbs().maxCoeff();
}

}  // namespace onlinekf_test
