// Tests of onlinekf/aggregated_predictor.hpp: the AdaHedge weights against a
// hand computation and against a second, direct implementation of
// de Rooij et al.'s AdaHedge run on separately built members; the aggregate
// against each member on fixed seeds; persistence; bad input.
#include <catch2/catch.hpp>

#include <onlinekf/aggregated_predictor.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "support.hpp"

namespace {

using onlinekf::AggregatedPredictor;
using onlinekf::AggregationOptions;
using Online = onlinekf::OnlinePredictor<double>;

AggregationOptions small_options(std::vector<double> betas,
                                 onlinekf::RefitSchedule refit = onlinekf::RefitSchedule::AtEpochStart) {
  AggregationOptions o;
  o.betas = std::move(betas);
  o.member.lambda = 1.0;
  o.member.t_init = 20;
  o.member.refit = refit;
  return o;
}

// The members built separately: one OnlinePredictor of m outputs per beta
// of o, with o's other settings (the second implementation the aggregate's
// members are compared with).
std::vector<Online> separate_members(const AggregationOptions& o, Eigen::Index m) {
  std::vector<Online> members;
  for (double b : o.betas) {
    onlinekf::OnlinePredictorOptions mo = o.member;
    mo.beta = b;
    members.emplace_back(m, mo);
  }
  return members;
}

// The schedule's name, for INFO().
const char* schedule_name(onlinekf::RefitSchedule r) {
  return r == onlinekf::RefitSchedule::Spread ? "Spread" : "AtEpochStart";
}

// AdaHedge written out directly in long double: weights from the losses and
// the gap, then the gap's increment h - mix for the observed losses.
struct ReferenceHedge {
  std::vector<long double> L;
  long double gap = 0;
  explicit ReferenceHedge(std::size_t K) : L(K, 0) {}
  std::vector<long double> weights() const {
    const std::size_t K = L.size();
    const long double Lmin = *std::min_element(L.begin(), L.end());
    std::vector<long double> w(K);
    long double sum = 0;
    for (std::size_t j = 0; j < K; ++j) {
      w[j] = gap == 0 ? (L[j] == Lmin ? 1.0L : 0.0L) : std::exp(-std::log((long double)K) / gap * (L[j] - Lmin));
      sum += w[j];
    }
    for (long double& x : w) x /= sum;
    return w;
  }
  void observe(const std::vector<long double>& l) {
    const std::vector<long double> w = weights();
    long double h = 0, s = 0, lead = std::numeric_limits<long double>::infinity();
    for (std::size_t j = 0; j < l.size(); ++j) {
      h += w[j] * l[j];
      if (w[j] > 0) lead = std::min(lead, l[j]);
    }
    long double mix = lead;
    if (gap > 0) {
      const long double eta = std::log((long double)l.size()) / gap;
      for (std::size_t j = 0; j < l.size(); ++j) s += w[j] * std::exp(-eta * (l[j] - lead));
      mix = lead - std::log(s) / eta;
    }
    gap += std::max(0.0L, h - mix);
    for (std::size_t j = 0; j < l.size(); ++j) L[j] += l[j];
  }
};

}  // namespace

TEST_CASE("AggregatedPredictor: the first AdaHedge weights by hand", "[aggregated]") {
  // After the first scored step with losses a < b: the weights were uniform
  // (eta = inf, all tied), h = (a + b) / 2, mix = a, so Delta = (b - a) / 2 and
  // eta = ln 2 / Delta; then w ∝ (1, exp(-eta (b - a))) = (1, 1/4): (0.8, 0.2).
  AggregatedPredictor<double> agg(1, small_options({1.0, 3.0}));
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 1, 40);
  Eigen::Index k = 0;
  for (; !agg.ready(); ++k) agg.update(Y.col(k));
  REQUIRE(agg.t_init() == 20);
  REQUIRE(agg.weights().isApprox(Eigen::Vector2d(0.5, 0.5)));
  const double a = (Y(0, k) - (*agg.member(0).predict())(0)), b = (Y(0, k) - (*agg.member(1).predict())(0));
  agg.update(Y.col(k));
  const bool first_better = a * a < b * b;
  const Eigen::Vector2d expected = first_better ? Eigen::Vector2d(0.8, 0.2) : Eigen::Vector2d(0.2, 0.8);
  REQUIRE((agg.weights() - expected).cwiseAbs().maxCoeff() < 1e-12);
  REQUIRE(agg.mixability_gap() == Approx(std::abs(a * a - b * b) / 2).epsilon(1e-12));
  REQUIRE(agg.learning_rate() == Approx(std::log(2.0) / (std::abs(a * a - b * b) / 2)).epsilon(1e-12));
}

