// onlinekf: the regret of an online predictor against the Kalman filter,
//   R_N = sum_k ||y_k - y~_k||^2 - ||y_k - y^_k||^2        (eq. 4)
// and the cumulative square loss
//   L_N = sum_k ||y^_k - y~_k||^2                          (eq. 16)
// both summed from k = start (T_init: the warm-up is not scored, Section IV-A).
#pragma once

#include <Eigen/Core>

#include <cstddef>
#include <string>
#include <vector>

#include "onlinekf/error.hpp"

namespace onlinekf {

/// The two terms of one scored step k.
struct RegretStep {
  /// ||y_k - y~_k||^2 - ||y_k - y^_k||^2, the step's term of eq. (4).
  double regret = 0;
  /// ||y^_k - y~_k||^2, the step's term of eq. (16).
  double square_loss = 0;
};

/// One step of eq. (4) and eq. (16) for the observation y, the learner's
/// prediction `online` (y~_k) and the oracle's `kalman` (y^_k): the one
/// place where the regret is computed (RegretTracker, cumulative_regret()
/// and monte_carlo() all call it).  No checks: the callers validate.
template <typename D1, typename D2, typename D3>
RegretStep regret_step(const Eigen::MatrixBase<D1>& y, const Eigen::MatrixBase<D2>& online,
                       const Eigen::MatrixBase<D3>& kalman) {
  return RegretStep{static_cast<double>((y - online).squaredNorm() - (y - kalman).squaredNorm()),
                    static_cast<double>((kalman - online).squaredNorm())};
}

/// Settings of RegretTracker.
struct RegretTrackerOptions {
  /// First scored time step (usually the predictor's T_init).
  std::size_t start = 0;
  /// Keep the cumulative R_k and L_k of every scored step.
  bool record = false;
};

/// Accumulates R_N (eq. 4) and L_N (eq. 16) step by step.
template <typename Scalar_>
class RegretTracker {
 public:
  using Scalar = Scalar_;

  /// Tracker for m >= 1 outputs.
  explicit RegretTracker(Eigen::Index m, const RegretTrackerOptions& options = RegretTrackerOptions{})
      : m_(m), options_(options) {
    if (m < 1) detail::throw_invalid_argument("RegretTracker: m must be >= 1, got " + std::to_string(m));
  }

  /// Scores step k (the number of add() calls so far): y the observation,
  /// online the learner's prediction y~_k, kalman the oracle's y^_k.  Steps
  /// before `start` only advance k.  Throws std::invalid_argument, changing
  /// nothing, on a size mismatch or a non-finite entry.
  template <typename D1, typename D2, typename D3>
  void add(const Eigen::MatrixBase<D1>& y, const Eigen::MatrixBase<D2>& online,
           const Eigen::MatrixBase<D3>& kalman) {
    check("y", y);
    check("online", online);
    check("kalman", kalman);
    if (k_ >= options_.start) {
      const RegretStep step = regret_step(y, online, kalman);
      regret_ += static_cast<Scalar>(step.regret);
      loss_ += static_cast<Scalar>(step.square_loss);
      if (options_.record) {
        regret_path_.push_back(regret_);
        loss_path_.push_back(loss_);
      }
    }
    ++k_;
  }

  /// R_N so far.
  Scalar regret() const { return regret_; }
  /// L_N so far.
  Scalar square_loss() const { return loss_; }
  /// Steps seen (scored or not).
  std::size_t steps() const { return k_; }
  /// Cumulative regret after each scored step (with options.record).
  const std::vector<Scalar>& regret_path() const { return regret_path_; }
  /// Cumulative square loss after each scored step (with options.record).
  const std::vector<Scalar>& square_loss_path() const { return loss_path_; }

 private:
  template <typename D>
  void check(const char* name, const Eigen::MatrixBase<D>& v) const {
    if (v.size() != m_)
      detail::throw_invalid_argument(std::string("RegretTracker::add: ") + name + " must have " +
                                     std::to_string(m_) + " entries, got " + std::to_string(v.size()));
    if (!v.allFinite())
      detail::throw_invalid_argument(std::string("RegretTracker::add: ") + name + " has a NaN or infinite entry");
  }

  Eigen::Index m_;
  RegretTrackerOptions options_;
  std::size_t k_ = 0;
  Scalar regret_{0};
  Scalar loss_{0};
  std::vector<Scalar> regret_path_, loss_path_;
};

/// Cumulative regret R_k (eq. 4) of the predictions `online` against
/// `kalman` for the observations Y (one row per time step, N x m each),
/// summed from k = start: entry k - start is R_k, k = start ... N - 1.
/// Throws std::invalid_argument, naming the argument, for shapes that
/// differ, start > N, a non-finite entry of Y or kalman, or a non-finite
/// prediction at a row >= start (rows before start, the warm-up, may be NaN).
template <typename DY, typename DO, typename DK>
std::vector<double> cumulative_regret(const Eigen::MatrixBase<DY>& Y, const Eigen::MatrixBase<DO>& online,
                                      const Eigen::MatrixBase<DK>& kalman, std::size_t start = 0) {
  const Eigen::Index N = Y.rows(), m = Y.cols();
  auto same_shape = [&](const char* name, Eigen::Index rows, Eigen::Index cols) {
    if (rows != N || cols != m)
      detail::throw_invalid_argument(std::string("regret: ") + name + " must be " + detail::shape_string(N, m) +
                                     " like Y, got " + detail::shape_string(rows, cols));
  };
  same_shape("Y_online", online.rows(), online.cols());
  same_shape("Y_kalman", kalman.rows(), kalman.cols());
  if (start > static_cast<std::size_t>(N))
    detail::throw_invalid_argument("regret: start must be in [0, N] = [0, " + std::to_string(N) + "], got " +
                                   std::to_string(start));
  if (!Y.allFinite()) detail::throw_invalid_argument("regret: Y has a NaN or infinite entry");
  if (!kalman.allFinite()) detail::throw_invalid_argument("regret: Y_kalman has a NaN or infinite entry");
  std::vector<double> out;
  out.reserve(static_cast<std::size_t>(N) - start);
  double acc = 0;
  for (Eigen::Index k = static_cast<Eigen::Index>(start); k < N; ++k) {
    if (!online.row(k).allFinite())
      detail::throw_invalid_argument("regret: Y_online has a NaN or infinite entry at row " + std::to_string(k) +
                                     " >= start");
    acc += regret_step(Y.row(k), online.row(k), kalman.row(k)).regret;
    out.push_back(acc);
  }
  return out;
}

}  // namespace onlinekf
