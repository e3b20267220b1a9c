// onlinekf: the settings of the predictors (Algorithm 1 and its Section VI
// variants): beta, lambda, T_init, the past horizon and the update form.
#pragma once

#include <cstddef>
#include <optional>

namespace onlinekf {

/// How the ridge estimate is updated inside an epoch.
enum class UpdateMethod {
  Auto,             ///< chosen per epoch from the conditioning of V_bar (default)
  ShermanMorrison,  ///< recursion on V_bar^{-1} and G~ (Section III); fastest
  SquareRoot        ///< Givens QR-RLS on the factor of the data; robust
};

/// Name of an UpdateMethod ("auto", "sherman_morrison", "square_root").
inline const char* to_string(UpdateMethod method) {
  switch (method) {
    case UpdateMethod::Auto: return "auto";
    case UpdateMethod::ShermanMorrison: return "sherman_morrison";
    case UpdateMethod::SquareRoot: return "square_root";
  }
  return "unknown";
}

/// When the batch ridge re-fit of eq. (10) for a new epoch is computed.
enum class RefitSchedule {
  AtEpochStart,  ///< all at once inside the update that starts the epoch (default)
  Spread         ///< built during the previous epoch, a bounded amount of work per step
};

/// Name of a RefitSchedule ("epoch_start", "spread").
inline const char* to_string(RefitSchedule schedule) {
  switch (schedule) {
    case RefitSchedule::AtEpochStart: return "epoch_start";
    case RefitSchedule::Spread: return "spread";
  }
  return "unknown";
}

/// Settings of OnlinePredictor, MultiStepPredictor and InputPredictor
/// (Algorithm 1's inputs beta, lambda, T_init).
struct OnlinePredictorOptions {
  /// beta > 0: past horizon p_i = max(1, ceil(beta ln T_i)) (Theorem 1, eq. 12).
  double beta = 2.0;
  /// lambda > 0: ridge regularisation of V_bar (eq. 10).
  double lambda = 1.0;
  /// Length of the warm-up / first epoch.  Default ceil(2 beta ln 2 beta)
  /// (Lemma III.1), raised to the smallest value with p_1 + f < T_init
  /// (f = 0 for one-step prediction).
  std::optional<std::size_t> t_init{};
  /// A constant past horizon p instead of the beta ln T schedule (e.g. the
  /// paper's p = 4 baseline); needs p + f < T_init.
  std::optional<std::size_t> past_horizon{};
  /// Rank-one update form inside an epoch.
  UpdateMethod method = UpdateMethod::Auto;
  /// Auto switches to SquareRoot when the predicted cond(V_bar) at the end
  /// of the epoch exceeds this; 0 selects default_condition_threshold(),
  /// 0.01 / eps of the Scalar type.
  double auto_condition_threshold = 0.0;
  /// A cap P on the beta ln T schedule: p_i = min(max(1, ceil(beta ln T_i)), P).
  /// Once p_i reaches P (and always with a constant past_horizon) an epoch
  /// start needs no re-fit and the history older than the regressors need is
  /// released: memory O(d^2 + p m) instead of O(N m).  Not with past_horizon.
  std::optional<std::size_t> max_past_horizon{};
  /// When the re-fit for a new epoch is computed (see RefitSchedule).
  RefitSchedule refit = RefitSchedule::AtEpochStart;
};

}  // namespace onlinekf
