// onlinekf: a tuning-free predictor -- one Algorithm 1 (OnlinePredictor) per
// beta of a grid, combined online by exponentially weighted averaging of
// their predictions, so that no beta has to be chosen.
//
// Member j predicts y~_k^j (eq. 11) with past horizons p_i = ceil(beta_j ln T_i).
// The aggregate predicts the mixture
//   y~_k = sum_j w_{k,j} y~_k^j,  w_{k,j} ∝ exp(-eta_k L_{k-1,j}),
// where L_{k-1,j} = sum_t ||y_t - y~_t^j||^2 is member j's cumulative square
// loss since the aggregate became ready.  The learning rate is AdaHedge's
// (de Rooij, van Erven, Grunwald & Koolen, "Follow the leader if you can,
// hedge if you must", JMLR 2014), which needs no bound on the losses -- the
// outputs of a marginally stable system, and so the losses, are unbounded:
//   eta_k = ln K / Delta_{k-1}   (infinite while Delta = 0: follow the leader),
//   h_k = w_k . l_k              (the mixture's expected loss),
//   mix_k = -(1 / eta_k) ln sum_j w_{k,j} exp(-eta_k l_{k,j})  (min over the leaders for eta = inf),
//   Delta_k = Delta_{k-1} + (h_k - mix_k)   (the cumulative mixability gap, >= 0).
// By convexity of the square loss the aggregate's own loss is at most h_k,
// so its regret against the best member in hindsight is at most AdaHedge's
// bound, 2 sqrt(ln K * L* (S - L*) / S) + O(S ln K) with S the loss range.
//
// The members share one stored history (y_0, y_1, ...: the same records for
// every beta).  One member, the owner, stores it -- appends, grows, and
// releases it with max_past_horizon -- and the others read it (the engine's
// regressors are windows of the owner's buffer; detail::EpochRegression's
// History).  The owner is the member whose history is released last: the
// first epoch start E with a final p (EpochRegression::last_refit) is the
// latest (ties: the first such member; none released: member 0).  Every
// other member then needs only records the owner still keeps: before its
// own release all of them, after it the window of its last p records, and
// every final p is max_past_horizon.  So the history costs the memory of
// one predictor and one append per step, whatever K is.  Per step the
// aggregate costs the K members' updates plus O(K m).  A copy of
// member(j) is a predictor of its own with its own copy of the records.
//
// All or none: an update either updates every member or changes nothing
// (std::domain_error from a re-fit's overflow, std::bad_alloc).  Only a
// member's update that starts an epoch with a re-fit can throw, so it runs
// in two phases (detail::EpochRegression): phase 1 appends y_k and does
// everything that can throw -- the re-fit up to its overflow check and
// every allocation its commit needs (with RefitSchedule::Spread the last
// rows of the fit when they could overflow, then undoably) -- keeping the
// new fit pending; phase 2 installs it by swaps and cannot throw.  The
// aggregate runs phase 1 of every such member, then the other members'
// updates, then phase 2; if one throws, the pending fits and records are
// dropped (the members are bit for bit as before) and the error propagates.
// So the rollback costs nothing: no copy of a member and no allocation
// beyond the members' own updates (none with Spread after reserve()).  The
// one update not undone is a member's repair of a Sherman-Morrison
// breakdown inside an epoch, a re-fit that could overflow where the
// epoch's own re-fit did not: the members updated before it in that step
// have consumed y_k and the others not, so the aggregate refuses every
// later update() and serialize() (std::domain_error).  (A re-fit overflows only where lambda plus a regressor
// column's sum of squares exceeds the largest Scalar: with lambda <= max / 2
// that takes about 5e11 samples at Member::max_observation() = sqrt(max)
// 1e-6, so in practice only for a lambda next to the largest Scalar.)
#pragma once

#include <Eigen/Core>

#include <cmath>
#include <cstddef>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "onlinekf/error.hpp"
#include "onlinekf/online_predictor.hpp"
#include "onlinekf/options.hpp"
#include "onlinekf/predictor.hpp"
#include "onlinekf/serialization.hpp"