TEST_CASE("AggregatedPredictor: weights and prediction equal a direct AdaHedge over separate members",
          "[aggregated]") {
  const std::vector<double> betas = {0.5, 1.0, 2.0, 4.0};
  const AggregationOptions o = small_options(betas);
  for (int system = 0; system < 2; ++system) {
    const Eigen::MatrixXd Y = system == 0
                                  ? onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 2, 1500)
                                  : onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 3, 1500);
    AggregatedPredictor<double> agg(Y.rows(), o);
    std::vector<Online> members = separate_members(o, Y.rows());
    ReferenceHedge ref(betas.size());
    double worst_w = 0, worst_pred = 0, own = 0;
    for (Eigen::Index k = 0; k < Y.cols(); ++k) {
      if (agg.ready()) {
        const std::vector<long double> w = ref.weights();
        Eigen::VectorXd mixture = Eigen::VectorXd::Zero(Y.rows());
        std::vector<long double> l(betas.size());
        for (std::size_t j = 0; j < betas.size(); ++j) {
          const Eigen::VectorXd pj = *members[j].predict();
          worst_w = std::max(worst_w, std::abs(double(w[j]) - agg.weights()(static_cast<Eigen::Index>(j))));
          mixture += double(w[j]) * pj;
          l[j] = (Y.col(k) - pj).squaredNorm();
        }
        const Eigen::VectorXd p = *agg.predict();
        worst_pred = std::max(worst_pred, (p - mixture).norm() / std::max(1.0, mixture.norm()));
        own += (Y.col(k) - p).squaredNorm();
        ref.observe(l);
      } else {
        REQUIRE_FALSE(agg.predict().has_value());
      }
      agg.update(Y.col(k));
      for (Online& m : members) m.update(Y.col(k));
    }
    CHECK(worst_w < 1e-9);
    CHECK(worst_pred < 1e-9);
    REQUIRE(agg.aggregate_loss() == Approx(own).epsilon(1e-10));
    REQUIRE(agg.mixability_gap() == Approx(double(ref.gap)).epsilon(1e-9));
    // Against each member on this fixed seed: the aggregate's loss is at most
    // the hedge's loss sum_t w_t . l_t (convexity), which AdaHedge keeps
    // within 2 Delta of the best member (mix-loss regret <= ln K / eta_T = Delta).
    const double best = agg.cumulative_losses().minCoeff();
    REQUIRE(agg.aggregate_loss() <= best + 2 * agg.mixability_gap());
    // And it beats the median member here (the worst beta is several times off).
    std::vector<double> L(agg.cumulative_losses().data(), agg.cumulative_losses().data() + betas.size());
    std::sort(L.begin(), L.end());
    CHECK(agg.aggregate_loss() < 0.5 * (L[1] + L[2]));
  }
}

