// onlinekf: the state-space model (eq. 1 of Tsiamis & Pappas, with the input
// term of Section VI):
//   x_{k+1} = A x_k + B u_k + w_k,   w_k ~ N(0, Q)
//   y_k     = C x_k + v_k,           v_k ~ N(0, R)
#pragma once

#include <Eigen/Dense>

#include "onlinekf/detail/linalg.hpp"
#include "onlinekf/detail/types.hpp"
#include "onlinekf/error.hpp"

namespace onlinekf {

namespace detail {

/// [C; C A; ...; C A^{n-1}] (n m x n) for an n x n A and an m x n C.
template <typename Scalar>
Matrix<Scalar> observability_matrix_dynamic(const Matrix<Scalar>& A, const Matrix<Scalar>& C) {
  const Eigen::Index n = A.rows(), m = C.rows();
  Matrix<Scalar> O(m * n, n);
  Matrix<Scalar> block = C;
  for (Eigen::Index i = 0; i < n; ++i) {
    O.middleRows(i * m, m) = block;
    if (i + 1 < n) block = multiply(block, A);
  }
  return O;
}

#if defined(ONLINEKF_PRECOMPILED)
extern template Matrix<double> observability_matrix_dynamic<double>(const Matrix<double>&, const Matrix<double>&);
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template Matrix<float> observability_matrix_dynamic<float>(const Matrix<float>&, const Matrix<float>&);
#endif

}  // namespace detail

/// A linear Gaussian state-space system, validated on construction.
///
/// Template parameters: the scalar type, and optionally the compile-time state
/// dimension N, output dimension M and input dimension U (Eigen::Dynamic by
/// default).  A system built without B has a zero B: no inputs for U =
/// Dynamic or 0, and a zero n x U matrix for a fixed U.
///
/// The constructor checks that the shapes are consistent, that every entry is
/// finite, that Q is symmetric positive semidefinite and R symmetric positive
/// definite; it throws std::invalid_argument naming the argument otherwise.
/// Nothing is symmetrised or otherwise "fixed" silently.
template <typename Scalar_, int N = Eigen::Dynamic, int M = Eigen::Dynamic, int U = Eigen::Dynamic>
class LinearSystem {
 public:
  using Scalar = Scalar_;
  using StateMatrix = Eigen::Matrix<Scalar, N, N>;   ///< n x n
  using InputMatrix = Eigen::Matrix<Scalar, N, U>;   ///< n x q
  using OutputMatrix = Eigen::Matrix<Scalar, M, N>;  ///< m x n
  using OutputCovariance = Eigen::Matrix<Scalar, M, M>;
  using StateVector = Eigen::Matrix<Scalar, N, 1>;
  using OutputVector = Eigen::Matrix<Scalar, M, 1>;
  using InputVector = Eigen::Matrix<Scalar, U, 1>;

  /// Autonomous system (no inputs): x_{k+1} = A x_k + w_k, y_k = C x_k + v_k.
  template <typename DA, typename DC, typename DQ, typename DR>
  LinearSystem(const Eigen::MatrixBase<DA>& A, const Eigen::MatrixBase<DC>& C, const Eigen::MatrixBase<DQ>& Q,
               const Eigen::MatrixBase<DR>& R)
      : LinearSystem(A, InputMatrix::Zero(N == Eigen::Dynamic ? A.rows() : N, U == Eigen::Dynamic ? 0 : U), C, Q, R) {}

  /// System with inputs: x_{k+1} = A x_k + B u_k + w_k, y_k = C x_k + v_k.
  template <typename DA, typename DB, typename DC, typename DQ, typename DR>
  LinearSystem(const Eigen::MatrixBase<DA>& A, const Eigen::MatrixBase<DB>& B, const Eigen::MatrixBase<DC>& C,
               const Eigen::MatrixBase<DQ>& Q, const Eigen::MatrixBase<DR>& R) {
    assign(detail::to_dynamic(A), detail::to_dynamic(B), detail::to_dynamic(C), detail::to_dynamic(Q),
           detail::to_dynamic(R));
  }

  /// State dimension n.
  Eigen::Index n() const { return A_.rows(); }
  /// Output dimension m.
  Eigen::Index m() const { return C_.rows(); }
  /// Input dimension q (0 for an autonomous system).
  Eigen::Index q() const { return B_.cols(); }

