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
#include <vector>

#include "support.hpp"

namespace {

using onlinekf::AggregatedPredictor;
using onlinekf::AggregationOptions;
using Online = onlinekf::OnlinePredictor<double>;

AggregationOptions small_options(std::vector<double> betas) {
  AggregationOptions o;
  o.betas = std::move(betas);
  o.member.lambda = 1.0;
  o.member.t_init = 20;
  return o;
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
    std::vector<Online> members;
    for (double b : betas) {
      onlinekf::OnlinePredictorOptions mo = o.member;
      mo.beta = b;
      members.emplace_back(Y.rows(), mo);
    }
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
