// onlinekf: the machinery shared by every predictor of the paper -- doubling
// epochs, the past-horizon schedule, the batch ridge re-fit at each epoch
// start and the rank-one updates inside an epoch (Algorithm 1, Section III),
// for the three regressions of the paper:
//
//   * one-step prediction (eq. 11):        y_k            on Z_k = [y_{k-p}; ...; y_{k-1}];
//   * f-step prediction (Section VI):      Y_k = [y_k; ...; y_{k+f}] on Z_k;
//   * prediction with inputs (Section VI): y_k on Z^c_k, the past p outputs
//                                          and inputs.
//
// All three store the data as one flat history of records, one record per
// time step (y_t, or [y_t; u_t] with inputs), so that every sample
// [regressor | target] of the regression is a contiguous window of it:
//
//   regressor of time t:  records t - p ... t - 1   (d = p * record entries)
//   target of time t:     the next m (f + 1) entries: y_t ... y_{t+f}
//                         (with inputs: the first m entries of record t, y_t)
//
// With inputs the regressor is therefore interleaved,
// [y_{t-p}; u_{t-p}; ...; y_{t-1}; u_{t-1}], a fixed permutation of the
// paper's Z^c_t = [y_{t-p}; ...; y_{t-1}; u_{t-p}; ...; u_{t-1}]: the ridge
// problem is the same up to that permutation (lambda I is invariant under
// it), and InputPredictor un-permutes the coefficients into [G_p  G_p^in].
//
// Schedule (Section III): warm-up k = 0 ... T_init - 1; epoch i >= 1 covers
// k = T_i ... 2 T_i - 1 with T_i = 2^{i-1} T_init and past horizon
// p_i = max(1, ceil(beta ln T_i)) (natural logarithm, rounded up), or a
// constant past_horizon.  At time k the samples whose targets are complete
// are t = p ... k - 1 - f (t + f <= k - 1: the data y_0 ... y_{k-1}); the
// re-fit at T_i uses t = p_i ... T_i - 1 - f, so every epoch needs
// p_i + f < T_i (at least one sample).
//
// Numerical choices (see rank_one.hpp and ridge_refit.hpp for the forms):
//   * the re-fit never forms V_bar or an inverse: chunked Householder QR of
//     the stacked data [sqrt(lambda) I; Z^T | Y^T];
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

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "onlinekf/detail/epoch_schedule.hpp"
#include "onlinekf/detail/rank_one.hpp"
#include "onlinekf/detail/ridge_refit.hpp"
#include "onlinekf/detail/state_file.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/options.hpp"

namespace onlinekf {

namespace detail {

/// Epochs, horizon schedule, batch re-fits and rank-one updates shared by
/// the predictors (Algorithm 1 and its Section VI variants).  The public
/// members are the predictors' common read-only interface; the predictors
/// add predict()/update() for their own data.
template <typename Scalar_>
class EpochRegression {
 public:
  /// The floating-point type (float or double).
  using Scalar = Scalar_;
  /// Dynamic column vector of Scalar.
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  /// Dynamic column-major matrix of Scalar.
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;

  /// Upper bound on T_init times the record size (and on past_horizon):
  /// 2^40 stored entries.
  static constexpr std::size_t kMaxHistoryEntries = EpochSchedule::kMaxHistoryEntries;

  /// Default T_init for the given options and future horizon f (see
  /// EpochSchedule::default_t_init).
  static std::size_t default_t_init(const OnlinePredictorOptions& options, std::size_t lead = 0) {
    return EpochSchedule::default_t_init(options, lead);
  }

  /// Auto's default switching threshold on cond(V_bar): 0.01 / eps of the
  /// Scalar type (see the header comment for the measurement behind it).
  static Scalar default_condition_threshold() { return Scalar(0.01) / std::numeric_limits<Scalar>::epsilon(); }
  /// The threshold in use (options().auto_condition_threshold or the default).
  Scalar condition_threshold() const { return threshold_; }

