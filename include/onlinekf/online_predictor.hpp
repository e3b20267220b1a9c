// onlinekf: Algorithm 1 of Tsiamis & Pappas (2023), the online predictor that
// learns to predict y_k from y_0 ... y_{k-1} without knowing A, C, Q, R or n.
//
// Schedule (Section III):
//   * warm-up k = 0 ... T_init - 1: observe only, predict() is empty;
//   * epoch i >= 1 covers k = T_i ... 2 T_i - 1 with T_i = 2^{i-1} T_init and
//     past horizon p_i = max(1, ceil(beta * ln T_i)) -- natural logarithm,
//     rounded up -- or a constant past_horizon when one is given;
//   * at the start of epoch i: a batch ridge fit over t = p_i ... T_i - 1 of
//     the stored history (eq. 10), V_bar = lambda I + sum Z_t Z_t^T;
//   * inside the epoch: y~_k = G~_{k-1} Z_k (eq. 11), then a rank-one update
//     with (Z_k, y_k), allocation-free, O(d^2) with d = m p_i.
//
// Numerical choices:
//   * the re-fit never forms V_bar or an inverse: chunked Householder QR of
//     the stacked data [sqrt(lambda) I; Z^T | Y^T] (see recursive_least_squares.hpp);
//   * UpdateMethod::Auto picks the rank-one form once per epoch, at the re-fit:
//     it estimates kappa = cond_2(V_bar) from the factor R, both on the first
//     half of the past (t < T_i / 2) and on all of it, extrapolates the growth
//     over the coming doubling, kappa_end = kappa * max(1, kappa / kappa_half),
//     and uses Sherman-Morrison while kappa_end <= auto_condition_threshold
//     (default 0.01 / eps: 4.5e13 in double, 8.4e4 in float), otherwise the
//     square-root (QR-RLS) update, whose error grows only like
//     sqrt(kappa) * eps.  The default comes from measurement
//     (bench/long_run_accuracy.cpp, paper's Section V system, 5 seeds to
//     N = 1e6): Sherman-Morrison's prediction error stayed below
//     0.001 sqrt(R_bar) up to cond(V_bar) ~ 3.5e14 in double (~0.04 / eps in
//     float as well), about 0.01-0.02 cond eps, far below the worst case
//     cond * eps; 0.01 / eps leaves a factor ~8 for the extrapolation.
#pragma once

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "onlinekf/error.hpp"
#include "onlinekf/recursive_least_squares.hpp"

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

/// Settings of OnlinePredictor (Algorithm 1's inputs beta, lambda, T_init).
struct OnlinePredictorOptions {
  /// beta > 0: past horizon p_i = max(1, ceil(beta ln T_i)) (Theorem 1, eq. 12).
  double beta = 2.0;
  /// lambda > 0: ridge regularisation of V_bar (eq. 10).
  double lambda = 1.0;
  /// Length of the warm-up / first epoch.  Default ceil(2 beta ln 2 beta)
  /// (Lemma III.1), raised to the smallest value with p_1 < T_init.
  std::optional<std::size_t> t_init{};
  /// A constant past horizon p instead of the beta ln T schedule (e.g. the
  /// paper's p = 4 baseline); must be < T_init.
  std::optional<std::size_t> past_horizon{};
  /// Rank-one update form inside an epoch.
  UpdateMethod method = UpdateMethod::Auto;
  /// Auto switches to SquareRoot when the predicted cond(V_bar) at the end
  /// of the epoch exceeds this; 0 selects default_condition_threshold(),
  /// 0.01 / eps of the Scalar type.
  double auto_condition_threshold = 0.0;
};

/// Algorithm 1: online prediction of the next observation by ridge
/// regression on the past p outputs, with doubling epochs.
///
/// Usage per time step k: `predict()` (empty during warm-up), then
/// `update(y_k)`.  The allocation-free pair is `predict(out)` + `update(y)`.
template <typename Scalar_>
class OnlinePredictor {
 public:
  using Scalar = Scalar_;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;

