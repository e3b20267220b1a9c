// onlinekf: the regret of an online predictor against the Kalman filter,
//   R_N = sum_k ||y_k - y~_k||^2 - ||y_k - y^_k||^2        (eq. 4)
// and the cumulative square loss
//   L_N = sum_k ||y^_k - y~_k||^2                          (eq. 16)
// both summed from k = start (T_init: the warm-up is not scored, Section IV-A).
#pragma once

#include <Eigen/Dense>

#include <cstddef>
#include <string>
#include <vector>

#include "onlinekf/error.hpp"

namespace onlinekf {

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
      const Scalar e_online = (y - online).squaredNorm();
      const Scalar e_kalman = (y - kalman).squaredNorm();
      regret_ += e_online - e_kalman;
      loss_ += (kalman - online).squaredNorm();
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

}  // namespace onlinekf