  /// Largest accepted |y| (and |u|) entry: sqrt(numeric max) * 1e-6.  Then
  /// every square in the Givens rotations, the Gram products and the re-fit
  /// stays finite for up to 1e12 observations, so no update can overflow
  /// half-way and leave a corrupted state.
  static Scalar max_observation() { return std::sqrt(std::numeric_limits<Scalar>::max()) * Scalar(1e-6); }

  /// Number of outputs m.
  Eigen::Index m() const { return layout_.outputs; }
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
  /// Regressor dimension d = p_i (m + q) (0 during warm-up).
  Eigen::Index dimension() const { return static_cast<Eigen::Index>(p_) * layout_.record(); }
  /// Past horizon p that the schedule gives an epoch of length T.
  std::size_t horizon_for(std::size_t T) const { return EpochSchedule::horizon_of(options_, T); }
  /// Update form of the current epoch (Auto only before the first epoch).
  UpdateMethod active_method() const { return active_; }
  /// Estimated cond_2(V_bar) at the last re-fit (0 during warm-up).
  Scalar condition_estimate() const { return cond_; }
  /// Whether a prediction is available (k >= T_init).
  bool ready() const { return epoch_ > 0; }
  /// How many times a Sherman-Morrison step broke down (P lost positive
  /// definiteness to rounding, or overflowed) and the epoch was re-fitted
  /// from the stored history instead.
  std::size_t recoveries() const { return recoveries_; }
  /// The stored records (y_t, or [y_t; u_t] with inputs) of t = 0 ... k - 1,
  /// flattened.
  const std::vector<Scalar>& history() const { return history_; }

 protected:
  /// Validates the options for `layout` (messages start with `who`) and
  /// sets up the warm-up.  Throws std::invalid_argument.
  EpochRegression(const char* who, const RegressionLayout& layout, const OnlinePredictorOptions& options);

  /// The shape of the regression.
  const RegressionLayout& layout() const { return layout_; }

  /// Payload version of the predictors' state files (serialization.hpp).
  static constexpr std::uint32_t kStateVersion = 1;

  /// Settings stored in a state file: the layout and the options.
  struct StoredSettings {
    RegressionLayout layout;        ///< m, q, f
    OnlinePredictorOptions options; ///< as given to the constructor
  };

  /// Writes the settings and the exact state: everything the next predict()
  /// and update() read, so that a restored predictor continues bit for bit.
  void write_state(StateWriter& w) const;

  /// The settings of a state file (StateFormatError if they are missing or
  /// out of range; the constructor validates them further).
  static StoredSettings read_settings(const StateReader& r);

  /// Builds a predictor with `make` from the settings of a state file and
  /// restores its state.  Errors of the settings (the constructor's
  /// std::invalid_argument) become StateFormatError.
  template <typename Derived, typename Make>
  static Derived restore(const StateReader& r, Make make) {
    const StoredSettings s = read_settings(r);
    std::optional<Derived> out;
    try {
      out.emplace(make(s));
    } catch (const StateFormatError&) {
      throw;
    } catch (const std::invalid_argument& e) {
      detail::throw_state_format_error(std::string("state file: invalid settings: ") + e.what());
    }
    static_cast<EpochRegression&>(*out).read_state(r, s.layout);
    return std::move(*out);
  }

  /// Restores the state written by write_state() into a predictor freshly
  /// built with the file's settings.  Checks that the state is one the
  /// algorithm can reach (epoch schedule, shapes, finite values), so that a
  /// crafted file with a valid checksum cannot cause out-of-range access;
  /// throws StateFormatError, leaving *this unchanged, otherwise.
  void read_state(const StateReader& r, const RegressionLayout& layout);

