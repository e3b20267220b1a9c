// onlinekf: the discrete algebraic Riccati equation (DARE).
//
// Control form, the convention of scipy.linalg.solve_discrete_are:
//   X = A^T X A - A^T X B (R + B^T X B)^{-1} B^T X A + Q.
// The Kalman filter's DARE (eq. 6 of Tsiamis & Pappas) is its dual:
//   P = solve_dare(A^T, C^T, Q, R).
//
// Method: the structure-preserving doubling algorithm (SDA) of Chu, Fan, Lin &
// Wang (2004).  With G = B R^{-1} B^T the DARE reads X = A^T X (I + G X)^{-1} A + Q,
// and the doubling iteration, started at A_0 = A, G_0 = G, H_0 = Q, is
//   W_k     = I + G_k H_k
//   A_{k+1} = A_k W_k^{-1} A_k
//   G_{k+1} = G_k + A_k W_k^{-1} G_k A_k^T
//   H_{k+1} = H_k + A_k^T H_k W_k^{-1} A_k
// H_k converges quadratically to the stabilizing solution X.  W_k is never
// inverted: we solve with its LU factorisation.
#pragma once

#include <Eigen/Dense>

#include <cmath>
#include <complex>
#include <sstream>

#include "onlinekf/error.hpp"
#include "onlinekf/detail/linalg.hpp"