  /// Predictor for m >= 1 outputs.  Throws std::invalid_argument for m = 0,
  /// beta or lambda not positive and finite, or T_init / past_horizon that
  /// leave p_i >= T_i.
  explicit OnlinePredictor(Eigen::Index m, const OnlinePredictorOptions& options = OnlinePredictorOptions{})
      : m_(m), options_(options) {
    const char* who = "OnlinePredictor";
    if (m < 1) detail::throw_invalid_argument(std::string(who) + ": m must be >= 1, got " + std::to_string(m));
    if (!(options.beta > 0.0) || !std::isfinite(options.beta))
      detail::throw_invalid_argument(std::string(who) + ": beta must be positive and finite, got " +
                                     std::to_string(options.beta));
    if (!(options.lambda > 0.0) || !std::isfinite(options.lambda))
      detail::throw_invalid_argument(std::string(who) + ": lambda must be positive and finite, got " +
                                     std::to_string(options.lambda));
    if (!(options.auto_condition_threshold >= 0.0) || !std::isfinite(options.auto_condition_threshold))
      detail::throw_invalid_argument(std::string(who) + ": auto_condition_threshold must be >= 0 and finite");
    if (options.past_horizon && *options.past_horizon < 1)
      detail::throw_invalid_argument(std::string(who) + ": past_horizon must be >= 1, got 0");
    const std::size_t max_t_init = kMaxHistoryEntries / static_cast<std::size_t>(m);
    if (options.past_horizon && *options.past_horizon >= max_t_init)
      detail::throw_invalid_argument(std::string(who) + ": past_horizon = " + std::to_string(*options.past_horizon) +
                                     " is too large (at most " + std::to_string(max_t_init - 1) + " for m = " +
                                     std::to_string(m) + ")");
    if (options.t_init) {
      t_init_ = *options.t_init;
      if (t_init_ < 1) detail::throw_invalid_argument(std::string(who) + ": t_init must be >= 1, got 0");
      if (t_init_ > max_t_init)
        detail::throw_invalid_argument(std::string(who) + ": t_init = " + std::to_string(t_init_) +
                                       " is too large (at most " + std::to_string(max_t_init) + " for m = " +
                                       std::to_string(m) + ")");
      if (options.past_horizon && *options.past_horizon >= t_init_)
        detail::throw_invalid_argument(std::string(who) + ": past_horizon = " +
                                       std::to_string(*options.past_horizon) + " must be smaller than t_init = " +
                                       std::to_string(t_init_));
    } else {
      t_init_ = default_t_init(options);
      if (t_init_ > max_t_init)
        detail::throw_invalid_argument(std::string(who) + ": beta = " + std::to_string(options.beta) +
                                       " is too large: its default t_init exceeds " + std::to_string(max_t_init));
    }
    // p_i < T_i for every epoch: past horizons grow like ln T_i while T_i
    // doubles, so checking every epoch until T_i overflows is cheap.
    for (std::size_t T = t_init_; T <= std::numeric_limits<std::size_t>::max() / 4; T *= 2) {
      const std::size_t p = horizon_for(T);
      if (p >= T)
        detail::throw_invalid_argument(std::string(who) + ": t_init = " + std::to_string(t_init_) +
                                       " is too small: the epoch of length T = " + std::to_string(T) +
                                       " would need past horizon p = " + std::to_string(p) + " < T");
    }
    threshold_ = options.auto_condition_threshold > 0.0 ? Scalar(options.auto_condition_threshold)
                                                        : default_condition_threshold();
    // The warm-up's storage (at most 2^16 entries up front; it grows
    // geometrically beyond, and each re-fit reserves its whole epoch).
    history_.reserve(std::min<std::size_t>(t_init_ * static_cast<std::size_t>(m_), std::size_t(1) << 16));
    next_refit_ = t_init_;
  }