TEST_CASE("AggregatedPredictor: persistence continues bit for bit", "[aggregated]") {
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 4, 900);
  AggregatedPredictor<double> agg(2, small_options({0.5, 2.0, 4.0}));
  for (Eigen::Index k = 0; k < 400; ++k) agg.update(Y.col(k));
  AggregatedPredictor<double> restored = AggregatedPredictor<double>::deserialize(agg.serialize());
  REQUIRE(restored.weights() == agg.weights());
  for (Eigen::Index k = 400; k < Y.cols(); ++k) {
    REQUIRE(onlinekf_test::same_bits(*restored.predict(), *agg.predict()));
    agg.update(Y.col(k));
    restored.update(Y.col(k));
  }
  REQUIRE(restored.serialize() == agg.serialize());
  REQUIRE_THROWS_AS(AggregatedPredictor<double>::deserialize(agg.serialize().substr(0, 100)), onlinekf::StateFormatError);
  REQUIRE_THROWS_AS(AggregatedPredictor<double>::deserialize(agg.member(0).serialize()), onlinekf::StateFormatError);
}

TEST_CASE("AggregatedPredictor: bad settings and bad input change nothing", "[aggregated]") {
  REQUIRE_THROWS_WITH(AggregatedPredictor<double>(1, small_options({})), Catch::Contains("betas must not be empty"));
  REQUIRE_THROWS_WITH(AggregatedPredictor<double>(1, small_options({1.0, -2.0})),
                      Catch::Contains("betas[1] must be positive"));
  REQUIRE_THROWS_WITH(AggregatedPredictor<double>(0, small_options({1.0})), Catch::Contains("m must be >= 1"));
  AggregationOptions with_p = small_options({1.0});
  with_p.member.past_horizon = 3;
  REQUIRE_THROWS_WITH(AggregatedPredictor<double>(1, with_p), Catch::Contains("past_horizon must be unset"));
  AggregationOptions tiny = small_options({1.0, 8.0});
  tiny.member.t_init = 5;  // beta = 8: p_1 = ceil(8 ln 5) = 13 >= 5
  REQUIRE_THROWS_WITH(AggregatedPredictor<double>(1, tiny), Catch::Contains("betas[1] = 8"));

  AggregatedPredictor<double> agg(2, small_options({1.0, 2.0}));
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 5, 60);
  for (Eigen::Index k = 0; k < Y.cols(); ++k) agg.update(Y.col(k));
  const std::string before = agg.serialize();
  REQUIRE_THROWS_AS(agg.update(Eigen::Vector3d(1, 2, 3)), std::invalid_argument);
  REQUIRE_THROWS_AS(agg.update(Eigen::Vector2d(1, std::nan(""))), std::invalid_argument);
  REQUIRE_THROWS_AS(agg.update(Eigen::Vector2d(1, 1e300)), std::invalid_argument);
  Eigen::VectorXd wrong(3);
  REQUIRE_THROWS_AS(agg.predict(Eigen::Ref<Eigen::VectorXd>(wrong)), std::invalid_argument);
  REQUIRE(agg.serialize() == before);
}

namespace {

// The members' re-fits overflow only for a ridge lambda next to the largest
// double (with lambda and |y| <= max_observation() in range, a column of
// V_bar needs ~1e12 samples to overflow: max_observation() is chosen so).
// With lambda = DBL_MAX - 13 c^2 and every observation c = max_observation(),
// a re-fit's Householder step of the regressor column of lag l forms
// lambda + sum_t y_{t-l}^2 (the reflections barely rotate anything when
// lambda dominates), over the T - p samples t = p ... T - 1.  At the first
// epoch start T = 20: p = ceil(4 ln 20) = 12 gives 8 c^2 < 13 c^2 (finite) and
// p = ceil(0.5 ln 20) = 2 gives 18 c^2 > 13 c^2 (overflow).  Spread's Givens
// rotations form the same sums, row by row during the warm-up.  So of the
// members {beta = 4, beta = 0.5} only the second overflows.  (The
// observation of the failing update is the target of the last sample, never
// in a regressor column, so it does not matter: every y at that step throws.)
onlinekf::OnlinePredictorOptions overflow_options(onlinekf::RefitSchedule refit) {
  const double c = Online::max_observation();
  onlinekf::OnlinePredictorOptions o;
  o.t_init = 20;
  o.method = onlinekf::UpdateMethod::SquareRoot;
  o.refit = refit;
  o.lambda = std::numeric_limits<double>::max() - 13.0 * c * c;
  return o;
}

}  // namespace