namespace onlinekf {

/// Settings of solve_dare().
struct DareOptions {
  /// Check R > 0, Q >= 0, stabilizability and detectability before solving,
  /// and report which one failed.  The residual and the closed-loop stability
  /// of the result are always verified.
  bool check_preconditions = true;
  /// Upper bound on doubling steps; each squares the closed-loop contraction.
  int max_iterations = 100;
};

namespace detail {

/// Relative Riccati residual ||X - (A^T X A - A^T X B S^{-1} B^T X A + Q)||_F
/// divided by ||Q||_F + ||X||_F (1 + ||A||_F^2), with S = R + B^T X B.
template <typename DA, typename DB, typename DQ, typename DR, typename DX>
typename DA::RealScalar dare_relative_residual(const Eigen::MatrixBase<DA>& A, const Eigen::MatrixBase<DB>& B,
                                               const Eigen::MatrixBase<DQ>& Q, const Eigen::MatrixBase<DR>& R,
                                               const Eigen::MatrixBase<DX>& X) {
  using Scalar = typename DA::Scalar;
  using Mat = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  const Mat BtXA = B.transpose() * X * A;
  const Mat S = R + B.transpose() * X * B;
  const Mat res = A.transpose() * X * A - BtXA.transpose() * S.ldlt().solve(BtXA) + Q - X;
  const Scalar denom = Q.norm() + X.norm() * (Scalar(1) + A.squaredNorm());
  return res.norm() / (denom > Scalar(0) ? denom : Scalar(1));
}

}  // namespace detail

namespace detail {

/// solve_dare() on dynamic-size matrices: the DARE is never on a hot path,
/// so every fixed-size front end shares this one instantiation per Scalar.
template <typename Scalar>
Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic> solve_dare_dynamic(
    const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& A,
    const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& B,
    const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& Q,
    const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& R, const DareOptions& options) {
  using MatN = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Mat = MatN;
  const char* who = "solve_dare";

  const Eigen::Index n = A.rows();
  const Eigen::Index q = B.cols();
  if (n == 0 || A.cols() != n)
    detail::throw_dare_error(DareFailure::InvalidArgument, std::string(who) + ": A must be square and non-empty, got " +
                                                               detail::shape_string(A.rows(), A.cols()));
  if (B.rows() != n || q == 0)
    detail::throw_dare_error(DareFailure::InvalidArgument, std::string(who) + ": B must be " + std::to_string(n) +
                                                               "xq with q >= 1, got " +
                                                               detail::shape_string(B.rows(), B.cols()));
  if (Q.rows() != n || Q.cols() != n)
    detail::throw_dare_error(DareFailure::InvalidArgument, std::string(who) + ": Q must be " +
                                                               detail::shape_string(n, n) + ", got " +
                                                               detail::shape_string(Q.rows(), Q.cols()));
  if (R.rows() != q || R.cols() != q)
    detail::throw_dare_error(DareFailure::InvalidArgument, std::string(who) + ": R must be " +
                                                               detail::shape_string(q, q) + ", got " +
                                                               detail::shape_string(R.rows(), R.cols()));
  if (!A.allFinite() || !B.allFinite() || !Q.allFinite() || !R.allFinite())
    detail::throw_dare_error(DareFailure::InvalidArgument,
                             std::string(who) + ": A, B, Q and R must have finite entries");

  if (options.check_preconditions) {
    try {
      detail::check_symmetric_pd(who, "R", R);
    } catch (const std::invalid_argument& e) {
      detail::throw_dare_error(DareFailure::RNotPositiveDefinite, e.what());
    }
    try {
      detail::check_symmetric_psd(who, "Q", Q);
    } catch (const std::invalid_argument& e) {
      detail::throw_dare_error(DareFailure::QNotPositiveSemidefinite, e.what());
    }
    std::complex<Scalar> mode;
    if (detail::find_uncontrollable_unstable_mode(A, B, &mode)) {
      std::ostringstream os;
      os << who << ": (A, B) is not stabilizable: the mode lambda = " << mode << " is uncontrollable";
      detail::throw_dare_error(DareFailure::NotStabilizable, os.str());
    }
    // Detectability of (A, Q^{1/2}) is stabilizability of (A^T, Q^{1/2}); the
    // range of Q^{1/2} is that of Q, so PBH on (A^T, Q) is the same test.
    if (detail::find_uncontrollable_unstable_mode(A.transpose(), Q, &mode)) {
      std::ostringstream os;
      os << who << ": (A, Q) is not detectable: the mode lambda = " << mode << " is unobservable";
      detail::throw_dare_error(DareFailure::NotDetectable, os.str());
    }
  }

  // SDA initial values.  G_0 = B R^{-1} B^T via a Cholesky solve, not an inverse.
  MatN Ak = A;
  MatN Gk = B * R.llt().solve(B.transpose());
  MatN Hk = Q;
  const MatN I = MatN::Identity(n, n);
  Eigen::PartialPivLU<MatN> lu(n);
  // Converged when the relative change of H is at rounding level.
  const Scalar tol = Scalar(10) * Scalar(n) * detail::eps<Scalar>();
  for (int it = 0; it < options.max_iterations; ++it) {
    lu.compute(I + Gk * Hk);
    const MatN V1 = lu.solve(Ak);  // W^{-1} A_k
    const MatN V2 = lu.solve(Gk);  // W^{-1} G_k
    const MatN Hn = Hk + Ak.transpose() * Hk * V1;
    MatN Gn = Gk + Ak * V2 * Ak.transpose();
    Ak = Ak * V1;
    // Keep G and H symmetric against rounding.
    Gk = Scalar(0.5) * (Gn + Gn.transpose());
    const Scalar change = (Hn - Hk).norm();
    Hk = Scalar(0.5) * (Hn + Hn.transpose());
    if (!Hk.allFinite()) break;
    if (change <= tol * Hk.norm()) break;
  }

  // Refinement: up to two Newton (Hewer) steps from the SDA result.  Each
  // solves the Stein equation X = A_c^T X A_c + Q + K^T R K for the closed
  // loop A_c = A - B K of the current X, by Smith doubling.  When G_0 =
  // B R^{-1} B^T is large (small R) the doubling loses digits that this
  // recovers; a step is kept only if it lowers the residual.
  if (Hk.allFinite()) {
    Scalar best = detail::dare_relative_residual(A, B, Q, R, Hk);
    for (int step = 0; step < 2 && best > Scalar(10) * Scalar(n) * detail::eps<Scalar>(); ++step) {
      const Mat BtX = B.transpose() * Hk;
      const Mat Kc = (R + BtX * B).ldlt().solve(BtX * A);
      Mat Ac = A - B * Kc;
      if (!(detail::spectral_radius(Ac) < Scalar(1))) break;
      Mat X = Q + Kc.transpose() * R * Kc;
      for (int j = 0; j < 200; ++j) {  // Smith doubling: X <- X + Ac^T X Ac, Ac <- Ac^2
        const Mat next = X + Ac.transpose() * X * Ac;
        Ac = Ac * Ac;
        const bool done = (next - X).norm() <= detail::eps<Scalar>() * next.norm();
        X = Scalar(0.5) * (next + next.transpose());
        if (done || !X.allFinite()) break;
      }
      if (!X.allFinite()) break;
      const Scalar res = detail::dare_relative_residual(A, B, Q, R, X);
      if (!(res < best)) break;
      best = res;
      Hk = X;
    }
  }

  // Verify: a finite, symmetric solution with a small residual that makes the
  // closed loop A - B (R + B^T X B)^{-1} B^T X A stable.
  const Scalar res_tol = Scalar(1000) * Scalar(n) * detail::eps<Scalar>();
  if (!Hk.allFinite())
    detail::throw_dare_error(DareFailure::NoStabilizingSolution,
                             std::string(who) + ": no stabilizing solution (the doubling iteration diverged)");
  const Scalar residual = detail::dare_relative_residual(A, B, Q, R, Hk);
  if (!(residual <= res_tol)) {
    std::ostringstream os;
    os << who << ": no stabilizing solution (relative Riccati residual " << residual << " > " << res_tol << ")";
    detail::throw_dare_error(DareFailure::NoStabilizingSolution, os.str());
  }
  const Mat BtX = B.transpose() * Hk;
  const Mat S = R + BtX * B;
  const Mat Kc = S.ldlt().solve(BtX * A);
  const Scalar rho = detail::spectral_radius(Mat(A - B * Kc));
  if (!(rho < Scalar(1))) {
    std::ostringstream os;
    os << who << ": no stabilizing solution (closed-loop spectral radius " << rho << " >= 1)";
    detail::throw_dare_error(DareFailure::NoStabilizingSolution, os.str());
  }
  return Hk;
}

}  // namespace detail

/// Solves the control-form DARE X = A^T X A - A^T X B (R + B^T X B)^{-1} B^T X A + Q
/// for its stabilizing solution (scipy.linalg.solve_discrete_are convention).
///
/// A is n x n, B is n x q, Q is n x n symmetric PSD, R is q x q symmetric PD.
/// Throws DareError (a std::domain_error, so Python sees ValueError) whose
/// reason() says what failed: bad shapes or non-finite entries
/// (InvalidArgument), or the precondition: R not
/// positive definite, Q not PSD, (A, B) not stabilizable, (A, Q) not
/// detectable, or no stabilizing solution (residual or closed-loop check).
template <typename DA, typename DB, typename DQ, typename DR>
Eigen::Matrix<typename DA::Scalar, DA::RowsAtCompileTime, DA::RowsAtCompileTime> solve_dare(
    const Eigen::MatrixBase<DA>& A, const Eigen::MatrixBase<DB>& B, const Eigen::MatrixBase<DQ>& Q,
    const Eigen::MatrixBase<DR>& R, const DareOptions& options = DareOptions{}) {
  const auto X = detail::solve_dare_dynamic<typename DA::Scalar>(detail::to_dynamic(A), detail::to_dynamic(B),
                                                                 detail::to_dynamic(Q), detail::to_dynamic(R), options);
  Eigen::Matrix<typename DA::Scalar, DA::RowsAtCompileTime, DA::RowsAtCompileTime> out(X.rows(), X.cols());
  for (Eigen::Index j = 0; j < X.cols(); ++j)
    for (Eigen::Index i = 0; i < X.rows(); ++i) out(i, j) = X(i, j);
  return out;
}

}  // namespace onlinekf
