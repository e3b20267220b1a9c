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
//   * once p is final (a constant past_horizon, or the schedule has reached
//     max_past_horizon; EpochSchedule::horizon_is_final) the re-fit at the
//     first such epoch start is the last one: at every later epoch start p
//     does not change, and the rank-one state already is the ridge fit of
//     eq. (10) over t = p ... T_i - 1 - f (the recursion after eq. (11) adds
//     exactly those samples), so nothing is re-fitted and the history older
//     than the next regressors (records k - f - p ... k - 1) is released:
//     memory O(d^2 + (p + f) (m + q)) instead of O(N (m + q)).  Auto then
//     moves to the square-root form for good, because (a) without the
//     history a Sherman-Morrison breakdown can no longer be repaired by a
//     re-fit, and switching later would need the factor of V_bar, which P
//     only gives through an inversion; (b) no further re-fit resets
//     Sherman-Morrison's rounding error, which grows like cond(V_bar) eps
//     while cond(V_bar) keeps growing on marginally stable systems; the
//     square-root form never breaks down and its error grows like
//     sqrt(cond(V_bar)) eps.  The price is its per-step cost (about 1.5-2x
//     Sherman-Morrison at small d).  An explicit ShermanMorrison keeps the
//     old behaviour (a re-fit every epoch, the whole history kept) for the
//     same two reasons.
//   * RefitSchedule::Spread builds the factor of the next epoch's re-fit
//     during the current epoch, two Givens-rotated rows per step (SpreadFit
//     below), so that no update does O(T) work; the update that starts the
//     epoch does only Auto's two condition estimates (O(d^2) iterations) and
//     the chosen form's assignment (O(d^3) for Sherman-Morrison), both
//     independent of T.  Same samples, same split point for Auto, so the
//     predictions equal AtEpochStart's up to rounding (Givens instead of
//     Householder).  The first epoch's fit (at T_init, during the warm-up)
//     and the repair of a Sherman-Morrison breakdown stay batch re-fits.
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
  /// The stored records (y_t, or [y_t; u_t] with inputs) of
  /// t = history_begin() ... k - 1, flattened.
  const std::vector<Scalar>& history() const { return history_; }
  /// Time of the first stored record: 0 until p is final (see the header
  /// comment), then the oldest record the next regressors need.
  std::size_t history_begin() const { return base_; }
  /// Whether p is final and the history is released: no epoch start
  /// re-fits any more (see the header comment).
  bool history_released() const { return steady_; }

 protected:
  /// Validates the options for `layout` (messages start with `who`) and
  /// sets up the warm-up.  Throws std::invalid_argument.
  EpochRegression(const char* who, const RegressionLayout& layout, const OnlinePredictorOptions& options);

  /// The shape of the regression.
  const RegressionLayout& layout() const { return layout_; }

  /// Payload version of the predictors' state files (serialization.hpp).
  /// Version 2 adds max_past_horizon, refit, the released history's start
  /// and the spread re-fit in progress; version 1 files still load.
  static constexpr std::uint32_t kStateVersion = 2;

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
  /// Writes the settings records that read_settings reads back (the scalar
  /// type, m, q, f and the options); shared with OnlinePredictorBank.
  static void write_settings(StateWriter& w, const OnlinePredictorOptions& options, std::size_t m, std::size_t q,
                             std::size_t f);

  /// The update form an epoch runs after a fit (shared with
  /// OnlinePredictorBank, per stream).  The last re-fit (p final from then
  /// on) and a fit that is not an epoch start (a recovery) run SquareRoot
  /// under Auto (the last one always); at an epoch start Auto extrapolates
  /// cond(V_bar) from the first half (cond_half) to the coming doubling,
  /// cond * max(1, cond / cond_half), and keeps Sherman-Morrison while that
  /// stays finite and <= threshold.
  static UpdateMethod choose_method(UpdateMethod option, bool last, bool new_epoch, Scalar cond_half, Scalar cond,
                                    Scalar threshold) {
    if (last) return UpdateMethod::SquareRoot;
    if (option != UpdateMethod::Auto) return option;
    if (!new_epoch) return UpdateMethod::SquareRoot;
    const Scalar growth = cond_half > Scalar(0) ? std::max(Scalar(1), cond / cond_half) : Scalar(1);
    const Scalar predicted = cond * growth;
    return (std::isfinite(predicted) && predicted <= threshold) ? UpdateMethod::ShermanMorrison
                                                                : UpdateMethod::SquareRoot;
  }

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
    if (history_.capacity() >= history_.size() + r) return;
    if (steady_)
      compact();  // released history: the window's capacity is fixed, nothing allocates
    else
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
    return history_.data() + (t - p - base_) * static_cast<std::size_t>(layout_.record());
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
  // Starts epoch T (new_epoch) or repairs the current one from the factor
  // [R | S] of its samples and Auto's two condition estimates: chooses the
  // update form, assigns it, releases the history after the last re-fit,
  // starts the spread fit of the next epoch; commits with non-throwing swaps.
  void install(const RowMatrix<Scalar>& RS, Scalar cond_half, Scalar cond, std::size_t T, std::size_t p,
               bool new_epoch);
  // Whether the re-fit that starts epoch T is the last one (see the header comment).
  bool last_refit(std::size_t T) const;

  // RefitSchedule::Spread: the fit of the next epoch, which starts at
  // T' = 2 T_i with p' = p(T') and uses the samples t = p' ... T' - 1 - f,
  // built during epoch i by Givens rotations (the square-root form's kernel,
  // SquareRootState::update), in order of t, kRowsPerStep = 2 samples per
  // step: the backlog of T_i - f - p' stored samples gains one sample a step
  // on the newest, so it catches up p' + f steps before the epoch ends, and
  // every step costs about the same (the update plus two rows).  Auto's first-half
  // estimate cond(V_bar) over t < (T' - f) / 2 is taken when the cursor
  // passes that point (a copy of the factor), as the batch re-fit does; both
  // estimates and the chosen form's assignment (O(d^2) iterations and an
  // O(d^3) conversion, independent of T) run in the update that starts the
  // epoch.
  struct SpreadFit {
    static constexpr std::size_t kRowsPerStep = 2;
    bool active = false;
    std::size_t T = 0, p = 0, cursor = 0, half = 0;
    bool choose = false, have_half = false;
    RowMatrix<Scalar> half_RS;  // the factor at the split point (Auto only)
    SquareRootState<Scalar> factor;
    // Prepares the fit of the epoch starting at T (allocates).
    void start(const EpochRegression& e, std::size_t next_T) {
      T = next_T;
      p = e.horizon_for(T);
      const Eigen::Index d = static_cast<Eigen::Index>(p) * e.layout_.record(), m = e.layout_.targets();
      RowMatrix<Scalar> RS = RowMatrix<Scalar>::Zero(d, d + m);
      RS.leftCols(d).diagonal().setConstant(std::sqrt(static_cast<Scalar>(e.options_.lambda)));
      const Vector zero = Vector::Zero(d);
      factor.assign_factor(RS, m, zero.data());
      cursor = p;
      const std::size_t end = T - e.layout_.lead;
      choose = e.options_.method == UpdateMethod::Auto && !e.last_refit(T);
      half = choose ? std::clamp(end / 2, p, end) : p;
      have_half = false;
      if (choose) half_RS = RS;
      active = true;
    }
  };
  // Copies up to `records` more records of the history into shadow_ (the
  // Spread schedule's next history buffer, see install()); no allocation.
  void fill_shadow(std::size_t records) {
    if (shadow_.capacity() == 0 || shadow_.size() >= history_.size()) return;
    const std::size_t n =
        std::min(records * static_cast<std::size_t>(layout_.record()), history_.size() - shadow_.size());
    if (shadow_.size() + n > shadow_.capacity()) return;  // not sized for this history: install() reserves
    const auto from = history_.begin() + static_cast<std::ptrdiff_t>(shadow_.size());
    shadow_.insert(shadow_.end(), from, from + static_cast<std::ptrdiff_t>(n));
  }
  // Adds the samples t = cursor ... min(newest, cursor + budget - 1) to the
  // spread fit (newest = k - f after record k is stored); no allocation.
  void spread_rows(std::size_t newest, std::size_t budget);

  // Released history: the window holds the records from k - f - p on
  // (what the next update and prediction read) and room for more; its
  // capacity, fixed when the history is released, is O(p + f) records.
  static std::size_t window_capacity(std::size_t p, std::size_t f, std::size_t r) {
    return (2 * (p + f + 1) + 64) * r;
  }
  // Drops the records older than k - f - p (before record k is appended):
  // an O((p + f) (m + q)) move, no allocation, once every ~64 + p + f steps.
  void compact() {
    const std::size_t r = static_cast<std::size_t>(layout_.record());
    const std::size_t keep_from = k_ - layout_.lead - p_;
    const std::size_t drop = (keep_from - base_) * r;
    std::copy(history_.begin() + static_cast<std::ptrdiff_t>(drop), history_.end(), history_.begin());
    history_.resize(history_.size() - drop);
    base_ = keep_from;
  }

  const char* who_;  // class name for messages (a string literal)
  RegressionLayout layout_;
  OnlinePredictorOptions options_;
  std::size_t t_init_;
  Scalar threshold_{};
  std::vector<Scalar> history_;
  std::size_t base_ = 0;    // time of the first stored record
  bool steady_ = false;     // p final, history released, no more re-fits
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
  SpreadFit spread_;
  std::vector<Scalar> shadow_;  // Spread: the next epoch's history buffer, being filled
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
void EpochRegression<Scalar_>::write_settings(StateWriter& w, const OnlinePredictorOptions& options, std::size_t m,
                                              std::size_t q, std::size_t f) {
  w.put("scalar", scalar_name());
  w.put("m", static_cast<std::uint64_t>(m)).put("q", static_cast<std::uint64_t>(q)).put("f", static_cast<std::uint64_t>(f));
  w.put("beta", options.beta).put("lambda", options.lambda);
  w.put("has_t_init", bool(options.t_init)).put("t_init", static_cast<std::uint64_t>(options.t_init.value_or(0)));
  w.put("has_past_horizon", bool(options.past_horizon))
      .put("past_horizon", static_cast<std::uint64_t>(options.past_horizon.value_or(0)));
  w.put("method", static_cast<std::uint64_t>(options.method));
  w.put("auto_condition_threshold", options.auto_condition_threshold);
  w.put("has_max_past_horizon", bool(options.max_past_horizon))
      .put("max_past_horizon", static_cast<std::uint64_t>(options.max_past_horizon.value_or(0)));
  w.put("refit", static_cast<std::uint64_t>(options.refit));
}

