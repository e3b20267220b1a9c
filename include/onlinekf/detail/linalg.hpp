// onlinekf (internal): small numerical helpers shared by the model headers
// (validation of user matrices, spectral radius, rank tests).  Nothing here is
// on a hot path.
//
// Compile time: every decomposition runs in a "core" function on dynamic-size
// matrices (the *_dynamic functions), so that a translation unit instantiates
// each Eigen decomposition once per Scalar whatever the fixed sizes of its
// models, and the precompiled library (ONLINEKF_PRECOMPILED) can hold them
// for double.  The front ends taking Eigen::MatrixBase only copy and forward.
// One Eigen decomposition serves the eigenvalue questions: the real Schur
// form (RealSchur), from which the general eigenvalues, the symmetric
// eigenvalues of the PSD/PD checks, the PSD square root and the PBH test's
// smallest singular value are read (see real_schur_dynamic).  The DARE's LU
// and Cholesky solves are small plain-loop kernels (lu_factor,
// cholesky_in_place), and every product goes through multiply().  JacobiSVD
// (without a QR preconditioner) is left to the rank tests of is_observable()
// and is_noise_controllable(), which need its accuracy on exactly
// rank-deficient matrices.
// IWYU pragma: private, include "onlinekf/linear_system.hpp"
#pragma once

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <sstream>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "onlinekf/detail/types.hpp"
#include "onlinekf/error.hpp"

