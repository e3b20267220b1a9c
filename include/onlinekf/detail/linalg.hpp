// onlinekf (internal): small numerical helpers shared by the model headers
// (validation of user matrices, spectral radius, rank tests).  Nothing here is
// on a hot path.
//
// Compile time: every decomposition runs in a "core" function on dynamic-size
// matrices (the *_dynamic functions), so that a translation unit instantiates
// each Eigen decomposition once per Scalar whatever the fixed sizes of its
// models, and the precompiled library (ONLINEKF_PRECOMPILED) can hold them
// for double.  The front ends taking Eigen::MatrixBase only copy and forward.
// The decompositions used are SelfAdjointEigenSolver (symmetric eigenvalues,
// PSD square root), EigenSolver (eigenvalues) and JacobiSVD without a QR
// preconditioner (singular values); JacobiSVD's default preconditioner
// instantiates two column-pivoting QRs (one for each shape) and costs several
// seconds of compile time, so a non-square matrix is reduced to a square
// triangular factor by Givens rotations first (see singular_values_dynamic).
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

#include "onlinekf/detail/types.hpp"
#include "onlinekf/error.hpp"

namespace onlinekf {
namespace detail {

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

/// Eigenvalues of a symmetric matrix, ascending.
template <typename Scalar>
Vector<Scalar> symmetric_eigenvalues_dynamic(const Matrix<Scalar>& M) {
  Eigen::SelfAdjointEigenSolver<Matrix<Scalar>> es(M, Eigen::EigenvaluesOnly);
  return es.eigenvalues();
}

/// Principal square root of a symmetric PSD matrix (negative rounding-level
/// eigenvalues are clamped to 0: the caller has validated PSD already).
template <typename Scalar>
Matrix<Scalar> psd_sqrt_dynamic(const Matrix<Scalar>& M) {
  if (M.size() == 0) return Matrix<Scalar>(M.rows(), M.cols());
  Eigen::SelfAdjointEigenSolver<Matrix<Scalar>> es(M);
  return es.eigenvectors() * es.eigenvalues().cwiseMax(0).cwiseSqrt().asDiagonal() * es.eigenvectors().transpose();
}

/// Lower Cholesky factor L, L L^T = M, of a symmetric positive definite M.
template <typename Scalar>
Matrix<Scalar> cholesky_lower_dynamic(const Matrix<Scalar>& M) {
  return Eigen::LLT<Matrix<Scalar>>(M).matrixL();
}

/// Eigenvalues of a square, non-empty matrix (EigenSolver, no eigenvectors).
template <typename Scalar>
Eigen::Matrix<std::complex<Scalar>, Eigen::Dynamic, 1> eigenvalues_dynamic(const Matrix<Scalar>& A) {
  Eigen::EigenSolver<Matrix<Scalar>> es(A, false);
  return es.eigenvalues();
}

/// Spectral radius max |lambda_i(A)| of a square matrix (0 if empty).
template <typename Scalar>
Scalar spectral_radius_dynamic(const Matrix<Scalar>& A) {
  if (A.size() == 0) return Scalar(0);
  return eigenvalues_dynamic(A).cwiseAbs().maxCoeff();
}

/// Singular values of M, descending (min(rows, cols) of them).
///
/// Numerical choice: a non-square M (transposed first if wide) is reduced to
/// its square upper-triangular factor R, M = Q [R; 0], by Givens rotations,
/// and R goes to JacobiSVD without a QR preconditioner.  Q is orthogonal, so
/// R has M's singular values, and both steps are backward stable: the result
/// agrees with JacobiSVD's own (column-pivoting) QR preconditioning to
/// rounding error, O(eps ||M||).  (The default preconditioner would
/// instantiate a column-pivoting QR for each shape, the single most
/// expensive template of these headers to compile.)
template <typename Scalar>
Vector<Scalar> singular_values_dynamic(const Matrix<Scalar>& M) {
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
  Eigen::JacobiSVD<Matrix<Scalar>, Eigen::NoQRPreconditioner> svd(T);
  return svd.singularValues();
}

/// The PBH test of find_uncontrollable_unstable_mode() (see there) on
/// dynamic-size matrices; Real is the input's type.
template <typename Real>
bool find_uncontrollable_unstable_mode_dynamic(const Matrix<Real>& A, const Matrix<Real>& B,
                                               std::complex<Real>* mode) {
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
    if (std::abs(lambda) < Work(1) - root_eps) continue;
    Mat E = E0;
    E.topLeftCorner(n, n).diagonal().array() += lambda.real();
    E.block(n, w, n, n).diagonal().array() += lambda.real();
    E.block(0, w, n, n).diagonal().setConstant(-lambda.imag());  // -Mi
    E.block(n, 0, n, n).diagonal().setConstant(lambda.imag());   //  Mi
    if (singular_values_dynamic<Work>(E)(2 * n - 1) <= root_eps * scale * Work(n)) {
      if (mode) *mode = std::complex<Real>(static_cast<Real>(lambda.real()), static_cast<Real>(lambda.imag()));
      return true;
    }
  }
  return false;
}

/// The cores held by the precompiled library for double.  KEYWORD is
/// `extern template` (declarations, below) or `template` (src/linalg.cpp).
#define ONLINEKF_LINALG_INSTANTIATIONS(KEYWORD)                                                              \
  KEYWORD Vector<double> symmetric_eigenvalues_dynamic<double>(const Matrix<double>&);                       \
  KEYWORD Matrix<double> psd_sqrt_dynamic<double>(const Matrix<double>&);                                    \
  KEYWORD Matrix<double> cholesky_lower_dynamic<double>(const Matrix<double>&);                              \
  KEYWORD Matrix<double> multiply<double>(const Matrix<double>&, const Matrix<double>&);                      \
  KEYWORD Eigen::Matrix<std::complex<double>, Eigen::Dynamic, 1> eigenvalues_dynamic<double>(                \
      const Matrix<double>&);                                                                                \
  KEYWORD double spectral_radius_dynamic<double>(const Matrix<double>&);                                     \
  KEYWORD Vector<double> singular_values_dynamic<double>(const Matrix<double>&);                             \
  KEYWORD bool find_uncontrollable_unstable_mode_dynamic<double>(const Matrix<double>&, const Matrix<double>&, \
                                                                 std::complex<double>*);                     \
  KEYWORD bool find_uncontrollable_unstable_mode_dynamic<float>(const Matrix<float>&, const Matrix<float>&,    \
                                                                std::complex<float>*);

#if defined(ONLINEKF_PRECOMPILED)
ONLINEKF_LINALG_INSTANTIATIONS(extern template)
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
  if (ev(0) < -Scalar(10) * Scalar(M.rows()) * eps<Scalar>() * scale) {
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
