// onlinekf: the ridge least-squares machinery behind Algorithm 1.
//
// The regression of y_t on Z_t over t = p ... k with ridge lambda (eq. 10),
//   G~_k = (sum y_t Z_t^T) (lambda I + sum Z_t Z_t^T)^{-1},
// is kept in one of two forms between epoch re-fits:
//
// * ShermanMorrisonState: P = V_bar^{-1} and G~, updated by the paper's
//   recursion (Section III, after eq. 11) in symmetric rank-one form:
//     g = P z,  a = 1 / (1 + z^T g),  P <- P - a g g^T,  G~ <- G~ + a (y - G~ z) g^T.
//   Cheapest, but P inherits the conditioning of V_bar: its relative error
//   grows like cond(V_bar) * eps.
//
// * SquareRootState: the upper-trapezoidal factor [R | S] of the augmented
//   data [sqrt(lambda) I, 0; Z^T, Y^T] = Q [R, S; 0, *], so R^T R = V_bar and
//   G~^T = R^{-1} S.  A new row [z^T | y^T] is rotated in with d Givens
//   rotations (QR-RLS); V_bar is never formed, and the prediction
//   y~ = S^T R^{-T} z costs one triangular solve.  Its error grows like
//   cond(R) * eps = sqrt(cond(V_bar)) * eps.
//
// The batch re-fit at each epoch start (ridge_factor) is a Householder QR of
// the stacked data, done in chunks of rows so that memory stays O(d^2) and
// never forms V_bar or an explicit inverse of it.
#pragma once

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>

#include "onlinekf/error.hpp"

namespace onlinekf {
namespace detail {

/// Row-major dynamic matrix (rows of [R | S] are swept by the Givens update).
template <typename Scalar>
using RowMatrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
/// Column-major dynamic matrix.
template <typename Scalar>
using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
/// Dynamic column vector.
template <typename Scalar>
using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

/// Accumulates the triangular factor of the augmented ridge data matrix
///   [sqrt(lambda) I_d, 0_{d x m}; Z_t^T, y_t^T  (t = t_begin ... t_end - 1)]
/// by chunked Householder QR.  Row t is the contiguous window
/// history[(t - p) m, (t + 1) m) = [y_{t-p}; ...; y_{t-1}; y_t], i.e.
/// [Z_t^T | y_t^T] with Z_t oldest first (eq. 7).
template <typename Scalar>
class RidgeFactorizer {
 public:
  /// d = m p regressors, m targets, ridge lambda > 0.
  RidgeFactorizer(Eigen::Index d, Eigen::Index m, Scalar lambda) : d_(d), m_(m), F_(Matrix<Scalar>::Zero(d + m, d + m)) {
    F_.topLeftCorner(d, d).diagonal().setConstant(std::sqrt(lambda));
  }

  /// Appends the rows t = t_begin ... t_end - 1 (requires t_begin >= p).
  void add_rows(const Scalar* history, std::size_t p, std::size_t t_begin, std::size_t t_end) {
    const Eigen::Index w = d_ + m_;
    const Eigen::Index chunk = std::max<Eigen::Index>(256, 4 * w);
    Matrix<Scalar> stack(w + chunk, w);
    for (std::size_t t0 = t_begin; t0 < t_end; t0 += static_cast<std::size_t>(chunk)) {
      const Eigen::Index rows = static_cast<Eigen::Index>(std::min<std::size_t>(chunk, t_end - t0));
      stack.topRows(w) = F_;
      for (Eigen::Index r = 0; r < rows; ++r) {
        const std::size_t t = t0 + static_cast<std::size_t>(r);
        stack.row(w + r) = Eigen::Map<const Eigen::Matrix<Scalar, 1, Eigen::Dynamic>>(
            history + (t - p) * static_cast<std::size_t>(m_), w);
      }
      Eigen::Ref<Matrix<Scalar>> block = stack.topRows(w + rows);
      Eigen::HouseholderQR<Eigen::Ref<Matrix<Scalar>>> qr(block);  // in place
      F_ = qr.matrixQR().topRows(w).template triangularView<Eigen::Upper>();
    }
  }