namespace onlinekf {
namespace detail {

/// x <- A x + B v through `tmp` (the size of x), with no temporary: the
/// state step of the Kalman filter (B = K, v = the innovation) and of the
/// simulator (B = Q^{1/2}, v = the process noise).
template <typename X, typename MA, typename MB, typename V>
void affine_step(X& x, X& tmp, const MA& A, const MB& B, const V& v) {
  tmp.noalias() = A * x;
  tmp.noalias() += B * v;
  x.swap(tmp);
}

/// Machine epsilon of Scalar.
template <typename Scalar>
constexpr Scalar eps() {
  return std::numeric_limits<Scalar>::epsilon();
}

/// Copy of M as a dynamic-size matrix, element by element.  (Assigning a
/// fixed 1 x 1 matrix with Eigen's vectorised copy trips a GCC 12
/// -Warray-bounds false positive; the checks here are not on a hot path.)
template <typename Derived>
Matrix<typename Derived::Scalar> to_dynamic(const Eigen::MatrixBase<Derived>& M) {
  Matrix<typename Derived::Scalar> out(M.rows(), M.cols());
  for (Eigen::Index j = 0; j < M.cols(); ++j)
    for (Eigen::Index i = 0; i < M.rows(); ++i) out(i, j) = M(i, j);
  return out;
}

/// dst = src element by element, resizing dst (same reason as to_dynamic).
template <typename Dst, typename Src>
void copy_elementwise(Eigen::PlainObjectBase<Dst>& dst, const Eigen::MatrixBase<Src>& src) {
  dst.resize(src.rows(), src.cols());
  for (Eigen::Index j = 0; j < src.cols(); ++j)
    for (Eigen::Index i = 0; i < src.rows(); ++i) dst(i, j) = src(i, j);
}

/// Throws std::invalid_argument unless M is rows x cols (a negative expected
/// size means "any").
template <typename Derived>
void check_shape(const char* who, const char* name, const Eigen::MatrixBase<Derived>& M, Eigen::Index rows,
                 Eigen::Index cols) {
  if ((rows >= 0 && M.rows() != rows) || (cols >= 0 && M.cols() != cols)) {
    std::ostringstream os;
    os << who << ": " << name << " must be " << (rows >= 0 ? std::to_string(rows) : std::string("any")) << "x"
       << (cols >= 0 ? std::to_string(cols) : std::string("any")) << ", got " << shape_string(M.rows(), M.cols());
    throw_invalid_argument(os.str());
  }
}

/// Throws std::invalid_argument if M is empty.
template <typename Derived>
void check_nonempty(const char* who, const char* name, const Eigen::MatrixBase<Derived>& M) {
  if (M.size() == 0) throw_invalid_argument(std::string(who) + ": " + name + " must not be empty");
}

/// Throws std::invalid_argument if M has a NaN or infinite entry.
template <typename Derived>
void check_finite(const char* who, const char* name, const Eigen::MatrixBase<Derived>& M) {
  if (!M.allFinite()) throw_invalid_argument(std::string(who) + ": " + name + " has a NaN or infinite entry");
}

/// Largest absolute entry, 0 for an empty matrix.
template <typename Derived>
typename Derived::RealScalar max_abs(const Eigen::MatrixBase<Derived>& M) {
  return M.size() == 0 ? typename Derived::RealScalar(0) : M.cwiseAbs().maxCoeff();
}

/// Symmetry test: max |M - M^T| <= 100 eps max |M|.  Nothing is symmetrised
/// silently; a matrix that fails is rejected.
template <typename Derived>
bool is_symmetric(const Eigen::MatrixBase<Derived>& M) {
  using Scalar = typename Derived::Scalar;
  if (M.rows() != M.cols()) return false;
  const Scalar scale = max_abs(M);
  return max_abs(M - M.transpose()) <= Scalar(100) * eps<Scalar>() * scale;
}

// ---------------------------------------------------------------------------
// Cores on dynamic-size matrices (one instantiation per Scalar).
// ---------------------------------------------------------------------------

/// a * b.  Every product of the cores goes through this one function (and
/// operands are plain matrices, transposes materialised), so that Eigen's
/// product machinery is instantiated once per Scalar instead of once per
/// product expression, and is not inlined at every call.
template <typename Scalar>
EIGEN_DONT_INLINE Matrix<Scalar> multiply(const Matrix<Scalar>& a, const Matrix<Scalar>& b) {
  Matrix<Scalar> out(a.rows(), b.cols());
  out.noalias() = a * b;
  return out;
}

/// a^T as a plain matrix (see multiply).
template <typename Scalar>
Matrix<Scalar> transposed(const Matrix<Scalar>& a) {
  return a.transpose();
}

/// The real Schur form M = U T U^T of a square matrix: U orthogonal, T upper
/// quasi-triangular (1 x 1 blocks for real eigenvalues, 2 x 2 blocks for
/// complex pairs), by Eigen's RealSchur (Hessenberg reduction and Francis
/// double-shift QR, backward stable: T = U^T (M + E) U with ||E|| = O(eps
/// ||M||)).  U is computed only when asked for; `ok` is false when the QR
/// iteration did not converge.
///
/// Compile time: this is the one eigenvalue decomposition of the headers.
/// The general eigenvalues, the symmetric eigenvalues of the PSD and PD checks,
/// the PSD square root and the PBH rank test all read their results off it,
/// so a translation unit instantiates RealSchur once per Scalar (Eigen's
/// EigenSolver and SelfAdjointEigenSolver would each add about as much).
template <typename Scalar>
struct SchurForm {
  Matrix<Scalar> T, U;
  bool ok = false;
};

/// See SchurForm.
template <typename Scalar>
EIGEN_DONT_INLINE SchurForm<Scalar> real_schur_dynamic(const Matrix<Scalar>& M, bool compute_u) {
  SchurForm<Scalar> out;
  Eigen::RealSchur<Matrix<Scalar>> schur(M.rows());
  schur.compute(M, compute_u);
  out.ok = schur.info() == Eigen::Success;
  out.T = schur.matrixT();
  if (compute_u) out.U = schur.matrixU();
  return out;
}

/// Whether T(i, i) starts a 2 x 2 block of the quasi-triangular T.
template <typename Scalar>
bool starts_block(const Matrix<Scalar>& T, Eigen::Index i) {
  return i + 1 < T.rows() && T(i + 1, i) != Scalar(0);
}

/// Eigenvalues of a symmetric matrix from its real Schur form, ascending
/// (NaN if the Schur iteration failed).
///
/// Numerical choice: for a symmetric M, U^T M U is symmetric, so the computed
/// T differs from a symmetric matrix by O(eps ||M||) (the backward error): its
/// entries above the diagonal blocks are O(eps ||M||), and a 2 x 2 block
/// (which rounding can produce only for two eigenvalues within O(eps ||M||) of
/// each other) is its mean diagonal value times I up to O(eps ||M||).  The
/// diagonal of T, each 2 x 2 block replaced by its mean, is thus within
/// O(eps ||M||) of M's eigenvalues (Weyl), the accuracy of a symmetric
/// eigensolver.
template <typename Scalar>
Vector<Scalar> symmetric_schur_diagonal(const Matrix<Scalar>& T) {
  const Eigen::Index n = T.rows();
  Vector<Scalar> d(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    if (starts_block(T, i)) {
      d(i) = d(i + 1) = Scalar(0.5) * (T(i, i) + T(i + 1, i + 1));
      ++i;
    } else {
      d(i) = T(i, i);
    }
  }
  return d;
}

/// Eigenvalues of a symmetric matrix, ascending (see symmetric_schur_diagonal).
template <typename Scalar>
Vector<Scalar> symmetric_eigenvalues_dynamic(const Matrix<Scalar>& M) {
  const SchurForm<Scalar> s = real_schur_dynamic(M, false);
  if (!s.ok) return Vector<Scalar>::Constant(M.rows(), std::numeric_limits<Scalar>::quiet_NaN());
  Vector<Scalar> d = symmetric_schur_diagonal(s.T);
  std::sort(d.data(), d.data() + d.size());
  return d;
}

/// Principal square root of a symmetric PSD matrix, U diag(sqrt(d)) U^T from
/// the real Schur form M = U T U^T with d = symmetric_schur_diagonal(T) (see
/// there: M = U diag(d) U^T + O(eps ||M||)); negative rounding-level entries of
/// d are clamped to 0 (the caller has validated PSD already).  The result is
/// symmetrised, (X + X^T) / 2.
template <typename Scalar>
Matrix<Scalar> psd_sqrt_dynamic(const Matrix<Scalar>& M) {
  if (M.size() == 0) return Matrix<Scalar>(M.rows(), M.cols());
  const SchurForm<Scalar> s = real_schur_dynamic(M, true);
  if (!s.ok) throw_domain_error("psd_sqrt: the Schur decomposition did not converge");
  const Vector<Scalar> d = symmetric_schur_diagonal(s.T);
  Matrix<Scalar> Us = s.U;
  for (Eigen::Index j = 0; j < Us.cols(); ++j) Us.col(j) *= std::sqrt(std::max(d(j), Scalar(0)));
  const Matrix<Scalar> X = multiply(Us, transposed(s.U));
  return Scalar(0.5) * (X + X.transpose());
}

/// Cholesky factorisation M = L L^T of a symmetric matrix, in place: on
/// return the lower triangle of L holds L (the strict upper triangle is set
/// to 0).  Returns false, leaving L partly overwritten, when a pivot is not
/// positive (M is not numerically positive definite) or not finite.
///
/// Plain loops (the right-looking, unblocked algorithm: column j of L is
/// column j of the updated M divided by the square root of its pivot).  The
/// matrices factored here (R, R + B^T X B, the noise covariances) are small;
/// Eigen's blocked LLT would add its triangular-solve and rank-update kernels
/// to every translation unit for nothing.  Cholesky is backward stable
/// without pivoting for a positive definite matrix.
template <typename Scalar>
EIGEN_DONT_INLINE bool cholesky_in_place(Matrix<Scalar>& L) {
  const Eigen::Index n = L.rows();
  for (Eigen::Index j = 0; j < n; ++j) {
    const Scalar pivot = L(j, j);
    if (!(pivot > Scalar(0)) || !(pivot <= std::numeric_limits<Scalar>::max())) return false;
    const Scalar root = std::sqrt(pivot);
    L(j, j) = root;
    for (Eigen::Index i = j + 1; i < n; ++i) L(i, j) /= root;
    // Trailing update: M(i, k) -= L(i, j) L(k, j), lower triangle only.
    for (Eigen::Index k = j + 1; k < n; ++k) {
      const Scalar lkj = L(k, j);
      for (Eigen::Index i = k; i < n; ++i) L(i, k) -= L(i, j) * lkj;
    }
    for (Eigen::Index i = 0; i < j; ++i) L(i, j) = Scalar(0);
  }
  return true;
}

/// X = M^{-1} B for M = L L^T, L from cholesky_in_place(): forward
/// substitution with L, then back substitution with L^T, column by column.
template <typename Scalar>
EIGEN_DONT_INLINE Matrix<Scalar> cholesky_solve(const Matrix<Scalar>& L, const Matrix<Scalar>& B) {
  const Eigen::Index n = L.rows();
  Matrix<Scalar> X = B;
  for (Eigen::Index c = 0; c < X.cols(); ++c) {
    for (Eigen::Index i = 0; i < n; ++i) {  // L z = b
      Scalar v = X(i, c);
      for (Eigen::Index k = 0; k < i; ++k) v -= L(i, k) * X(k, c);
      X(i, c) = v / L(i, i);
    }
    for (Eigen::Index i = n - 1; i >= 0; --i) {  // L^T x = z
      Scalar v = X(i, c);
      for (Eigen::Index k = i + 1; k < n; ++k) v -= L(k, i) * X(k, c);
      X(i, c) = v / L(i, i);
    }
  }
  return X;
}

/// Lower Cholesky factor L, L L^T = M, of a symmetric positive definite M
/// (the caller has validated M; see cholesky_in_place).
template <typename Scalar>
Matrix<Scalar> cholesky_lower_dynamic(const Matrix<Scalar>& M) {
  Matrix<Scalar> L = M;
  if (!cholesky_in_place(L)) throw_domain_error("cholesky: the matrix is not numerically positive definite");
  return L;
}

/// LU factorisation with partial (row) pivoting, P W = L U, of a square W:
/// LU holds L below the diagonal (unit diagonal implied) and U on and above
/// it; row i of P W is row perm[i] of W.
template <typename Scalar>
struct LuFactor {
  Matrix<Scalar> LU;
  std::vector<Eigen::Index> perm;
};

/// See LuFactor.  Plain loops (Gaussian elimination with the largest pivot of
/// each column, backward stable in practice; the DARE's W_k are small).  A
/// zero pivot is not treated: the solve then gives non-finite entries, which
/// the caller checks for.  (Eigen's PartialPivLU, blocked, would add its
/// own kernels to every translation unit that solves a DARE.)
template <typename Scalar>
EIGEN_DONT_INLINE LuFactor<Scalar> lu_factor(const Matrix<Scalar>& W) {
  const Eigen::Index n = W.rows();
  LuFactor<Scalar> f{W, std::vector<Eigen::Index>(static_cast<std::size_t>(n))};
  Matrix<Scalar>& a = f.LU;
  for (Eigen::Index i = 0; i < n; ++i) f.perm[static_cast<std::size_t>(i)] = i;
  for (Eigen::Index j = 0; j < n; ++j) {
    Eigen::Index p = j;
    for (Eigen::Index i = j + 1; i < n; ++i)
      if (std::abs(a(i, j)) > std::abs(a(p, j))) p = i;
    if (p != j) {
      a.row(p).swap(a.row(j));
      std::swap(f.perm[static_cast<std::size_t>(p)], f.perm[static_cast<std::size_t>(j)]);
    }
    const Scalar pivot = a(j, j);
    for (Eigen::Index i = j + 1; i < n; ++i) a(i, j) /= pivot;
    for (Eigen::Index k = j + 1; k < n; ++k) {
      const Scalar ajk = a(j, k);
      for (Eigen::Index i = j + 1; i < n; ++i) a(i, k) -= a(i, j) * ajk;
    }
  }
  return f;
}

/// X = W^{-1} B from lu_factor(W): X = U^{-1} L^{-1} P B, column by column.
template <typename Scalar>
EIGEN_DONT_INLINE Matrix<Scalar> lu_solve(const LuFactor<Scalar>& f, const Matrix<Scalar>& B) {
  const Matrix<Scalar>& a = f.LU;
  const Eigen::Index n = a.rows();
  Matrix<Scalar> X(n, B.cols());
  for (Eigen::Index c = 0; c < B.cols(); ++c) {
    for (Eigen::Index i = 0; i < n; ++i) X(i, c) = B(f.perm[static_cast<std::size_t>(i)], c);
    for (Eigen::Index i = 0; i < n; ++i) {  // L z = P b (unit diagonal)
      Scalar v = X(i, c);
      for (Eigen::Index k = 0; k < i; ++k) v -= a(i, k) * X(k, c);
      X(i, c) = v;
    }
    for (Eigen::Index i = n - 1; i >= 0; --i) {  // U x = z
      Scalar v = X(i, c);
      for (Eigen::Index k = i + 1; k < n; ++k) v -= a(i, k) * X(k, c);
      X(i, c) = v / a(i, i);
    }
  }
  return X;
}

/// Eigenvalues of a square, non-empty matrix, read off its real Schur form
/// (NaN if the Schur iteration failed): T(i, i) for a 1 x 1 block; for a
/// 2 x 2 block [[a, b], [c, d]], the pair m +- i sqrt(-(p^2 + b c)) with
/// m = (a + d) / 2 and p = (a - d) / 2 (its characteristic polynomial; the
/// block is scaled by its largest entry first so that p^2 and b c cannot
/// overflow).  Eigen's RealSchur leaves 2 x 2 blocks only for complex pairs;
/// should p^2 + b c be >= 0 the two real roots m +- sqrt(p^2 + b c) are taken.
template <typename Scalar>
Eigen::Matrix<std::complex<Scalar>, Eigen::Dynamic, 1> eigenvalues_dynamic(const Matrix<Scalar>& A) {
  using Complex = std::complex<Scalar>;
  const Eigen::Index n = A.rows();
  const SchurForm<Scalar> s = real_schur_dynamic(A, false);
  const Matrix<Scalar>& T = s.T;
  const Scalar nan = std::numeric_limits<Scalar>::quiet_NaN();
  Eigen::Matrix<Complex, Eigen::Dynamic, 1> ev(n);
  if (!s.ok) return ev.setConstant(Complex(nan, nan));
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!starts_block(T, i)) {
      ev(i) = Complex(T(i, i), Scalar(0));
      continue;
    }
    const Scalar a = T(i, i), b = T(i, i + 1), c = T(i + 1, i), d = T(i + 1, i + 1);
    const Scalar m = Scalar(0.5) * (a + d);
    Scalar p = Scalar(0.5) * (a - d);
    const Scalar w = std::max({std::abs(p), std::abs(b), std::abs(c)});
    p /= w;
    const Scalar disc = p * p + (b / w) * (c / w);  // (p^2 + b c) / w^2
    const Scalar r = w * std::sqrt(std::abs(disc));
    if (disc < Scalar(0)) {
      ev(i) = Complex(m, r);
      ev(i + 1) = Complex(m, -r);
    } else {
      ev(i) = Complex(m + r, Scalar(0));
      ev(i + 1) = Complex(m - r, Scalar(0));
    }
    ++i;
  }
  return ev;
}

