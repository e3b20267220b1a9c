// The references of reference.hpp, compiled once.
#include "reference.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include <algorithm>

namespace onlinekf_test {

Eigen::VectorXcd eigen_solver_eigenvalues(const Eigen::MatrixXd& A) {
  return Eigen::EigenSolver<Eigen::MatrixXd>(A, false).eigenvalues();
}

EigenPairs eigen_solver_pairs(const Eigen::MatrixXd& A) {
  const Eigen::EigenSolver<Eigen::MatrixXd> es(A);
  return {es.eigenvalues(), es.eigenvectors()};
}

Eigen::VectorXd jacobi_singular_values(const Eigen::MatrixXd& M) {
  return Eigen::JacobiSVD<Eigen::MatrixXd>(M).singularValues();
}

Eigen::MatrixXd triangular_factor_with_singular_values(const Eigen::MatrixXd& X, const Eigen::MatrixXd& Z,
                                                       const Eigen::VectorXd& sigma) {
  const Eigen::MatrixXd U = Eigen::HouseholderQR<Eigen::MatrixXd>(X).householderQ();
  const Eigen::MatrixXd W = Eigen::HouseholderQR<Eigen::MatrixXd>(Z).householderQ();
  return Eigen::HouseholderQR<Eigen::MatrixXd>(U * sigma.asDiagonal() * W.transpose())
      .matrixQR()
      .triangularView<Eigen::Upper>();
}

Eigen::VectorXd jacobi_singular_values(const Eigen::MatrixXcd& M) {
  // Through the real SVD (no second, complex JacobiSVD to compile): M = A + iB
  // acts on R^2n as E = [A -B; B A], and M = U S V^H gives E = [Re U -Im U;
  // Im U Re U] (S (+) S) [Re V -Im V; Im V Re V]^T with orthogonal outer
  // factors, so E has each singular value of M twice.
  const Eigen::Index r = M.rows(), c = M.cols();
  Eigen::MatrixXd E(2 * r, 2 * c);
  E << M.real(), -M.imag(), M.imag(), M.real();
  const Eigen::VectorXd twice = Eigen::JacobiSVD<Eigen::MatrixXd>(E).singularValues();  // descending
  Eigen::VectorXd sv(std::min(r, c));
  for (Eigen::Index i = 0; i < sv.size(); ++i) sv(i) = twice(2 * i);
  return sv;
}

Eigen::VectorXd self_adjoint_eigenvalues(const Eigen::MatrixXd& M) {
  return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(M, Eigen::EigenvaluesOnly).eigenvalues();
}

LdVector self_adjoint_eigenvalues(const LdMatrix& M) {
  return Eigen::SelfAdjointEigenSolver<LdMatrix>(M, Eigen::EigenvaluesOnly).eigenvalues();
}

SymmetricEigenPairs self_adjoint_pairs(const Eigen::MatrixXd& M) {
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(M);
  return {es.eigenvalues(), es.eigenvectors()};
}

}  // namespace onlinekf_test