  /// Upper-triangular factor R (d x d) with R^T R = V_bar.
  auto R() const { return F_.topLeftCorner(d_, d_); }
  /// S (d x m) with G~^T = R^{-1} S.
  auto S() const { return F_.topRightCorner(d_, m_); }

 private:
  Eigen::Index d_, m_;
  Matrix<Scalar> F_;
};

/// Estimate of the 2-norm condition number of V_bar = R^T R, i.e.
/// (sigma_max(R) / sigma_min(R))^2, from 40 steps each of power iteration on
/// R^T R and inverse power iteration (two triangular solves per step).  Both
/// are lower bounds that converge to the extreme singular values; O(d^2) per
/// step, done once per epoch.
template <typename DR>
typename DR::Scalar gram_condition_estimate(const Eigen::MatrixBase<DR>& R) {
  using Scalar = typename DR::Scalar;
  const Eigen::Index d = R.rows();
  const auto U = R.template triangularView<Eigen::Upper>();
  // A deterministic start vector with no special structure.
  Vector<Scalar> v(d);
  for (Eigen::Index i = 0; i < d; ++i) v(i) = Scalar(1) + Scalar(i % 7) / Scalar(7);
  v.normalize();
  Vector<Scalar> x = v, u(d);
  Scalar smax2 = 0, sminv2 = 0;
  for (int it = 0; it < 40; ++it) {
    u.noalias() = U * x;
    smax2 = u.squaredNorm();  // ||R x||^2 with ||x|| = 1
    x.noalias() = U.transpose() * u;
    const Scalar nx = x.norm();
    if (!(nx > Scalar(0)) || !std::isfinite(nx)) break;
    x /= nx;
  }
  x = v;
  for (int it = 0; it < 40; ++it) {
    u = x;
    U.transpose().solveInPlace(u);  // R^{-T} x
    U.solveInPlace(u);              // R^{-1} R^{-T} x
    const Scalar nu = u.norm();
    if (!std::isfinite(nu)) return std::numeric_limits<Scalar>::infinity();
    sminv2 = nu;  // ||V_bar^{-1} x|| with ||x|| = 1 -> 1 / sigma_min(V_bar)
    if (!(nu > Scalar(0))) break;
    x = u / nu;
  }
  return smax2 * sminv2;
}

/// Sherman-Morrison form: P = V_bar^{-1} (d x d) and G~ (m x d).
template <typename Scalar>
class ShermanMorrisonState {
 public:
  /// Initialises from a ridge factor: P = R^{-1} R^{-T} (two triangular
  /// solves against the identity, never an inverse of V_bar), G~ = (R^{-1} S)^T.
  template <typename DR, typename DS>
  void assign(const Eigen::MatrixBase<DR>& R, const Eigen::MatrixBase<DS>& S) {
    const Eigen::Index d = R.rows();
    const Eigen::Index m = S.cols();
    Matrix<Scalar> Rinv = Matrix<Scalar>::Identity(d, d);
    R.template triangularView<Eigen::Upper>().solveInPlace(Rinv);
    P_.noalias() = Rinv * Rinv.transpose();
    Matrix<Scalar> Gt = S;
    R.template triangularView<Eigen::Upper>().solveInPlace(Gt);
    G_ = Gt.transpose();
    g_.resize(d);
    e_.resize(m);
  }

  /// y~ = G~ z (eq. 11).
  template <typename DZ, typename DO>
  void predict(const Eigen::MatrixBase<DZ>& z, Eigen::MatrixBase<DO>& out) const {
    out.noalias() = G_ * z;
  }