TEST_CASE("AggregatedPredictor: a re-fit that overflows in a later member changes nothing", "[aggregated]") {
  using onlinekf::RefitSchedule;
  const double c = Online::max_observation();
  const Eigen::VectorXd big = Eigen::VectorXd::Constant(1, c);
  for (const RefitSchedule refit : {RefitSchedule::AtEpochStart, RefitSchedule::Spread}) {
    for (const bool reserved : {false, true}) {
      INFO(schedule_name(refit) << (reserved ? ", reserved" : ""));
      AggregationOptions o;
      o.betas = {4.0, 0.5};
      o.member = overflow_options(refit);
      // The premise, on separate predictors: beta = 4 re-fits at k = 19,
      // beta = 0.5 throws there, and its own state is left as it was.
      for (const double beta : o.betas) {
        onlinekf::OnlinePredictorOptions mo = o.member;
        mo.beta = beta;
        Online p(1, mo);
        for (int k = 0; k < 19; ++k) p.update(big);
        const std::string before = p.serialize();
        if (beta == 4.0) {
          p.update(big);
          REQUIRE(p.epoch() == 1);
          REQUIRE(p.past_horizon() == 12);
        } else {
          REQUIRE(p.past_horizon() == 0);
          REQUIRE_THROWS_AS(p.update(big), std::domain_error);
          REQUIRE(p.serialize() == before);
          REQUIRE(p.n_observed() == 19);
        }
      }
      AggregatedPredictor<double> agg(1, o);
      if (reserved) agg.reserve(100);  // Spread: member 0's next fit comes from (and goes back to) the pool
      for (int k = 0; k < 19; ++k) agg.update(big);
      const std::string before = agg.serialize();
      // Member 0 is re-fitted (phase 1) and then rolled back when member 1 throws.
      REQUIRE_THROWS_WITH(agg.update(big), Catch::Contains("the ridge fit overflowed"));
      REQUIRE(agg.serialize() == before);
      REQUIRE(agg.n_observed() == 19);
      REQUIRE(agg.member(0).n_observed() == 19);
      REQUIRE(agg.member(0).epoch() == 0);
      REQUIRE(agg.member(0).history().size() == 19);
      // Again, with another y (the rollback left nothing pending).
      REQUIRE_THROWS_AS(agg.update(Eigen::VectorXd::Zero(1)), std::domain_error);
      REQUIRE(agg.serialize() == before);
    }
  }
}