/// Spectral radius max |lambda_i(A)| of a square matrix (0 if empty; NaN if
/// the Schur iteration failed, which every caller's `rho < 1` test rejects).
template <typename Scalar>
Scalar spectral_radius_dynamic(const Matrix<Scalar>& A) {
  if (A.size() == 0) return Scalar(0);
  const auto ev = eigenvalues_dynamic(A);
  Scalar rho = 0;
  for (Eigen::Index i = 0; i < ev.size(); ++i) {
    const Scalar r = std::abs(ev(i));
    if (!(r <= rho)) rho = r;  // NaN propagates
  }
  return rho;
}

/// The square upper-triangular factor R of M = Q [R; 0] (M transposed first
/// if it is wide), by Givens rotations: min(rows, cols) square, with M's
/// singular values (Q is orthogonal; backward stable).
template <typename Scalar>
Matrix<Scalar> triangular_factor_dynamic(const Matrix<Scalar>& M) {
  Matrix<Scalar> T = M.rows() >= M.cols() ? M : Matrix<Scalar>(M.transpose());
  const Eigen::Index r = T.rows(), c = T.cols();
  if (r > c) {
    // Column by column, bottom up: rotate rows (i - 1, i) to zero T(i, j).
    for (Eigen::Index j = 0; j < c; ++j)
      for (Eigen::Index i = r - 1; i > j; --i) {
        if (T(i, j) == Scalar(0)) continue;
        Eigen::JacobiRotation<Scalar> G;
        G.makeGivens(T(i - 1, j), T(i, j));
        T.applyOnTheLeft(i - 1, i, G.adjoint());
        T(i, j) = Scalar(0);
      }
    T.conservativeResize(c, c);
  }
  return T;
}