namespace onlinekf {

/// Settings of AggregatedPredictor.
struct AggregationOptions {
  /// The members' beta values (at least one, each positive and finite).
  std::vector<double> betas = {0.5, 1.0, 2.0, 4.0};
  /// Every other setting of the members (lambda, t_init, method,
  /// max_past_horizon, refit, ...); its beta is ignored and past_horizon
  /// must be unset (a constant p would make every member the same).
  OnlinePredictorOptions member{};
};

template <typename Scalar_>
class AggregatedPredictor;

/// AggregatedPredictor predicts an m-vector from the outputs alone (the shape
/// monte_carlo() scores it by; it is not a Predictor).
template <typename Scalar_>
struct PredictorTraits<AggregatedPredictor<Scalar_>> {
  using Scalar = Scalar_;                                      ///< float or double
  static constexpr const char* kName = "AggregatedPredictor";  ///< class name
  static constexpr bool kInputs = false;                       ///< update(y)
  static constexpr bool kMatrixPrediction = false;             ///< predict() -> m-vector
};

/// One OnlinePredictor per beta, combined by AdaHedge-weighted averaging of
/// their predictions (see the header comment).  Usage per time step k:
/// `predict()` (empty until every member is past its warm-up), then
/// `update(y_k)`; the allocation-free pair is `predict(out)` + `update(y)`.
template <typename Scalar_>
class AggregatedPredictor {
 public:
  /// The floating-point type of the members (float or double).
  using Scalar = Scalar_;
  /// Dynamic column vector of Scalar.
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  /// The member type.
  using Member = OnlinePredictor<Scalar>;

  /// Aggregate of m >= 1 outputs.  Throws std::invalid_argument for an empty
  /// or invalid beta grid, a past_horizon, or member options that
  /// OnlinePredictor rejects (the message names the beta).
  explicit AggregatedPredictor(Eigen::Index m, const AggregationOptions& options = AggregationOptions{});

  /// Number of outputs m.
  Eigen::Index m() const { return m_; }
  /// The options the aggregate was built with.
  const AggregationOptions& options() const { return options_; }
  /// Number of members K.
  std::size_t size() const { return members_.list.size(); }
  /// Member j (the OnlinePredictor with beta = options().betas[j]).  Its
  /// history() is the aggregate's one history; a copy of it owns a copy.
  const Member& member(std::size_t j) const { return members_.list.at(j); }
  /// The member that stores the aggregate's one history (the others read
  /// it): the one whose history is released last (see the header comment).
  std::size_t history_owner() const { return members_.owner; }
  /// Number of observations consumed.
  std::size_t n_observed() const { return k_; }
  /// The first k with a prediction: the largest member T_init.
  std::size_t t_init() const { return t_init_; }
  /// Whether a prediction is available (every member is past its warm-up).
  bool ready() const { return k_ >= t_init_; }

  /// The mixture w_k (K entries, summing to 1) that the next prediction uses;
  /// uniform before the aggregate is ready.
  const Eigen::VectorXd& weights() const { return weights_; }
  /// Cumulative square losses L_j of the members since the aggregate became ready.
  const Eigen::VectorXd& cumulative_losses() const { return losses_; }
  /// Cumulative square loss of the aggregate's own predictions.
  double aggregate_loss() const { return own_loss_; }
  /// AdaHedge's cumulative mixability gap Delta (0 while following the leader).
  double mixability_gap() const { return gap_; }
  /// The learning rate of the next weights, ln K / Delta (infinite while Delta = 0).
  double learning_rate() const;

  /// The mixture prediction of y_k, or empty before ready().  Allocates.
  std::optional<Vector> predict() const {
    if (!ready()) return std::nullopt;
    return prediction_;
  }

  /// Allocation-free prediction into `out` (m entries).  Returns false,
  /// leaving `out` untouched, before ready().  Throws std::invalid_argument
  /// if `out` has the wrong size.
  bool predict(Eigen::Ref<Vector> out) const;

  /// Consumes y_k: scores every member's prediction, updates the weights
  /// and every member.  Throws std::invalid_argument if y does not have m
  /// finite entries or one exceeds Member::max_observation(),
  /// std::domain_error if a member's re-fit overflows; in both cases
  /// nothing changes (see the header comment for how, and its one exception).
  template <typename DY>
  void update(const Eigen::MatrixBase<DY>& y);

  /// For real-time loops: Member::reserve(steps) for every member, so that
  /// the updates before time `steps` allocate nothing beyond the members'
  /// batch re-fits -- nothing at all with RefitSchedule::Spread, epoch
  /// starts included; with AtEpochStart only the update that starts an
  /// epoch allocates (its re-fit).  Changes no result and is not part of the
  /// saved state (call it again after load()).  Throws
  /// std::invalid_argument, naming `steps`, if it is beyond a member's
  /// largest history (checked for every member before any reserves), or
  /// std::bad_alloc; then the state is unchanged (members before the one
  /// that failed may keep their reservations).
  void reserve(std::size_t steps);