TEST_CASE("AggregatedPredictor: members on different schedules update exactly like separate members",
          "[aggregated]") {
  // t_init unset: each beta has its own T_init (2, 2, 6, 17 for 0.5 ... 4),
  // so at most steps some members re-fit (two phases) while the others are
  // inside an epoch.  The aggregate's members must be the separately fed
  // predictors to the bit, with and without reserve(), and with
  // max_past_horizon = 4, where the members' histories are released at
  // different epoch starts (beta = 2, 4 at their first, 6 and 17; beta = 1
  // at 32; beta = 0.5 at 512: p = ceil(0.5 ln T) reaches 4 at T > e^6), all
  // reading the one history that beta = 0.5, released last, stores.
  using onlinekf::RefitSchedule;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 21, 1100);
  for (const RefitSchedule refit : {RefitSchedule::AtEpochStart, RefitSchedule::Spread})
  for (const bool capped : {false, true})
    for (const bool reserved : {false, true}) {
      INFO(schedule_name(refit) << (reserved ? ", reserved" : "")
                                                                        << (capped ? ", max_past_horizon = 4" : ""));
      AggregationOptions o;
      o.member.refit = refit;
      if (capped) o.member.max_past_horizon = 4;
      AggregatedPredictor<double> agg(1, o);
      std::vector<Online> members = separate_members(o, 1);
      REQUIRE(members[0].t_init() == 2);
      REQUIRE(members[2].t_init() == 6);
      REQUIRE(members[3].t_init() == 17);
      if (reserved) agg.reserve(static_cast<std::size_t>(Y.cols()));
      std::size_t mixed = 0;  // steps where some but not all members start an epoch
      for (Eigen::Index k = 0; k < Y.cols(); ++k) {
        std::size_t starts = 0;
        for (std::size_t j = 0; j < members.size(); ++j) {
          const std::size_t e = members[j].epoch();
          members[j].update(Y.col(k));
          starts += members[j].epoch() != e;
        }
        mixed += starts > 0 && starts < members.size();
        agg.update(Y.col(k));
        const std::vector<double>& shared = agg.member(agg.history_owner()).history();
        for (std::size_t j = 0; j < members.size(); ++j) {
          INFO("k = " << k << ", member " << j);
          REQUIRE(agg.member(j).epoch() == members[j].epoch());
          REQUIRE(agg.member(j).history_released() == members[j].history_released());
          REQUIRE(&agg.member(j).history() == &shared);  // one stored history
          if (members[j].ready()) REQUIRE(onlinekf_test::same_bits(*agg.member(j).predict(), *members[j].predict()));
        }
      }
      REQUIRE(mixed >= 10);
      REQUIRE(agg.history_owner() == 0);  // beta = 0.5 is released last (never, uncapped: the first member)
      if (capped) {
        // Every member released: the one history is the owner's window.
        for (const Online& p : members) REQUIRE(p.history_released());
        REQUIRE(agg.member(0).history().size() <= 2 * (4 + 1) + 64);
      } else {
        // A member's image stores the records it reads (here all of them):
        // the same bytes as the separately fed member's.
        for (std::size_t j = 0; j < members.size(); ++j) REQUIRE(agg.member(j).serialize() == members[j].serialize());
      }
    }
}

TEST_CASE("AggregatedPredictor: members released at the same epoch start as the owner", "[aggregated]") {
  // t_init = 20 for all and max_past_horizon = 2: p = ceil(beta ln 20) >= 2
  // for every beta, so all four members make their last re-fit at k + 1 = 20
  // and the owner (member 0) releases the history in the same update as the
  // others, whose spread fits still read record k - p then.
  using onlinekf::RefitSchedule;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 26, 300);
  for (const RefitSchedule refit : {RefitSchedule::AtEpochStart, RefitSchedule::Spread}) {
    INFO(schedule_name(refit));
    AggregationOptions o = small_options({0.5, 1.0, 2.0, 4.0}, refit);
    o.member.max_past_horizon = 2;
    AggregatedPredictor<double> agg(1, o);
    std::vector<Online> members = separate_members(o, 1);
    for (Eigen::Index k = 0; k < Y.cols(); ++k) {
      agg.update(Y.col(k));
      for (std::size_t j = 0; j < members.size(); ++j) {
        members[j].update(Y.col(k));
        INFO("k = " << k << ", member " << j);
        REQUIRE(agg.member(j).history_released() == (k >= 19));
        if (members[j].ready()) REQUIRE(onlinekf_test::same_bits(*agg.member(j).predict(), *members[j].predict()));
      }
    }
  }
}

TEST_CASE("AggregatedPredictor: the history is stored once, in memory and in the state file", "[aggregated]") {
  // N = 3000 records of m = 2 doubles: 48,000 bytes of history.  K = 4
  // copies would add 3 x 48,000 bytes to the aggregate's image; it holds
  // the owner's full image and the other members' without the records.
  const Eigen::Index N = 3000, m = 2;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 23, N);
  AggregatedPredictor<double> agg(m, small_options({0.5, 1.0, 2.0, 4.0}));
  for (Eigen::Index k = 0; k < N; ++k) agg.update(Y.col(k));
  const std::size_t history_bytes = 8 * static_cast<std::size_t>(N * m);
  std::size_t members_bytes = 0;
  for (std::size_t j = 0; j < agg.size(); ++j) {
    REQUIRE(agg.member(j).history().size() == static_cast<std::size_t>(N * m));
    REQUIRE(agg.member(j).history().data() == agg.member(0).history().data());
    members_bytes += agg.member(j).serialize().size();  // each a complete image, history included
  }
  const std::size_t image = agg.serialize().size();
  INFO("image " << image << " bytes, members' full images " << members_bytes << " bytes");
  REQUIRE(image < members_bytes - 3 * history_bytes + 4096);
  REQUIRE(image > history_bytes);
}