template <typename Scalar_>
void EpochRegression<Scalar_>::write_state(StateWriter& w) const {
  write_settings(w, options_, layout_.outputs, layout_.inputs, layout_.lead);
  w.put("history_begin", static_cast<std::uint64_t>(base_)).put("steady", steady_);
  w.put("spread_active", spread_.active);
  if (spread_.active) {
    w.put("spread_cursor", static_cast<std::uint64_t>(spread_.cursor)).put("spread_have_half", spread_.have_half);
    w.put_array("spread_RS", spread_.factor.factor());
    if (spread_.have_half) w.put_array("spread_half_RS", spread_.half_RS);
  }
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
  if (r.payload_version() >= 2) {  // version 1 files have neither (no cap, AtEpochStart)
    if (r.get_bool("has_max_past_horizon"))
      s.options.max_past_horizon = static_cast<std::size_t>(count("max_past_horizon"));
    const std::uint64_t refit = r.get_u64("refit");
    if (refit > static_cast<std::uint64_t>(RefitSchedule::Spread))
      detail::throw_state_format_error("state file: record 'refit' = " + std::to_string(refit) + " is not a schedule");
    s.options.refit = static_cast<RefitSchedule>(refit);
  }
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
  // Version 2: the released history starts at history_begin (version 1
  // always stored all of it).
  const std::uint64_t begin = r.payload_version() >= 2 ? r.get_u64("history_begin") : 0;
  const bool steady = r.payload_version() >= 2 && r.get_bool("steady");
  if (begin > k) fail("history_begin = " + std::to_string(begin) + " is beyond k = " + std::to_string(k));
  if (!steady && begin != 0) fail("history_begin = " + std::to_string(begin) + " without a released history");
  if (steady) {
    // A released history is reachable only once p is final, in the square-root
    // form, with the records the next update reads (k - f - p ... k - 1).
    if (epoch == 0 || !EpochSchedule::horizon_is_final(options_, static_cast<std::size_t>(T)) ||
        active != static_cast<std::uint64_t>(UpdateMethod::SquareRoot) ||
        options_.method == UpdateMethod::ShermanMorrison || k - begin < p + layout_.lead)
      fail("inconsistent released history (history_begin = " + std::to_string(begin) + ", k = " +
           std::to_string(k) + ")");
  }
  const Matrix hist =
      detail::read_finite_array<Scalar>(r, "history", static_cast<Eigen::Index>((k - begin) * rec), 1);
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
  // The spread fit in progress (version 2): its settings follow from the
  // epoch (start() recomputes them); the stored part is the cursor and the
  // factors, checked like a square-root state.
  SpreadFit spread;
  if (r.payload_version() >= 2 && r.get_bool("spread_active")) {
    if (epoch == 0 || steady || options_.refit != RefitSchedule::Spread)
      fail("a spread re-fit in progress where none can be");
    spread.start(*this, 2 * static_cast<std::size_t>(T));
    const std::uint64_t cursor = r.get_u64("spread_cursor");
    const bool have_half = r.get_bool("spread_have_half");
    if (cursor < spread.p || cursor + layout_.lead > k || (have_half && (!spread.choose || cursor < spread.half)) ||
        (!have_half && spread.choose && cursor > spread.half))
      fail("inconsistent spread re-fit (cursor = " + std::to_string(cursor) + ")");
    const Eigen::Index dn = static_cast<Eigen::Index>(spread.p) * layout_.record();
    auto read_factor = [&](const char* name) {
      RowMatrix<Scalar> RS = detail::read_finite_array<Scalar>(r, name, dn, dn + layout_.targets());
      for (Eigen::Index j = 0; j < dn; ++j)
        if (RS(j, j) == Scalar(0) || !RS.row(j).head(j).isZero(Scalar(0)))
          fail(std::string("record '") + name + "' is not an upper-triangular factor");
      return RS;
    };
    const Vector zero = Vector::Zero(dn);
    spread.factor.assign_factor(read_factor("spread_RS"), layout_.targets(), zero.data());
    if (have_half) spread.half_RS = read_factor("spread_half_RS");
    spread.cursor = static_cast<std::size_t>(cursor);
    spread.have_half = have_half;
  }
  std::vector<Scalar> history(hist.data(), hist.data() + hist.size());
  const std::size_t need = steady      ? window_capacity(static_cast<std::size_t>(p), layout_.lead, rec)
                           : epoch > 0 ? 2 * static_cast<std::size_t>(T) * rec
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
  base_ = static_cast<std::size_t>(begin);
  steady_ = steady;
  std::swap(spread_, spread);
}

