// onlinekf: a bank of S independent Algorithm 1 predictors (Tsiamis &
// Pappas 2023, Section III) that share one schedule -- Monte Carlo runs in
// lockstep, or a fleet of sensors with the same settings.
//
// Each stream s is exactly an OnlinePredictor fed y^(s)_0, y^(s)_1, ...:
// the same warm-up, epochs T_i, past horizons p_i, batch re-fits (eq. 10),
// rank-one updates (the recursion after eq. 11) and, with Auto, the same
// per-epoch choice of the update form.  The streams are computed side by
// side: the state is laid out structure-of-arrays with the stream index
// innermost, in blocks of kLanes streams (detail/bank_kernels.hpp), so that
// every kernel -- Sherman-Morrison, the square-root (QR-RLS) step and the
// chunked Householder re-fit -- runs the scalar algorithm's operations on a
// vector of streams at once.
//
// Auto chooses per stream (a lane mask), not per bank: a stream's choice
// is the scalar predictor's (the same cond(V_bar) estimate on the same
// factor), so its predictions do not depend on which other streams share
// the bank.  A block whose streams all use one form runs only that kernel;
// a mixed block runs both and each stream reads its own.
//
// Equality with OnlinePredictor (tested in tests/cpp/test_predictor_bank.cpp):
// bit for bit with the square-root form and with Sherman-Morrison at
// d <= 16; at d > 16 Sherman-Morrison agrees to rounding (the scalar
// dynamic-size kernel sums in another order; see bank_kernels.hpp).
// Predictions never depend on the number of streams, their order in the
// bank, the number of threads or the vector instruction set the kernels
// run at (onlinekf/simd.hpp: simd_level(), set_simd_level()).
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "onlinekf/detail/bank_kernels.hpp"
#include "onlinekf/detail/epoch_regression.hpp"
#include "onlinekf/detail/epoch_schedule.hpp"
#include "onlinekf/detail/state_file.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/options.hpp"
#include "onlinekf/serialization.hpp"
#include "onlinekf/simd.hpp"

namespace onlinekf {

namespace detail {
// The settings records of the predictors' state files (EpochRegression's
// read_settings), shared by the bank's state file.
template <typename Scalar>
struct BankSettings : EpochRegression<Scalar> {
  using EpochRegression<Scalar>::read_settings;
  using EpochRegression<Scalar>::write_settings;
  using EpochRegression<Scalar>::choose_method;
  using EpochRegression<Scalar>::kStateVersion;
  using typename EpochRegression<Scalar>::StoredSettings;
};
}  // namespace detail

/// S independent one-step predictors (Algorithm 1) with one schedule.
///
/// Per time step k: `predict(out)` (m x S, false during the warm-up
/// k < T_init), then `update(Y)` with Y m x S, column s being stream s's
/// y_k.  `predict_sequence` runs many steps at once, on several threads.
template <typename Scalar_>
class OnlinePredictorBank {
 public:
  /// The floating-point type (float or double).
  using Scalar = Scalar_;
  /// Dynamic column-major matrix of Scalar.
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  /// Streams per block of the structure-of-arrays state.
  static constexpr int kLanes = detail::kBankLanes<Scalar>;

  /// A bank of `streams` >= 1 predictors with m >= 1 outputs each and the
  /// given options (as OnlinePredictor's).  Throws std::invalid_argument
  /// naming the bad argument (streams, m, or the option).
  OnlinePredictorBank(Eigen::Index streams, Eigen::Index m,
                      const OnlinePredictorOptions& options = OnlinePredictorOptions{});

  /// Number of streams S.
  Eigen::Index streams() const { return S_; }
  /// Outputs per stream m.
  Eigen::Index m() const { return m_; }
  /// The options the bank was built with.
  const OnlinePredictorOptions& options() const { return options_; }
  /// Warm-up length T_init.
  std::size_t t_init() const { return t_init_; }
  /// Observations consumed per stream (k: the next update is y_k).
  std::size_t n_observed() const { return clock_.k; }
  /// Current epoch i (0 during the warm-up).
  std::size_t epoch() const { return clock_.epoch; }
  /// Past horizon p_i of the current epoch (0 during the warm-up).
  std::size_t past_horizon() const { return clock_.p; }
  /// Regressor dimension d = p_i m (0 during the warm-up).
  Eigen::Index dimension() const { return static_cast<Eigen::Index>(clock_.p) * m_; }
  /// Whether a prediction is available (k >= T_init).
  bool ready() const { return clock_.epoch > 0; }
  /// Update form of stream s in the current epoch (Auto before the first
  /// epoch).  Throws std::invalid_argument if s is not a stream.
  UpdateMethod active_method(Eigen::Index s) const;
  /// Estimated cond_2(V_bar) of stream s at its last re-fit (0 in the warm-up).
  Scalar condition_estimate(Eigen::Index s) const;
  /// Sherman-Morrison breakdowns of stream s repaired by a re-fit.
  std::size_t recoveries(Eigen::Index s) const;