/// Singular values of M, descending (min(rows, cols) of them), for the rank
/// tests of numerical_rank().
///
/// Numerical choice: M is reduced to its square triangular factor R
/// (triangular_factor_dynamic) and R goes to JacobiSVD without a QR
/// preconditioner.  Both steps are backward stable: the result agrees with
/// JacobiSVD's own (column-pivoting) QR preconditioning to rounding error,
/// O(eps ||M||).  (The default preconditioner would instantiate a
/// column-pivoting QR for each shape.)  Only is_observable() and
/// is_noise_controllable() use it, whose default tolerance (numpy's, at the
/// rounding level) needs the SVD's accuracy on exactly rank-deficient
/// matrices; the PBH test uses smallest_singular_value_dynamic().
template <typename Scalar>
Vector<Scalar> singular_values_dynamic(const Matrix<Scalar>& M) {
  Eigen::JacobiSVD<Matrix<Scalar>, Eigen::NoQRPreconditioner> svd(triangular_factor_dynamic(M));
  return svd.singularValues();
}

/// The smallest of the min(rows, cols) singular values of M, for the PBH test.
///
/// Numerical choice: with R = triangular_factor_dynamic(M) (k x k, M's
/// singular values), the symmetric matrix [[0, R], [R^T, 0]] has the
/// eigenvalues +-sigma_i(R); its k-th largest eigenvalue, from the real Schur
/// form (symmetric_eigenvalues_dynamic), is sigma_k to O(eps ||M||), the
/// absolute accuracy of an SVD.  The PBH tolerance is sqrt(eps) ||M||, far
/// above that.  (This reuses the one eigenvalue decomposition instead of
/// instantiating an SVD.)
template <typename Scalar>
Scalar smallest_singular_value_dynamic(const Matrix<Scalar>& M) {
  const Matrix<Scalar> R = triangular_factor_dynamic(M);
  const Eigen::Index k = R.rows();
  if (k == 0) return Scalar(0);
  Matrix<Scalar> S = Matrix<Scalar>::Zero(2 * k, 2 * k);
  S.topRightCorner(k, k) = R;
  S.bottomLeftCorner(k, k) = R.transpose();
  const Vector<Scalar> ev = symmetric_eigenvalues_dynamic(S);  // ascending
  return ev(k);  // the k-th largest of 2k
}

