// onlinekf (internal): the epoch schedule of Algorithm 1 (Section III) and
// the validation of the predictors' settings.  Independent of the scalar
// type, so float and double predictors share one copy of it.
//
//   * warm-up k = 0 ... T_init - 1, default T_init = ceil(2 beta ln 2 beta)
//     (Lemma III.1), raised until p_1 + f < T_init;
//   * epoch i >= 1 covers k = T_i ... 2 T_i - 1 with T_i = 2^(i-1) T_init;
//   * past horizon p_i = max(1, ceil(beta ln T_i)) -- natural logarithm,
//     rounded up -- capped at max_past_horizon P if given, or a constant
//     past_horizon; p_i is final (the same for every later epoch) with a
//     constant past_horizon or once it reaches P (the uncapped schedule does
//     not decrease);
//   * every epoch needs p_i + f < T_i, so that its re-fit has a sample.
// IWYU pragma: private, include "onlinekf/online_predictor.hpp"
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>

#include "onlinekf/error.hpp"
#include "onlinekf/options.hpp"

namespace onlinekf {
namespace detail {

/// Shape of one regression: m outputs, q inputs per record, f extra future
/// outputs in the target (see the header comment).
struct RegressionLayout {
  /// Outputs m >= 1.
  Eigen::Index outputs = 1;
  /// Inputs q >= 0 stored beside each output (only with lead == 0).
  Eigen::Index inputs = 0;
  /// f >= 0: the target is y_t ... y_{t+f}.
  std::size_t lead = 0;
  /// Entries per stored record (m + q).
  Eigen::Index record() const { return outputs + inputs; }
  /// Entries of one target, m (f + 1).
  Eigen::Index targets() const { return outputs * static_cast<Eigen::Index>(lead + 1); }
};

/// The epoch schedule of one predictor: T_init and p(T), validated.
class EpochSchedule {
 public:
  /// Upper bound on T_init times the record size (and on past_horizon):
  /// 2^40 stored entries.
  static constexpr std::size_t kMaxHistoryEntries = std::size_t(1) << 40;

  /// Default T_init for the given options and future horizon f:
  /// ceil(2 beta ln(2 beta)) (Lemma III.1), at least 1, raised until
  /// p_1 + f < T_init.  Returns a value above kMaxHistoryEntries when beta is
  /// too large for any storable T_init.
  static std::size_t default_t_init(const OnlinePredictorOptions& options, std::size_t lead = 0) {
    constexpr std::size_t too_large = kMaxHistoryEntries + 1;
    if (lead >= kMaxHistoryEntries) return too_large;
    const double b2 = 2.0 * options.beta;
    const double raw = b2 > 1.0 ? std::ceil(b2 * std::log(b2)) : 1.0;
    if (!(raw <= double(kMaxHistoryEntries))) return too_large;
    std::size_t T = static_cast<std::size_t>(std::max(1.0, raw));
    if (options.past_horizon) {
      const std::size_t p = *options.past_horizon;
      return p >= kMaxHistoryEntries ? too_large : std::max(T, p + lead + 1);
    }
    // p(T) + f < T holds for every T past the smallest such T >= beta
    // (beta ln T - T decreases there): scan a little, then bisect between
    // doublings.
    auto fits = [&](std::size_t t) {
      const std::size_t p = horizon_of(options, t);
      return p < t && lead < t - p;
    };
    for (int i = 0; i < 1024; ++i, ++T)
      if (fits(T)) return T;
    std::size_t lo = T, hi = 2 * T;
    while (!fits(hi)) {
      lo = hi;
      hi *= 2;
      if (hi > kMaxHistoryEntries) return too_large;
    }
    while (hi - lo > 1) {
      const std::size_t mid = lo + (hi - lo) / 2;
      (fits(mid) ? hi : lo) = mid;
    }
    return hi;
  }

  /// Past horizon p that `options` give an epoch of length T:
  /// max(1, ceil(beta ln T)) or the constant past_horizon.
  static std::size_t horizon_of(const OnlinePredictorOptions& options, std::size_t T) {
    if (options.past_horizon) return *options.past_horizon;
    const std::size_t p = uncapped_horizon(options.beta, T);
    return options.max_past_horizon ? std::min(p, *options.max_past_horizon) : p;
  }

  /// Whether the past horizon of an epoch of length T is final, i.e. every
  /// later epoch has the same p: a constant past_horizon, or p(T) has
  /// reached max_past_horizon.
  static bool horizon_is_final(const OnlinePredictorOptions& options, std::size_t T) {
    if (options.past_horizon) return true;
    return options.max_past_horizon && uncapped_horizon(options.beta, T) >= *options.max_past_horizon;
  }

  /// p = max(1, ceil(beta ln T)), natural log, rounded up (Section III).
  /// A p beyond 2^62 (huge beta) saturates: no storable epoch has T > p.
  static std::size_t uncapped_horizon(double beta, std::size_t T) {
    const double p = std::ceil(beta * std::log(static_cast<double>(T)));
    if (!(p < 4.6e18)) return std::numeric_limits<std::size_t>::max();
    return p < 1.0 ? std::size_t(1) : static_cast<std::size_t>(p);
  }