  /// The exact state as a versioned binary image (serialization.hpp).
  std::string serialize() const;
  /// The aggregate saved by serialize(); StateFormatError for a bad image.
  static AggregatedPredictor deserialize(std::string_view bytes);
  /// Writes serialize() to the file `path` (std::runtime_error if it cannot).
  void save(const std::string& path) const { save_state_file(path, serialize()); }
  /// The aggregate saved to `path` by save(); StateFormatError for a bad file.
  static AggregatedPredictor load(const std::string& path) { return deserialize(load_state_file(path)); }

  /// Payload version of the state files.  Version 2 stores the history once
  /// (the owner's image; the other members' images without it); version 1
  /// files, one full image per member, still load.
  static constexpr std::uint32_t kStateVersion = 2;
  /// Kind of the state files.
  static constexpr const char* kName = PredictorTraits<AggregatedPredictor>::kName;

 private:
  using Engine = detail::EpochRegression<Scalar>;
  void refresh();  // weights from (losses_, gap_), member predictions, the mixture
  // Drops phase 1 of the members 0 ... end - 1 that have it pending.
  void discard_staged(std::size_t end) noexcept;

  // The members and the owner of the one history.  A copy links the copy's
  // readers to the copy's owner (copying a reader copies the records it
  // reads, which the link then frees again); moves keep the links.
  struct Members {
    std::vector<Member> list;
    std::size_t owner = 0;
    Members() = default;
    Members(const Members& o) : list(o.list), owner(o.owner) { link(); }
    Members(Members&&) noexcept = default;
    Members& operator=(const Members& o) {
      if (this != &o) {
        list = o.list;
        owner = o.owner;
        link();
      }
      return *this;
    }
    Members& operator=(Members&&) noexcept = default;
    // Makes every member but the owner read the owner's history (frees theirs).
    void link() noexcept {
      for (std::size_t j = 0; j < list.size(); ++j) {
        if (j == owner) continue;
        auto& h = static_cast<Engine&>(list[j]).history_;
        std::vector<Scalar>().swap(h);
        h.base = 0;
        h.shared = &static_cast<Engine&>(list[owner]).history_;
      }
    }
    // The owner for these members' settings (see the header comment).
    static std::size_t choose_owner(const std::vector<Member>& list) {
      std::size_t owner = 0, latest = 0;
      for (std::size_t j = 0; j < list.size(); ++j) {
        const Engine& e = list[j];
        std::size_t release = std::numeric_limits<std::size_t>::max();
        for (std::size_t E = e.t_init(); E <= Engine::kMaxHistoryEntries; E *= 2)
          if (e.last_refit(E)) {
            release = E;
            break;
          }
        if (j == 0 || release > latest) {
          owner = j;
          latest = release;
        }
      }
      return owner;
    }
  };
  [[noreturn]] static void fail_broken(const char* what);