  /// Allocation-free prediction of every stream's y_k into `out` (m x S,
  /// column s for stream s, eq. 11).  Returns false, leaving `out`
  /// untouched, during the warm-up; std::invalid_argument for a wrong shape.
  bool predict(Eigen::Ref<Matrix> out) const;
  /// The predictions (m x S), or empty during the warm-up.  Allocates.
  std::optional<Matrix> predict() const;

  /// Consumes y_k of every stream: Y is m x S, column s for stream s.
  /// Throws std::invalid_argument (naming the stream) for a wrong shape, a
  /// NaN or infinite entry or one above OnlinePredictor's
  /// max_observation(), std::domain_error if a re-fit overflows; in every
  /// case nothing changes.  Allocates only at epoch starts (the re-fit).
  template <typename DY>
  void update(const Eigen::MatrixBase<DY>& Y);

  /// N steps at once: for k = 0 ... N - 1, column s, rows k m ... k m + m - 1
  /// of `out` receive stream s's prediction of y_k (NaN during the
  /// warm-up), then y_k -- the same rows of Y ((m N) x S) -- is consumed.
  /// Equal to N calls of predict() and update().  `threads` >= 1 workers
  /// take disjoint blocks of streams (0: hardware concurrency); the results
  /// do not depend on it.  Bad input (checked before anything runs):
  /// std::invalid_argument naming the stream and the step; on a re-fit
  /// overflow (std::domain_error) the bank is restored as it was.
  void predict_sequence(const Eigen::Ref<const Matrix>& Y, Eigen::Ref<Matrix> out, unsigned threads = 1);

  /// The exact state as a versioned binary image (serialization.hpp).
  std::string serialize() const;
  /// The bank saved by serialize(); StateFormatError (a
  /// std::invalid_argument) for a corrupted, truncated or foreign image.
  static OnlinePredictorBank deserialize(std::string_view bytes);
  /// Writes serialize() to the file `path` (std::runtime_error if it cannot).
  void save(const std::string& path) const { save_state_file(path, serialize()); }
  /// The bank saved to `path` by save(); StateFormatError for a bad file.
  static OnlinePredictorBank load(const std::string& path) { return deserialize(load_state_file(path)); }

 private:
  static constexpr int L = kLanes;
  using Lanes = detail::BankLaneState<Scalar>;
  using Scratch = detail::BankScratch<Scalar>;

  // The shared schedule: time, epoch, T_i, p_i, the next epoch start, and
  // whether p is final (no more re-fits; see epoch_regression.hpp).
  struct Clock {
    std::size_t k = 0, epoch = 0, T = 0, p = 0, next_refit = 0;
    bool steady = false;
  };
  // One block of L streams: its lane-interleaved history (record t, entry i,
  // lane l at [(t m + i) L + l]), its rank-one state and scratch.
  struct Block {
    std::vector<Scalar> hist;
    Lanes st;
    Scratch scratch;
  };
  // What one step of a block needs beyond the kernels, computed before any
  // state changes (so that a failure leaves the bank as it was).
  struct Staged {
    bool refit = false, recover = false;
    std::array<bool, L> broken{};
    Lanes st;
  };

  int real_lanes(std::size_t b) const {
    return static_cast<int>(std::min<Eigen::Index>(L, S_ - static_cast<Eigen::Index>(b) * L));
  }
  const Scalar* regressor(const Block& blk, std::size_t t, std::size_t p) const {
    return blk.hist.data() + (t - p) * static_cast<std::size_t>(m_) * L;
  }
  static const char* kName() { return "OnlinePredictorBank"; }
  [[noreturn]] static void fail(const std::string& what) { detail::throw_invalid_argument(std::string(kName()) + what); }

  // The options and layout of one predictor (what EpochSchedule validates).
  detail::RegressionLayout layout() const { return detail::RegressionLayout{m_, 0, 0}; }
  // Batch re-fit (eq. 10) of every lane of block b over t = p ... T - 1 into
  // `out`; new_epoch as in EpochRegression::refit.  false on overflow.
  bool refit_block(std::size_t b, std::size_t T, std::size_t p, bool new_epoch, bool last, Lanes& out) const;
  // Everything of one step of block b that can fail; no state changes.
  bool prepare(std::size_t b, const Clock& c, Staged& stage) const;
  // The rest of the step (cannot fail).
  void commit(std::size_t b, const Clock& c, Staged& stage);
  // The schedule after one step.
  Clock next(const Clock& c) const;
  // Appends column s0 ... s0 + L - 1 of one record (m entries per stream,
  // stream s's at y + s * stride) to block b (padding lanes: zeros).
  void append(std::size_t b, const Scalar* y, Eigen::Index stride);
  // Reserves room for one more record in every block (may allocate).
  void reserve_record();
  // Throws unless the m x S entries are finite and bounded; the message
  // names step `step` unless it is negative (built only on failure).
  template <typename DY>
  void check(const Eigen::MatrixBase<DY>& Y, const char* fn, long long step) const;