/// The PBH test of find_uncontrollable_unstable_mode() (see there) on
/// dynamic-size matrices; Real is the input's type.  The modes tested are
/// those with |lambda| >= min_modulus (default 1 - sqrt(eps), "unstable or
/// marginal"; the DARE's detectability check after a solve passes
/// 1 + sqrt(eps), "unstable beyond the eigenvalue tolerance").
template <typename Real>
bool find_uncontrollable_unstable_mode_dynamic(const Matrix<Real>& A, const Matrix<Real>& B,
                                               std::complex<Real>* mode, Real min_modulus = Real(-1)) {
  // Working precision: double for float input (see the front end), else Real.
  using Work = std::conditional_t<std::is_same<Real, float>::value, double, Real>;
  using Mat = Matrix<Work>;
  const Eigen::Index n = A.rows();
  if (n == 0) return false;
  const Mat Aw = A.template cast<Work>();
  const Mat Bw = B.template cast<Work>();
  const auto lambdas = eigenvalues_dynamic<Work>(Aw);
  // Tolerances of the input type Real.
  const Work root_eps = std::sqrt(Work(eps<Real>()));
  const Work from = min_modulus < Real(0) ? Work(1) - root_eps : Work(min_modulus);
  Work scale = std::max(Work(1), max_abs(Aw));
  if (Bw.size() > 0) scale = std::max(scale, max_abs(Bw));
  // [lambda I - A, B] = Mr + i Mi, Mr = [Re(lambda) I - A, B] and
  // Mi = [Im(lambda) I, 0], through its real embedding [[Mr, -Mi], [Mi, Mr]]
  // (2n x 2(n + q)): sigma_n of the complex matrix is the 2n-th singular
  // value of the embedding.  E0 is the embedding for lambda = 0.
  const Eigen::Index w = n + Bw.cols();
  Mat E0 = Mat::Zero(2 * n, 2 * w);
  E0.topLeftCorner(n, n) = -Aw;
  E0.block(0, n, n, Bw.cols()) = Bw;
  E0.bottomRightCorner(n, w) = E0.topLeftCorner(n, w);
  for (Eigen::Index i = 0; i < n; ++i) {
    const std::complex<Work> lambda = lambdas(i);
    if (!(std::abs(lambda) >= from)) continue;
    Mat E = E0;
    E.topLeftCorner(n, n).diagonal().array() += lambda.real();
    E.block(n, w, n, n).diagonal().array() += lambda.real();
    E.block(0, w, n, n).diagonal().setConstant(-lambda.imag());  // -Mi
    E.block(n, 0, n, n).diagonal().setConstant(lambda.imag());   //  Mi
    if (smallest_singular_value_dynamic<Work>(E) <= root_eps * scale * Work(n)) {
      if (mode) *mode = std::complex<Real>(static_cast<Real>(lambda.real()), static_cast<Real>(lambda.imag()));
      return true;
    }
  }
  return false;
}

