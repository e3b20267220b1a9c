// onlinekf: small numerical helpers shared by the headers (validation of
// user matrices, spectral radius, rank tests).  Nothing here is on a hot path.
#pragma once

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <sstream>
#include <string>
#include <type_traits>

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
Eigen::Matrix<typename Derived::Scalar, Eigen::Dynamic, Eigen::Dynamic> to_dynamic(const Eigen::MatrixBase<Derived>& M) {
  Eigen::Matrix<typename Derived::Scalar, Eigen::Dynamic, Eigen::Dynamic> out(M.rows(), M.cols());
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

/// Eigenvalues of a symmetric matrix, ascending.
template <typename Derived>
Eigen::Matrix<typename Derived::Scalar, Eigen::Dynamic, 1> symmetric_eigenvalues(
    const Eigen::MatrixBase<Derived>& M) {
  using Mat = Eigen::Matrix<typename Derived::Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  Eigen::SelfAdjointEigenSolver<Mat> es{to_dynamic(M), Eigen::EigenvaluesOnly};
  return es.eigenvalues();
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
  using Scalar = typename Derived::Scalar;
  using Mat = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  if (A.size() == 0) return Scalar(0);
  Eigen::EigenSolver<Mat> es{to_dynamic(A), false};
  return es.eigenvalues().cwiseAbs().maxCoeff();
}

/// Numerical rank from the singular values.  Default tolerance, as in
/// numpy.linalg.matrix_rank: max(rows, cols) * sigma_max * eps.
template <typename Derived>
Eigen::Index numerical_rank(const Eigen::MatrixBase<Derived>& M, typename Derived::RealScalar tol = -1) {
  using Real = typename Derived::RealScalar;
  using Mat = Eigen::Matrix<typename Derived::Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  if (M.size() == 0) return 0;
  Eigen::JacobiSVD<Mat> svd{to_dynamic(M)};
  const auto& s = svd.singularValues();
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
///    SVD of its real embedding [[Re, -Im], [Im, Re]], which has the same
///    singular values, each twice; no complex decomposition is instantiated
///    (a complex JacobiSVD was the most expensive template of the library
///    to compile);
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
  using Real = typename DA::RealScalar;
  // Working precision: double for float input (see above), else Real.
  using Work = std::conditional_t<std::is_same<Real, float>::value, double, Real>;
  using Mat = Eigen::Matrix<Work, Eigen::Dynamic, Eigen::Dynamic>;
  const Eigen::Index n = A.rows();
  if (n == 0) return false;
  const Mat Aw = to_dynamic(A).template cast<Work>();
  const Mat Bw = to_dynamic(B).template cast<Work>();
  Eigen::EigenSolver<Mat> es{Aw, false};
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
    const std::complex<Work> lambda = es.eigenvalues()(i);
    if (std::abs(lambda) < Work(1) - root_eps) continue;
    Mat E = E0;
    E.topLeftCorner(n, n).diagonal().array() += lambda.real();
    E.block(n, w, n, n).diagonal().array() += lambda.real();
    E.block(0, w, n, n).diagonal().setConstant(-lambda.imag());  // -Mi
    E.block(n, 0, n, n).diagonal().setConstant(lambda.imag());   //  Mi
    Eigen::JacobiSVD<Mat> svd(E);
    if (svd.singularValues()(2 * n - 1) <= root_eps * scale * Work(n)) {
      if (mode) *mode = std::complex<Real>(static_cast<Real>(lambda.real()), static_cast<Real>(lambda.imag()));
      return true;
    }
  }
  return false;
}

/// Principal square root of a symmetric PSD matrix (negative rounding-level
/// eigenvalues are clamped to 0: the caller has validated PSD already).
template <typename Derived>
Eigen::Matrix<typename Derived::Scalar, Derived::RowsAtCompileTime, Derived::ColsAtCompileTime> psd_sqrt(
    const Eigen::MatrixBase<Derived>& M) {
  // Computed on dynamic sizes: one eigensolver instantiation per Scalar.
  using Mat = Eigen::Matrix<typename Derived::Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  if (M.size() == 0) return Mat(M.rows(), M.cols());
  Eigen::SelfAdjointEigenSolver<Mat> es{to_dynamic(M)};
  return es.eigenvectors() * es.eigenvalues().cwiseMax(0).cwiseSqrt().asDiagonal() * es.eigenvectors().transpose();
}

}  // namespace detail
}  // namespace onlinekf
