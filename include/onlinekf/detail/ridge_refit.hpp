// onlinekf (internal): the batch ridge re-fit of eq. (10) at each epoch start
// and Auto's estimate of cond(V_bar).
//
// The regression of y_t on Z_t over t = p ... T - 1 with ridge lambda (eq. 10),
//   G~ = (sum y_t Z_t^T) (lambda I + sum Z_t Z_t^T)^{-1},
// is computed by a Householder QR of the stacked data
//   [sqrt(lambda) I, 0; Z_t^T, y_t^T],
// done in chunks of rows so that memory stays O(d^2).  V_bar = R^T R is never
// formed and nothing is inverted: the factor [R | S] is handed to the
// rank-one forms (rank_one.hpp), which start from it.
// IWYU pragma: private, include "onlinekf/online_predictor.hpp"
#pragma once

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>

#include "onlinekf/detail/types.hpp"

namespace onlinekf {
namespace detail {

/// Accumulates the triangular factor of the augmented ridge data matrix
///   [sqrt(lambda) I_d, 0_{d x m}; Z_t^T, y_t^T  (t = t_begin ... t_end - 1)]
/// by chunked Householder QR.  The history is a sequence of records of
/// `stride` entries (y_t for the one-step predictor, [y_t; u_t] with inputs),
/// and row t is the contiguous window of d + m entries starting at record
/// t - p: [y_{t-p}; ...; y_{t-1} | y_t], i.e. [Z_t^T | y_t^T] with Z_t
/// oldest first (eq. 7); with f-step targets the window simply runs on to
/// y_{t+f} (Section VI).
template <typename Scalar>
class RidgeFactorizer {
 public:
  /// d = m p regressors, m targets, ridge lambda > 0, records of m entries.
  RidgeFactorizer(Eigen::Index d, Eigen::Index m, Scalar lambda) : RidgeFactorizer(d, m, lambda, m) {}
  /// d regressors, m targets, ridge lambda > 0, records of `stride` entries
  /// (row t starts at history + (t - p) stride).
  RidgeFactorizer(Eigen::Index d, Eigen::Index m, Scalar lambda, Eigen::Index stride)
      : d_(d), m_(m), stride_(stride), F_(Matrix<Scalar>::Zero(d + m, d + m)) {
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
            history + (t - p) * static_cast<std::size_t>(stride_), w);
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
  Eigen::Index d_, m_, stride_;
  Matrix<Scalar> F_;
};

/// Estimate of the 2-norm condition number of V_bar = R^T R, i.e.
/// (sigma_max(R) / sigma_min(R))^2, by power iteration on R^T R and inverse
/// power iteration (two triangular solves per step).  Both are lower bounds
/// that increase monotonically to the extreme eigenvalues of V_bar; each
/// stops once a step changes its estimate by less than 1e-3 relatively (at
/// most 40 steps), which is ample for choosing an update method.  O(d^2) per
/// step, done once per epoch.
template <typename DR>
typename DR::Scalar gram_condition_estimate(const Eigen::MatrixBase<DR>& R) {
  using Scalar = typename DR::Scalar;
  const Eigen::Index d = R.rows();
  const auto U = R.template triangularView<Eigen::Upper>();
  constexpr int kMaxSteps = 40;
  const Scalar rtol = Scalar(1e-3);
  // A deterministic start vector with no special structure.
  Vector<Scalar> v(d);
  for (Eigen::Index i = 0; i < d; ++i) v(i) = Scalar(1) + Scalar(i % 7) / Scalar(7);
  v.normalize();
  Vector<Scalar> x = v, u(d);
  Scalar smax2 = 0, sminv2 = 0;
  for (int it = 0; it < kMaxSteps; ++it) {
    u.noalias() = U * x;
    const Scalar prev = smax2;
    smax2 = u.squaredNorm();  // ||R x||^2 = x^T V_bar x with ||x|| = 1
    if (!std::isfinite(smax2)) return std::numeric_limits<Scalar>::infinity();
    if (it > 0 && smax2 - prev <= rtol * smax2) break;
    x.noalias() = U.transpose() * u;
    const Scalar nx = x.norm();
    if (!(nx > Scalar(0))) break;
    x /= nx;
  }
  x = v;
  for (int it = 0; it < kMaxSteps; ++it) {
    u = x;
    U.transpose().solveInPlace(u);  // R^{-T} x
    const Scalar prev = sminv2;
    sminv2 = u.squaredNorm();  // x^T V_bar^{-1} x with ||x|| = 1 -> 1 / lambda_min(V_bar)
    if (!std::isfinite(sminv2)) return std::numeric_limits<Scalar>::infinity();
    if (it > 0 && sminv2 - prev <= rtol * sminv2) break;
    U.solveInPlace(u);  // V_bar^{-1} x
    const Scalar nu = u.norm();
    if (!(nu > Scalar(0)) || !std::isfinite(nu)) break;
    x = u / nu;
  }
  return smax2 * sminv2;
}

}  // namespace detail
}  // namespace onlinekf