  /// System matrix A (n x n).
  const StateMatrix& A() const { return A_; }
  /// Input matrix B (n x q).
  const InputMatrix& B() const { return B_; }
  /// Observation matrix C (m x n).
  const OutputMatrix& C() const { return C_; }
  /// Process-noise covariance Q (n x n).
  const StateMatrix& Q() const { return Q_; }
  /// Measurement-noise covariance R (m x m).
  const OutputCovariance& R() const { return R_; }

  /// Spectral radius rho(A); Assumption 1 of the paper asks rho(A) <= 1.
  Scalar spectral_radius() const { return detail::spectral_radius(A_); }

  /// Whether (A, C) is observable (Assumption 2): the observability matrix
  /// O_n = [C; CA; ...; CA^{n-1}] (eq. 5) has rank n.  The rank is numerical,
  /// from the SVD; tol < 0 selects numpy's default n m sigma_max eps.
  bool is_observable(Scalar tol = Scalar(-1)) const {
    return detail::numerical_rank(detail::observability_matrix_dynamic(detail::to_dynamic(A_), detail::to_dynamic(C_)),
                                  tol) == n();
  }

  /// Whether (A, Q^{1/2}) is controllable (Assumption 2): the matrix
  /// [Q^{1/2}, A Q^{1/2}, ..., A^{n-1} Q^{1/2}] has numerical rank n.  (Its
  /// transpose, [Q^{1/2}; Q^{1/2} A^T; ...], is the observability matrix of
  /// (A^T, Q^{1/2}); the rank is the same.)
  bool is_noise_controllable(Scalar tol = Scalar(-1)) const {
    const detail::Matrix<Scalar> At = detail::to_dynamic(A_).transpose();
    const detail::Matrix<Scalar> Qh = detail::psd_sqrt_dynamic(detail::to_dynamic(Q_));
    return detail::numerical_rank(detail::observability_matrix_dynamic(At, Qh), tol) == n();
  }

 private:
  // The constructor's checks and copies, on dynamic-size copies of the
  // arguments: one instantiation per class whatever the argument types (and
  // held by the precompiled library for LinearSystem<double>).
  void assign(const detail::Matrix<Scalar>& A, const detail::Matrix<Scalar>& B, const detail::Matrix<Scalar>& C,
              const detail::Matrix<Scalar>& Q, const detail::Matrix<Scalar>& R);

  StateMatrix A_;
  InputMatrix B_;
  OutputMatrix C_;
  StateMatrix Q_;
  OutputCovariance R_;
};

template <typename Scalar_, int N, int M, int U>
void LinearSystem<Scalar_, N, M, U>::assign(const detail::Matrix<Scalar>& A, const detail::Matrix<Scalar>& B,
                                            const detail::Matrix<Scalar>& C, const detail::Matrix<Scalar>& Q,
                                            const detail::Matrix<Scalar>& R) {
  const char* who = "LinearSystem";
  detail::check_nonempty(who, "A", A);
  detail::check_shape(who, "A", A, A.rows(), A.rows());
  const Eigen::Index n = A.rows();
  if (N != Eigen::Dynamic && n != N) detail::check_shape(who, "A", A, N, N);
  detail::check_nonempty(who, "C", C);
  detail::check_shape(who, "C", C, -1, n);
  const Eigen::Index m = C.rows();
  if (M != Eigen::Dynamic && m != M) detail::check_shape(who, "C", C, M, n);
  detail::check_shape(who, "B", B, n, -1);
  if (U != Eigen::Dynamic && B.cols() != U) detail::check_shape(who, "B", B, n, U);
  detail::check_shape(who, "Q", Q, n, n);
  detail::check_shape(who, "R", R, m, m);
  detail::check_finite(who, "A", A);
  detail::check_finite(who, "B", B);
  detail::check_finite(who, "C", C);
  detail::check_finite(who, "Q", Q);
  detail::check_finite(who, "R", R);
  detail::check_symmetric_psd(who, "Q", Q);
  detail::check_symmetric_pd(who, "R", R);
  detail::copy_elementwise(A_, A);
  detail::copy_elementwise(B_, B);
  detail::copy_elementwise(C_, C);
  detail::copy_elementwise(Q_, Q);
  detail::copy_elementwise(R_, R);
}

#if defined(ONLINEKF_PRECOMPILED)
extern template class LinearSystem<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class LinearSystem<float>;
#endif

}  // namespace onlinekf
