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

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>

#include "onlinekf/detail/types.hpp"

namespace onlinekf {
namespace detail {

/// Reduces the column-major rows x cols array A (leading dimension lda,
/// rows >= cols) to upper-triangular form in place by Householder
/// reflections, H_j = I - tau v v^T with v_j = 1 (the formulas of LAPACK's
/// dlarfg, as in Eigen's makeHouseholder: beta = -sign(a_jj) ||a_j:||,
/// tau = (beta - a_jj) / beta).  The reflectors are not kept (the re-fit
/// needs only R); the entries below the diagonal are left as garbage.
///
/// Plain loops over contiguous columns: they vectorise, and cost a fraction
/// of the compile time of Eigen's blocked HouseholderQR and the GEMM kernels
/// it instantiates.
template <typename Scalar>
void householder_triangularize(Scalar* A, Eigen::Index rows, Eigen::Index cols, Eigen::Index lda) {
  for (Eigen::Index j = 0; j < cols; ++j) {
    Scalar* ONLINEKF_RESTRICT aj = A + j * lda;
    Scalar tail = 0;  // ||a_{j+1:, j}||^2
    for (Eigen::Index i = j + 1; i < rows; ++i) tail += aj[i] * aj[i];
    if (tail == Scalar(0)) continue;  // already triangular in this column: H_j = I
    const Scalar alpha = aj[j];
    const Scalar norm = std::sqrt(alpha * alpha + tail);
    const Scalar beta = alpha >= Scalar(0) ? -norm : norm;
    const Scalar tau = (beta - alpha) / beta;
    const Scalar scale = Scalar(1) / (alpha - beta);
    for (Eigen::Index i = j + 1; i < rows; ++i) aj[i] *= scale;  // v_{j+1:}
    aj[j] = beta;
    // A_{j:, c} -= tau v (v^T A_{j:, c}) for the columns c > j, two at a
    // time so that each pass over v serves two columns.
    Eigen::Index c = j + 1;
    for (; c + 1 < cols; c += 2) {
      Scalar* ONLINEKF_RESTRICT a0 = A + c * lda;
      Scalar* ONLINEKF_RESTRICT a1 = a0 + lda;
      Scalar s0 = a0[j], s1 = a1[j];
      for (Eigen::Index i = j + 1; i < rows; ++i) s0 += aj[i] * a0[i], s1 += aj[i] * a1[i];
      s0 *= tau;
      s1 *= tau;
      a0[j] -= s0;
      a1[j] -= s1;
      for (Eigen::Index i = j + 1; i < rows; ++i) a0[i] -= s0 * aj[i], a1[i] -= s1 * aj[i];
    }
    for (; c < cols; ++c) {
      Scalar* ONLINEKF_RESTRICT ac = A + c * lda;
      Scalar s = ac[j];
      for (Eigen::Index i = j + 1; i < rows; ++i) s += aj[i] * ac[i];
      s *= tau;
      ac[j] -= s;
      for (Eigen::Index i = j + 1; i < rows; ++i) ac[i] -= s * aj[i];
    }
  }
}

/// Estimate of the 2-norm condition number of V_bar = R^T R, i.e.
/// (sigma_max(R) / sigma_min(R))^2, by power iteration on R^T R and inverse
/// power iteration (two triangular solves per step).  Both are lower bounds
/// that increase monotonically to the extreme eigenvalues of V_bar; each
/// stops once a step changes its estimate by less than 1e-3 relatively (at
/// most kMaxSteps = 40 steps), which is ample for choosing an update method.
///
/// Resumable: one step() is one iteration, O(d^2) (a triangular product and
/// its transpose, or two triangular solves), so that the spread re-fit can
/// run the estimate a bounded slice per update; gram_condition_estimate()
/// runs it to the end at once, with the same operations in the same order
/// (the same result to the bit).  The state (x, the two running estimates,
/// the stage and the iteration) is what a state file stores mid-estimate;
/// u is scratch.  After reset() nothing allocates.
template <typename Scalar>
class GramConditionEstimator {
 public:
  /// Iterations of each of the two loops at most.
  static constexpr int kMaxSteps = 40;
  /// Stages: power iteration, inverse iteration, finished.
  enum Stage : int { kPower = 0, kInverse = 1, kDone = 2 };