template <typename Scalar_>
void EpochRegression<Scalar_>::advance() {
  const std::size_t k = k_;
  const bool boundary = (k + 1 == next_refit_);
  // With a final p (steady_) an epoch start re-fits nothing: the update
  // below adds the sample k - f like any other, after which the state is
  // the ridge fit of eq. (10) over t = p ... k - f, the re-fit's samples.
  const bool refit_now = boundary && !steady_;
  const std::size_t r = static_cast<std::size_t>(layout_.record());
  bool ok = true;
  if (!refit_now && ready()) {
    // Sample t = k - f: regressor records t - p ... t - 1, target right
    // after it; the next sample's regressor is one record later, and the
    // next prediction's regressor is records k + 1 - p ... k.
    const std::size_t t = k - layout_.lead;
    const Scalar* z = regressor(t, p_);
    const Scalar* y = z + p_ * r;
    const Scalar* z_pred = regressor(k + 1, p_);
    ok = active_ == UpdateMethod::SquareRoot ? sr_.update(z, y, z + r, z_pred) : sm_.update(z, y, z + r, z_pred);
  }
  if (ok && !boundary && spread_.active) {
    spread_rows(k - layout_.lead, SpreadFit::kRowsPerStep);
    fill_shadow(3);  // 3 records a step: complete before the epoch ends (T_i old + T_i new records)
  }
  if (refit_now || !ok) {
    try {
      if (refit_now && spread_.active && spread_.T == k + 1) {
        // The spread fit: at most the last few samples are left.
        spread_rows(k - layout_.lead, std::numeric_limits<std::size_t>::max());
        fill_shadow(std::numeric_limits<std::size_t>::max() / (r + 1));
        const RowMatrix<Scalar>& RS = spread_.factor.factor();
        if (!RS.allFinite())
          detail::throw_domain_error(std::string(who_) + "::update: the ridge fit overflowed; rescale the observations");
        const Eigen::Index d = RS.rows();
        const Scalar cond_half = spread_.choose ? gram_condition_estimate(spread_.half_RS.leftCols(d)) : Scalar(0);
        install(RS, cond_half, gram_condition_estimate(RS.leftCols(d)), k + 1, spread_.p, true);
      } else if (refit_now) {
        refit(k + 1, horizon_for(k + 1), true);
      } else {
        refit(k + 1, p_, false);
      }
    } catch (...) {
      history_.resize(history_.size() - r);
      if (shadow_.size() > history_.size()) shadow_.resize(history_.size());
      throw;
    }
  } else if (boundary) {
    T_ = k + 1;
    next_refit_ = 2 * T_;
    ++epoch_;
  }
  k_ = k + 1;
}