  /// Throws std::invalid_argument unless v has `size` finite entries of
  /// magnitude <= max_observation(); the message starts "<Class>::update:
  /// <name>".  One pass over the entries; the message is built only on failure.
  template <typename DV>
  void check_entries(const char* name, const Eigen::MatrixBase<DV>& v, Eigen::Index size) const {
    if (v.size() != size)
      fail_update(name, std::string(" must have ") + std::to_string(size) + " entries, got " + std::to_string(v.size()));
    const Scalar bound = max_observation();
    bool finite = true, bounded = true;
    for (Eigen::Index i = 0; i < size; ++i) {
      const auto x = v(i);  // checked in the caller's type, before any rounding to Scalar
      finite = finite && std::isfinite(x);
      bounded = bounded && std::abs(x) <= bound;
    }
    if (!finite) fail_update(name, " has a NaN or infinite entry");
    if (!bounded)
      fail_update(name, " has an entry larger than " + std::to_string(double(bound)) +
                            " in magnitude; rescale the observations");
  }

  /// Room for one more record (only the warm-up can allocate: each re-fit
  /// reserves its whole epoch), so that append() cannot throw half-way.
  void reserve_record() {
    const std::size_t r = static_cast<std::size_t>(layout_.record());
    if (history_.capacity() < history_.size() + r)
      history_.reserve(std::max(2 * history_.capacity(), history_.size() + r));
  }

  /// Appends entries of the current record (after reserve_record(); the
  /// entries of one record must add up to m + q before advance()).
  template <typename DV>
  void append(const Eigen::MatrixBase<DV>& v) {
    for (Eigen::Index i = 0; i < v.size(); ++i) history_.push_back(static_cast<Scalar>(v(i)));
  }

  /// Consumes the record just appended (time k): inside an epoch the
  /// rank-one update with the sample that has just become complete,
  /// t = k - f, which also prepares the prediction from Z_{k+1}; at an epoch
  /// boundary the re-fit.  If it throws (std::domain_error: the re-fit
  /// overflowed) the record is removed again and nothing has changed.
  void advance();

  /// eq. (7): the regressor Z_t of time t with past horizon p, the records
  /// t - p ... t - 1 of the history, oldest first (d = p (m + q) entries;
  /// the sample's target follows it).  A pointer into the history, no copy.
  const Scalar* regressor(std::size_t t, std::size_t p) const {
    return history_.data() + (t - p) * static_cast<std::size_t>(layout_.record());
  }

  /// The prediction (m (f + 1) entries) for the regressor Z_k, formed by the
  /// last advance(); only when ready().
  const Vector& prediction() const { return active_ == UpdateMethod::SquareRoot ? sr_.prediction() : sm_.prediction(); }

  /// Current coefficients (targets x d, in the record-interleaved regressor
  /// order; empty during warm-up).  Allocates.
  Matrix raw_coefficients() const;

 private:
  [[noreturn]] void fail_update(const char* name, const std::string& what) const {
    detail::throw_invalid_argument(std::string(who_) + "::update: " + name + what);
  }

  static std::string scalar_name() {
    return std::is_same_v<Scalar, float> ? "float32" : std::is_same_v<Scalar, double> ? "float64" : "other";
  }

  // Batch ridge fit (eq. 10; Section VI for the variants) over the samples
  // t = p ... T - 1 - f of the history, where T is the number of stored
  // records.  With new_epoch, T starts epoch i + 1 and the update method is
  // chosen afresh; otherwise it is the recovery from a Sherman-Morrison
  // breakdown inside the epoch, which rebuilds the state at the current time
  // (Auto moves to SquareRoot for the rest of the epoch; an explicit
  // ShermanMorrison rebuilds P).  Builds everything into locals and commits
  // with non-throwing swaps.
  void refit(std::size_t T, std::size_t p, bool new_epoch);