  /// Sizes the vectors for d x d factors (allocates) and starts.
  void reset(Eigen::Index d) {
    x_.resize(d);
    u_.resize(d);
    start();
  }
  /// Starts a new estimate (no allocation).
  void start() {
    start_vector();
    smax2_ = sminv2_ = Scalar(0);
    it_ = 0;
    stage_ = kPower;
  }
  /// Whether the estimate is complete.
  bool done() const { return stage_ == kDone; }
  /// The estimate of cond_2(R^T R) (infinite if an iterate overflowed); only when done().
  Scalar value() const { return infinite_ ? std::numeric_limits<Scalar>::infinity() : smax2_ * sminv2_; }

  /// One iteration on the upper triangle of R (d x d, as given to reset();
  /// a matrix or block with direct access, row- or column-major).
  template <typename DR>
  void step(const Eigen::MatrixBase<DR>& R) {
    static_assert(bool(DR::Flags & Eigen::DirectAccessBit), "GramConditionEstimator::step needs a matrix or a block");
    const Scalar rtol = Scalar(1e-3);
    if (stage_ == kPower) {
      upper_times(R, x_, u_);
      const Scalar prev = smax2_;
      smax2_ = u_.squaredNorm();  // ||R x||^2 = x^T V_bar x with ||x|| = 1
      if (!std::isfinite(smax2_)) return finish_infinite();
      if (it_ > 0 && smax2_ - prev <= rtol * smax2_) return next_loop();
      upper_transpose_times(R, u_, x_);
      const Scalar nx = x_.norm();
      if (!(nx > Scalar(0))) return next_loop();
      x_ /= nx;
      if (++it_ == kMaxSteps) next_loop();
    } else if (stage_ == kInverse) {
      u_ = x_;
      upper_transpose_solve(R, u_);  // R^{-T} x
      const Scalar prev = sminv2_;
      sminv2_ = u_.squaredNorm();  // x^T V_bar^{-1} x with ||x|| = 1 -> 1 / lambda_min(V_bar)
      if (!std::isfinite(sminv2_)) return finish_infinite();
      if (it_ > 0 && sminv2_ - prev <= rtol * sminv2_) return finish();
      upper_solve(R, u_);  // V_bar^{-1} x
      const Scalar nu = u_.norm();
      if (!(nu > Scalar(0)) || !std::isfinite(nu)) return finish();
      x_ = u_ / nu;
      if (++it_ == kMaxSteps) finish();
    }
  }

  /// The stored state: stage, iteration, x and the two running estimates.
  int stage() const { return stage_; }
  /// Iteration within the current loop.
  int iteration() const { return it_; }
  /// The current iterate.
  const Vector<Scalar>& iterate() const { return x_; }
  /// The running estimate of lambda_max(V_bar).
  Scalar largest() const { return smax2_; }
  /// The running estimate of 1 / lambda_min(V_bar).
  Scalar inverse_smallest() const { return sminv2_; }
  /// Restores a state read from a file (x has the size given to reset();
  /// 0 <= stage < kDone, 0 <= it < kMaxSteps, checked by the caller).
  void restore(int stage, int it, const Vector<Scalar>& x, Scalar smax2, Scalar sminv2) {
    stage_ = stage;
    it_ = it;
    x_ = x;
    smax2_ = smax2;
    sminv2_ = sminv2;
    infinite_ = false;
  }