TEST_CASE("AggregatedPredictor: copies own their histories", "[aggregated]") {
  using onlinekf::RefitSchedule;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 24, 1500);
  for (const RefitSchedule refit : {RefitSchedule::AtEpochStart, RefitSchedule::Spread}) {
    INFO(schedule_name(refit));
    AggregationOptions o = small_options({0.5, 1.0, 2.0, 4.0}, refit);
    std::optional<AggregatedPredictor<double>> agg(std::in_place, 1, o);
    onlinekf::OnlinePredictorOptions mo = o.member;
    mo.beta = 2.0;
    Online separate(1, mo);
    for (Eigen::Index k = 0; k < 700; ++k) {
      agg->update(Y.col(k));
      separate.update(Y.col(k));
    }
    // A copy of the aggregate: its members read the copy's owner, and both
    // continue like the original would.  A copy of a member that reads the
    // aggregate's history is a predictor of its own: it outlives the aggregate.
    AggregatedPredictor<double> copy = *agg;
    AggregatedPredictor<double> assigned(1, small_options({1.0}));
    assigned = copy;
    Online solo = agg->member(2);
    REQUIRE(agg->history_owner() != 2);
    for (std::size_t j = 0; j < copy.size(); ++j) {
      REQUIRE(&copy.member(j).history() == &copy.member(copy.history_owner()).history());
      REQUIRE(&assigned.member(j).history() == &assigned.member(assigned.history_owner()).history());
      REQUIRE(copy.member(j).history().data() != agg->member(j).history().data());
    }
    for (Eigen::Index k = 700; k < 1000; ++k) {
      agg->update(Y.col(k));
      copy.update(Y.col(k));
      assigned.update(Y.col(k));
      REQUIRE(onlinekf_test::same_bits(*copy.predict(), *agg->predict()));
      REQUIRE(onlinekf_test::same_bits(*assigned.predict(), *agg->predict()));
    }
    agg.reset();
    for (Eigen::Index k = 700; k < Y.cols(); ++k) {
      solo.update(Y.col(k));
      separate.update(Y.col(k));
      REQUIRE(onlinekf_test::same_bits(*solo.predict(), *separate.predict()));
    }
    REQUIRE(solo.serialize() == separate.serialize());
  }
}