  /// Validates `options` for `layout` (messages start with `who`) and fixes
  /// T_init.  Throws std::invalid_argument naming the offending setting.
  EpochSchedule(const char* who, const RegressionLayout& layout, const OnlinePredictorOptions& options)
      : options_(options) {
    const std::string w(who);
    const Eigen::Index m = layout.outputs;
    if (m < 1) detail::throw_invalid_argument(w + ": m must be >= 1, got " + std::to_string(m));
    if (layout.inputs < 0) detail::throw_invalid_argument(w + ": q must be >= 0, got " + std::to_string(layout.inputs));
    if (!(options.beta > 0.0) || !std::isfinite(options.beta))
      detail::throw_invalid_argument(w + ": beta must be positive and finite, got " + std::to_string(options.beta));
    if (!(options.lambda > 0.0) || !std::isfinite(options.lambda))
      detail::throw_invalid_argument(w + ": lambda must be positive and finite, got " + std::to_string(options.lambda));
    if (!(options.auto_condition_threshold >= 0.0) || !std::isfinite(options.auto_condition_threshold))
      detail::throw_invalid_argument(w + ": auto_condition_threshold must be >= 0 and finite");
    if (options.past_horizon && *options.past_horizon < 1)
      detail::throw_invalid_argument(w + ": past_horizon must be >= 1, got 0");
    if (options.max_past_horizon && *options.max_past_horizon < 1)
      detail::throw_invalid_argument(w + ": max_past_horizon must be >= 1, got 0");
    if (options.max_past_horizon && options.past_horizon)
      detail::throw_invalid_argument(w + ": max_past_horizon caps the beta ln T schedule; give it or past_horizon, not both");
    if (options.refit != RefitSchedule::AtEpochStart && options.refit != RefitSchedule::Spread)
      detail::throw_invalid_argument(w + ": refit is not a RefitSchedule");
    const std::size_t r = static_cast<std::size_t>(layout.record());
    if (r > kMaxHistoryEntries || layout.lead >= kMaxHistoryEntries)
      detail::throw_invalid_argument(w + ": the record (m + q = " + std::to_string(r) + ") or the horizon f = " +
                                     std::to_string(layout.lead) + " is too large");
    const std::size_t max_t_init = kMaxHistoryEntries / r;
    const std::string per = " for m + q = " + std::to_string(r) + ")";
    if (options.past_horizon && *options.past_horizon >= max_t_init)
      detail::throw_invalid_argument(w + ": past_horizon = " + std::to_string(*options.past_horizon) +
                                     " is too large (at most " + std::to_string(max_t_init - 1) + per);
    const std::size_t f = layout.lead;
    if (options.t_init) {
      t_init_ = *options.t_init;
      if (t_init_ < 1) detail::throw_invalid_argument(w + ": t_init must be >= 1, got 0");
      if (t_init_ > max_t_init)
        detail::throw_invalid_argument(w + ": t_init = " + std::to_string(t_init_) + " is too large (at most " +
                                       std::to_string(max_t_init) + per);
      if (options.past_horizon && *options.past_horizon + f >= t_init_)
        detail::throw_invalid_argument(w + ": past_horizon = " + std::to_string(*options.past_horizon) +
                                       (f ? " plus the horizon f = " + std::to_string(f) : std::string()) +
                                       " must be smaller than t_init = " + std::to_string(t_init_));
    } else {
      t_init_ = default_t_init(options, f);
      if (t_init_ > max_t_init) {
        // Name what makes it large: f itself, or beta's horizon p_1.
        if (default_t_init(options, 0) <= max_t_init)
          detail::throw_invalid_argument(w + ": the horizon f = " + std::to_string(f) +
                                         " is too large: its default t_init exceeds " + std::to_string(max_t_init));
        detail::throw_invalid_argument(w + ": beta = " + std::to_string(options.beta) +
                                       " is too large: its default t_init exceeds " + std::to_string(max_t_init));
      }
    }
    // p_i + f < T_i for every epoch: past horizons grow like ln T_i while
    // T_i doubles, so checking every epoch until T_i overflows is cheap.
    for (std::size_t T = t_init_; T <= std::numeric_limits<std::size_t>::max() / 4; T *= 2) {
      const std::size_t p = horizon_of(options_, T);
      if (p >= T || f >= T - p)
        detail::throw_invalid_argument(w + ": t_init = " + std::to_string(t_init_) +
                                       " is too small: the epoch of length T = " + std::to_string(T) +
                                       " would need past horizon p = " + std::to_string(p) +
                                       (f ? " and horizon f = " + std::to_string(f) + " with p + f < T"
                                          : std::string(" < T")));
    }
  }

  /// Warm-up length T_init.
  std::size_t t_init() const { return t_init_; }
  /// Past horizon p that the schedule gives an epoch of length T.
  std::size_t horizon_for(std::size_t T) const { return horizon_of(options_, T); }
  /// horizon_is_final() for these options.
  bool final_for(std::size_t T) const { return horizon_is_final(options_, T); }

 private:
  OnlinePredictorOptions options_;
  std::size_t t_init_ = 0;
};

}  // namespace detail
}  // namespace onlinekf