 private:
  // A deterministic start vector with no special structure.
  void start_vector() {
    for (Eigen::Index i = 0; i < x_.size(); ++i) x_(i) = Scalar(1) + Scalar(i % 7) / Scalar(7);
    x_.normalize();
    infinite_ = false;
  }
  // The four triangular operations of step(), as dot products and axpys
  // over the contiguous rows (row-major R) or columns (column-major R) of
  // the upper triangle: the same O(d^2) multiply-adds as Eigen's
  // triangular products and solves, in a different order (the same result
  // up to rounding), but compiled into two small vector kernels.  Why:
  // the spread re-fit runs the estimate only in a few updates per epoch,
  // hundreds of thousands of updates apart, so its code is never in the
  // instruction cache there; Eigen's blocked kernels made those updates
  // take ~100 instruction-cache misses each (callgrind --cache-sim=yes),
  // several microseconds on the test machine, 2-4x a median update.
  using Map = Eigen::Map<Vector<Scalar>>;
  using ConstMap = Eigen::Map<const Vector<Scalar>>;
  static Scalar dot(const Scalar* a, const Scalar* b, Eigen::Index n) { return ConstMap(a, n).dot(ConstMap(b, n)); }
  // y -= s a (n entries)
  static void axpy(Scalar s, const Scalar* a, Scalar* y, Eigen::Index n) { Map(y, n) -= s * ConstMap(a, n); }
  // Entry (i, j) of R is at R.data()[i * ld + j] (row-major) or [i + j * ld].
  template <typename DR>
  static const Scalar* line(const Eigen::MatrixBase<DR>& R, Eigen::Index i) {
    return R.derived().data() + i * R.derived().outerStride();
  }
  // u = U x (U the upper triangle of R).
  template <typename DR>
  static void upper_times(const Eigen::MatrixBase<DR>& R, const Vector<Scalar>& x, Vector<Scalar>& u) {
    const Eigen::Index d = R.rows();
    if constexpr (bool(DR::IsRowMajor)) {
      for (Eigen::Index i = 0; i < d; ++i) u(i) = dot(line(R, i) + i, x.data() + i, d - i);
    } else {
      u.setZero();
      for (Eigen::Index j = 0; j < d; ++j) axpy(-x(j), line(R, j), u.data(), j + 1);
    }
  }
  // x = U^T u.
  template <typename DR>
  static void upper_transpose_times(const Eigen::MatrixBase<DR>& R, const Vector<Scalar>& u, Vector<Scalar>& x) {
    const Eigen::Index d = R.rows();
    if constexpr (bool(DR::IsRowMajor)) {
      x.setZero();
      for (Eigen::Index i = 0; i < d; ++i) axpy(-u(i), line(R, i) + i, x.data() + i, d - i);
    } else {
      for (Eigen::Index j = 0; j < d; ++j) x(j) = dot(line(R, j), u.data(), j + 1);
    }
  }
  // b = U^{-T} b (forward substitution).
  template <typename DR>
  static void upper_transpose_solve(const Eigen::MatrixBase<DR>& R, Vector<Scalar>& b) {
    const Eigen::Index d = R.rows();
    if constexpr (bool(DR::IsRowMajor)) {
      for (Eigen::Index i = 0; i < d; ++i) {
        const Scalar* r = line(R, i);
        b(i) /= r[i];
        axpy(b(i), r + i + 1, b.data() + i + 1, d - i - 1);
      }
    } else {
      for (Eigen::Index j = 0; j < d; ++j) {
        const Scalar* c = line(R, j);
        b(j) = (b(j) - dot(c, b.data(), j)) / c[j];
      }
    }
  }
  // b = U^{-1} b (back substitution).
  template <typename DR>
  static void upper_solve(const Eigen::MatrixBase<DR>& R, Vector<Scalar>& b) {
    const Eigen::Index d = R.rows();
    if constexpr (bool(DR::IsRowMajor)) {
      for (Eigen::Index i = d - 1; i >= 0; --i) {
        const Scalar* r = line(R, i);
        b(i) = (b(i) - dot(r + i + 1, b.data() + i + 1, d - i - 1)) / r[i];
      }
    } else {
      for (Eigen::Index j = d - 1; j >= 0; --j) {
        const Scalar* c = line(R, j);
        b(j) /= c[j];
        axpy(b(j), c, b.data(), j);
      }
    }
  }
  void next_loop() {
    start_vector();
    it_ = 0;
    stage_ = kInverse;
  }
  void finish() { stage_ = kDone; }
  void finish_infinite() {
    infinite_ = true;
    stage_ = kDone;
  }