TEST_CASE("AggregatedPredictor: state files of one full image per member (version 1) still load", "[aggregated]") {
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 25, 900);
  AggregatedPredictor<double> agg(2, small_options({0.5, 2.0, 4.0}));
  for (Eigen::Index k = 0; k < 400; ++k) agg.update(Y.col(k));
  // The version-1 layout: the aggregate's records and every member's full
  // image (version 2 adds the owner: then the owner's image is read in full
  // and the others' records are the owner's).
  auto file = [&](const std::vector<std::string>& images, std::uint32_t version = 1, std::uint64_t owner = 0) {
    onlinekf::StateWriter w("AggregatedPredictor", version);
    w.put("m", std::uint64_t(2)).put("members", std::uint64_t(images.size()));
    w.put("k", std::uint64_t(agg.n_observed())).put("gap", agg.mixability_gap()).put("own_loss", agg.aggregate_loss());
    w.put_array("losses", agg.cumulative_losses());
    if (version >= 2) w.put("history_owner", owner);
    for (std::size_t j = 0; j < images.size(); ++j) w.put("member_" + std::to_string(j), images[j]);
    return w.bytes();
  };
  std::vector<std::string> images;
  for (std::size_t j = 0; j < agg.size(); ++j) images.push_back(agg.member(j).serialize());
  AggregatedPredictor<double> restored = AggregatedPredictor<double>::deserialize(file(images));
  REQUIRE(restored.serialize() == agg.serialize());
  for (std::size_t j = 0; j < restored.size(); ++j)
    REQUIRE(&restored.member(j).history() == &restored.member(restored.history_owner()).history());
  for (Eigen::Index k = 400; k < Y.cols(); ++k) {
    REQUIRE(onlinekf_test::same_bits(*restored.predict(), *agg.predict()));
    agg.update(Y.col(k));
    restored.update(Y.col(k));
  }
  // A member whose records differ from the others' (fed one other y).
  AggregatedPredictor<double> fresh(2, small_options({0.5, 2.0, 4.0}));
  Online other(2, agg.member(1).options());
  for (Eigen::Index k = 0; k < 400; ++k) {
    fresh.update(Y.col(k));
    other.update(k == 100 ? Eigen::VectorXd(Y.col(k) * 2.0) : Eigen::VectorXd(Y.col(k)));
  }
  images.clear();
  for (std::size_t j = 0; j < fresh.size(); ++j) images.push_back(j == 1 ? other.serialize() : fresh.member(j).serialize());
  agg = fresh;  // file() reads agg's records
  REQUIRE_THROWS_WITH(AggregatedPredictor<double>::deserialize(file(images)), Catch::Contains("histories do not agree"));
  // Version 2 naming a member that is not the owner for these settings
  // (member 0, beta = 0.5: none is released, the first member stores it).
  images.clear();
  for (std::size_t j = 0; j < fresh.size(); ++j) images.push_back(fresh.member(j).serialize());
  REQUIRE(AggregatedPredictor<double>::deserialize(file(images, 2, 0)).serialize() == fresh.serialize());
  REQUIRE_THROWS_WITH(AggregatedPredictor<double>::deserialize(file(images, 2, 1)), Catch::Contains("history_owner = 1"));
  REQUIRE_THROWS_WITH(AggregatedPredictor<double>::deserialize(file(images, 2, 3)),
                      Catch::Contains("history_owner = 3 is out of range"));
}

TEST_CASE("AggregatedPredictor: reserve() changes no result, and a rejected steps changes nothing", "[aggregated]") {
  using onlinekf::RefitSchedule;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 22, 1300);
  for (const RefitSchedule refit : {RefitSchedule::AtEpochStart, RefitSchedule::Spread}) {
    INFO(schedule_name(refit));
    AggregationOptions o = small_options({0.5, 1.0, 2.0, 4.0}, refit);
    AggregatedPredictor<double> plain(2, o), reserved(2, o);
    reserved.reserve(600);   // covers the first epochs only
    reserved.reserve(1300);  // extended
    for (Eigen::Index k = 0; k < Y.cols(); ++k) {
      REQUIRE(plain.predict().has_value() == reserved.predict().has_value());
      if (plain.ready()) REQUIRE(onlinekf_test::same_bits(*plain.predict(), *reserved.predict()));
      plain.update(Y.col(k));
      reserved.update(Y.col(k));
      if (k == 700) REQUIRE(plain.serialize() == reserved.serialize());
    }
    REQUIRE(plain.serialize() == reserved.serialize());
    REQUIRE(plain.weights() == reserved.weights());
    // Beyond the members' largest history (2^40 entries, records of m = 2):
    // std::invalid_argument naming steps, and the aggregate is as it was.
    const std::string before = reserved.serialize();
    const std::size_t limit = Online::kMaxHistoryEntries / (2 * 2);
    REQUIRE_THROWS_WITH(reserved.reserve(limit + 1), Catch::Contains("AggregatedPredictor::reserve: steps = ") &&
                                                         Catch::Contains("is too large"));
    REQUIRE_THROWS_AS(reserved.reserve(std::numeric_limits<std::size_t>::max()), std::invalid_argument);
    REQUIRE(reserved.serialize() == before);
    // Steps already consumed: nothing to do.
    reserved.reserve(10);
    REQUIRE(reserved.serialize() == before);
  }
}