  /// Default T_init for the given options: ceil(2 beta ln(2 beta)) (Lemma
  /// III.1), at least 1, raised until p_1 < T_init.
  /// Returns a value above kMaxHistoryEntries when beta is too large for any
  /// storable T_init.
  static std::size_t default_t_init(const OnlinePredictorOptions& options) {
    constexpr std::size_t too_large = kMaxHistoryEntries + 1;
    const double b2 = 2.0 * options.beta;
    const double raw = b2 > 1.0 ? std::ceil(b2 * std::log(b2)) : 1.0;
    if (!(raw <= double(kMaxHistoryEntries))) return too_large;
    std::size_t T = static_cast<std::size_t>(std::max(1.0, raw));
    if (options.past_horizon) {
      const std::size_t p = *options.past_horizon;
      return p >= kMaxHistoryEntries ? too_large : std::max(T, p + 1);
    }
    // p(T) < T holds for every T past the smallest such T >= beta (beta ln T
    // - T decreases there): scan a little, then bisect between doublings.
    for (int i = 0; i < 1024; ++i, ++T)
      if (horizon_of(options, T) < T) return T;
    std::size_t lo = T, hi = 2 * T;
    while (horizon_of(options, hi) >= hi) {
      lo = hi;
      hi *= 2;
      if (hi > kMaxHistoryEntries) return too_large;
    }
    while (hi - lo > 1) {
      const std::size_t mid = lo + (hi - lo) / 2;
      (horizon_of(options, mid) < mid ? hi : lo) = mid;
    }
    return hi;
  }

  /// Upper bound on T_init * m (and on past_horizon): 2^40 stored entries.
  static constexpr std::size_t kMaxHistoryEntries = std::size_t(1) << 40;

  /// Auto's default switching threshold on cond(V_bar): 0.01 / eps of the
  /// Scalar type (see the header comment for the measurement behind it).
  static Scalar default_condition_threshold() { return Scalar(0.01) / std::numeric_limits<Scalar>::epsilon(); }
  /// The threshold in use (options().auto_condition_threshold or the default).
  Scalar condition_threshold() const { return threshold_; }

  /// Number of outputs m.
  Eigen::Index m() const { return m_; }
  /// The options the predictor was built with.
  const OnlinePredictorOptions& options() const { return options_; }
  /// Warm-up length T_init.
  std::size_t t_init() const { return t_init_; }
  /// Number of observations consumed (k: the next update is y_k).
  std::size_t n_observed() const { return k_; }
  /// Current epoch i (0 during warm-up).
  std::size_t epoch() const { return epoch_; }
  /// Length T_i of the current epoch (T_init during warm-up).
  std::size_t epoch_length() const { return epoch_ == 0 ? t_init_ : T_; }
  /// Past horizon p_i of the current epoch (0 during warm-up).
  std::size_t past_horizon() const { return p_; }
  /// Regressor dimension d = m p_i (0 during warm-up).
  Eigen::Index dimension() const { return static_cast<Eigen::Index>(p_) * m_; }
  /// Past horizon p that the schedule gives an epoch of length T.
  std::size_t horizon_for(std::size_t T) const { return horizon_of(options_, T); }
  /// Update form of the current epoch (Auto only before the first epoch).
  UpdateMethod active_method() const { return active_; }
  /// Estimated cond_2(V_bar) at the last re-fit (0 during warm-up).
  Scalar condition_estimate() const { return cond_; }
  /// Whether a prediction is available (k >= T_init).
  bool ready() const { return epoch_ > 0; }

  /// Current estimate G~_{k-1} (m x m p_i; empty during warm-up).  Allocates.
  Matrix coefficients() const {
    if (!ready()) return Matrix(m_, 0);
    return active_ == UpdateMethod::SquareRoot ? sr_.coefficients() : sm_.coefficients();
  }

  /// Prediction y~_k of the next observation from y_0 ... y_{k-1} (eq. 11),
  /// or empty during the warm-up k < T_init.
  std::optional<Vector> predict() const {
    if (!ready()) return std::nullopt;
    return std::optional<Vector>(std::in_place, prediction_ref());
  }

  /// Allocation-free prediction into `out` (size m).  Returns false, leaving
  /// `out` untouched, during the warm-up.
  bool predict(Eigen::Ref<Vector> out) const {
    if (out.size() != m_)
      detail::throw_invalid_argument("OnlinePredictor::predict: out must have " + std::to_string(m_) +
                                     " entries, got " + std::to_string(out.size()));
    if (!ready()) return false;
    predict_unchecked(out);
    return true;
  }