  Eigen::Index S_, m_;
  OnlinePredictorOptions options_;
  std::size_t t_init_;
  Scalar threshold_;
  Clock clock_;
  std::vector<Block> blocks_;
  std::vector<Staged> stages_;  // update()'s per-block staging, one per block
};

template <typename Scalar_>
OnlinePredictorBank<Scalar_>::OnlinePredictorBank(Eigen::Index streams, Eigen::Index m,
                                                  const OnlinePredictorOptions& options)
    : S_(streams), m_(m), options_(options), t_init_(0), threshold_(0) {
  if (streams < 1) fail(": streams must be >= 1, got " + std::to_string(streams));
  (void)detail::bank_kernels<Scalar>();  // a bad ONLINEKF_SIMD fails here, not in update()
  t_init_ = detail::EpochSchedule(kName(), layout(), options).t_init();
  if (options.refit != RefitSchedule::AtEpochStart)
    fail(": refit = " + std::string(to_string(options.refit)) + " is not supported; use epoch_start");
  threshold_ = options.auto_condition_threshold > 0.0
                   ? Scalar(options.auto_condition_threshold)
                   : detail::EpochRegression<Scalar>::default_condition_threshold();
  clock_.next_refit = t_init_;
  blocks_.resize(static_cast<std::size_t>((S_ + L - 1) / L));
  stages_.resize(blocks_.size());
  const std::size_t warm = std::min<std::size_t>(t_init_ * static_cast<std::size_t>(m) * L, std::size_t(1) << 16);
  for (auto& blk : blocks_) blk.hist.reserve(warm);
}

template <typename Scalar_>
UpdateMethod OnlinePredictorBank<Scalar_>::active_method(Eigen::Index s) const {
  if (s < 0 || s >= S_) fail("::active_method: stream " + std::to_string(s) + " is not in 0 ... " + std::to_string(S_ - 1));
  if (!ready()) return UpdateMethod::Auto;
  return static_cast<UpdateMethod>(blocks_[static_cast<std::size_t>(s / L)].st.method[static_cast<std::size_t>(s % L)]);
}

template <typename Scalar_>
auto OnlinePredictorBank<Scalar_>::condition_estimate(Eigen::Index s) const -> Scalar {
  if (s < 0 || s >= S_)
    fail("::condition_estimate: stream " + std::to_string(s) + " is not in 0 ... " + std::to_string(S_ - 1));
  return ready() ? blocks_[static_cast<std::size_t>(s / L)].st.cond[static_cast<std::size_t>(s % L)] : Scalar(0);
}

template <typename Scalar_>
std::size_t OnlinePredictorBank<Scalar_>::recoveries(Eigen::Index s) const {
  if (s < 0 || s >= S_) fail("::recoveries: stream " + std::to_string(s) + " is not in 0 ... " + std::to_string(S_ - 1));
  return static_cast<std::size_t>(blocks_[static_cast<std::size_t>(s / L)].st.recoveries[static_cast<std::size_t>(s % L)]);
}

template <typename Scalar_>
bool OnlinePredictorBank<Scalar_>::predict(Eigen::Ref<Matrix> out) const {
  if (out.rows() != m_ || out.cols() != S_)
    fail("::predict: out must be m x S = " + detail::shape_string(m_, S_) + ", got " +
         detail::shape_string(out.rows(), out.cols()));
  if (!ready()) return false;
  for (Eigen::Index s = 0; s < S_; ++s) {
    const Lanes& st = blocks_[static_cast<std::size_t>(s / L)].st;
    const std::size_t l = static_cast<std::size_t>(s % L);
    const Scalar* pred = st.method[l] == static_cast<std::uint8_t>(UpdateMethod::SquareRoot) ? st.sr_pred.data()
                                                                                            : st.sm_pred.data();
    for (Eigen::Index i = 0; i < m_; ++i) out(i, s) = pred[static_cast<std::size_t>(i) * L + l];
  }
  return true;
}

template <typename Scalar_>
auto OnlinePredictorBank<Scalar_>::predict() const -> std::optional<Matrix> {
  if (!ready()) return std::nullopt;
  Matrix out(m_, S_);
  predict(out);
  return out;
}

template <typename Scalar_>
template <typename DY>
void OnlinePredictorBank<Scalar_>::check(const Eigen::MatrixBase<DY>& Y, const char* fn, long long step) const {
  auto where = [step]() { return step < 0 ? std::string() : "(step " + std::to_string(step) + ")"; };
  const Scalar bound = detail::EpochRegression<Scalar>::max_observation();
  for (Eigen::Index s = 0; s < Y.cols(); ++s) {
    bool finite = true, bounded = true;
    for (Eigen::Index i = 0; i < Y.rows(); ++i) {
      const auto x = Y(i, s);  // checked in the caller's type, before any rounding to Scalar
      finite = finite && std::isfinite(x);
      bounded = bounded && std::abs(x) <= bound;
    }
    if (!finite) fail(std::string("::") + fn + ": Y" + where() + " of stream " + std::to_string(s) + " has a NaN or infinite entry");
    if (!bounded)
      fail(std::string("::") + fn + ": Y" + where() + " of stream " + std::to_string(s) + " has an entry larger than " +
           std::to_string(double(bound)) + " in magnitude; rescale the observations");
  }
}

template <typename Scalar_>
void OnlinePredictorBank<Scalar_>::reserve_record() {
  const std::size_t r = static_cast<std::size_t>(m_) * L;
  for (auto& blk : blocks_)
    if (blk.hist.capacity() < blk.hist.size() + r) blk.hist.reserve(std::max(2 * blk.hist.capacity(), blk.hist.size() + r));
}

template <typename Scalar_>
void OnlinePredictorBank<Scalar_>::append(std::size_t b, const Scalar* y, Eigen::Index stride) {
  const int real = real_lanes(b);
  std::vector<Scalar>& h = blocks_[b].hist;
  const std::size_t at = h.size();
  h.resize(at + static_cast<std::size_t>(m_) * L, Scalar(0));  // within capacity (reserve_record)
  for (int l = 0; l < real; ++l)
    for (Eigen::Index i = 0; i < m_; ++i) h[at + static_cast<std::size_t>(i) * L + l] = y[l * stride + i];
}

template <typename Scalar_>
template <typename DY>
void OnlinePredictorBank<Scalar_>::update(const Eigen::MatrixBase<DY>& Y) {
  if (Y.rows() != m_ || Y.cols() != S_)
    fail("::update: Y must be m x S = " + detail::shape_string(m_, S_) + ", got " + detail::shape_string(Y.rows(), Y.cols()));
  check(Y, "update", -1);
  reserve_record();
  // The record of every stream, lane-interleaved (a column of Y at a time).
  for (std::size_t b = 0; b < blocks_.size(); ++b) {
    const int real = real_lanes(b);
    std::vector<Scalar>& h = blocks_[b].hist;
    const std::size_t at = h.size();
    h.resize(at + static_cast<std::size_t>(m_) * L, Scalar(0));
    for (int l = 0; l < real; ++l)
      for (Eigen::Index i = 0; i < m_; ++i)
        h[at + static_cast<std::size_t>(i) * L + l] = static_cast<Scalar>(Y(i, static_cast<Eigen::Index>(b) * L + l));
  }
  // Two phases: everything that can fail (re-fits, recoveries) for every
  // block first, then the commits, which cannot fail.
  std::vector<Staged>& stages = stages_;  // kept between calls: no allocation in the steady state
  bool ok = true;
  try {
    for (std::size_t b = 0; b < blocks_.size() && ok; ++b) ok = prepare(b, clock_, stages[b]);
  } catch (...) {
    for (auto& blk : blocks_) blk.hist.resize(blk.hist.size() - static_cast<std::size_t>(m_) * L);
    throw;
  }
  if (!ok) {
    for (auto& blk : blocks_) blk.hist.resize(blk.hist.size() - static_cast<std::size_t>(m_) * L);
    detail::throw_domain_error(std::string(kName()) + "::update: the ridge fit overflowed; rescale the observations");
  }
  for (std::size_t b = 0; b < blocks_.size(); ++b) commit(b, clock_, stages[b]);
  clock_ = next(clock_);
}

template <typename Scalar_>
auto OnlinePredictorBank<Scalar_>::next(const Clock& c) const -> Clock {
  Clock n = c;
  if (c.k + 1 == c.next_refit) {
    n.T = c.k + 1;
    n.next_refit = 2 * n.T;
    ++n.epoch;
    if (!c.steady) {
      n.p = detail::EpochSchedule::horizon_of(options_, n.T);
      n.steady = options_.method != UpdateMethod::ShermanMorrison && detail::EpochSchedule::horizon_is_final(options_, n.T);
    }
  }
  n.k = c.k + 1;
  return n;
}

template <typename Scalar_>
bool OnlinePredictorBank<Scalar_>::prepare(std::size_t b, const Clock& c, Staged& stage) const {
  const std::size_t k = c.k;
  const bool boundary = k + 1 == c.next_refit;
  stage.refit = boundary && !c.steady;
  stage.recover = false;
  if (stage.refit) {
    const std::size_t T = k + 1, p = detail::EpochSchedule::horizon_of(options_, T);
    const bool last = options_.method != UpdateMethod::ShermanMorrison && detail::EpochSchedule::horizon_is_final(options_, T);
    return refit_block(b, T, p, true, last, stage.st);
  }
  if (c.epoch == 0) return true;
  const Block& blk = blocks_[b];
  if (blk.st.run_sm && detail::bank_kernels<Scalar>().sm_broken(blk.st, regressor(blk, k, c.p), real_lanes(b), stage.broken)) {
    // Recovery (EpochRegression::advance): re-fit at the current time, from
    // the history, before anything changes.
    stage.recover = true;
    return refit_block(b, k + 1, c.p, false, false, stage.st);
  }
  return true;
}

template <typename Scalar_>
void OnlinePredictorBank<Scalar_>::commit(std::size_t b, const Clock& c, Staged& stage) {
  Block& blk = blocks_[b];
  const std::size_t k = c.k;
  if (stage.refit) {
    std::swap(blk.st, stage.st);
    blk.scratch.resize(blk.st.d, m_);
    const std::size_t need = 2 * (k + 1) * static_cast<std::size_t>(m_) * L;
    if (blk.hist.capacity() < need) blk.hist.reserve(need);  // (may throw bad_alloc only; the state is consistent)
    return;
  }
  if (c.epoch == 0) return;
  const Scalar* z = regressor(blk, k, c.p);
  const Scalar* y = z + c.p * static_cast<std::size_t>(m_) * L;
  const Scalar* zn = z + static_cast<std::size_t>(m_) * L;  // Z_{k+1}: next update and next prediction
  const detail::BankKernelTable<Scalar>& kernels = detail::bank_kernels<Scalar>();  // (onlinekf/simd.hpp)
  if (blk.st.run_sm) kernels.sm_step(blk.st, blk.scratch, z, y, zn, zn);
  if (blk.st.run_sr) kernels.sr_step(blk.st, blk.scratch, z, y, zn);
  if (stage.recover) {
    const int real = real_lanes(b);
    for (int l = 0; l < real; ++l) {
      const std::size_t ul = static_cast<std::size_t>(l);
      if (!stage.broken[ul] || blk.st.method[ul] == static_cast<std::uint8_t>(UpdateMethod::SquareRoot)) continue;
      detail::bank_copy_lane(stage.st, blk.st, l);
      if (blk.st.method[ul] == static_cast<std::uint8_t>(UpdateMethod::SquareRoot)) detail::bank_zero_sm_lane(blk.st, l);
      ++blk.st.recoveries[ul];
    }
    blk.st.update_flags(real);
  }
}

template <typename Scalar_>
bool OnlinePredictorBank<Scalar_>::refit_block(std::size_t b, std::size_t T, std::size_t p, bool new_epoch, bool last,
                                               Lanes& out) const {
  const Block& blk = blocks_[b];
  const int real = real_lanes(b);
  const Eigen::Index d = static_cast<Eigen::Index>(p) * m_;
  const std::size_t end = T;  // one past the last complete sample (f = 0)
  detail::BankRidgeFactorizer<Scalar> factor(d, m_, static_cast<Scalar>(options_.lambda));
  // As EpochRegression::refit: the first half, then the rest (Auto's growth
  // of cond(V_bar) over one doubling), with the same chunks.
  const bool choose = new_epoch && options_.method == UpdateMethod::Auto && !last;
  const std::size_t half = choose ? std::clamp(end / 2, p, end) : p;
  factor.add_rows(blk.hist.data(), 0, p, p, half);
  std::array<Scalar, L> cond_half{};
  if (choose)
    for (int l = 0; l < real; ++l) cond_half[static_cast<std::size_t>(l)] = factor.condition_estimate(l);
  factor.add_rows(blk.hist.data(), 0, p, half, end);
  if (!factor.finite(real)) return false;
  out.resize(d, m_);
  out.recoveries = blk.st.recoveries;
  for (int l = 0; l < L; ++l) {
    const std::size_t ul = static_cast<std::size_t>(l);
    if (l >= real) {  // padding: the form of the block's first stream
      out.method[ul] = out.method[0];
      out.cond[ul] = Scalar(1);
      continue;
    }
    const Scalar cond = factor.condition_estimate(l);
    const UpdateMethod method =
        detail::BankSettings<Scalar>::choose_method(options_.method, last, new_epoch, cond_half[ul], cond, threshold_);
    out.method[ul] = static_cast<std::uint8_t>(method);
    out.cond[ul] = cond;
  }
  const Scalar* z_next = regressor(blk, end, p);
  Scratch scratch;
  scratch.resize(d, m_);
  detail::bank_sr_assign(out, scratch, factor, z_next);
  // Sherman-Morrison lanes only (resize() left the others' form zero).
  for (int l = 0; l < real; ++l)
    if (out.method[static_cast<std::size_t>(l)] != static_cast<std::uint8_t>(UpdateMethod::SquareRoot))
      detail::bank_sm_assign_lane(out, factor, z_next, z_next, l);
  out.update_flags(real);
  return true;
}

template <typename Scalar_>
void OnlinePredictorBank<Scalar_>::predict_sequence(const Eigen::Ref<const Matrix>& Y, Eigen::Ref<Matrix> out,
                                                    unsigned threads) {
  if (Y.cols() != S_ || Y.rows() % m_ != 0)
    fail("::predict_sequence: Y must be (m N) x S with m = " + std::to_string(m_) + ", S = " + std::to_string(S_) +
         ", got " + detail::shape_string(Y.rows(), Y.cols()));
  if (out.rows() != Y.rows() || out.cols() != S_)
    fail("::predict_sequence: out must be " + detail::shape_string(Y.rows(), S_) + ", got " +
         detail::shape_string(out.rows(), out.cols()));
  const std::size_t N = static_cast<std::size_t>(Y.rows() / m_);
  for (std::size_t k = 0; k < N; ++k)
    check(Y.middleRows(static_cast<Eigen::Index>(k) * m_, m_), "predict_sequence", static_cast<long long>(k));
  if (N == 0) return;
  // Snapshot for the (practically unreachable) re-fit overflow.
  std::vector<Lanes> saved(blocks_.size());
  std::vector<std::size_t> sizes(blocks_.size());
  for (std::size_t b = 0; b < blocks_.size(); ++b) saved[b] = blocks_[b].st, sizes[b] = blocks_[b].hist.size();
  const std::size_t rec = static_cast<std::size_t>(m_) * L;
  auto run = [&](std::size_t b0, std::size_t b1) {
    Staged stage;
    for (std::size_t b = b0; b < b1; ++b) {
      Block& blk = blocks_[b];
      const int real = real_lanes(b);
      Clock c = clock_;
      for (std::size_t k = 0; k < N; ++k) {
        const Eigen::Index row = static_cast<Eigen::Index>(k) * m_;
        for (int l = 0; l < real; ++l) {
          const Eigen::Index s = static_cast<Eigen::Index>(b) * L + l;
          const std::size_t ul = static_cast<std::size_t>(l);
          const Scalar* pred = blk.st.method[ul] == static_cast<std::uint8_t>(UpdateMethod::SquareRoot)
                                   ? blk.st.sr_pred.data() : blk.st.sm_pred.data();
          for (Eigen::Index i = 0; i < m_; ++i)
            out(row + i, s) = c.epoch > 0 ? pred[static_cast<std::size_t>(i) * L + ul] : std::numeric_limits<Scalar>::quiet_NaN();
        }
        if (blk.hist.capacity() < blk.hist.size() + rec) blk.hist.reserve(std::max(2 * blk.hist.capacity(), blk.hist.size() + rec));
        append(b, Y.data() + row + static_cast<Eigen::Index>(b) * L * Y.outerStride(), Y.outerStride());
        if (!prepare(b, c, stage)) return false;
        commit(b, c, stage);
        c = next(c);
      }
    }
    return true;
  };
  const std::size_t nb = blocks_.size();
  unsigned nt = threads ? threads : std::max(1u, std::thread::hardware_concurrency());
  nt = static_cast<unsigned>(std::min<std::size_t>(nt, nb));
  bool ok = true;
  std::exception_ptr error;
  if (nt <= 1) {
    try {
      ok = run(0, nb);
    } catch (...) {
      error = std::current_exception();
    }
  } else {
    std::vector<std::thread> pool;
    std::vector<char> oks(nt, 1);
    std::vector<std::exception_ptr> errors(nt);
    for (unsigned t = 0; t < nt; ++t)
      pool.emplace_back([&, t]() {
        try {
          oks[t] = run(nb * t / nt, nb * (t + 1) / nt);
        } catch (...) {
          errors[t] = std::current_exception();
        }
      });
    for (auto& th : pool) th.join();
    for (unsigned t = 0; t < nt; ++t) {
      ok = ok && oks[t];
      if (errors[t] && !error) error = errors[t];
    }
  }
  if (!ok || error) {
    for (std::size_t b = 0; b < nb; ++b) {
      std::swap(blocks_[b].st, saved[b]);
      blocks_[b].hist.resize(sizes[b]);
      blocks_[b].scratch.resize(blocks_[b].st.d, m_);
    }
    if (error) std::rethrow_exception(error);
    detail::throw_domain_error(std::string(kName()) + "::predict_sequence: the ridge fit overflowed; rescale the observations");
  }
  for (std::size_t k = 0; k < N; ++k) clock_ = next(clock_);
}

template <typename Scalar_>
std::string OnlinePredictorBank<Scalar_>::serialize() const {
  StateWriter w(kName(), detail::BankSettings<Scalar>::kStateVersion);
  // The settings records of the predictors' state files (read back by
  // EpochRegression::read_settings).
  detail::BankSettings<Scalar>::write_settings(w, options_, m_, 0, 0);
  // The bank's own records: the clock, then per stream (one column each)
  // the history and both rank-one forms.
  w.put("streams", static_cast<std::uint64_t>(S_));
  w.put("k", static_cast<std::uint64_t>(clock_.k))
      .put("epoch", static_cast<std::uint64_t>(clock_.epoch))
      .put("T", static_cast<std::uint64_t>(clock_.T))
      .put("p", static_cast<std::uint64_t>(clock_.p))
      .put("steady", clock_.steady);
  {
    Matrix hist(static_cast<Eigen::Index>(clock_.k) * m_, S_);
    for (Eigen::Index s = 0; s < S_; ++s) {
      const std::vector<Scalar>& v = blocks_[static_cast<std::size_t>(s / L)].hist;
      for (Eigen::Index e = 0; e < hist.rows(); ++e) hist(e, s) = v[static_cast<std::size_t>(e * L + s % L)];
    }
    w.put_array("history", hist);
  }
  Eigen::Matrix<std::uint64_t, Eigen::Dynamic, Eigen::Dynamic> meta(2, S_);
  Matrix cond(1, S_);
  for (Eigen::Index s = 0; s < S_; ++s) {
    const Lanes& st = blocks_[static_cast<std::size_t>(s / L)].st;
    const std::size_t l = static_cast<std::size_t>(s % L);
    meta(0, s) = ready() ? st.method[l] : 0;
    meta(1, s) = st.recoveries[l];
    cond(0, s) = ready() ? st.cond[l] : Scalar(0);
  }
  w.put_array("active_recoveries", meta).put_array("cond", cond);
  if (ready()) {
    const Eigen::Index d = dimension();
    auto st = [&](const char* name, std::vector<Scalar> Lanes::*member, Eigen::Index rows) {
      Matrix a(rows, S_);
      for (Eigen::Index s = 0; s < S_; ++s) {
        const std::vector<Scalar>& v = blocks_[static_cast<std::size_t>(s / L)].st.*member;
        for (Eigen::Index e = 0; e < rows; ++e) a(e, s) = v[static_cast<std::size_t>(e * L + s % L)];
      }
      w.put_array(name, a);
    };
    st("sm_P", &Lanes::P, d * d);
    st("sm_Gt", &Lanes::Gt, d * m_);
    st("sm_g", &Lanes::g, d);
    st("sm_pred", &Lanes::sm_pred, m_);
    st("sr_RS", &Lanes::RS, d * (d + m_));
    st("sr_pred", &Lanes::sr_pred, m_);
  }
  return w.bytes();
}

template <typename Scalar_>
OnlinePredictorBank<Scalar_> OnlinePredictorBank<Scalar_>::deserialize(std::string_view bytes) {
  using Settings = detail::BankSettings<Scalar>;
  const StateReader r(bytes, kName(), Settings::kStateVersion);
  auto bad = [](const std::string& what) { detail::throw_state_format_error("state file: " + what); };
  const std::string scalar = r.get_string("scalar");
  const char* expected = std::is_same_v<Scalar, float> ? "float32" : "float64";
  if (scalar != expected) bad("scalar type '" + scalar + "', expected '" + expected + "'");
  const typename Settings::StoredSettings s = Settings::read_settings(r);
  if (s.layout.inputs != 0 || s.layout.lead != 0) bad("q and f must be 0 in a predictor bank");
  const std::uint64_t streams = r.get_u64("streams");
  if (streams < 1 || streams > (std::uint64_t(1) << 40)) bad("streams = " + std::to_string(streams) + " is out of range");
  std::optional<OnlinePredictorBank> out;
  try {
    out.emplace(static_cast<Eigen::Index>(streams), s.layout.outputs, s.options);
  } catch (const std::invalid_argument& e) {
    bad(std::string("invalid settings: ") + e.what());
  }
  OnlinePredictorBank& bank = *out;
  const Eigen::Index S = bank.S_, m = bank.m_;
  // The clock must be one the schedule reaches (as EpochRegression::read_state).
  Clock c;
  c.next_refit = bank.t_init_;
  const std::uint64_t k = r.get_u64("k"), epoch = r.get_u64("epoch");
  if (k > detail::EpochSchedule::kMaxHistoryEntries / static_cast<std::uint64_t>(m)) bad("k = " + std::to_string(k) + " is out of range");
  if (epoch > 64) bad("epoch = " + std::to_string(epoch) + " is out of range");
  // Replay the schedule (cheap: O(epochs)) to the stored time.
  while (c.k < k) {
    if (c.k + 1 < c.next_refit) {
      c.k = std::min<std::size_t>(static_cast<std::size_t>(k), c.next_refit - 1);
      continue;
    }
    c = bank.next(c);
  }
  if (c.epoch != epoch || c.T != r.get_u64("T") || c.p != r.get_u64("p") || c.steady != r.get_bool("steady"))
    bad("inconsistent schedule (k = " + std::to_string(k) + ", epoch = " + std::to_string(epoch) + ")");
  const Eigen::Index n = static_cast<Eigen::Index>(k) * m;
  const Matrix hist = detail::read_finite_array<Scalar>(r, "history", n, S);
  if (hist.size() > 0 && !(hist.cwiseAbs().maxCoeff() <= detail::EpochRegression<Scalar>::max_observation()))
    bad("record 'history' has an entry larger than max_observation()");
  const auto meta = r.get_array<std::uint64_t>("active_recoveries", 2, S);
  const Matrix cond = detail::read_finite_array<Scalar>(r, "cond", 1, S);
  const Eigen::Index d = static_cast<Eigen::Index>(c.p) * m;
  Matrix P, Gt, g, smp, RS, srp;
  if (c.epoch > 0) {
    P = detail::read_finite_array<Scalar>(r, "sm_P", d * d, S);
    Gt = detail::read_finite_array<Scalar>(r, "sm_Gt", d * m, S);
    g = detail::read_finite_array<Scalar>(r, "sm_g", d, S);
    smp = detail::read_finite_array<Scalar>(r, "sm_pred", m, S);
    RS = detail::read_finite_array<Scalar>(r, "sr_RS", d * (d + m), S);
    srp = detail::read_finite_array<Scalar>(r, "sr_pred", m, S);
  }
  for (Eigen::Index j = 0; j < S; ++j) {
    const std::uint64_t method = meta(0, j);
    if (c.epoch == 0) {
      if (method != 0 || meta(1, j) != 0 || cond(0, j) != Scalar(0)) bad("inconsistent warm-up state of stream " + std::to_string(j));
      continue;
    }
    if (method != std::uint64_t(UpdateMethod::ShermanMorrison) && method != std::uint64_t(UpdateMethod::SquareRoot))
      bad("stream " + std::to_string(j) + ": 'active' is not an update method");
    if (s.options.method != UpdateMethod::Auto && method != std::uint64_t(s.options.method))
      bad("stream " + std::to_string(j) + ": 'active' does not match the requested method");
    if (c.steady && method != std::uint64_t(UpdateMethod::SquareRoot))
      bad("stream " + std::to_string(j) + ": a final past horizon needs the square-root form");
    if (meta(1, j) > k || !(cond(0, j) >= Scalar(0))) bad("stream " + std::to_string(j) + ": inconsistent 'cond' / 'recoveries'");
    for (Eigen::Index row = 0; row < d; ++row)
      for (Eigen::Index col = 0; col < d + m; ++col) {
        const Scalar v = RS(row * (d + m) + col, j);
        if ((col < row && v != Scalar(0)) || (col == row && v == Scalar(0)))
          bad("stream " + std::to_string(j) + ": record 'sr_RS' is not upper triangular with a nonzero diagonal");
      }
  }
  // Commit into the fresh bank (nothing below throws but bad_alloc).
  const std::size_t rec = static_cast<std::size_t>(m) * L;
  for (std::size_t b = 0; b < bank.blocks_.size(); ++b) {
    Block& blk = bank.blocks_[b];
    const int real = bank.real_lanes(b);
    blk.hist.assign(static_cast<std::size_t>(k) * rec, Scalar(0));
    if (c.epoch > 0) blk.hist.reserve(std::max<std::size_t>(2 * c.T * rec, blk.hist.size()));
    blk.st.resize(d, m);
    blk.scratch.resize(d, m);
    for (int l = 0; l < L; ++l) {
      const std::size_t ul = static_cast<std::size_t>(l);
      if (l >= real) {  // padding: zero data, R = I, form of the first stream
        for (Eigen::Index j = 0; j < d; ++j) blk.st.RS[static_cast<std::size_t>((j * (d + m) + j) * L + l)] = Scalar(1);
        blk.st.method[ul] = blk.st.method[0];
        continue;
      }
      const Eigen::Index sj = static_cast<Eigen::Index>(b) * L + l;
      for (Eigen::Index e = 0; e < n; ++e) blk.hist[static_cast<std::size_t>(e) * L + ul] = hist(e, sj);
      blk.st.method[ul] = static_cast<std::uint8_t>(meta(0, sj));
      blk.st.recoveries[ul] = meta(1, sj);
      blk.st.cond[ul] = cond(0, sj);
      if (c.epoch == 0) continue;
      auto put = [&](std::vector<Scalar>& v, const Matrix& a) {
        for (Eigen::Index e = 0; e < a.rows(); ++e) v[static_cast<std::size_t>(e) * L + ul] = a(e, sj);
      };
      put(blk.st.P, P);
      put(blk.st.Gt, Gt);
      put(blk.st.g, g);
      put(blk.st.sm_pred, smp);
      put(blk.st.RS, RS);
      put(blk.st.sr_pred, srp);
    }
    blk.st.update_flags(real);
  }
  bank.clock_ = c;
  return std::move(*out);
}

#if defined(ONLINEKF_PRECOMPILED)
// Compiled once in onlinekf::precompiled (src/predictor_bank.cpp).
extern template class OnlinePredictorBank<double>;
#endif

}  // namespace onlinekf