/// The cores held by the precompiled library, for the scalar S (double;
/// float too with ONLINEKF_PRECOMPILED_FLOAT).  KEYWORD is `extern template`
/// (declarations, below) or `template` (src/linalg.cpp).
#define ONLINEKF_LINALG_INSTANTIATIONS(KEYWORD, S)                                                    \
  KEYWORD SchurForm<S> real_schur_dynamic<S>(const Matrix<S>&, bool);                                 \
  KEYWORD Vector<S> symmetric_eigenvalues_dynamic<S>(const Matrix<S>&);                               \
  KEYWORD Matrix<S> psd_sqrt_dynamic<S>(const Matrix<S>&);                                            \
  KEYWORD bool cholesky_in_place<S>(Matrix<S>&);                                                      \
  KEYWORD Matrix<S> cholesky_solve<S>(const Matrix<S>&, const Matrix<S>&);                            \
  KEYWORD Matrix<S> cholesky_lower_dynamic<S>(const Matrix<S>&);                                      \
  KEYWORD LuFactor<S> lu_factor<S>(const Matrix<S>&);                                                 \
  KEYWORD Matrix<S> lu_solve<S>(const LuFactor<S>&, const Matrix<S>&);                                \
  KEYWORD Matrix<S> multiply<S>(const Matrix<S>&, const Matrix<S>&);                                  \
  KEYWORD Eigen::Matrix<std::complex<S>, Eigen::Dynamic, 1> eigenvalues_dynamic<S>(const Matrix<S>&); \
  KEYWORD S spectral_radius_dynamic<S>(const Matrix<S>&);                                             \
  KEYWORD Matrix<S> triangular_factor_dynamic<S>(const Matrix<S>&);                                   \
  KEYWORD Vector<S> singular_values_dynamic<S>(const Matrix<S>&);                                     \
  KEYWORD S smallest_singular_value_dynamic<S>(const Matrix<S>&);                                     \
  KEYWORD bool find_uncontrollable_unstable_mode_dynamic<S>(const Matrix<S>&, const Matrix<S>&, std::complex<S>*, S);