  /// Consumes y_k.  Throws std::invalid_argument if y does not have m finite
  /// entries or one exceeds max_observation(), std::domain_error if the
  /// re-fit overflows; in every case nothing changes (time does not advance,
  /// the statistics are untouched).
  template <typename DY>
  void update(const Eigen::MatrixBase<DY>& y) {
    if (y.size() != m_)
      detail::throw_invalid_argument("OnlinePredictor::update: y must have " + std::to_string(m_) +
                                     " entries, got " + std::to_string(y.size()));
    if (!y.allFinite()) detail::throw_invalid_argument("OnlinePredictor::update: y has a NaN or infinite entry");
    // Numerical choice: |y| <= sqrt(max) * 1e-6 (1.3e148 in double, 1.8e13 in
    // float).  Then every square in the Givens rotations, the Gram products
    // and the re-fit stays finite for up to 1e12 observations, so no update
    // can overflow half-way and leave a corrupted state.
    if (!(y.cwiseAbs().maxCoeff() <= max_observation()))
      detail::throw_invalid_argument("OnlinePredictor::update: y has an entry larger than " +
                                     std::to_string(double(max_observation())) +
                                     " in magnitude; rescale the observations");
    const std::size_t k = k_;
    const bool boundary = (k + 1 == next_refit_);
    const std::size_t m = static_cast<std::size_t>(m_);
    // Room for y_k first (only the warm-up can allocate; capacity for an
    // epoch is reserved at its re-fit), so appending cannot throw half-way.
    if (history_.capacity() < history_.size() + m) history_.reserve(std::max(2 * history_.capacity(), history_.size() + m));
    for (Eigen::Index i = 0; i < m_; ++i) history_.push_back(static_cast<Scalar>(y(i)));
    // Inside an epoch: the rank-one update with (Z_k, y_k), which also
    // prepares the prediction for Z_{k+1} (both are windows of the history).
    // At an epoch boundary it is skipped, since the re-fit redoes the whole
    // past including y_k.
    bool ok = true;
    if (!boundary && ready()) {
      const Scalar* z = history_.data() + (k - p_) * m;
      const Scalar* yk = history_.data() + k * m;
      const Scalar* z_next = z + m;
      ok = active_ == UpdateMethod::SquareRoot ? sr_.update(z, yk, z_next) : sm_.update(z, yk, z_next);
    }
    if (boundary || !ok) {
      try {
        if (boundary)
          refit(k + 1, horizon_for(k + 1), true);
        else
          refit(k + 1, p_, false);
      } catch (...) {
        history_.resize(history_.size() - m);
        throw;
      }
    }
    k_ = k + 1;
  }

  /// Largest accepted |y| entry: sqrt(numeric max) * 1e-6 (see update()).
  static Scalar max_observation() { return std::sqrt(std::numeric_limits<Scalar>::max()) * Scalar(1e-6); }

  /// How many times a Sherman-Morrison step broke down (P lost positive
  /// definiteness to rounding, or overflowed) and the epoch was re-fitted
  /// from the stored history instead; see update().
  std::size_t recoveries() const { return recoveries_; }

  /// The stored observations y_0 ... y_{k-1}, flattened (k m entries).
  const std::vector<Scalar>& history() const { return history_; }

 private:
  static std::size_t horizon_of(const OnlinePredictorOptions& options, std::size_t T) {
    if (options.past_horizon) return *options.past_horizon;
    // p = max(1, ceil(beta ln T)), natural log, rounded up (Section III).
    // A p beyond 2^62 (huge beta) saturates: no storable epoch has T > p.
    const double p = std::ceil(options.beta * std::log(static_cast<double>(T)));
    if (!(p < 4.6e18)) return std::numeric_limits<std::size_t>::max();
    return p < 1.0 ? std::size_t(1) : static_cast<std::size_t>(p);
  }

