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
// inverted: we solve with its LU factorisation (partial pivoting,
// detail::lu_factor).
#pragma once

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <utility>

#include "onlinekf/detail/linalg.hpp"
#include "onlinekf/detail/types.hpp"
#include "onlinekf/error.hpp"

namespace onlinekf {

/// Settings of solve_dare().
struct DareOptions {
  /// Check R > 0 and Q >= 0 before solving, (A, Q) detectable after it, and,
  /// when no stabilizing solution comes out, find out why ((A, B) not
  /// stabilizable, (A, Q) not detectable) and say so.  The residual and the
  /// closed-loop stability of the result are always verified.
  bool check_preconditions = true;
  /// Upper bound on doubling steps; each squares the closed-loop contraction.
  int max_iterations = 100;
};

namespace detail {

/// What the DARE's checks compute from a candidate solution X: S = R + B^T X B,
/// B^T X A and the gain L = S^{-1} B^T X A (by a Cholesky solve; `ok` is
/// false, and L meaningless, when S is not numerically positive definite).
template <typename Scalar>
struct DareGain {
  Matrix<Scalar> S, BtXA, L;
  bool ok = false;
};

/// DareGain of X for (A, B, R), with Bt = B^T.
///
/// Numerical choice: S is factored by Cholesky (detail::cholesky_in_place),
/// not LDLT: for R > 0 and X >= 0 it is symmetric positive definite, and
/// Cholesky is backward stable there; a candidate X that makes S indefinite
/// is no stabilizing solution (`ok` is false, and the callers treat its
/// residual as infinite).  One
/// factorisation type for the whole solver (G_0 = B R^{-1} B^T uses it too).
template <typename Scalar>
DareGain<Scalar> dare_gain(const Matrix<Scalar>& A, const Matrix<Scalar>& B, const Matrix<Scalar>& Bt,
                           const Matrix<Scalar>& R, const Matrix<Scalar>& X) {
  DareGain<Scalar> g;
  const Matrix<Scalar> BtX = multiply(Bt, X);
  g.S = R + multiply(BtX, B);
  g.BtXA = multiply(BtX, A);
  Matrix<Scalar> chol = g.S;
  g.ok = cholesky_in_place(chol);
  if (g.ok) g.L = cholesky_solve(chol, g.BtXA);
  return g;
}

/// Relative Riccati residual ||X - (A^T X A - A^T X B S^{-1} B^T X A + Q)||_F
/// divided by ||Q||_F + ||X||_F (1 + ||A||_F^2), with S = R + B^T X B and
/// g = dare_gain(A, B, B^T, R, X); infinite when S is not positive definite.
template <typename Scalar>
Scalar dare_relative_residual(const Matrix<Scalar>& A, const Matrix<Scalar>& At, const Matrix<Scalar>& Q,
                              const Matrix<Scalar>& X, const DareGain<Scalar>& g) {
  if (!g.ok) return std::numeric_limits<Scalar>::infinity();
  const Matrix<Scalar> res =
      multiply(multiply(At, X), A) - multiply(transposed(g.BtXA), g.L) + Q - X;
  const Scalar denom = Q.norm() + X.norm() * (Scalar(1) + A.squaredNorm());
  return res.norm() / (denom > Scalar(0) ? denom : Scalar(1));
}

/// The result of solve_dare_dynamic(): the stabilizing solution X and, from
/// the final check, S = R + B^T X B and the gain L = S^{-1} B^T X A.
template <typename Scalar>
struct DareSolution {
  Matrix<Scalar> X, S, L;
};

/// What solve_dare_attempt() returns: the verified stabilizing solution, or
/// none and the message saying which check failed.
template <typename Scalar>
struct DareAttempt {
  std::optional<DareSolution<Scalar>> solution;
  std::string failure;
};

/// Throws DareError(NotDetectable) naming the unobservable mode.
template <typename Scalar>
[[noreturn]] void throw_not_detectable(const char* who, std::complex<Scalar> mode) {
  std::ostringstream os;
  os << who << ": (A, Q) is not detectable: the mode lambda = " << mode << " is unobservable";
  detail::throw_dare_error(DareFailure::NotDetectable, os.str());
}

/// The SDA iteration, its refinement and the final checks of solve_dare() on
/// validated input: the stabilizing solution, or the reason none came out.
template <typename Scalar>
DareAttempt<Scalar> solve_dare_attempt(const Matrix<Scalar>& A, const Matrix<Scalar>& At, const Matrix<Scalar>& B,
                                       const Matrix<Scalar>& Bt, const Matrix<Scalar>& Q, const Matrix<Scalar>& R,
                                       const DareOptions& options) {
  using Mat = Matrix<Scalar>;
  const char* who = "solve_dare";
  const Eigen::Index n = A.rows();
  DareAttempt<Scalar> out;
  // SDA initial values.  G_0 = B R^{-1} B^T via a Cholesky solve, not an
  // inverse (R > 0 was checked, or the caller asked for no checks; a failed
  // factorisation leaves non-finite entries that stop the iteration below).
  Mat Ak = A;
  Mat chol_r = R;
  Mat Gk = cholesky_in_place(chol_r)
               ? multiply<Scalar>(B, cholesky_solve(chol_r, Bt))
               : Mat(Mat::Constant(n, n, std::numeric_limits<Scalar>::quiet_NaN()));
  Mat Hk = Q;
  // Converged when the relative change of H is at rounding level.
  const Scalar tol = Scalar(10) * Scalar(n) * detail::eps<Scalar>();
  for (int it = 0; it < options.max_iterations; ++it) {
    Mat W = multiply(Gk, Hk);  // W_k = I + G_k H_k
    W.diagonal().array() += Scalar(1);
    const LuFactor<Scalar> lu = lu_factor(W);
    const Mat V1 = lu_solve(lu, Ak);  // W^{-1} A_k
    const Mat V2 = lu_solve(lu, Gk);  // W^{-1} G_k
    const Mat AkT = transposed(Ak);
    const Mat Hn = Hk + multiply(multiply(AkT, Hk), V1);
    const Mat Gn = Gk + multiply(multiply(Ak, V2), AkT);
    Ak = multiply(Ak, V1);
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
    DareGain<Scalar> gain = dare_gain(A, B, Bt, R, Hk);
    Scalar best = dare_relative_residual(A, At, Q, Hk, gain);
    for (int step = 0; step < 2 && gain.ok && best > Scalar(10) * Scalar(n) * detail::eps<Scalar>(); ++step) {
      const Mat& Kc = gain.L;
      Mat Ac = A - multiply(B, Kc);
      if (!(detail::spectral_radius_dynamic(Ac) < Scalar(1))) break;
      Mat X = Q + multiply(multiply(transposed(Kc), R), Kc);
      for (int j = 0; j < 200; ++j) {  // Smith doubling: X <- X + Ac^T X Ac, Ac <- Ac^2
        const Mat next = X + multiply(multiply(transposed(Ac), X), Ac);
        Ac = multiply(Ac, Ac);
        const bool done = (next - X).norm() <= detail::eps<Scalar>() * next.norm();
        X = Scalar(0.5) * (next + next.transpose());
        if (done || !X.allFinite()) break;
      }
      if (!X.allFinite()) break;
      DareGain<Scalar> next_gain = dare_gain(A, B, Bt, R, X);
      const Scalar res = dare_relative_residual(A, At, Q, X, next_gain);
      if (!(res < best)) break;
      best = res;
      Hk = X;
      gain = std::move(next_gain);
    }
  }

  // Verify: a finite, symmetric solution with a small residual that makes the
  // closed loop A - B (R + B^T X B)^{-1} B^T X A stable.
  const Scalar res_tol = Scalar(1000) * Scalar(n) * detail::eps<Scalar>();
  if (!Hk.allFinite()) {
    out.failure = std::string(who) + ": no stabilizing solution (the doubling iteration diverged)";
    return out;
  }
  DareGain<Scalar> gain = dare_gain(A, B, Bt, R, Hk);
  const Scalar residual = dare_relative_residual(A, At, Q, Hk, gain);
  if (!(residual <= res_tol)) {
    std::ostringstream os;
    os << who << ": no stabilizing solution (relative Riccati residual " << residual << " > " << res_tol << ")";
    out.failure = os.str();
    return out;
  }
  // Stable beyond rounding: a closed-loop eigenvalue on the unit circle is
  // computed within about n eps ||A_c|| of modulus 1, on either side, so a
  // closed loop that is marginal (e.g. a marginal mode that Q does not see
  // and the gain leaves alone) is not called stable by the rounding of its
  // eigenvalues; a genuinely stable one is far inside that margin.
  const Mat Ac = A - multiply(B, gain.L);
  const Scalar rho = detail::spectral_radius_dynamic<Scalar>(Ac);
  const Scalar margin = Scalar(10) * Scalar(n) * detail::eps<Scalar>() * std::max(Scalar(1), Ac.norm());
  if (!(rho < Scalar(1) - margin)) {
    std::ostringstream os;
    os << who << ": no stabilizing solution (closed-loop spectral radius " << rho << " >= 1 to rounding)";
    out.failure = os.str();
    return out;
  }
  out.solution = DareSolution<Scalar>{std::move(Hk), std::move(gain.S), std::move(gain.L)};
  return out;
}

/// solve_dare() on dynamic-size matrices: the DARE is never on a hot path,
/// so every fixed-size front end (and the Kalman filter, and lqr_gain()) shares
/// this one instantiation per Scalar.
template <typename Scalar>
DareSolution<Scalar> solve_dare_dynamic(const Matrix<Scalar>& A, const Matrix<Scalar>& B, const Matrix<Scalar>& Q,
                                        const Matrix<Scalar>& R, const DareOptions& options) {
  using Mat = Matrix<Scalar>;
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

  const Mat At = transposed(A), Bt = transposed(B);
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
  }