#if defined(ONLINEKF_PRECOMPILED)
ONLINEKF_LINALG_INSTANTIATIONS(extern template, double)
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
ONLINEKF_LINALG_INSTANTIATIONS(extern template, float)
#endif

// ---------------------------------------------------------------------------
// Front ends (any Eigen expression; they copy to dynamic size and forward).
// ---------------------------------------------------------------------------

/// Eigenvalues of a symmetric matrix, ascending.
template <typename Derived>
Vector<typename Derived::Scalar> symmetric_eigenvalues(const Eigen::MatrixBase<Derived>& M) {
  return symmetric_eigenvalues_dynamic(to_dynamic(M));
}

/// Throws std::invalid_argument unless M is square, symmetric and positive
/// semidefinite (smallest eigenvalue >= -n eps * largest |eigenvalue| * 10).
template <typename Derived>
void check_symmetric_psd(const char* who, const char* name, const Eigen::MatrixBase<Derived>& M) {
  using Scalar = typename Derived::Scalar;
  if (M.rows() != M.cols()) throw_invalid_argument(std::string(who) + ": " + name + " must be square");
  if (!is_symmetric(M)) throw_invalid_argument(std::string(who) + ": " + name + " must be symmetric");
  if (M.size() == 0) return;
  const auto ev = symmetric_eigenvalues(M);
  const Scalar scale = std::max(std::abs(ev(0)), std::abs(ev(ev.size() - 1)));
  if (!(ev(0) >= -Scalar(10) * Scalar(M.rows()) * eps<Scalar>() * scale)) {  // NaN: no convergence
    std::ostringstream os;
    os << who << ": " << name << " must be positive semidefinite (smallest eigenvalue " << ev(0) << ")";
    throw_invalid_argument(os.str());
  }
}