template <typename Scalar_>
void EpochRegression<Scalar_>::spread_rows(std::size_t newest, std::size_t budget) {
  SpreadFit& s = spread_;
  const std::size_t rec = static_cast<std::size_t>(layout_.record());
  for (std::size_t n = 0;; ++n) {
    if (s.choose && !s.have_half && s.cursor == s.half) {
      // Auto's first-half factor, of t = p' ... half - 1 (the batch re-fit's
      // split point): a copy into storage sized at start(), estimated at the
      // epoch start.
      s.half_RS = s.factor.factor();
      s.have_half = true;
    }
    if (n == budget || s.cursor > newest) break;
    // Row t = [Z_t^T | y_t^T ... y_{t+f}^T]: records t - p' ... t + f (eq. 7).
    const Scalar* z = history_.data() + (s.cursor - s.p - base_) * rec;
    s.factor.update(z, z + s.p * rec, z, z);
    ++s.cursor;
  }
}

template <typename Scalar_>
auto EpochRegression<Scalar_>::raw_coefficients() const -> Matrix {
  if (!ready()) return Matrix(layout_.targets(), 0);
  return active_ == UpdateMethod::SquareRoot ? sr_.coefficients() : sm_.coefficients();
}

template <typename Scalar_>
void EpochRegression<Scalar_>::refit(std::size_t T, std::size_t p, bool new_epoch) {
  const Eigen::Index rec = layout_.record();
  const Eigen::Index d = static_cast<Eigen::Index>(p) * rec;
  const std::size_t end = T - layout_.lead;  // one past the last complete sample
  detail::RidgeFactorizer<Scalar> factor(d, layout_.targets(), static_cast<Scalar>(options_.lambda), rec);
  // First half, then the rest: the growth of cond(V_bar) over one doubling.
  // (Only Auto needs the first-half estimate.)
  // The last re-fit: from this epoch on p is final and the history is
  // released (see the header comment), in the square-root form.
  const bool choose = new_epoch && options_.method == UpdateMethod::Auto && !last_refit(T);
  // (A re-fit reads the whole history: it never runs once it is released,
  // so base_ == 0 here.)
  const std::size_t half = choose ? std::clamp(end / 2, p, end) : p;
  factor.add_rows(history_.data(), p, p, half);
  const Scalar cond_half = choose ? factor.condition_estimate() : Scalar(0);
  factor.add_rows(history_.data(), p, half, end);
  if (!factor.R().allFinite() || !factor.S().allFinite())
    detail::throw_domain_error(std::string(who_) + "::update: the ridge fit overflowed; rescale the observations");
  install(factor.factor(), cond_half, factor.condition_estimate(), T, p, new_epoch);
}