  // Solve first, decide stabilizability afterwards.  A PBH rank test before
  // the solve is not backward stable: its eigenvalue tolerance makes a stable
  // mode within sqrt(eps) of the unit circle "unstable", and its rank
  // tolerance a tiny input column "zero", so it refuses problems that have a
  // well-defined stabilizing solution (DAREX #14 of Benner, Laub & Mehrmann:
  // the mode 1 - 1e-8 with the input 1e-8).  A computed X that passes the
  // residual and closed-loop checks below is the stabilizing solution of a
  // problem within rounding of this one, which proves (A, B) stabilizable;
  // only when no such X comes out do the PBH tests say why.
  DareAttempt<Scalar> attempt = solve_dare_attempt(A, At, B, Bt, Q, R, options);
  if (attempt.solution) {
    // A stabilizing solution exists, but detectability of (A, Q) is a
    // precondition of its own (it makes X the unique PSD solution, the LQR
    // optimum).  It is refused only for a mode unstable beyond the PBH
    // tolerance: the PBH test here looks at the modes with |lambda| >=
    // 1 + sqrt(eps) (instead of 1 - sqrt(eps)), so a stable or marginal mode
    // of A (within the eigenvalue tolerance of the test, sqrt(eps)) is never
    // the one blamed; a marginal unobservable mode leaves no stabilizing
    // solution and is reported by the branch below.
    std::complex<Scalar> mode;
    if (options.check_preconditions &&
        detail::find_uncontrollable_unstable_mode_dynamic(At, Q, &mode,
                                                          Scalar(1) + std::sqrt(detail::eps<Scalar>())))
      throw_not_detectable<Scalar>(who, mode);
    return std::move(*attempt.solution);
  }
  if (options.check_preconditions) {
    std::complex<Scalar> mode;
    if (detail::find_uncontrollable_unstable_mode_dynamic(A, B, &mode)) {
      std::ostringstream os;
      os << who << ": (A, B) is not stabilizable: the mode lambda = " << mode << " is uncontrollable";
      detail::throw_dare_error(DareFailure::NotStabilizable, os.str());
    }
    // Detectability of (A, Q^{1/2}) is stabilizability of (A^T, Q^{1/2}); the
    // range of Q^{1/2} is that of Q, so PBH on (A^T, Q) is the same test.
    if (detail::find_uncontrollable_unstable_mode_dynamic(At, Q, &mode)) throw_not_detectable<Scalar>(who, mode);
  }
  detail::throw_dare_error(DareFailure::NoStabilizingSolution, attempt.failure);
}

#if defined(ONLINEKF_PRECOMPILED)
extern template DareSolution<double> solve_dare_dynamic<double>(const Matrix<double>&, const Matrix<double>&,
                                                                const Matrix<double>&, const Matrix<double>&,
                                                                const DareOptions&);
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template DareSolution<float> solve_dare_dynamic<float>(const Matrix<float>&, const Matrix<float>&,
                                                              const Matrix<float>&, const Matrix<float>&,
                                                              const DareOptions&);
#endif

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
/// R and Q are checked first; stabilizability is decided by the solve itself
/// (a verified stabilizing solution proves it, so a stable mode close to the
/// unit circle with a tiny input is never refused), and the PBH tests run
/// only to say why no stabilizing solution came out; detectability is
/// refused for a mode unobservable and unstable beyond the PBH tolerance.
template <typename DA, typename DB, typename DQ, typename DR>
Eigen::Matrix<typename DA::Scalar, DA::RowsAtCompileTime, DA::RowsAtCompileTime> solve_dare(
    const Eigen::MatrixBase<DA>& A, const Eigen::MatrixBase<DB>& B, const Eigen::MatrixBase<DQ>& Q,
    const Eigen::MatrixBase<DR>& R, const DareOptions& options = DareOptions{}) {
  const auto solution = detail::solve_dare_dynamic<typename DA::Scalar>(
      detail::to_dynamic(A), detail::to_dynamic(B), detail::to_dynamic(Q), detail::to_dynamic(R), options);
  Eigen::Matrix<typename DA::Scalar, DA::RowsAtCompileTime, DA::RowsAtCompileTime> X;
  detail::copy_elementwise(X, solution.X);
  return X;
}

/// The LQR gain L = (R + B^T X B)^{-1} B^T X A, with X = solve_dare(A, B, Q, R)
/// the stabilizing solution: u_k = -L x_k minimises sum x^T Q x + u^T R u for
/// x_{k+1} = A x_k + B u_k, and A - B L is stable.  L is q x n.  The solve is a
/// Cholesky solve with R + B^T X B (never an explicit inverse), the one
/// solve_dare() checks its result with.  Throws DareError exactly as
/// solve_dare() does.
template <typename DA, typename DB, typename DQ, typename DR>
Eigen::Matrix<typename DA::Scalar, DB::ColsAtCompileTime, DA::RowsAtCompileTime> lqr_gain(
    const Eigen::MatrixBase<DA>& A, const Eigen::MatrixBase<DB>& B, const Eigen::MatrixBase<DQ>& Q,
    const Eigen::MatrixBase<DR>& R, const DareOptions& options = DareOptions{}) {
  const auto solution = detail::solve_dare_dynamic<typename DA::Scalar>(
      detail::to_dynamic(A), detail::to_dynamic(B), detail::to_dynamic(Q), detail::to_dynamic(R), options);
  Eigen::Matrix<typename DA::Scalar, DB::ColsAtCompileTime, DA::RowsAtCompileTime> L;
  detail::copy_elementwise(L, solution.L);
  return L;
}

}  // namespace onlinekf