  Vector<Scalar> x_, u_;
  Scalar smax2_ = 0, sminv2_ = 0;
  int it_ = 0;
  int stage_ = kPower;
  bool infinite_ = false;
};

/// gram_condition_estimate: GramConditionEstimator run to the end on R
/// (d x d, upper triangle used); O(d^2) per iteration, at most 80
/// iterations.  Allocates its two vectors.
template <typename DR>
typename DR::Scalar gram_condition_estimate(const Eigen::MatrixBase<DR>& R) {
  GramConditionEstimator<typename DR::Scalar> e;
  e.reset(R.rows());
  while (!e.done()) e.step(R);
  return e.value();
}

/// Accumulates the triangular factor of the augmented ridge data matrix
///   [sqrt(lambda) I_d, 0_{d x m}; Z_t^T, y_t^T  (t = t_begin ... t_end - 1)]
/// (eq. 10) by a chunked Householder QR: each chunk of rows is stacked under
/// the current factor and triangularised again, so memory stays O(d^2) and
/// V_bar = R^T R is never formed.  The history is a sequence of records of
/// `stride` entries (y_t for the one-step predictor, [y_t; u_t] with
/// inputs), and row t is the contiguous window of d + m entries starting at
/// record t - p: [y_{t-p}; ...; y_{t-1} | y_t], i.e. [Z_t^T | y_t^T] with Z_t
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
  void add_rows(const Scalar* history, std::size_t p, std::size_t t_begin, std::size_t t_end);

  /// Upper-triangular factor R (d x d) with R^T R = V_bar.
  auto R() const { return F_.topLeftCorner(d_, d_); }
  /// S (d x m) with G~^T = R^{-1} S.
  auto S() const { return F_.topRightCorner(d_, m_); }
  /// [R | S] (d x (d + m)), row-major, zero below the diagonal of R.
  RowMatrix<Scalar> factor() const { return F_.topRows(d_); }
  /// gram_condition_estimate() of the current R: cond_2(V_bar), for Auto.
  Scalar condition_estimate() const;

 private:
  Eigen::Index d_, m_, stride_;
  Matrix<Scalar> F_;
};

template <typename Scalar>
void RidgeFactorizer<Scalar>::add_rows(const Scalar* history, std::size_t p, std::size_t t_begin, std::size_t t_end) {
  const Eigen::Index w = d_ + m_;
  const Eigen::Index chunk = std::max<Eigen::Index>(256, 4 * w);
  Matrix<Scalar> stack(w + chunk, w);
  for (std::size_t t0 = t_begin; t0 < t_end; t0 += static_cast<std::size_t>(chunk)) {
    const Eigen::Index rows = static_cast<Eigen::Index>(std::min<std::size_t>(chunk, t_end - t0));
    stack.topRows(w) = F_;
    for (Eigen::Index r = 0; r < rows; ++r) {
      const Scalar* row = history + (t0 + static_cast<std::size_t>(r) - p) * static_cast<std::size_t>(stride_);
      for (Eigen::Index c = 0; c < w; ++c) stack(w + r, c) = row[c];
    }
    householder_triangularize(stack.data(), w + rows, w, stack.rows());
    F_ = stack.topRows(w).template triangularView<Eigen::Upper>();
  }
}

template <typename Scalar>
auto RidgeFactorizer<Scalar>::condition_estimate() const -> Scalar { return gram_condition_estimate(R()); }

#if defined(ONLINEKF_PRECOMPILED)
// Compiled once in onlinekf::precompiled (src/predictors.cpp).
extern template class RidgeFactorizer<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class RidgeFactorizer<float>;
#endif

}  // namespace detail
}  // namespace onlinekf