/// Throws std::invalid_argument unless M is square, symmetric and positive
/// definite (smallest eigenvalue > n eps * largest eigenvalue * 10).
template <typename Derived>
void check_symmetric_pd(const char* who, const char* name, const Eigen::MatrixBase<Derived>& M) {
  using Scalar = typename Derived::Scalar;
  if (M.rows() != M.cols()) throw_invalid_argument(std::string(who) + ": " + name + " must be square");
  if (!is_symmetric(M)) throw_invalid_argument(std::string(who) + ": " + name + " must be symmetric");
  if (M.size() == 0) throw_invalid_argument(std::string(who) + ": " + name + " must not be empty");
  const auto ev = symmetric_eigenvalues(M);
  if (!(ev(0) > Scalar(10) * Scalar(M.rows()) * eps<Scalar>() * std::abs(ev(ev.size() - 1)))) {
    std::ostringstream os;
    os << who << ": " << name << " must be positive definite (smallest eigenvalue " << ev(0) << ")";
    throw_invalid_argument(os.str());
  }
}

/// Spectral radius max |lambda_i(A)| of a square matrix (0 if empty).
template <typename Derived>
typename Derived::RealScalar spectral_radius(const Eigen::MatrixBase<Derived>& A) {
  return spectral_radius_dynamic(to_dynamic(A));
}

/// Numerical rank from the singular values.  Default tolerance, as in
/// numpy.linalg.matrix_rank: max(rows, cols) * sigma_max * eps.
template <typename Derived>
Eigen::Index numerical_rank(const Eigen::MatrixBase<Derived>& M, typename Derived::RealScalar tol = -1) {
  using Real = typename Derived::RealScalar;
  if (M.size() == 0) return 0;
  const Vector<Real> s = singular_values_dynamic(to_dynamic(M));
  if (tol < 0) tol = Real(std::max(M.rows(), M.cols())) * s(0) * eps<Real>();
  return static_cast<Eigen::Index>((s.array() > tol).count());
}

/// Popov-Belevitch-Hautus test of (A, B): returns an eigenvalue lambda of A
/// with |lambda| >= 1 - sqrt(eps) for which [lambda I - A, B] loses rank, or
/// nothing (as a bool) when every such mode is controllable.  The rank
/// tolerance is sqrt(eps) * max(1, ||[A B]||): eigenvalues of a defective A
/// (a Jordan block) are only accurate to about sqrt(eps), so a tighter
/// tolerance would call uncontrollable modes controllable.
///
/// Numerical choices:
///  * the rank of the complex matrix [lambda I - A, B] is read off the real
///    singular values of its real embedding [[Re, -Im], [Im, Re]], which has
///    the same singular values, each twice; no complex decomposition is
///    instantiated;
///  * float input is tested in double.  The tolerances stay those of float
///    (the data and the DARE that follows are float), but the eigenvalues and
///    singular values are computed in double: the eigenvalues of a defective
///    float A are more accurate, and no complex<float> arithmetic runs
///    (Eigen 3.4.0's SSE pset1<Packet2cf> reads a 4-byte aligned
///    std::complex<float> through a `const double*`, undefined behaviour
///    that UBSan reports; upstream Eigen has since fixed it).
/// Nothing here is on a hot path.
template <typename DA, typename DB>
bool find_uncontrollable_unstable_mode(const Eigen::MatrixBase<DA>& A, const Eigen::MatrixBase<DB>& B,
                                       std::complex<typename DA::RealScalar>* mode) {
  return find_uncontrollable_unstable_mode_dynamic(to_dynamic(A), to_dynamic(B), mode);
}

/// Principal square root of a symmetric PSD matrix (negative rounding-level
/// eigenvalues are clamped to 0: the caller has validated PSD already), with
/// M's compile-time sizes.
template <typename Derived>
Eigen::Matrix<typename Derived::Scalar, Derived::RowsAtCompileTime, Derived::ColsAtCompileTime> psd_sqrt(
    const Eigen::MatrixBase<Derived>& M) {
  Eigen::Matrix<typename Derived::Scalar, Derived::RowsAtCompileTime, Derived::ColsAtCompileTime> out;
  copy_elementwise(out, psd_sqrt_dynamic(to_dynamic(M)));
  return out;
}

}  // namespace detail
}  // namespace onlinekf