template <typename Scalar_>
bool EpochRegression<Scalar_>::last_refit(std::size_t T) const {
  return options_.method != UpdateMethod::ShermanMorrison && EpochSchedule::horizon_is_final(options_, T);
}

template <typename Scalar_>
void EpochRegression<Scalar_>::install(const RowMatrix<Scalar>& RS, Scalar cond_half, Scalar cond, std::size_t T,
                                       std::size_t p, bool new_epoch) {
  const std::size_t r = static_cast<std::size_t>(layout_.record());
  const std::size_t end = T - layout_.lead;
  const bool last = new_epoch && last_refit(T);
  const UpdateMethod method = choose_method(options_.method, last, new_epoch, cond_half, cond, threshold_);
  detail::ShermanMorrisonState<Scalar> sm;
  detail::SquareRootState<Scalar> sr;
  // The regressor of the next update (sample T - f) and of the next
  // prediction, Z_T = records T - p ... T - 1.
  const Scalar* z_next = regressor(end, p);
  const Scalar* z_pred = regressor(T, p);
  if (method == UpdateMethod::ShermanMorrison)
    sm.assign_factor(RS, layout_.targets(), z_next, z_pred);
  else
    sr.assign_factor(RS, layout_.targets(), z_pred);
  // Spread: the next epoch's fit starts now, from [sqrt(lambda) I | 0].
  SpreadFit spread;
  if (new_epoch && options_.refit == RefitSchedule::Spread && !last) spread.start(*this, 2 * T);
  const std::size_t epoch_start = new_epoch ? T : T_;
  const std::size_t need = 2 * epoch_start * r;
  std::vector<Scalar> window;  // the released history: records T - f - p ... T - 1
  const std::size_t keep_from = T - layout_.lead - p;
  if (last) {
    window.reserve(window_capacity(p, layout_.lead, r));
    window.assign(history_.begin() + static_cast<std::ptrdiff_t>((keep_from - base_) * r), history_.end());
  }
  // Spread: the buffer the history moves to at the next epoch start
  // (shadow_, capacity for that epoch) is filled a few records per step,
  // so that no update copies the O(T) history to grow it; at this epoch
  // start it is swapped in if complete (not after a restore: then this one
  // epoch start grows the history by a copy).
  const bool use_shadow = new_epoch && !last && options_.refit == RefitSchedule::Spread;
  const bool shadow_ready = use_shadow && shadow_.size() == history_.size() && shadow_.capacity() >= need;
  std::vector<Scalar> next_shadow;  // empty; after the commit it holds (and frees) the buffer left over
  if (!last && !shadow_ready && history_.capacity() < need) history_.reserve(need);
  if (use_shadow) next_shadow.reserve(2 * need);  // the epoch starting at 2 T stores up to 4 T records
  // Commit (nothing below throws).
  if (shadow_ready) history_.swap(shadow_);
  if (use_shadow || last) shadow_.swap(next_shadow);
  std::swap(sm_, sm);
  std::swap(sr_, sr);
  if (new_epoch) std::swap(spread_, spread);  // a repair keeps the spread fit in progress
  active_ = method;
  cond_ = cond;
  if (last) {
    history_.swap(window);
    base_ = keep_from;
    steady_ = true;
  }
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