  /// Applies the rank-one update.  Returns false and changes nothing when P
  /// has broken down: 1 + z^T P z is not finite (overflow), or z^T P z is
  /// negative beyond its rounding error 10 d eps |z| |P z| -- impossible in
  /// exact arithmetic, since P is positive definite.
  template <typename DZ, typename DY>
  bool update(const Eigen::MatrixBase<DZ>& z, const Eigen::MatrixBase<DY>& y) {
    g_.noalias() = P_ * z;
    const Scalar zg = z.dot(g_);
    const Scalar denom = Scalar(1) + zg;
    if (!std::isfinite(denom)) return false;
    if (zg < Scalar(0) &&
        -zg > Scalar(10) * Scalar(z.size()) * std::numeric_limits<Scalar>::epsilon() * z.norm() * g_.norm())
      return false;
    const Scalar a = Scalar(1) / denom;
    e_.noalias() = y - G_ * z;
    // P <- P - a g g^T (symmetric rank-one; g g^T is exactly symmetric).
    P_.noalias() -= (a * g_) * g_.transpose();
    // G~ <- G~ + a e g^T  (= e z^T V_bar_k^{-1}, since V_bar_k^{-1} z = a g).
    G_.noalias() += (a * e_) * g_.transpose();
    return true;
  }

  /// G~ (m x d).
  const Matrix<Scalar>& coefficients() const { return G_; }
  /// P = V_bar^{-1}.
  const Matrix<Scalar>& inverse_gram() const { return P_; }

 private:
  Matrix<Scalar> P_, G_;
  Vector<Scalar> g_, e_;
};

/// Square-root (QR-RLS) form: the factor [R | S] (d x (d + m)), row-major.
template <typename Scalar>
class SquareRootState {
 public:
  /// Takes the factor from the batch re-fit.
  template <typename DR, typename DS>
  void assign(const Eigen::MatrixBase<DR>& R, const Eigen::MatrixBase<DS>& S) {
    const Eigen::Index d = R.rows();
    const Eigen::Index m = S.cols();
    RS_.resize(d, d + m);
    RS_.leftCols(d) = R.template triangularView<Eigen::Upper>();
    RS_.rightCols(m) = S;
    row_.resize(d + m);
    w_.resize(d);
    d_ = d;
    m_ = m;
  }

  /// y~ = S^T R^{-T} z: one forward substitution and an m x d product.
  template <typename DZ, typename DO>
  void predict(const Eigen::MatrixBase<DZ>& z, Eigen::MatrixBase<DO>& out) const {
    w_ = z;
    RS_.leftCols(d_).template triangularView<Eigen::Upper>().transpose().solveInPlace(w_);
    out.noalias() = RS_.rightCols(m_).transpose() * w_;
  }

  /// Rotates the row [z^T | y^T] into [R | S] with d Givens rotations.
  /// Always succeeds for finite input (returns true, for symmetry with
  /// ShermanMorrisonState).
  template <typename DZ, typename DY>
  bool update(const Eigen::MatrixBase<DZ>& z, const Eigen::MatrixBase<DY>& y) {
    row_.head(d_) = z;
    row_.tail(m_) = y;
    const Eigen::Index w = d_ + m_;
    Scalar* r = row_.data();
    for (Eigen::Index j = 0; j < d_; ++j) {
      const Scalar b = r[j];
      if (b == Scalar(0)) continue;
      Scalar* Rj = RS_.data() + j * w;
      const Scalar a = Rj[j];
      const Scalar rad = std::sqrt(a * a + b * b);
      const Scalar c = a / rad;
      const Scalar s = b / rad;
      Rj[j] = rad;
      for (Eigen::Index l = j + 1; l < w; ++l) {
        const Scalar t = Rj[l];
        Rj[l] = c * t + s * r[l];
        r[l] = c * r[l] - s * t;
      }
    }
    return true;
  }

  /// G~ = (R^{-1} S)^T (m x d); allocates, not for the hot path.
  Matrix<Scalar> coefficients() const {
    Matrix<Scalar> Gt = RS_.rightCols(m_);
    RS_.leftCols(d_).template triangularView<Eigen::Upper>().solveInPlace(Gt);
    return Gt.transpose();
  }
  /// The factor [R | S].
  const RowMatrix<Scalar>& factor() const { return RS_; }

 private:
  RowMatrix<Scalar> RS_;
  Vector<Scalar> row_;
  mutable Vector<Scalar> w_;
  Eigen::Index d_ = 0, m_ = 0;
};

}  // namespace detail
}  // namespace onlinekf
