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
//   * RefitSchedule::Spread builds the state the next epoch starts from
//     during the current epoch (SpreadFit below): the factor of the next
//     re-fit by Givens rotations, three rows per step until the backlog is
//     absorbed (about half-way) and then the new row of each step; then, a
//     bounded slice per step, Auto's two condition estimates, the choice
//     (choose_method) and, for Sherman-Morrison, P = R^{-1} R^{-T} column by
//     column from a snapshot of the factor plus rank-one updates with the
//     samples after it.  Every step's extra work is O(d^2) with a small
//     constant; the update that starts the epoch adds its sample and swaps
//     the prepared state in.  Same samples, the same shared choice, so the
//     predictions equal AtEpochStart's up to rounding (Givens instead of
//     Householder, P by columns); the choice is made on the factor of all
//     but the last few hundred samples (see SpreadFit).  The first epoch's
//     fit is built the same way during the warm-up (its snapshot waits for
//     three quarters of the samples); the repair of a Sherman-Morrison
//     breakdown stays a batch re-fit.  The update that starts an epoch
//     allocates the next fit (nothing after reserve()), and frees nothing:
//     the previous fit and state are freed a group per update (Spent).
//   * an update that re-fits runs in two phases: phase 1 does everything
//     that can throw -- the re-fit up to its overflow check and every
//     allocation of the commit -- into Pending, leaving the state as it
//     was; phase 2 installs it by swaps and cannot throw.  update() runs
//     them back to back; AggregatedPredictor runs phase 1 on all its members
//     before phase 2 on any, so that a failure in one changes none.  With
//     Spread, the fit's last rows (the sample completed by this update) are
//     rotated in by phase 2 when a bound shows they cannot overflow: every
//     square a Givens rotation forms is at most the squared Frobenius norm
//     of [R | S] plus the rows' squared norms, and below max / 4 none
//     overflows (one pass over [R | S], which replaces the finiteness check
//     the install made after the rows); otherwise phase 1
//     rotates them in after copying the factor (undone from the copy if a
//     later member fails) and checks the result.
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <new>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "onlinekf/detail/epoch_schedule.hpp"
#include "onlinekf/detail/rank_one.hpp"
#include "onlinekf/detail/ridge_refit.hpp"
#include "onlinekf/detail/state_file.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/options.hpp"

namespace onlinekf {

template <typename Scalar_>
class AggregatedPredictor;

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
  const std::vector<Scalar>& history() const { return hist(); }
  /// Time of the first stored record: 0 until p is final (see the header
  /// comment), then the oldest record the next regressors need.
  std::size_t history_begin() const { return hist().base; }
  /// Whether p is final and the history is released: no epoch start
  /// re-fits any more (see the header comment).
  bool history_released() const { return steady_; }

  /// For real-time loops: allocates now the history storage that the
  /// updates before time `steps` need (rounded up to the end of the epoch
  /// that contains step steps - 1) and writes each of its pages once, so
  /// that none of those updates allocates, frees or faults in history
  /// storage; with RefitSchedule::Spread it also allocates and touches the
  /// fit that each epoch start before `steps` begins, so that none of those
  /// updates allocates at all.  Like std::vector::reserve it
  /// changes no result and is not part of the saved state (call it again
  /// after load()).  No effect once the history is released.  Throws
  /// std::invalid_argument if `steps` is beyond the largest history, or
  /// std::bad_alloc, changing nothing.
  void reserve(std::size_t steps);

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
  /// Without `with_history` the records are left out (an aggregate's member
  /// that reads the aggregate's one history; read_state() then takes it).
  void write_state(StateWriter& w, bool with_history = true) const;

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
  /// std::invalid_argument) become StateFormatError.  `owner`: see read_state().
  template <typename Derived, typename Make>
  static Derived restore(const StateReader& r, Make make, const EpochRegression* owner = nullptr) {
    const StoredSettings s = read_settings(r);
    std::optional<Derived> out;
    try {
      out.emplace(make(s));
    } catch (const StateFormatError&) {
      throw;
    } catch (const std::invalid_argument& e) {
      detail::throw_state_format_error(std::string("state file: invalid settings: ") + e.what());
    }
    static_cast<EpochRegression&>(*out).read_state(r, s.layout, owner);
    return std::move(*out);
  }

  /// Restores the state written by write_state() into a predictor freshly
  /// built with the file's settings.  Checks that the state is one the
  /// algorithm can reach (epoch schedule, shapes, finite values), so that a
  /// crafted file with a valid checksum cannot cause out-of-range access;
  /// throws StateFormatError, leaving *this unchanged, otherwise.  With an
  /// `owner` (an aggregate's member written without its history) the
  /// records are those the owner stores, checked to be the ones the state
  /// reads, and *this reads them from there.
  void read_state(const StateReader& r, const RegressionLayout& layout, const EpochRegression* owner = nullptr);

  /// Throws std::invalid_argument unless v has `size` finite entries of
  /// magnitude <= max_observation(); the message starts "<Class>::update:
  /// <name>".  One pass over the entries; the message is built only on failure.
  /// Always inlined (the hot path's one pass over the m entries; GCC left
  /// it out of line, a call per update): the messages of both failures are
  /// built out of line (fail_size(), fail_entries()).
  template <typename DV>
  EIGEN_ALWAYS_INLINE void check_entries(const char* name, const Eigen::MatrixBase<DV>& v, Eigen::Index size) const {
    if (v.size() != size) fail_size(name, size, v.size());
    const Scalar bound = max_observation();
    // |x| <= bound is false for NaN and +-inf too: one compare per entry
    // (in the caller's type, before any rounding to Scalar), and only on
    // failure a second pass for the message.
    bool ok = true;
    for (Eigen::Index i = 0; i < size; ++i) ok &= std::abs(v(i)) <= bound;
    if (!ok) fail_entries(name, v, size);
  }