  // The prediction for Z_k was formed by the last update (or re-fit).
  const Vector& prediction_ref() const {
    return active_ == UpdateMethod::SquareRoot ? sr_.prediction() : sm_.prediction();
  }
  template <typename Out>
  void predict_unchecked(Out& out) const {
    out = prediction_ref();
  }

  // Batch ridge fit (eq. 10) over t = p ... T - 1 of the history, where T is
  // the number of stored observations.  With new_epoch, T starts epoch
  // i + 1 and the update method is chosen afresh; otherwise it is the
  // recovery from a Sherman-Morrison breakdown inside the epoch, which
  // rebuilds the state at the current time (Auto moves to SquareRoot for the
  // rest of the epoch; an explicit ShermanMorrison rebuilds P).  Builds
  // everything into locals and commits with non-throwing swaps.
  void refit(std::size_t T, std::size_t p, bool new_epoch) {
    const Eigen::Index d = static_cast<Eigen::Index>(p) * m_;
    detail::RidgeFactorizer<Scalar> factor(d, m_, static_cast<Scalar>(options_.lambda));
    // First half, then the rest: the growth of cond(V_bar) over one doubling.
    // (Only Auto needs the first-half estimate.)
    const bool choose = new_epoch && options_.method == UpdateMethod::Auto;
    const std::size_t half = choose ? std::max(p, T / 2) : p;
    factor.add_rows(history_.data(), p, p, half);
    const Scalar cond_half = choose ? detail::gram_condition_estimate(factor.R()) : Scalar(0);
    factor.add_rows(history_.data(), p, half, T);
    if (!factor.R().allFinite() || !factor.S().allFinite())
      detail::throw_domain_error("OnlinePredictor::update: the ridge fit overflowed; rescale the observations");
    const Scalar cond = detail::gram_condition_estimate(factor.R());

    UpdateMethod method = options_.method;
    if (!new_epoch) {
      if (method == UpdateMethod::Auto) method = UpdateMethod::SquareRoot;
    } else if (method == UpdateMethod::Auto) {
      const Scalar growth = cond_half > Scalar(0) ? std::max(Scalar(1), cond / cond_half) : Scalar(1);
      const Scalar predicted = cond * growth;
      method = (std::isfinite(predicted) && predicted <= threshold_) ? UpdateMethod::ShermanMorrison
                                                                     : UpdateMethod::SquareRoot;
    }
    detail::ShermanMorrisonState<Scalar> sm;
    detail::SquareRootState<Scalar> sr;
    // The regressor of the next update, Z_T = [y_{T-p}; ...; y_{T-1}].
    const Scalar* z_next = history_.data() + (T - p) * static_cast<std::size_t>(m_);
    if (method == UpdateMethod::ShermanMorrison)
      sm.assign(factor.R(), factor.S(), z_next);
    else
      sr.assign(factor.R(), factor.S(), z_next);
    const std::size_t epoch_start = new_epoch ? T : T_;
    const std::size_t need = 2 * epoch_start * static_cast<std::size_t>(m_);
    if (history_.capacity() < need) history_.reserve(need);
    // Commit (nothing below throws).
    std::swap(sm_, sm);
    std::swap(sr_, sr);
    active_ = method;
    cond_ = cond;
    if (new_epoch) {
      p_ = p;
      T_ = T;
      next_refit_ = 2 * T;
      ++epoch_;
    } else {
      ++recoveries_;
    }
  }

  Eigen::Index m_;
  OnlinePredictorOptions options_;
  std::size_t t_init_ = 0;
  Scalar threshold_{};
  std::vector<Scalar> history_;
  std::size_t k_ = 0;
  std::size_t epoch_ = 0;
  std::size_t T_ = 0;
  std::size_t p_ = 0;
  std::size_t next_refit_ = 0;  // k + 1 at which the next epoch starts
  UpdateMethod active_ = UpdateMethod::Auto;
  Scalar cond_{};
  std::size_t recoveries_ = 0;
  detail::ShermanMorrisonState<Scalar> sm_;
  detail::SquareRootState<Scalar> sr_;
};

}  // namespace onlinekf