  Eigen::Index m_;
  AggregationOptions options_;
  Members members_;
  std::size_t t_init_ = 0;
  std::size_t k_ = 0;
  Eigen::VectorXd weights_, losses_, step_loss_;
  double gap_ = 0.0, own_loss_ = 0.0;
  Eigen::MatrixXd member_pred_;  // m x K: the members' predictions of y_k
  Vector prediction_, scratch_;
  std::vector<unsigned char> staged_;  // update(): whether member j's re-fit is pending (K entries)
  bool broken_ = false;  // a breakdown repair overflowed half-way through an update (header comment)
};

template <typename Scalar_>
AggregatedPredictor<Scalar_>::AggregatedPredictor(Eigen::Index m, const AggregationOptions& options)
    : m_(m), options_(options) {
  const std::string who = kName;
  if (m < 1) detail::throw_invalid_argument(who + ": m must be >= 1, got " + std::to_string(m));
  if (options.betas.empty()) detail::throw_invalid_argument(who + ": betas must not be empty");
  if (options.member.past_horizon)
    detail::throw_invalid_argument(who + ": past_horizon must be unset (a constant p makes every beta the same)");
  std::vector<Member>& members = members_.list;
  members.reserve(options.betas.size());
  for (std::size_t j = 0; j < options.betas.size(); ++j) {
    OnlinePredictorOptions o = options.member;
    o.beta = options.betas[j];
    if (!(o.beta > 0.0) || !std::isfinite(o.beta))
      detail::throw_invalid_argument(who + ": betas[" + std::to_string(j) + "] must be positive and finite, got " +
                                     std::to_string(o.beta));
    try {
      members.emplace_back(m, o);
    } catch (const std::invalid_argument& e) {
      detail::throw_invalid_argument(who + ": betas[" + std::to_string(j) + "] = " + std::to_string(o.beta) + ": " +
                                     e.what());
    }
    t_init_ = std::max(t_init_, members.back().t_init());
  }
  members_.owner = Members::choose_owner(members);
  members_.link();
  const Eigen::Index K = static_cast<Eigen::Index>(members.size());
  weights_ = Eigen::VectorXd::Constant(K, 1.0 / double(K));
  losses_ = Eigen::VectorXd::Zero(K);
  step_loss_ = Eigen::VectorXd::Zero(K);
  member_pred_ = Eigen::MatrixXd::Zero(m, K);
  prediction_ = Vector::Zero(m);
  scratch_ = Vector::Zero(m);
  staged_.assign(members.size(), 0);
}

template <typename Scalar_>
void AggregatedPredictor<Scalar_>::fail_broken(const char* what) {
  detail::throw_domain_error(std::string(kName) + "::" + what +
                             ": a member's re-fit overflowed half-way through an earlier update, so the members "
                             "are at different times; the aggregate cannot continue (rebuild or load it)");
}

template <typename Scalar_>
double AggregatedPredictor<Scalar_>::learning_rate() const {
  if (!(gap_ > 0.0)) return std::numeric_limits<double>::infinity();
  return std::log(double(size())) / gap_;
}

template <typename Scalar_>
bool AggregatedPredictor<Scalar_>::predict(Eigen::Ref<Vector> out) const {
  if (out.size() != m_)
    detail::throw_invalid_argument(std::string(kName) + "::predict: out must have " + std::to_string(m_) +
                                   " entries, got " + std::to_string(out.size()));
  if (!ready()) return false;
  out = prediction_;
  return true;
}

template <typename Scalar_>
template <typename DY>
void AggregatedPredictor<Scalar_>::update(const Eigen::MatrixBase<DY>& y) {
  // The members' check, done once up front so that no member consumes a
  // y that another rejects.  Messages are built only on failure.
  auto fail = [](const std::string& what) {
    detail::throw_invalid_argument(std::string(kName) + "::update: y" + what);
  };
  if (y.size() != m_) fail(" must have " + std::to_string(m_) + " entries, got " + std::to_string(y.size()));
  const Scalar bound = Member::max_observation();
  for (Eigen::Index i = 0; i < m_; ++i) {
    const auto v = y(i);  // checked in the caller's type, before any rounding to Scalar
    if (!std::isfinite(v)) fail(" has a NaN or infinite entry");
    if (!(std::abs(v) <= bound))
      fail(" has an entry larger than " + std::to_string(double(bound)) + " in magnitude; rescale the observations");
  }
  if (broken_) fail_broken("update");
  // All or none (header comment).  The owner stores y_k for every member
  // (reserve_record() may throw std::bad_alloc: nothing has changed then).
  std::vector<Member>& members = members_.list;
  const std::size_t K_members = members.size();
  Engine& owner = members[members_.owner];
  owner.reserve_record();
  owner.append(y);
  // Phase 1 of every member whose update re-fits (the members' schedules
  // differ when t_init is unset): on a throw, member j has undone itself,
  // 0 ... j - 1 are undone here, and the owner's record is removed.
  std::size_t j = 0;
  try {
    for (; j < K_members; ++j) {
      Engine& e = members[j];
      staged_[j] = e.refits_next();
      if (staged_[j]) e.prepare_advance();
    }
  } catch (...) {
    discard_staged(j);
    owner.drop_record();
    throw;
  }
  // The other members' updates (one can throw only from a breakdown
  // repair: the pending re-fits are dropped, but the members updated before
  // it here have consumed y_k; see the header comment).
  std::size_t i = 0;
  try {
    for (; i < K_members; ++i)
      if (!staged_[i]) static_cast<Engine&>(members[i]).advance();
  } catch (...) {
    discard_staged(K_members);
    bool advanced = false;
    for (std::size_t a = 0; a < i; ++a) advanced |= !staged_[a];
    if (advanced)
      broken_ = true;
    else
      owner.drop_record();
    throw;
  }
  // Phase 2 (cannot throw), the owner last: a member whose history is
  // released by this update reads its last spread rows (records from
  // k - p on) in its phase 2, and the owner's release, in its own phase 2,
  // keeps only the records from k + 1 - p on.
  for (std::size_t a = 0; a < K_members; ++a)
    if (staged_[a] && a != members_.owner) static_cast<Engine&>(members[a]).commit_advance();
  if (staged_[members_.owner]) owner.commit_advance();
  if (ready()) {
    // Score the predictions of y_k made before it (AdaHedge, header comment).
    const Eigen::Index K = static_cast<Eigen::Index>(K_members);
    for (Eigen::Index j = 0; j < K; ++j) {
      double l = 0.0;
      for (Eigen::Index i = 0; i < m_; ++i) {
        const double e = double(y(i)) - member_pred_(i, j);
        l += e * e;
      }
      step_loss_(j) = l;
    }
    double own = 0.0;
    for (Eigen::Index i = 0; i < m_; ++i) {
      const double e = double(y(i)) - double(prediction_(i));
      own += e * e;
    }
    own_loss_ += own;
    const double h = weights_.dot(step_loss_);
    const double eta = learning_rate();
    // The mix loss, shifted by the smallest loss among the members with
    // weight so that the exponentials cannot underflow to zero all at once.
    double lmin = std::numeric_limits<double>::infinity();
    for (Eigen::Index j = 0; j < K; ++j)
      if (weights_(j) > 0.0) lmin = std::min(lmin, step_loss_(j));
    double mix = lmin;
    if (std::isfinite(eta)) {
      double s = 0.0;
      for (Eigen::Index j = 0; j < K; ++j)
        if (weights_(j) > 0.0) s += weights_(j) * std::exp(-eta * (step_loss_(j) - lmin));
      mix = lmin - std::log(s) / eta;
    }
    gap_ += std::max(0.0, h - mix);  // >= 0 in exact arithmetic (Jensen)
    losses_ += step_loss_;
  }
  ++k_;
  refresh();
}

template <typename Scalar_>
void AggregatedPredictor<Scalar_>::discard_staged(std::size_t end) noexcept {
  for (std::size_t i = 0; i < end; ++i)
    if (staged_[i]) static_cast<Engine&>(members_.list[i]).discard_advance();
}

template <typename Scalar_>
void AggregatedPredictor<Scalar_>::reserve(std::size_t steps) {
  // The owner reserves the history, every member its spread fits.
  for (const Member& p : members_.list) static_cast<const Engine&>(p).check_reserve(steps, kName);
  for (Member& p : members_.list) p.reserve(steps);
}

template <typename Scalar_>
void AggregatedPredictor<Scalar_>::refresh() {
  const Eigen::Index K = static_cast<Eigen::Index>(size());
  if (!ready()) return;
  // w_j ∝ exp(-eta (L_j - min L)); with eta = inf, uniform over the leaders.
  const double eta = learning_rate();
  const double Lmin = losses_.minCoeff();
  for (Eigen::Index j = 0; j < K; ++j) {
    if (std::isfinite(eta))
      weights_(j) = std::exp(-eta * (losses_(j) - Lmin));
    else
      weights_(j) = losses_(j) == Lmin ? 1.0 : 0.0;
  }
  weights_ /= weights_.sum();
  // The mixture sum_j w_j y~^j, accumulated in double.
  for (Eigen::Index j = 0; j < K; ++j) {
    members_.list[static_cast<std::size_t>(j)].predict(Eigen::Ref<Vector>(scratch_));
    member_pred_.col(j) = scratch_.template cast<double>();
  }
  for (Eigen::Index i = 0; i < m_; ++i) {
    double acc = 0.0;
    for (Eigen::Index j = 0; j < K; ++j) acc += weights_(j) * member_pred_(i, j);
    prediction_(i) = static_cast<Scalar>(acc);
  }
}

template <typename Scalar_>
std::string AggregatedPredictor<Scalar_>::serialize() const {
  if (broken_) fail_broken("serialize");
  const std::vector<Member>& members = members_.list;
  StateWriter w(kName, kStateVersion);
  w.put("m", static_cast<std::uint64_t>(m_)).put("members", static_cast<std::uint64_t>(members.size()));
  w.put("k", static_cast<std::uint64_t>(k_)).put("gap", gap_).put("own_loss", own_loss_);
  w.put_array("losses", losses_);
  w.put("history_owner", static_cast<std::uint64_t>(members_.owner));
  // The owner's image holds the history, the others' do not (version 2).
  for (std::size_t j = 0; j < members.size(); ++j)
    w.put("member_" + std::to_string(j), members[j].serialize_state(j == members_.owner));
  return w.bytes();
}

template <typename Scalar_>
AggregatedPredictor<Scalar_> AggregatedPredictor<Scalar_>::deserialize(std::string_view bytes) {
  auto fail = [](const std::string& what) { detail::throw_state_format_error("state file: " + what); };
  const StateReader r(bytes, kName, kStateVersion);
  const std::uint64_t m = r.get_u64("m"), K = r.get_u64("members"), k = r.get_u64("k");
  if (m < 1 || m > (std::uint64_t(1) << 20) || K < 1 || K > 4096) fail("m or the number of members is out of range");
  const bool shared = r.payload_version() >= 2;  // version 1: one full image per member
  const std::uint64_t owner = shared ? r.get_u64("history_owner") : 0;
  if (owner >= K) fail("history_owner = " + std::to_string(owner) + " is out of range");
  auto image = [&](std::uint64_t j) { return r.get_string("member_" + std::to_string(j)); };
  // Version 2: the owner first, then the others read its history from
  // `source` (the owner, wherever it is at the time).
  std::optional<Member> first;
  if (shared) first.emplace(Member::deserialize(image(owner)));
  const Engine* source = shared ? &*first : nullptr;
  std::vector<Member> members;
  members.reserve(static_cast<std::size_t>(K));
  for (std::uint64_t j = 0; j < K; ++j) {
    if (shared && j == owner) {
      members.push_back(std::move(*first));
      source = &members.back();
    } else {
      members.push_back(Member::deserialize_state(image(j), source));
    }
  }
  AggregationOptions o;
  o.member = members.front().options();
  o.betas.clear();
  for (const Member& p : members) {
    OnlinePredictorOptions a = p.options(), b = o.member;
    a.beta = b.beta = 0.0;
    const bool same = a.lambda == b.lambda && a.t_init == b.t_init && a.past_horizon == b.past_horizon &&
                      a.method == b.method && a.auto_condition_threshold == b.auto_condition_threshold &&
                      a.max_past_horizon == b.max_past_horizon && a.refit == b.refit;
    if (!same || p.m() != static_cast<Eigen::Index>(m) || p.n_observed() != k)
      fail("the members' settings or times do not agree");
    o.betas.push_back(p.options().beta);
  }
  std::optional<AggregatedPredictor> out;
  try {
    out.emplace(static_cast<Eigen::Index>(m), o);
  } catch (const std::invalid_argument& e) {
    fail(std::string("invalid settings: ") + e.what());
  }
  // The owner is a function of the settings: a file naming another could
  // make it release records that a member still reads.
  const std::size_t own = out->members_.owner;
  if (shared && owner != own) fail("history_owner = " + std::to_string(owner) + " does not fit the members' settings");
  if (!shared) {
    // Version 1: every member stored its own copy.  Each must be the part
    // of the owner's that it keeps (a member's records start at its own
    // release, never before the owner's), so that reading the owner's
    // instead changes nothing.
    const std::vector<Scalar>& ho = members[own].history();
    const std::size_t rec = static_cast<std::size_t>(m), base = members[own].history_begin();
    for (const Member& p : members) {
      const std::vector<Scalar>& h = p.history();
      const std::size_t b = p.history_begin();
      if (b < base || !std::equal(h.begin(), h.end(), ho.begin() + static_cast<std::ptrdiff_t>((b - base) * rec)))
        fail("the members' histories do not agree");
    }
  }
  const Eigen::VectorXd losses = detail::read_finite_array<double>(r, "losses", static_cast<Eigen::Index>(K), 1);
  const double gap = r.get_f64("gap"), own_loss = r.get_f64("own_loss");
  if (!(losses.minCoeff() >= 0.0) || !(gap >= 0.0) || !std::isfinite(gap) || !(own_loss >= 0.0) ||
      !std::isfinite(own_loss))
    fail("negative or non-finite losses");
  out->members_.list = std::move(members);
  out->members_.link();
  out->k_ = static_cast<std::size_t>(k);
  out->losses_ = losses;
  out->gap_ = gap;
  out->own_loss_ = own_loss;
  out->refresh();
  return std::move(*out);
}

#if defined(ONLINEKF_PRECOMPILED)
// Compiled once in onlinekf::precompiled (src/predictors.cpp).
extern template class AggregatedPredictor<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class AggregatedPredictor<float>;
#endif

}  // namespace onlinekf