  const char* who_;  // class name for messages (a string literal)
  RegressionLayout layout_;
  OnlinePredictorOptions options_;
  std::size_t t_init_;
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

template <typename Scalar_>
EpochRegression<Scalar_>::EpochRegression(const char* who, const RegressionLayout& layout, const OnlinePredictorOptions& options)
    : who_(who), layout_(layout), options_(options), t_init_(EpochSchedule(who, layout, options).t_init()) {
  const std::size_t r = static_cast<std::size_t>(layout.record());
  threshold_ = options.auto_condition_threshold > 0.0 ? Scalar(options.auto_condition_threshold)
                                                      : default_condition_threshold();
  // The warm-up's storage (at most 2^16 entries up front; it grows
  // geometrically beyond, and each re-fit reserves its whole epoch).
  history_.reserve(std::min<std::size_t>(t_init_ * r, std::size_t(1) << 16));
  next_refit_ = t_init_;
}

template <typename Scalar_>
void EpochRegression<Scalar_>::write_state(StateWriter& w) const {
  w.put("scalar", scalar_name());
  w.put("m", static_cast<std::uint64_t>(layout_.outputs))
      .put("q", static_cast<std::uint64_t>(layout_.inputs))
      .put("f", static_cast<std::uint64_t>(layout_.lead));
  w.put("beta", options_.beta).put("lambda", options_.lambda);
  w.put("has_t_init", bool(options_.t_init)).put("t_init", static_cast<std::uint64_t>(options_.t_init.value_or(0)));
  w.put("has_past_horizon", bool(options_.past_horizon))
      .put("past_horizon", static_cast<std::uint64_t>(options_.past_horizon.value_or(0)));
  w.put("method", static_cast<std::uint64_t>(options_.method));
  w.put("auto_condition_threshold", options_.auto_condition_threshold);
  w.put("k", static_cast<std::uint64_t>(k_))
      .put("epoch", static_cast<std::uint64_t>(epoch_))
      .put("T", static_cast<std::uint64_t>(T_))
      .put("p", static_cast<std::uint64_t>(p_))
      .put("recoveries", static_cast<std::uint64_t>(recoveries_))
      .put("active", static_cast<std::uint64_t>(active_))
      .put("cond", static_cast<double>(cond_));
  w.put_array("history", history_.data(), static_cast<Eigen::Index>(history_.size()), 1);
  if (ready()) {
    if (active_ == UpdateMethod::SquareRoot)
      sr_.write(w);
    else
      sm_.write(w);
  }
}

template <typename Scalar_>
auto EpochRegression<Scalar_>::read_settings(const StateReader& r) -> StoredSettings {
  auto count = [&](const char* name) {
    const std::uint64_t v = r.get_u64(name);
    if (v > kMaxHistoryEntries)
      detail::throw_state_format_error(std::string("state file: record '") + name + "' = " + std::to_string(v) +
                                       " is out of range");
    return v;
  };
  StoredSettings s;
  s.layout.outputs = static_cast<Eigen::Index>(count("m"));
  s.layout.inputs = static_cast<Eigen::Index>(count("q"));
  s.layout.lead = static_cast<std::size_t>(count("f"));
  s.options.beta = r.get_f64("beta");
  s.options.lambda = r.get_f64("lambda");
  if (r.get_bool("has_t_init")) s.options.t_init = static_cast<std::size_t>(count("t_init"));
  if (r.get_bool("has_past_horizon")) s.options.past_horizon = static_cast<std::size_t>(count("past_horizon"));
  const std::uint64_t method = r.get_u64("method");
  if (method > static_cast<std::uint64_t>(UpdateMethod::SquareRoot))
    detail::throw_state_format_error("state file: record 'method' = " + std::to_string(method) + " is not a method");
  s.options.method = static_cast<UpdateMethod>(method);
  s.options.auto_condition_threshold = r.get_f64("auto_condition_threshold");
  return s;
}

template <typename Scalar_>
void EpochRegression<Scalar_>::read_state(const StateReader& r, const RegressionLayout& layout) {
  auto fail = [](const std::string& what) { detail::throw_state_format_error("state file: " + what); };
  const std::string scalar = r.get_string("scalar");
  if (scalar != scalar_name()) fail("scalar type '" + scalar + "', expected '" + scalar_name() + "'");
  if (layout.outputs != layout_.outputs || layout.inputs != layout_.inputs || layout.lead != layout_.lead)
    fail("m, q, f = " + std::to_string(layout.outputs) + ", " + std::to_string(layout.inputs) + ", " +
         std::to_string(layout.lead) + " do not fit this predictor (" + std::to_string(layout_.outputs) + ", " +
         std::to_string(layout_.inputs) + ", " + std::to_string(layout_.lead) + ")");
  const std::uint64_t k = r.get_u64("k"), epoch = r.get_u64("epoch"), T = r.get_u64("T"), p = r.get_u64("p");
  const std::uint64_t recoveries = r.get_u64("recoveries"), active = r.get_u64("active");
  const double cond = r.get_f64("cond");
  const std::size_t rec = static_cast<std::size_t>(layout_.record());
  // The schedule: epoch 0 is the warm-up k < T_init; epoch i >= 1 has
  // T = 2^{i-1} T_init <= k < 2 T and p = the schedule's p(T).
  if (epoch == 0) {
    if (k >= t_init_ || T != 0 || p != 0 || active != 0 || cond != 0.0 || recoveries != 0)
      fail("inconsistent warm-up state (k = " + std::to_string(k) + ", T_init = " + std::to_string(t_init_) + ")");
  } else {
    if (epoch > 64) fail("epoch = " + std::to_string(epoch) + " is out of range");
    std::uint64_t expected_T = t_init_;
    for (std::uint64_t i = 1; i < epoch; ++i) {
      if (expected_T > kMaxHistoryEntries) fail("epoch = " + std::to_string(epoch) + " is out of range");
      expected_T *= 2;
    }
    if (T != expected_T || p != horizon_for(T) || k < T || k >= 2 * T)
      fail("inconsistent epoch state (epoch " + std::to_string(epoch) + ", T = " + std::to_string(T) +
           ", p = " + std::to_string(p) + ", k = " + std::to_string(k) + ")");
    if (active != static_cast<std::uint64_t>(UpdateMethod::ShermanMorrison) &&
        active != static_cast<std::uint64_t>(UpdateMethod::SquareRoot))
      fail("record 'active' = " + std::to_string(active) + " is not an update method");
    if (options_.method != UpdateMethod::Auto && active != static_cast<std::uint64_t>(options_.method))
      fail("record 'active' does not match the requested method");
    if (!(cond >= 0.0) || recoveries > k) fail("inconsistent records 'cond' / 'recoveries'");
  }
  if (k > kMaxHistoryEntries / rec) fail("k = " + std::to_string(k) + " is out of range");
  const Matrix hist = detail::read_finite_array<Scalar>(r, "history", static_cast<Eigen::Index>(k * rec), 1);
  if (hist.size() > 0 && !(hist.cwiseAbs().maxCoeff() <= max_observation()))
    fail("record 'history' has an entry larger than max_observation()");
  detail::ShermanMorrisonState<Scalar> sm;
  detail::SquareRootState<Scalar> sr;
  const UpdateMethod method = static_cast<UpdateMethod>(active);
  if (epoch > 0) {
    const Eigen::Index d = static_cast<Eigen::Index>(p) * layout_.record();
    if (method == UpdateMethod::SquareRoot)
      sr.read(r, d, layout_.targets());
    else
      sm.read(r, d, layout_.targets());
  }
  std::vector<Scalar> history(hist.data(), hist.data() + hist.size());
  const std::size_t need = epoch > 0 ? 2 * static_cast<std::size_t>(T) * rec
                                     : std::min<std::size_t>(t_init_ * rec, std::size_t(1) << 16);
  history.reserve(std::max(need, history.size()));
  // Commit (nothing below throws).
  history_.swap(history);
  std::swap(sm_, sm);
  std::swap(sr_, sr);
  k_ = static_cast<std::size_t>(k);
  epoch_ = static_cast<std::size_t>(epoch);
  T_ = static_cast<std::size_t>(T);
  p_ = static_cast<std::size_t>(p);
  next_refit_ = epoch > 0 ? 2 * T_ : t_init_;
  active_ = method;
  cond_ = static_cast<Scalar>(cond);
  recoveries_ = static_cast<std::size_t>(recoveries);
}

template <typename Scalar_>
void EpochRegression<Scalar_>::advance() {
  const std::size_t k = k_;
  const bool boundary = (k + 1 == next_refit_);
  const std::size_t r = static_cast<std::size_t>(layout_.record());
  bool ok = true;
  if (!boundary && ready()) {
    // Sample t = k - f: regressor records t - p ... t - 1, target right
    // after it; the next sample's regressor is one record later, and the
    // next prediction's regressor is records k + 1 - p ... k.
    const std::size_t t = k - layout_.lead;
    const Scalar* z = regressor(t, p_);
    const Scalar* y = z + p_ * r;
    const Scalar* z_pred = regressor(k + 1, p_);
    ok = active_ == UpdateMethod::SquareRoot ? sr_.update(z, y, z + r, z_pred) : sm_.update(z, y, z + r, z_pred);
  }
  if (boundary || !ok) {
    try {
      if (boundary)
        refit(k + 1, horizon_for(k + 1), true);
      else
        refit(k + 1, p_, false);
    } catch (...) {
      history_.resize(history_.size() - r);
      throw;
    }
  }
  k_ = k + 1;
}

template <typename Scalar_>
auto EpochRegression<Scalar_>::raw_coefficients() const -> Matrix {
  if (!ready()) return Matrix(layout_.targets(), 0);
  return active_ == UpdateMethod::SquareRoot ? sr_.coefficients() : sm_.coefficients();
}

template <typename Scalar_>
void EpochRegression<Scalar_>::refit(std::size_t T, std::size_t p, bool new_epoch) {
  const Eigen::Index rec = layout_.record();
  const std::size_t r = static_cast<std::size_t>(rec);
  const Eigen::Index d = static_cast<Eigen::Index>(p) * rec;
  const std::size_t end = T - layout_.lead;  // one past the last complete sample
  detail::RidgeFactorizer<Scalar> factor(d, layout_.targets(), static_cast<Scalar>(options_.lambda), rec);
  // First half, then the rest: the growth of cond(V_bar) over one doubling.
  // (Only Auto needs the first-half estimate.)
  const bool choose = new_epoch && options_.method == UpdateMethod::Auto;
  const std::size_t half = choose ? std::clamp(end / 2, p, end) : p;
  factor.add_rows(history_.data(), p, p, half);
  const Scalar cond_half = choose ? factor.condition_estimate() : Scalar(0);
  factor.add_rows(history_.data(), p, half, end);
  if (!factor.R().allFinite() || !factor.S().allFinite())
    detail::throw_domain_error(std::string(who_) + "::update: the ridge fit overflowed; rescale the observations");
  const Scalar cond = factor.condition_estimate();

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
  // The regressor of the next update (sample T - f) and of the next
  // prediction, Z_T = records T - p ... T - 1.
  const Scalar* z_next = regressor(end, p);
  const Scalar* z_pred = regressor(T, p);
  if (method == UpdateMethod::ShermanMorrison)
    sm.assign_factor(factor.factor(), layout_.targets(), z_next, z_pred);
  else
    sr.assign_factor(factor.factor(), layout_.targets(), z_pred);
  const std::size_t epoch_start = new_epoch ? T : T_;
  const std::size_t need = 2 * epoch_start * r;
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

#if defined(ONLINEKF_PRECOMPILED)
// Compiled once in onlinekf::precompiled (src/predictors.cpp).
extern template class EpochRegression<double>;
#endif

}  // namespace detail
}  // namespace onlinekf