  /// Room for one more record (only the warm-up can allocate: each re-fit
  /// reserves its whole epoch), so that append() cannot throw half-way.
  /// The common case (room left) is one comparison inline; growing or
  /// compacting is grow_record(), out of line.
  void reserve_record() {
    if (history_.capacity() - history_.size() < static_cast<std::size_t>(layout_.record())) grow_record();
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
  /// The common step -- inside an epoch, no spread re-fit, no breakdown --
  /// is inline (one comparison with step_.limit, see StepPlan); every other
  /// case is advance_general().
  void advance() {
    const std::size_t next = k_ + 1;
    if (next < step_.limit && rank_one_step(k_)) {
      k_ = next;
      return;
    }
    // A breakdown (rank_one_step() false) changed nothing: advance_general()
    // repeats the step, which fails the same way, and re-fits.
    advance_general();
  }

  /// eq. (7): the regressor Z_t of time t with past horizon p, the records
  /// t - p ... t - 1 of the history, oldest first (d = p (m + q) entries;
  /// the sample's target follows it).  A pointer into the history, no copy.
  const Scalar* regressor(std::size_t t, std::size_t p) const {
    const History& h = hist();
    return h.data() + (t - p - h.base) * static_cast<std::size_t>(layout_.record());
  }

  /// The prediction (m (f + 1) entries) for the regressor Z_k, formed by the
  /// last advance(); only when ready().
  const Vector& prediction() const { return active_ == UpdateMethod::SquareRoot ? sr_.prediction() : sm_.prediction(); }

  /// Current coefficients (targets x d, in the record-interleaved regressor
  /// order; empty during warm-up).  Allocates.
  Matrix raw_coefficients() const;

 private:
  // The two-phase update below, for an aggregate of predictors that must
  // update all or none of them.
  template <typename>
  friend class ::onlinekf::AggregatedPredictor;

  // Whether the next update (of y_k) starts an epoch with a re-fit, the
  // only update that can throw (std::domain_error, std::bad_alloc) short of
  // a Sherman-Morrison breakdown repair inside an epoch.
  bool refits_next() const { return k_ + 1 == next_refit_ && !steady_; }
  // reserve()'s argument check: std::invalid_argument, naming who::reserve
  // and `steps`, if the history could not hold `steps` records.
  void check_reserve(std::size_t steps, const std::string& who) const {
    const std::size_t r = static_cast<std::size_t>(layout_.record()), limit = kMaxHistoryEntries / (2 * r);
    if (steps > limit)
      detail::throw_invalid_argument(who + "::reserve: steps = " + std::to_string(steps) + " is too large (at most " +
                                     std::to_string(limit) + " for records of " + std::to_string(r) + " entries)");
  }
  // Phase 1 of such an update, after reserve_record() and append(): the
  // re-fit up to its overflow check and every allocation of its commit
  // (the spread fit: also its last rows), kept pending in pending_; the
  // state is otherwise unchanged.  If it throws, the record is removed again
  // and nothing has changed.
  void prepare_advance() { prepare_refit_step(k_, true); }
  // Phase 2: installs the pending fit and ends the update; cannot throw.
  void commit_advance() noexcept {
    apply_pending();
    k_ = k_ + 1;
  }
  // Instead of phase 2: drops the pending fit and the record, so that the
  // state (and serialize()) is bit for bit that before the update.
  void discard_advance() noexcept;
  // Removes record k (appended by the update in progress) if it is stored;
  // nothing for a reader of a shared history, nothing if already removed.
  void drop_record() noexcept;

  // advance() for every case (an epoch boundary, the spread re-fit, a
  // breakdown, the warm-up).
  void advance_general();
  // Phase 1 of a re-fit at time k: the epoch start (refit_now) or the
  // repair of a breakdown; on a throw it removes record k and rethrows.
  void prepare_refit_step(std::size_t k, bool refit_now);
  // Phase 2 of prepare_refit_step(); cannot throw.
  void apply_pending() noexcept;
  // The rank-one update of advance() at time k = k_ (record k just
  // appended: the last of the history) with the sample t = k - f:
  // regressor records t - p ... t - 1, target right after it; the next
  // sample's regressor is one record later, and the next prediction's
  // regressor is records k + 1 - p ... k.  The pointers are the history's
  // end plus the offsets of step_ (the same as regressor(), without its
  // products, its base and the record size).  False if it broke down.
  bool rank_one_step([[maybe_unused]] std::size_t k) {
    const History& h = hist();
    const Scalar* end = h.data() + h.size();
    const Scalar* z = end + step_.z;
    const Scalar* z_pred = end + step_.z_pred;
    eigen_assert(z == regressor(k - layout_.lead, p_) && z_pred == regressor(k + 1, p_));
    const Scalar* y = end + step_.y;
    const Scalar* z_next = end + step_.z_next;
    return active_ == UpdateMethod::SquareRoot ? sr_.update(z, y, z_next, z_pred) : sm_.update(z, y, z_next, z_pred);
  }
  // What advance()'s common step reads, derived from the state (epoch,
  // next_refit_, p, the options) so that the step tests one bound and adds
  // four offsets; plan_step() sets it after every change of those (an
  // epoch start or a recovery's commit, a steady epoch start, a restore).
  // Not part of the saved state.
  struct StepPlan {
    // The inline step runs while k + 1 < limit: next_refit_ inside an
    // epoch without the spread re-fit, else 0 (the warm-up, Spread: every
    // update is advance_general()).
    std::size_t limit = 0;
    // Entries from the end of the history (record k appended) to Z_{k-f}
    // (records k - f - p ... k - f - 1), y_{k-f}, Z_{k-f+1} and Z_{k+1}
    // (records k + 1 - p ... k).
    std::ptrdiff_t z = 0, y = 0, z_next = 0, z_pred = 0;
  };
  void plan_step() noexcept {
    const auto r = static_cast<std::ptrdiff_t>(layout_.record());
    const auto f = static_cast<std::ptrdiff_t>(layout_.lead), p = static_cast<std::ptrdiff_t>(p_);
    step_.limit = ready() && options_.refit != RefitSchedule::Spread ? next_refit_ : 0;
    step_.z = -(f + p + 1) * r;
    step_.y = -(f + 1) * r;
    step_.z_next = -(f + p) * r;
    step_.z_pred = -p * r;
  }

  // reserve_record()'s uncommon case: no room for one more record.
  EIGEN_DONT_INLINE void grow_record() {
    const std::size_t r = static_cast<std::size_t>(layout_.record());
    if (steady_)
      compact();  // released history: the window's capacity is fixed, nothing allocates
    else
      history_.reserve(std::max(2 * history_.capacity(), history_.size() + r));
  }

  [[noreturn]] void fail_update(const char* name, const std::string& what) const {
    detail::throw_invalid_argument(std::string(who_) + "::update: " + name + what);
  }
  // check_entries()' error for a vector of `got` entries instead of `size`
  // (out of line: the message is built only here).
  [[noreturn]] EIGEN_DONT_INLINE void fail_size(const char* name, Eigen::Index size, Eigen::Index got) const {
    fail_update(name, std::string(" must have ") + std::to_string(size) + " entries, got " + std::to_string(got));
  }
  // check_entries()' error: a NaN or infinite entry first, else the bound.
  template <typename DV>
  [[noreturn]] EIGEN_DONT_INLINE void fail_entries(const char* name, const Eigen::MatrixBase<DV>& v,
                                                   Eigen::Index size) const {
    for (Eigen::Index i = 0; i < size; ++i)
      if (!std::isfinite(v(i))) fail_update(name, " has a NaN or infinite entry");
    fail_update(name, " has an entry larger than " + std::to_string(double(max_observation())) +
                          " in magnitude; rescale the observations");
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
  // ShermanMorrison rebuilds P).  Phase 1 only: builds everything into
  // pending_, which apply_pending() commits with non-throwing swaps.
  void refit(std::size_t T, std::size_t p, bool new_epoch);
  // Phase 1 of starting epoch T (new_epoch) or repairing the current one
  // from the factor [R | S] of its samples and Auto's two condition
  // estimates: chooses the update form and assigns it into pending_, then
  // prepare_commit().
  void install(const RowMatrix<Scalar>& RS, Scalar cond_half, Scalar cond, std::size_t T, std::size_t p,
               bool new_epoch);
  // Phase 1 of the commit of install() and of the spread install: every
  // allocation (the next spread fit, the released history's window, the
  // history's next buffer), into pending_.
  void prepare_commit(std::size_t T, std::size_t p, bool new_epoch);
  // Phase 2, cannot throw: swaps in sm and sr (the one of `method` is the
  // new state), starts the next spread fit, moves or releases the history,
  // then empties pending_.
  void apply_commit(detail::ShermanMorrisonState<Scalar>& sm, detail::SquareRootState<Scalar>& sr,
                    UpdateMethod method, Scalar cond) noexcept;
  // Drops pending_ (phase 1 undone: the spread fit's last rows, the fit
  // taken from reserve()'s pool); cannot throw.
  void discard_pending() noexcept;
  // Whether the re-fit that starts epoch T is the last one (see the header comment).
  bool last_refit(std::size_t T) const;

  // RefitSchedule::Spread: the state the next epoch starts from, built
  // during epoch i so that no update does O(T) or O(d^3) work.  The next
  // epoch starts at T' = 2 T_i with p' = p(T') and the samples
  // t = p' ... T' - 1 - f.  Stages, each a bounded amount of work per update:
  //
  //   Rows     the backlog of stored samples and each new one are rotated
  //            into the live factor [R | S] (the square-root form's Givens
  //            kernel, without its prediction), in order of t,
  //            kRowsPerStep = 3 a step: the backlog of T_i - f - p' samples
  //            gains one a step, so it is absorbed after about T_i / 2
  //            updates, and from then on only the new sample is rotated in
  //            (one a step).  Three rather than two rows a step leave half
  //            the epoch for the stages below; the rows over the epoch are
  //            the same 2 T_i either way.  Auto's first-half factor (the
  //            batch re-fit's split point t < (T' - f) / 2) is copied into
  //            `frozen` when the cursor passes it.
  //   Half     (Auto) the first-half estimate of cond(V_bar) on `frozen`.
  //   Wait     until L updates before the epoch start (L below), so that
  //            the estimate sees all but the last L samples.
  //   Full     the live factor is copied into `frozen` (the snapshot, of the
  //            samples t < snap) and cond(V_bar) is estimated on it; then
  //            choose_method() -- the one shared choice -- decides the form.
  //   Convert  (Sherman-Morrison chosen) P = R^{-1} R^{-T} of the snapshot,
  //            column by column, then G~^T = R^{-1} S.
  //   Replay   the samples t >= snap, rotated into the live factor since the
  //            snapshot, are added to P by rank-one updates, 3 a step.
  //   Ready    each new sample goes into the live factor (and into P).
  //
  // One unit of Half / Full / Convert work is one iteration of the condition
  // estimate or one column of P, O(d'^2) multiply-adds, about half a Givens
  // row; kUnitsPerStep = 2 a step.  The update that starts the epoch then
  // adds the last sample and installs the state by swaps (the square-root
  // form: the live factor and one forward substitution for the prediction).
  // Whatever a short epoch (T_i below about 2 L) has not finished is done
  // in that update, at small d.
  //
  // Auto's estimate is therefore made on the factor of all but the last
  // L samples (L = lead_steps(), about 1.5 (45 + d' / 2) + 8, or all but the
  // last quarter in short epochs) instead of all of them; it is
  // extrapolated to the epoch start along the growth from the first half
  // (extrapolate_condition()) before the shared choose_method() sees it, so
  // that the choice matches the batch re-fit's (tests check the forms and
  // predictions against AtEpochStart on the paper's system).  If a rank-one
  // step of Replay/Ready breaks down (P lost definiteness), the epoch starts
  // in the square-root form from the live factor, which always holds every
  // sample.
  struct SpreadFit {
    enum Stage : int { kInit = 0, kRows = 1, kHalf = 2, kWait = 3, kFull = 4, kConvert = 5, kReplay = 6, kReady = 7 };
    static constexpr std::size_t kRowsPerStep = 3;
    static constexpr int kUnitsPerStep = 2;
    static constexpr std::size_t kReplayPerStep = 3;
    bool active = false;
    std::size_t T = 0, p = 0, cursor = 0, half = 0;
    bool choose = false, have_half = false;
    bool convert = false;  // Sherman-Morrison possible for the next epoch
    int stage = kInit;
    std::size_t init = 0;       // Init: entries of the storage zeroed so far
    std::size_t snap = 0;       // samples t = p ... snap - 1 are in the snapshot
    std::size_t col = 0;        // Convert: the next column of P
    std::size_t sm_cursor = 0;  // Replay / Ready: the next sample to add to sm
    bool sm_ok = true;          // no breakdown of sm so far
    UpdateMethod method = UpdateMethod::Auto;  // chosen at the end of Full
    Scalar cond_half{}, cond{};
    RowMatrix<Scalar> frozen;          // the first-half factor, then the snapshot
    SquareRootState<Scalar> factor;    // the live factor
    ShermanMorrisonState<Scalar> sm;   // the Sherman-Morrison state being built
    GramConditionEstimator<Scalar> est;
    // Dimension d' of the next epoch.
    Eigen::Index dim(const EpochRegression& e) const { return static_cast<Eigen::Index>(p) * e.layout_.record(); }
    // Whether this is the first epoch's fit, built during the warm-up.
    bool in_warm_up(const EpochRegression& e) const { return T == e.t_init_; }
    // The updates this fit is built over: T_init in the warm-up, else the
    // current epoch, T' / 2.
    std::size_t span(const EpochRegression& e) const { return in_warm_up(e) ? T : T / 2; }
    // Updates before the epoch start that Full, Convert and Replay need at
    // most (see above): Full 1 + 2 kMaxSteps / kUnitsPerStep, Convert
    // 1 + d' / kUnitsPerStep + 1, Replay half of those rows (3 a step, one
    // new), and a margin.
    std::size_t lead_steps(const EpochRegression& e) const {
      const std::size_t full = 1 + 2 * GramConditionEstimator<Scalar>::kMaxSteps / kUnitsPerStep;
      const std::size_t conv = convert ? 2 + (static_cast<std::size_t>(dim(e)) + kUnitsPerStep - 1) / kUnitsPerStep : 0;
      const std::size_t replay = convert ? (full + conv + 1) / 2 : 0;
      return full + conv + replay + 8;
    }
    // Prepares the fit of the epoch starting at next_T: all its storage is
    // allocated here (nothing if it already has its size: a fit prepared by
    // reserve()), so that the stages allocate nothing, but not touched: its
    // pages are written one per update in stage Init (init_page()).
    void start(const EpochRegression& e, std::size_t next_T) {
      T = next_T;
      p = e.horizon_for(T);
      dn = dim(e);
      mn = e.layout_.targets();
      cursor = p;
      const std::size_t end = T - e.layout_.lead;
      const bool last = e.last_refit(T);
      choose = e.options_.method == UpdateMethod::Auto && !last;
      convert = e.options_.method != UpdateMethod::SquareRoot && !last;
      half = choose ? std::clamp(end / 2, p, end) : p;
      have_half = false;
      stage = kInit;
      init = 0;
      snap = col = sm_cursor = 0;
      sm_ok = true;
      method = UpdateMethod::Auto;
      cond_half = cond = Scalar(0);
      allocate();
      sqrt_lambda = std::sqrt(static_cast<Scalar>(e.options_.lambda));
      // Init zeroes a page's worth of entries per update, or more in short
      // epochs so that it takes at most an eighth of the epoch (T' / 2
      // updates; T_init in the warm-up), leaving the rest to the rows and
      // the stages.
      const std::size_t eighth = std::max<std::size_t>(1, span(e) / 8);
      init_rate = std::max<std::size_t>(4096 / sizeof(Scalar), (storage_entries() + eighth - 1) / eighth);
      active = true;
    }
    std::size_t init_rate = 0;  // entries Init zeroes per update (start())
    Scalar sqrt_lambda{};
    Eigen::Index dn = 0, mn = 0;  // d' and the targets
    // Sizes the storage for d' (Eigen's resize to the current size does not
    // reallocate: nothing for storage that already has its size).
    void allocate() {
      factor.resize(dn, mn);
      frozen.resize(dn, dn + mn);
      if (convert) sm.resize(dn, mn);
      if (est.iterate().size() != dn) est.reset(dn);
    }
    // The storage Init zeroes, in order: the live factor, frozen, and P and
    // G~^T when a conversion is possible.
    std::size_t ranges(Scalar** ptr, std::size_t* len) {
      const std::size_t dd = static_cast<std::size_t>(frozen.rows()), w = static_cast<std::size_t>(frozen.cols());
      std::size_t n = 0;
      ptr[n] = factor.storage(), len[n++] = dd * w;
      ptr[n] = frozen.data(), len[n++] = dd * w;
      if (convert) {
        ptr[n] = sm.P_storage(), len[n++] = dd * dd;
        ptr[n] = sm.Gt_storage(), len[n++] = dd * (w - dd);
      }
      return n;
    }
    // The number of entries Init zeroes (the sum of ranges()).
    std::size_t storage_entries() {
      Scalar* ptr[4];
      std::size_t len[4], total = 0;
      const std::size_t n = ranges(ptr, len);
      for (std::size_t i = 0; i < n; ++i) total += len[i];
      return total;
    }
    void finish_init() {
      factor.set_ridge(sqrt_lambda);
      if (convert) sm.clear_vectors();
      stage = kRows;
    }
    // Zeroes the next init_rate entries (a page's worth, or more in short
    // epochs); a fixed amount per update, so that the stages' timing, and
    // with it the state file, does not depend on where the storage lies.
    void init_page() {
      Scalar* ptr[4];
      std::size_t len[4];
      const std::size_t n = ranges(ptr, len);
      std::size_t todo = init_rate, offset = init;
      for (std::size_t i = 0; i < n && todo > 0; ++i) {
        if (offset >= len[i]) {
          offset -= len[i];
          continue;
        }
        const std::size_t k = std::min(todo, len[i] - offset);
        std::fill(ptr[i] + offset, ptr[i] + offset + k, Scalar(0));
        init += k;
        todo -= k;
        offset = 0;
      }
      if (init >= storage_entries()) finish_init();
    }
    // Zeroes all the storage at once (the final update of a short epoch, a
    // restore); `finish`: end stage Init.
    void zero_storage(bool finish) {
      Scalar* ptr[4];
      std::size_t len[4];
      const std::size_t n = ranges(ptr, len);
      for (std::size_t i = 0; i < n; ++i) std::fill(ptr[i], ptr[i] + len[i], Scalar(0));
      if (finish) {
        init = storage_entries();
        finish_init();
      }
    }
  };
  // Whether writing entries [from, to) of v touched a page that the entries
  // before `from` did not (a page fault on fresh memory).
  static bool new_page(const std::vector<Scalar>& v, std::size_t from, std::size_t to) {
    if (to <= from) return false;
    if (from == 0) return true;
    const std::uintptr_t a = reinterpret_cast<std::uintptr_t>(v.data());
    return (a + to * sizeof(Scalar) - 1) / 4096 != (a + from * sizeof(Scalar) - 1) / 4096;
  }
  // Where the pages of a buffer have been written up to: its data pointer
  // and an entry count (a buffer that moved, by a swap, a copy or a
  // reallocation, starts again from its size).  Not part of the state.
  struct Touched {
    const Scalar* data = nullptr;
    std::size_t end = 0;
  };
  // Writes zeros into v's spare capacity up to the end of the page that
  // holds entry `t.end`, when that frontier is less than a page ahead of
  // v's size (v.resize up and back down: no reallocation, capacity is not
  // exceeded, the contents are unchanged).  So the appends of the following
  // updates, and in particular of the update that starts the next epoch
  // (its last record and the last copy into shadow_), land on pages already
  // faulted in.  Measured on the 2-core test machine (a VM): a page fault
  // costs 3-6 us on an existing mapping, and the first page of a fresh
  // multi-megabyte mapping 30-60 us.  At most one new page per call;
  // returns whether it wrote anything.
  static bool pretouch(std::vector<Scalar>& v, Touched& t) {
    constexpr std::size_t kPage = 4096;
    const std::size_t size = v.size(), cap = v.capacity();
    if (t.data != v.data() || t.end < size) t = Touched{v.data(), size};
    if (t.end >= cap || t.end >= size + kPage / sizeof(Scalar)) return false;
    const std::uintptr_t a = reinterpret_cast<std::uintptr_t>(v.data());
    const std::uintptr_t page_end = (a + t.end * sizeof(Scalar)) / kPage * kPage + kPage;
    const std::size_t to = std::min(cap, static_cast<std::size_t>((page_end - a) / sizeof(Scalar)));
    v.resize(to);  // value-initialises [size, to) within the capacity
    v.resize(size);
    t.end = to;
    return true;
  }
  // One pretouch() of the history or, if it is far enough ahead, of shadow_
  // (not for a released history, whose window is compacted in place).
  bool pretouch_buffers() {
    if (steady_) return false;
    return pretouch(history_, touched_history_) || pretouch(shadow_, touched_shadow_);
  }
  // One update's share of the spread fit after record k is stored (newest =
  // k - f, the sample that has just become complete); `final`: the update
  // that starts the next epoch, which finishes everything.  No allocation.
  // It is the rows, then the stages after them; `parts` selects them (the
  // update that starts the epoch does them in its two phases).
  enum SpreadParts : int { kSpreadRows = 1, kSpreadStages = 2, kSpreadAll = 3 };
  void spread_step(std::size_t newest, bool final, int parts = kSpreadAll);
  // Whether rotating the samples cursor ... newest into the spread fit's
  // factor cannot overflow (see prepare_install_spread()).
  bool spread_rows_cannot_overflow(std::size_t newest);
  // Auto under Spread: cond(V_bar) of the snapshot extrapolated to the epoch start.
  Scalar extrapolate_condition(const SpreadFit& s, Scalar cond) const;
  // The update k that starts the next epoch from the spread fit, phase 1:
  // fills the shadow, prepare_commit(), and the fit's last rows if they
  // could overflow (then with a copy of the factor to undo them, and the
  // overflow check); phase 2 (finish_install_spread(), cannot throw): the
  // rows if not done, the stages (spread_step(.., true)), the install.
  void prepare_install_spread(std::size_t k);
  void finish_install_spread() noexcept;
  // Buffers the Spread schedule no longer needs (the history's previous
  // buffer) are released a page per update (madvise on Linux) instead of
  // freed at once: freeing a touched buffer of 5 MB costs ~0.4 ms and one of
  // 21 MB 2-10 ms in the kernel (measured on this 2-core machine), O(T) work
  // in one update; a buffer whose pages are gone is freed in microseconds.
  // Not copied with the predictor, not part of its state.
  struct RetiredBuffer {
    std::vector<Scalar> buffer;
    std::size_t released = 0;  // bytes from buffer.data() already given back
  };
  // Storage that belongs to one object's memory management, not to its
  // state: a copy of the predictor starts with T's empty value (and a copy
  // assignment keeps the target's), moves move it.
  template <typename T>
  struct Transient : T {
    Transient() = default;
    Transient(const Transient&) : T() {}
    Transient(Transient&&) noexcept = default;
    Transient& operator=(const Transient&) { return *this; }
    Transient& operator=(Transient&&) noexcept = default;
  };
  // Takes over an unneeded buffer (no allocation): released over the next
  // updates, or freed now if one is still being released.
  void retire(std::vector<Scalar>& buffer) {
    if (retired_.buffer.capacity() != 0) return;  // the caller's buffer is freed by its owner
    retired_.buffer.swap(buffer);
    retired_.released = 0;
  }
  // Gives back one page of the retired buffer, or frees it once its pages
  // are gone.
  void release_retired() {
    std::vector<Scalar>& b = retired_.buffer;
    if (b.capacity() == 0) return;
#if defined(__linux__) && defined(MADV_DONTNEED)
    const std::size_t page = 4096;  // the smallest page size of Linux's architectures; a multiple of it is fine
    const std::uintptr_t begin = reinterpret_cast<std::uintptr_t>(b.data());
    const std::uintptr_t first = (begin + page - 1) / page * page;
    const std::uintptr_t last = (begin + b.size() * sizeof(Scalar)) / page * page;
    const std::uintptr_t at = first + retired_.released;
    if (at + page <= last) {
      // The buffer's contents are never read again: its pages may read as zero.
      ::madvise(reinterpret_cast<void*>(at), page, MADV_DONTNEED);
      retired_.released += page;
      return;
    }
#endif
    std::vector<Scalar>().swap(b);
  }
  // Storage the Spread schedule no longer reads, freed one group per update
  // by release_spent() (a free of a large block is a system call, and the
  // update that starts an epoch would otherwise free the previous epoch's
  // whole state).  Not copied with the predictor (Transient), not part of its state.
  struct Spent {
    SpreadFit fit;                      // the previous spread fit (holding the previous live state)
    ShermanMorrisonState<Scalar> sm, sm_live;
    SquareRootState<Scalar> sr_live;
    int next = 0;                       // the next group to free
  };
  // Moves x into the slot (x is left empty, nothing allocated); whatever
  // the slot still held is freed now.
  template <typename T>
  void bury(T& slot, T& x) {
    slot = T();
    std::swap(slot, x);
    spent_.next = 0;
  }
  // Frees the next group of spent_ (at most one per update).
  void release_spent() {
    switch (spent_.next) {
      case 0: spent_.fit.factor = SquareRootState<Scalar>(); break;
      case 1: spent_.fit.sm = ShermanMorrisonState<Scalar>(); break;
      case 2: spent_.fit.frozen = RowMatrix<Scalar>(); break;
      case 3: spent_.fit.est = GramConditionEstimator<Scalar>(); break;
      case 4: spent_.sm = ShermanMorrisonState<Scalar>(); break;
      case 5: spent_.sm_live = ShermanMorrisonState<Scalar>(); break;
      case 6: spent_.sr_live = SquareRootState<Scalar>(); break;
      default: return;
    }
    ++spent_.next;
  }
  // Spread fits that reserve() allocated (and touched) in advance, one for
  // each epoch start before its `steps`.  Not copied with the predictor (Transient).
  struct Prepared {
    std::vector<SpreadFit> fits;
  };
  // The prepared fit of the epoch starting at T, or null.
  SpreadFit* find_prepared(std::size_t T) {
    for (SpreadFit& f : prepared_.fits)
      if (f.active && f.T == T) return &f;
    return nullptr;
  }
  // Moves the prepared fit of the epoch starting at T, if any, into s (no allocation).
  void take_prepared(SpreadFit& s, std::size_t T) {
    if (SpreadFit* f = find_prepared(T)) std::swap(s, *f);
  }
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

  // A re-fit between its two phases (prepare_refit_step() and
  // apply_pending()): what the commit installs and the storage it
  // allocated; empty outside an update.  Not copied with the predictor
  // (Transient), not part of its state.
  struct Pending {
    enum Kind : int { kNone = 0, kBatch = 1, kSpread = 2 };
    int kind = kNone;
    std::size_t T = 0, p = 0;
    bool new_epoch = false, last = false, use_shadow = false, shadow_ready = false;
    UpdateMethod method = UpdateMethod::Auto;  // kBatch: the form of sm / sr
    Scalar cond{};
    ShermanMorrisonState<Scalar> sm;  // kBatch: the new state (the one of `method`)
    SquareRootState<Scalar> sr;
    SpreadFit spread;                 // the next epoch's spread fit
    SpreadFit* slot = nullptr;        // the entry of prepared_ it came from, or null
    std::vector<Scalar> window, next_shadow;
    // kSpread: the fit's last rows done in phase 1 (undone by
    // discard_pending(): from spread_undo_ if `backup`, by zeroing if the
    // fit was in Init) and the fit's counters before them.
    bool rows_done = false, backup = false;
    int stage = 0;
    std::size_t init = 0, cursor = 0;
    bool have_half = false;
  };
  // Empties pending_ (frees what it holds; no allocation).
  void clear_pending() noexcept {
    Pending& q = pending_;
    q.kind = Pending::kNone;
    q.slot = nullptr;
    q.rows_done = q.backup = false;
    q.sm = ShermanMorrisonState<Scalar>();
    q.sr = SquareRootState<Scalar>();
    q.spread = SpreadFit();
    std::vector<Scalar>().swap(q.window);
    std::vector<Scalar>().swap(q.next_shadow);
  }

  // The stored records of t = base ... k - 1, flattened.  A member of an
  // AggregatedPredictor other than the one that stores the aggregate's
  // single history (its "owner") stores nothing and reads the owner's
  // through `shared` (view()); such a reader never appends, grows,
  // compacts or releases it.  A copy owns what it copies: copying a reader
  // (AggregatedPredictor::member(j) copied into a predictor of its own)
  // copies the records it reads, so the copy is a complete predictor that
  // does not depend on the aggregate.  Moves keep the link (the aggregate's
  // member vector moves its buffer, so the owner's address stays the same).
  struct History : std::vector<Scalar> {
    using Base = std::vector<Scalar>;
    std::size_t base = 0;            // time of the first stored record
    const History* shared = nullptr;  // the owner's history, for a reader
    History() = default;
    History(const History& o) : Base(static_cast<const Base&>(o.view())), base(o.view().base) {}
    History(History&&) noexcept = default;
    History& operator=(const History& o) {
      if (this != &o) {
        const History& v = o.view();
        Base::operator=(static_cast<const Base&>(v));
        base = v.base;
        shared = nullptr;
      }
      return *this;
    }
    History& operator=(History&&) noexcept = default;
    const History& view() const { return shared ? *shared : *this; }
  };
  // The records this predictor reads (its own or the owner's).
  const History& hist() const { return history_.view(); }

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
    const std::size_t drop = (keep_from - history_.base) * r;
    std::copy(history_.begin() + static_cast<std::ptrdiff_t>(drop), history_.end(), history_.begin());
    history_.resize(history_.size() - drop);
    history_.base = keep_from;
  }

  const char* who_;  // class name for messages (a string literal)
  RegressionLayout layout_;
  OnlinePredictorOptions options_;
  std::size_t t_init_;
  Scalar threshold_{};
  History history_;         // the stored records, or the link to the aggregate's (see History)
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
  Transient<RetiredBuffer> retired_;  // Spread: a buffer being released (see release_retired())
  Touched touched_history_, touched_shadow_;  // Spread: see pretouch()
  Transient<Spent> spent_;                    // Spread: see release_spent()
  Transient<Prepared> prepared_;              // Spread: see reserve()
  Transient<Pending> pending_;                // a re-fit between its two phases
  Transient<std::vector<Scalar>> spread_undo_;  // Spread: a copy of the fit's factor (prepare_install_spread())
  std::size_t reserved_until_ = 0;            // reserve(): the history holds records 0 ... this - 1 without growing
  StepPlan step_;                             // advance()'s common step (see StepPlan)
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
  // Spread: the first epoch's fit is built during the warm-up too.
  if (options_.refit == RefitSchedule::Spread) spread_.start(*this, t_init_);
}

template <typename Scalar_>
void EpochRegression<Scalar_>::reserve(std::size_t steps) {
  const std::size_t r = static_cast<std::size_t>(layout_.record());
  check_reserve(steps, who_);
  if (steady_ || steps <= k_) return;  // a released history has its fixed window
  // The capacity every epoch start before `steps` reserves for its epoch:
  // 2 T records for the last epoch T_i < steps (T_init records before).
  std::size_t T = t_init_, records = steps;
  while (T < steps) {
    records = std::max(records, 2 * T);
    T *= 2;
  }
  const std::size_t want = records * r;
  const bool own = !history_.shared;  // a reader's history is the owner's to reserve
  std::vector<Scalar> grown;  // may throw std::bad_alloc here or below: nothing has changed then
  if (own && history_.capacity() < want) {
    grown.reserve(want);
    grown.assign(history_.begin(), history_.end());
  }
  // Spread: the fit that each epoch start E before `steps` begins (for
  // 2 E), allocated and written once now (start() then allocates nothing,
  // and stage Init rewrites zeros on pages already faulted in); one that an
  // earlier reserve() prepared is moved over in the commit.
  std::vector<SpreadFit> fits;
  const bool spread = options_.refit == RefitSchedule::Spread;
  for (std::size_t E = next_refit_; spread && E <= steps && !last_refit(E); E *= 2) {
    fits.emplace_back();
    if (!find_prepared(2 * E)) {
      fits.back().start(*this, 2 * E);
      fits.back().zero_storage(false);
    }
  }
  // Commit (nothing below throws).
  if (grown.capacity() != 0) history_.swap(grown);
  std::size_t E = next_refit_;
  for (SpreadFit& f : fits) {
    if (!f.active) take_prepared(f, 2 * E);
    E *= 2;
  }
  prepared_.fits.swap(fits);
  // Writes every page of the spare capacity once, so that no later append
  // faults a page in (resize within the capacity: no reallocation).
  if (own) {
    const std::size_t size = history_.size();
    history_.resize(history_.capacity());
    history_.resize(size);
    touched_history_ = Touched{history_.data(), history_.capacity()};
  }
  reserved_until_ = std::max(reserved_until_, steps);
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
void EpochRegression<Scalar_>::write_state(StateWriter& w, bool with_history) const {
  write_settings(w, options_, layout_.outputs, layout_.inputs, layout_.lead);
  w.put("history_begin", static_cast<std::uint64_t>(hist().base)).put("steady", steady_);
  w.put("spread_active", spread_.active);
  if (spread_.active) {
    const SpreadFit& s = spread_;
    w.put("spread_cursor", static_cast<std::uint64_t>(s.cursor)).put("spread_have_half", s.have_half);
    if (s.stage != SpreadFit::kInit) w.put_array("spread_RS", s.factor.factor());  // Init: [sqrt(lambda) I | 0] to be
    w.put("spread_init", static_cast<std::uint64_t>(s.init));
    if (s.have_half && s.stage <= SpreadFit::kHalf) w.put_array("spread_half_RS", s.frozen);
    // The stages after the rows (optional records: a file without them is
    // at stage Rows, as every version-2 file of the two-rows-a-step fit).
    w.put("spread_stage", static_cast<std::uint64_t>(s.stage));
    if (s.stage == SpreadFit::kHalf || s.stage == SpreadFit::kFull) {
      w.put("spread_est_stage", static_cast<std::uint64_t>(s.est.stage()))
          .put("spread_est_it", static_cast<std::uint64_t>(s.est.iteration()))
          .put("spread_est_max", static_cast<double>(s.est.largest()))
          .put("spread_est_inv_min", static_cast<double>(s.est.inverse_smallest()));
      w.put_array("spread_est_x", s.est.iterate());
    }
    if (s.stage > SpreadFit::kHalf) w.put("spread_cond_half", static_cast<double>(s.cond_half));
    if (s.stage >= SpreadFit::kFull) w.put("spread_snap", static_cast<std::uint64_t>(s.snap));
    if (s.stage == SpreadFit::kFull || s.stage == SpreadFit::kConvert) w.put_array("spread_snap_RS", s.frozen);
    if (s.stage > SpreadFit::kFull) {
      w.put("spread_cond", static_cast<double>(s.cond)).put("spread_method", static_cast<std::uint64_t>(s.method));
      if (s.method == UpdateMethod::ShermanMorrison) {
        w.put("spread_col", static_cast<std::uint64_t>(s.col))
            .put("spread_sm_cursor", static_cast<std::uint64_t>(s.sm_cursor))
            .put("spread_sm_ok", s.sm_ok);
        if (s.sm_ok) s.sm.write(w, "spread_sm_");
      }
    }
  }
  w.put("k", static_cast<std::uint64_t>(k_))
      .put("epoch", static_cast<std::uint64_t>(epoch_))
      .put("T", static_cast<std::uint64_t>(T_))
      .put("p", static_cast<std::uint64_t>(p_))
      .put("recoveries", static_cast<std::uint64_t>(recoveries_))
      .put("active", static_cast<std::uint64_t>(active_))
      .put("cond", static_cast<double>(cond_));
  if (with_history) w.put_array("history", hist().data(), static_cast<Eigen::Index>(hist().size()), 1);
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
void EpochRegression<Scalar_>::read_state(const StateReader& r, const RegressionLayout& layout,
                                          const EpochRegression* owner) {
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
  const History* shared = owner ? &owner->hist() : nullptr;
  Matrix hist;  // (the owner's records were checked when the owner was read)
  if (shared && (shared->base != begin || shared->size() != (k - begin) * rec))
    fail("the member's stored history does not match the aggregate's (history_begin = " + std::to_string(begin) +
         ", k = " + std::to_string(k) + ")");
  if (!shared) hist = detail::read_finite_array<Scalar>(r, "history", static_cast<Eigen::Index>((k - begin) * rec), 1);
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
    if (steady || options_.refit != RefitSchedule::Spread)
      fail("a spread re-fit in progress where none can be");
    // In the warm-up the fit of the first epoch (T_init), later that of the next one.
    spread.start(*this, epoch == 0 ? t_init_ : 2 * static_cast<std::size_t>(T));
    const std::uint64_t cursor = r.get_u64("spread_cursor");
    const bool have_half = r.get_bool("spread_have_half");
    // (cursor = p': no sample rotated in yet, which early in the warm-up
    // can precede the first complete sample.)
    if (cursor < spread.p || (cursor > spread.p && cursor + layout_.lead > k) || (have_half && (!spread.choose || cursor < spread.half)) ||
        (!have_half && spread.choose && cursor > spread.half))
      fail("inconsistent spread re-fit (cursor = " + std::to_string(cursor) + ")");
    // A version-2 file of the two-rows-a-step fit has no stage: Rows.
    const std::uint64_t stage =
        r.has("spread_stage") ? r.get_u64("spread_stage") : static_cast<std::uint64_t>(SpreadFit::kRows);
    // From the snapshot on (and without Auto from stage Half on) the cursor is
    // at the newest sample, k - 1 - f; Auto's Half and Wait may still have a backlog.
    if (stage > SpreadFit::kReady ||
        (stage > SpreadFit::kRows && cursor + layout_.lead != k && !(have_half && stage <= SpreadFit::kWait)) ||
        (stage == SpreadFit::kHalf && !have_half))
      fail("inconsistent spread re-fit (stage = " + std::to_string(stage) + ")");
    const Eigen::Index dn = static_cast<Eigen::Index>(spread.p) * layout_.record();
    auto read_factor = [&](const char* name) {
      RowMatrix<Scalar> RS = detail::read_finite_array<Scalar>(r, name, dn, dn + layout_.targets());
      for (Eigen::Index j = 0; j < dn; ++j)
        if (RS(j, j) == Scalar(0) || !RS.row(j).head(j).isZero(Scalar(0)))
          fail(std::string("record '") + name + "' is not an upper-triangular factor");
      return RS;
    };
    const Vector zero = Vector::Zero(dn);
    if (stage == SpreadFit::kInit) {
      // Nothing computed yet: the storage is zeroed now, Init continues from
      // the stored count (rewriting zeros) so that the run stays the same.
      const std::uint64_t init = r.get_u64("spread_init");
      if (cursor != spread.p || have_half) fail("inconsistent spread re-fit (stage Init)");
      spread.zero_storage(false);
      if (init >= spread.storage_entries()) fail("record 'spread_init' = " + std::to_string(init) + " is out of range");
      spread.init = static_cast<std::size_t>(init);
    } else {
      spread.zero_storage(true);
      spread.factor.assign_factor(read_factor("spread_RS"), layout_.targets(), zero.data());
    }
    if (have_half && stage <= SpreadFit::kHalf) spread.frozen = read_factor("spread_half_RS");
    if (stage == SpreadFit::kHalf || stage == SpreadFit::kFull) {
      const std::uint64_t est_stage = r.get_u64("spread_est_stage"), est_it = r.get_u64("spread_est_it");
      const double smax2 = r.get_f64("spread_est_max"), sminv2 = r.get_f64("spread_est_inv_min");
      const Vector x = detail::read_finite_array<Scalar>(r, "spread_est_x", dn, 1);
      if (est_stage >= GramConditionEstimator<Scalar>::kDone ||
          est_it >= static_cast<std::uint64_t>(GramConditionEstimator<Scalar>::kMaxSteps) || !(smax2 >= 0.0) ||
          !(sminv2 >= 0.0) || !std::isfinite(smax2) || !std::isfinite(sminv2))
        fail("inconsistent condition estimate of the spread re-fit");
      spread.est.restore(static_cast<int>(est_stage), static_cast<int>(est_it), x, static_cast<Scalar>(smax2),
                         static_cast<Scalar>(sminv2));
    }
    if (stage > SpreadFit::kHalf) {
      const double cond_half = r.get_f64("spread_cond_half");
      if (!(cond_half >= 0.0)) fail("record 'spread_cond_half' is out of range");
      spread.cond_half = static_cast<Scalar>(cond_half);
    }
    if (stage >= SpreadFit::kFull) {
      const std::uint64_t snap = r.get_u64("spread_snap");
      if (snap < spread.p || snap > cursor) fail("record 'spread_snap' = " + std::to_string(snap) + " is out of range");
      spread.snap = static_cast<std::size_t>(snap);
    }
    if (stage == SpreadFit::kFull || stage == SpreadFit::kConvert) spread.frozen = read_factor("spread_snap_RS");
    if (stage > SpreadFit::kFull) {
      const double cond = r.get_f64("spread_cond");
      const std::uint64_t method = r.get_u64("spread_method");
      const bool sm = method == static_cast<std::uint64_t>(UpdateMethod::ShermanMorrison);
      if (!(cond >= 0.0) || (!sm && method != static_cast<std::uint64_t>(UpdateMethod::SquareRoot)) ||
          (sm && !spread.convert) || (stage == SpreadFit::kConvert && !sm))
        fail("inconsistent choice of the spread re-fit (spread_method = " + std::to_string(method) + ")");
      spread.cond = static_cast<Scalar>(cond);
      spread.method = static_cast<UpdateMethod>(method);
      if (sm) {
        const std::uint64_t col = r.get_u64("spread_col"), sm_cursor = r.get_u64("spread_sm_cursor");
        const bool sm_ok = r.get_bool("spread_sm_ok");
        const bool converting = stage == SpreadFit::kConvert;
        if (col > static_cast<std::uint64_t>(dn) || (!converting && sm_cursor < spread.snap) ||
            (!converting && sm_cursor > cursor) || (converting && (sm_cursor != 0 || !sm_ok)) ||
            (stage == SpreadFit::kReady && sm_ok && sm_cursor != cursor))
          fail("inconsistent Sherman-Morrison state of the spread re-fit");
        if (sm_ok) spread.sm.read(r, dn, layout_.targets(), "spread_sm_");
        spread.col = static_cast<std::size_t>(col);
        spread.sm_cursor = static_cast<std::size_t>(sm_cursor);
        spread.sm_ok = sm_ok;
      }
    }
    spread.cursor = static_cast<std::size_t>(cursor);
    spread.have_half = have_half;
    spread.stage = static_cast<int>(stage);
  }
  std::vector<Scalar> history(hist.data(), hist.data() + hist.size());
  const std::size_t need = shared      ? 0
                           : steady    ? window_capacity(static_cast<std::size_t>(p), layout_.lead, rec)
                           : epoch > 0 ? 2 * static_cast<std::size_t>(T) * rec
                                       : std::min<std::size_t>(t_init_ * rec, std::size_t(1) << 16);
  history.reserve(std::max(need, history.size()));
  // Commit (nothing below throws).
  history_.swap(history);
  history_.base = static_cast<std::size_t>(begin);
  history_.shared = shared;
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
  steady_ = steady;
  std::swap(spread_, spread);
  plan_step();
}

template <typename Scalar_>
void EpochRegression<Scalar_>::advance_general() {
  const std::size_t k = k_;
  const bool boundary = (k + 1 == next_refit_);
  // With a final p (steady_) an epoch start re-fits nothing: the update
  // below adds the sample k - f like any other, after which the state is
  // the ridge fit of eq. (10) over t = p ... k - f, the re-fit's samples.
  const bool refit_now = boundary && !steady_;
  const std::size_t r = static_cast<std::size_t>(layout_.record());
  bool ok = true;
  if (!refit_now && ready()) ok = rank_one_step(k);
  if (!boundary && options_.refit == RefitSchedule::Spread) {
    // One group of the previous epoch's storage freed (see apply_commit(); not
    // part of the state).
    release_spent();
    const std::size_t shadow_before = shadow_.size();
    if (ok && spread_.active && k >= layout_.lead) {
      spread_step(k - layout_.lead, false);
      fill_shadow(3);  // 3 records a step: complete before the epoch ends (T_i old + T_i new records)
    }
    // Page-table work, about one event an update: a page fault on fresh
    // memory costs ~5 us and a one-page madvise ~4 us on the 2-core test
    // machine (2-4x a median step at m = 1), so the spread's storage is
    // touched a page's worth per update (Init) and the retired buffer is
    // released a page per update, only in an update whose history or
    // shadow record did not start a new page (not part of the state).
    const bool fault = (!history_.shared && new_page(history_, history_.size() - r, history_.size())) ||
                       new_page(shadow_, shadow_before, shadow_.size());
    if (spread_.active && spread_.stage == SpreadFit::kInit)
      spread_.init_page();
    else if (!fault && !pretouch_buffers())
      release_retired();
  }
  if (refit_now || !ok) {
    // The two phases of AggregatedPredictor's update, back to back.
    prepare_refit_step(k, refit_now);
    apply_pending();
  } else if (boundary) {
    T_ = k + 1;
    next_refit_ = 2 * T_;
    ++epoch_;
    plan_step();
  }
  k_ = k + 1;
}

template <typename Scalar_>
void EpochRegression<Scalar_>::prepare_refit_step(std::size_t k, bool refit_now) {
  try {
    if (refit_now && spread_.active && spread_.T == k + 1) {
      // The spread fit: the last sample and whatever a short epoch left.
      prepare_install_spread(k);
    } else if (refit_now) {
      refit(k + 1, horizon_for(k + 1), true);
    } else {
      refit(k + 1, p_, false);
    }
  } catch (...) {
    discard_advance();
    throw;
  }
}

template <typename Scalar_>
void EpochRegression<Scalar_>::apply_pending() noexcept {
  Pending& q = pending_;
  if (q.kind == Pending::kSpread)
    finish_install_spread();
  else
    apply_commit(q.sm, q.sr, q.method, q.cond);
}

template <typename Scalar_>
void EpochRegression<Scalar_>::discard_advance() noexcept {
  discard_pending();
  drop_record();
}

template <typename Scalar_>
void EpochRegression<Scalar_>::drop_record() noexcept {
  const std::size_t r = static_cast<std::size_t>(layout_.record());
  if (history_.shared || history_.size() <= (k_ - history_.base) * r) return;
  history_.resize(history_.size() - r);
  if (shadow_.size() > history_.size()) shadow_.resize(history_.size());
}

template <typename Scalar_>
void EpochRegression<Scalar_>::discard_pending() noexcept {
  Pending& q = pending_;
  if (q.kind == Pending::kSpread && q.rows_done) {
    SpreadFit& s = spread_;
    if (q.stage == SpreadFit::kInit)
      s.zero_storage(false);  // Init continues from q.init, rewriting zeros (as after a restore)
    else if (q.backup)
      std::copy(spread_undo_.begin(), spread_undo_.begin() + static_cast<std::ptrdiff_t>(s.factor.factor().size()),
                s.factor.storage());
    // (frozen may hold the first-half copy of the undone rows: unread
    // while have_half is false, overwritten when the cursor passes half.)
    s.stage = q.stage;
    s.init = q.init;
    s.cursor = q.cursor;
    s.have_half = q.have_half;
  }
  if (q.slot) std::swap(*q.slot, q.spread);  // back into reserve()'s pool, as it was
  clear_pending();
}

template <typename Scalar_>
void EpochRegression<Scalar_>::spread_rows(std::size_t newest, std::size_t budget) {
  SpreadFit& s = spread_;
  const std::size_t rec = static_cast<std::size_t>(layout_.record());
  for (std::size_t n = 0;; ++n) {
    if (s.choose && !s.have_half && s.cursor == s.half) {
      // Auto's first-half factor, of t = p' ... half - 1 (the batch re-fit's
      // split point): a copy into storage sized at start().
      s.frozen = s.factor.factor();
      s.have_half = true;
    }
    if (n == budget || s.cursor > newest) break;
    // Row t = [Z_t^T | y_t^T ... y_{t+f}^T]: records t - p' ... t + f (eq. 7).
    const Scalar* z = regressor(s.cursor, s.p);
    s.factor.rotate_in(z, z + s.p * rec);
    ++s.cursor;
  }
}

template <typename Scalar_>
void EpochRegression<Scalar_>::spread_step(std::size_t newest, bool final, int parts) {
  SpreadFit& s = spread_;
  const std::size_t cursor_before = s.cursor;
  if (parts & kSpreadRows) {
    if (s.stage == SpreadFit::kInit) {
      if (!final) return;  // the rows start once the storage is initialised
      s.zero_storage(true);
    }
    spread_rows(newest, final ? std::numeric_limits<std::size_t>::max() : SpreadFit::kRowsPerStep);
  }
  if (!(parts & kSpreadStages)) return;
  // The stages start once every complete sample is in: not while the
  // backlog lasts, and in the warm-up not before the first sample
  // (cursor = p' > newest + 1) nor before Auto's first half.  In a short
  // epoch (fewer than 2 L updates: T_init in the warm-up, T' / 2 after it)
  // Auto's first-half estimate already runs while the backlog lasts, which
  // leaves the rest more updates; in a long one the backlog's three rows a
  // step and the estimate would add up in the same updates, so there the
  // stages also skip the update that absorbs the last backlog rows (it
  // rotated in more than its own new sample): it would otherwise also
  // start Auto's first-half estimate, the largest step of the epoch (its
  // rows, the estimate's start and its first iterations, with their code
  // cold in the caches).  They still finish well before the epoch start
  // (lead_steps() has a margin of 8 updates).  The snapshot always waits
  // for every complete sample.
  const bool caught_up = s.cursor == newest + 1;
  const bool short_epoch = s.span(*this) < 2 * s.lead_steps(*this);
  const bool backlog_update = !final && (parts & kSpreadRows) && s.cursor > cursor_before + 1;
  if (backlog_update && !short_epoch) return;
  if (!(caught_up && (!s.choose || s.have_half)) && !(s.choose && s.have_half && short_epoch)) return;
  const Eigen::Index d = s.dim(*this);
  const std::size_t rec = static_cast<std::size_t>(layout_.record());
  auto decide = [&] {
    s.method = choose_method(options_.method, last_refit(s.T), true, s.cond_half, s.cond, threshold_);
    if (s.method == UpdateMethod::ShermanMorrison) {
      s.sm.clear();
      s.col = 0;
      s.stage = SpreadFit::kConvert;
    } else {
      s.stage = SpreadFit::kReady;
    }
  };
  // kUnitsPerStep a step, more when the epoch start is closer than the work
  // left needs at that rate (short epochs, where d is small): the work left
  // is spread evenly over the updates left instead of landing on the last.
  const std::size_t now = newest + layout_.lead + 1;  // k + 1 of this update
  const std::size_t left = s.T > now ? s.T - now : 1;
  const std::size_t est_units = 2 * GramConditionEstimator<Scalar>::kMaxSteps;
  std::size_t need = 0;
  if (s.stage <= SpreadFit::kHalf && s.choose) need += est_units;
  if (s.stage <= SpreadFit::kFull) need += est_units + 1;
  if (s.stage <= SpreadFit::kConvert && s.convert)
    need += static_cast<std::size_t>(d) + 1 - (s.stage == SpreadFit::kConvert ? s.col : 0);
  // With a possible conversion to Sherman-Morrison, the stages get half the
  // updates left: the rest is for the replay of the samples after the
  // snapshot (a rank-one update each, about two units), which otherwise
  // lands on the last updates of a short epoch.
  const std::size_t span = s.convert ? std::max<std::size_t>(1, left / 2) : left;
  const std::size_t rate = std::max<std::size_t>(SpreadFit::kUnitsPerStep, (need + span - 1) / span);
  int units = final ? std::numeric_limits<int>::max() : static_cast<int>(std::min<std::size_t>(rate, 1 << 20));
  while (units > 0 && s.stage < SpreadFit::kReplay) {
    switch (s.stage) {
      case SpreadFit::kRows:
        s.stage = s.choose ? SpreadFit::kHalf : SpreadFit::kWait;
        s.est.start();
        break;
      case SpreadFit::kHalf:
        s.est.step(s.frozen.leftCols(d));
        --units;
        if (s.est.done()) {
          s.cond_half = s.est.value();
          s.stage = SpreadFit::kWait;
        }
        break;
      case SpreadFit::kWait:
        // newest + f + 1 is the k + 1 of this update; the epoch starts at T'.
        // In the warm-up (where every epoch is short, L > T_init) the
        // snapshot also waits for three quarters of the samples, so that
        // Auto's estimate and its extrapolation see most of them.
        if (!final && (!caught_up || newest + layout_.lead + 1 + s.lead_steps(*this) < s.T ||
                       (s.in_warm_up(*this) && 4 * (s.cursor - s.p) < 3 * (s.T - layout_.lead - s.p)))) {
          units = 0;
          break;
        }
        s.frozen = s.factor.factor();  // the snapshot (same size: a copy, no allocation)
        s.snap = s.cursor;
        s.est.start();
        s.stage = SpreadFit::kFull;
        --units;
        break;
      case SpreadFit::kFull:
        s.est.step(s.frozen.leftCols(d));
        --units;
        if (s.est.done()) {
          s.cond = s.est.value();
          if (s.choose) s.cond = extrapolate_condition(s, s.cond);
          decide();
        }
        break;
      case SpreadFit::kConvert:
        if (s.col < static_cast<std::size_t>(d)) {
          const Eigen::Index j = static_cast<Eigen::Index>(s.col);
          s.sm.assign_columns(s.frozen, j, j + 1);
          ++s.col;
        } else {
          // G~^T = R^{-1} S of the snapshot and g = P z_snap for its next sample.
          const Scalar* z = regressor(s.snap, s.p);
          s.sm.finish_assign(s.frozen, z, z);
          s.sm_cursor = s.snap;
          s.stage = SpreadFit::kReplay;
        }
        --units;
        break;
      default:
        units = 0;
        break;
    }
  }
  if (s.stage >= SpreadFit::kReplay && s.method == UpdateMethod::ShermanMorrison && s.sm_ok) {
    // The samples since the snapshot, by rank-one updates (Section III,
    // after eq. 11); the last one predicts from Z_{T'}.
    const std::size_t pending = newest + 1 - std::min(newest + 1, s.sm_cursor);
    const std::size_t budget = final ? std::numeric_limits<std::size_t>::max()
                                     : std::max(SpreadFit::kReplayPerStep, (pending + left - 1) / left + 1);
    for (std::size_t n = 0; n < budget && s.sm_cursor <= newest; ++n) {
      const std::size_t t = s.sm_cursor;
      const Scalar* z = regressor(t, s.p);
      const Scalar* z_next = regressor(t + 1, s.p);
      const Scalar* z_pred = final && t == newest ? regressor(s.T, s.p) : z_next;
      if (!s.sm.update(z, z + s.p * rec, z_next, z_pred)) {
        s.sm_ok = false;
        break;
      }
      ++s.sm_cursor;
    }
    if (s.sm_cursor > newest) s.stage = SpreadFit::kReady;
  }
}

template <typename Scalar_>
auto EpochRegression<Scalar_>::extrapolate_condition(const SpreadFit& s, Scalar cond) const -> Scalar {
  // The snapshot has n_s = snap - p' samples, the batch re-fit n_e = T' - f - p'
  // and the first half n_h = half - p'.  cond(V_bar) grows like a power of
  // the sample count on the systems where the choice matters (marginally
  // stable ones: |y_k| grows polynomially), so log cond is extrapolated
  // linearly in log n from (n_h, cond_half) through (n_s, cond) to n_e:
  // the estimate at the epoch start that the batch re-fit would make, up to
  // the estimate's own 1e-3 tolerance.  choose_method() then applies the one
  // shared rule to it.  No growth is assumed where cond did not grow.
  const double n_h = static_cast<double>(s.half - s.p), n_s = static_cast<double>(s.snap - s.p);
  const double n_e = static_cast<double>(s.T - layout_.lead - s.p);
  if (!(cond > Scalar(0)) || !std::isfinite(cond) || !(s.cond_half > Scalar(0)) || !(n_s > n_h) || !(n_h > 0.0) ||
      !(n_e > n_s))
    return cond;
  const double slope = std::log(static_cast<double>(cond) / static_cast<double>(s.cond_half)) / std::log(n_s / n_h);
  if (!(slope > 0.0)) return cond;
  return static_cast<Scalar>(static_cast<double>(cond) * std::pow(n_e / n_s, slope));
}

template <typename Scalar_>
bool EpochRegression<Scalar_>::spread_rows_cannot_overflow(std::size_t newest) {
  // The Givens rotations of rows into [R | S] keep the Frobenius norm of
  // the stacked [R | S; rows] (up to rounding), and every square they form
  // (a^2 + b^2 for a new diagonal entry, the rotated entries) is at most
  // the squared norm of one column after the rows, so at most
  // ||[R | S]||_F^2 + the rows' squared norms.  Below max / 4 no rotation
  // can overflow (the margin covers the O(d eps) relative rounding).  One
  // vectorised pass over [R | S], as long as the finiteness check after the
  // rows that it makes unnecessary; false for a factor that already holds
  // an inf or NaN.  A crude bound (the trace of V_bar, not its largest
  // diagonal entry), but only data near overflow fails it, and then the
  // rows are checked after all (prepare_install_spread()).
  const SpreadFit& s = spread_;
  const RowMatrix<Scalar>& RS = s.factor.factor();
  Scalar sum = RS.squaredNorm();
  const Eigen::Index w = RS.cols();
  for (std::size_t t = s.cursor; t <= newest; ++t) {
    // [Z_t^T | targets]: the records t - p' ... t + f
    const Scalar* row = regressor(t, s.p);
    sum += Eigen::Map<const Vector>(row, w).squaredNorm();
  }
  return sum <= std::numeric_limits<Scalar>::max() / Scalar(4);  // false for NaN too
}

template <typename Scalar_>
void EpochRegression<Scalar_>::prepare_install_spread(std::size_t k) {
  SpreadFit& s = spread_;
  Pending& q = pending_;
  const std::size_t newest = k - layout_.lead, r = static_cast<std::size_t>(layout_.record());
  q.kind = Pending::kSpread;
  q.stage = s.stage;
  q.init = s.init;
  q.cursor = s.cursor;
  q.have_half = s.have_half;
  // The rest of the history into the next buffer (copies of stored
  // records: nothing to undo but the new one, see discard_advance()).
  fill_shadow(std::numeric_limits<std::size_t>::max() / (r + 1));
  prepare_commit(k + 1, s.p, true);
  // The last rows (the sample that has just become complete, and whatever a
  // short epoch left): in phase 2 when they cannot overflow, the common
  // case; otherwise now, undoably, with the overflow check.
  if (s.stage != SpreadFit::kInit && spread_rows_cannot_overflow(newest)) return;
  if (s.stage != SpreadFit::kInit) {
    const std::size_t n = static_cast<std::size_t>(s.factor.factor().size());
    if (spread_undo_.size() < n) spread_undo_.resize(n);  // may throw std::bad_alloc: nothing changed yet
    std::copy(s.factor.storage(), s.factor.storage() + n, spread_undo_.data());
    q.backup = true;
  }
  q.rows_done = true;
  spread_step(newest, true, kSpreadRows);
  const RowMatrix<Scalar>& RS = s.factor.factor();
  // Finite iff sum(x * 0) is 0 (an inf or NaN entry makes it NaN): one
  // vectorised pass, about 3x faster than allFinite()'s scalar loop.
  if (!std::isfinite((RS.array() * Scalar(0)).sum()))
    detail::throw_domain_error(std::string(who_) + "::update: the ridge fit overflowed; rescale the observations");
}

template <typename Scalar_>
void EpochRegression<Scalar_>::finish_install_spread() noexcept {
  SpreadFit& s = spread_;
  const std::size_t T = pending_.T, newest = T - 1 - layout_.lead;
  spread_step(newest, true, pending_.rows_done ? kSpreadStages : kSpreadAll);
  UpdateMethod method = s.method;
  if (method == UpdateMethod::ShermanMorrison && !s.sm_ok) method = UpdateMethod::SquareRoot;  // see SpreadFit
  // Nothing is freed here (a free can be a system call): a Sherman-Morrison
  // state built for nothing and the inactive live state (empty but for a
  // repaired epoch) go to spent_, freed over the next updates like the rest
  // of the previous fit (see apply_commit()).
  if (method == UpdateMethod::SquareRoot) bury(spent_.sm, s.sm);
  if (active_ == UpdateMethod::SquareRoot)
    bury(spent_.sm_live, sm_);
  else
    bury(spent_.sr_live, sr_);
  if (method == UpdateMethod::SquareRoot) s.factor.predict_from(regressor(T, s.p));
  apply_commit(s.sm, s.factor, method, s.cond);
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
  // so hist().base == 0 here; a reader's owner releases it last.)
  const std::size_t half = choose ? std::clamp(end / 2, p, end) : p;
  factor.add_rows(hist().data(), p, p, half);
  const Scalar cond_half = choose ? factor.condition_estimate() : Scalar(0);
  factor.add_rows(hist().data(), p, half, end);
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
  Pending& q = pending_;
  q.kind = Pending::kBatch;
  q.method = method;
  q.cond = cond;
  std::swap(q.sm, sm);
  std::swap(q.sr, sr);
  prepare_commit(T, p, new_epoch);
}

template <typename Scalar_>
void EpochRegression<Scalar_>::prepare_commit(std::size_t T, std::size_t p, bool new_epoch) {
  Pending& q = pending_;
  const std::size_t r = static_cast<std::size_t>(layout_.record());
  const bool last = new_epoch && last_refit(T);
  const bool spread_schedule = options_.refit == RefitSchedule::Spread;
  q.T = T;
  q.p = p;
  q.new_epoch = new_epoch;
  q.last = last;
  // Spread: the next epoch's fit starts now, from [sqrt(lambda) I | 0].
  if (new_epoch && spread_schedule && !last) {
    // reserve(): its storage exists and is touched (start() allocates
    // nothing then); discard_pending() puts it back.
    q.slot = find_prepared(2 * T);
    if (q.slot) std::swap(q.spread, *q.slot);
    q.spread.start(*this, 2 * T);
  }
  const std::size_t epoch_start = new_epoch ? T : T_;
  const std::size_t need = 2 * epoch_start * r;
  // The released history: records T - f - p ... T - 1.
  const std::size_t keep_from = T - layout_.lead - p;
  const bool own = !history_.shared;  // a reader's history is the owner's business
  if (last && own) {
    q.window.reserve(window_capacity(p, layout_.lead, r));
    q.window.assign(history_.begin() + static_cast<std::ptrdiff_t>((keep_from - history_.base) * r), history_.end());
  }
  // Spread: the buffer the history moves to at the next epoch start
  // (shadow_, capacity for that epoch) is filled a few records per step,
  // so that no update copies the O(T) history to grow it; at this epoch
  // start it is swapped in if complete (not after a restore: then this one
  // epoch start grows the history by a copy).
  q.use_shadow = new_epoch && !last && spread_schedule && own;
  q.shadow_ready = q.use_shadow && shadow_.size() == history_.size() && shadow_.capacity() >= need;
  // (A larger capacity changes no state: nothing to undo.)
  if (own && !last && !q.shadow_ready && history_.capacity() < need) history_.reserve(need);
  // The epoch starting at 2 T stores up to 4 T records: the next buffer
  // (q.next_shadow, empty otherwise; after the commit it holds the buffer
  // left over), unless the history will hold them or reserve() covered
  // this epoch (then nothing before its end allocates).
  const std::size_t capacity_after = q.shadow_ready ? shadow_.capacity() : std::max(history_.capacity(), need);
  if (q.use_shadow && capacity_after < 2 * need && reserved_until_ <= T) q.next_shadow.reserve(2 * need);
}

template <typename Scalar_>
void EpochRegression<Scalar_>::apply_commit(detail::ShermanMorrisonState<Scalar>& sm,
                                            detail::SquareRootState<Scalar>& sr, UpdateMethod method,
                                            Scalar cond) noexcept {
  Pending& q = pending_;
  const std::size_t T = q.T, p = q.p;
  const bool new_epoch = q.new_epoch, last = q.last;
  const bool spread_schedule = options_.refit == RefitSchedule::Spread;
  if (q.shadow_ready) history_.swap(shadow_);
  if (q.use_shadow || last) shadow_.swap(q.next_shadow);
  std::swap(sm_, sm);
  std::swap(sr_, sr);
  if (new_epoch) std::swap(spread_, q.spread);  // a repair keeps the spread fit in progress
  // Spread: the previous fit's storage (its factors and, in q.spread now,
  // the previous epoch's live state) is freed a group per update.
  if (new_epoch && spread_schedule) bury(spent_.fit, q.spread);
  active_ = method;
  cond_ = cond;
  if (last && !history_.shared) {
    history_.swap(q.window);
    history_.base = T - layout_.lead - p;
  }
  if (last) steady_ = true;
  // Spread: the buffers left over (the previous history) are released
  // page by page over the next updates (see release_retired()).
  if (spread_schedule && new_epoch) retire(last ? q.window : q.next_shadow);
  if (new_epoch) {
    p_ = p;
    T_ = T;
    next_refit_ = 2 * T;
    ++epoch_;
  } else {
    ++recoveries_;
  }
  plan_step();
  clear_pending();  // frees what is left, as the commit's locals were
}

#if defined(ONLINEKF_PRECOMPILED)
// Compiled once in onlinekf::precompiled (src/predictors.cpp).
extern template class EpochRegression<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class EpochRegression<float>;
#endif

}  // namespace detail
}  // namespace onlinekf
