// Section V of Tsiamis & Pappas: on the paper's system, regret grows like a
// logarithm when the past horizon follows p_i = ceil(beta ln T_i), and
// linearly for a constant p = 4 (Fig. 1).
//
// Statistic.  Over S independent seeds we record R_t at t = 160 and every
// doubling to 2560, and take the per-seed increments d1 = R_320 - R_160 and
// d4 = R_2560 - R_1280 (three doublings apart).  Linear regret makes
// d4 ~ 8 d1; a polylog(t) regret makes d4 ~ d1 (log t) or ~1.3 d1 (log^2 t).
//  * log schedule (beta = 1, 2): x_s = d4 - 2 d1 must be negative: mean(x) +
//    5 se(x) < 0, where se(x) = sd(x) / sqrt(S) is estimated from the seeds.
//    Under linear growth mean(x) ~ 6 d1 > 0.
//  * constant p = 4: x_s = d4 - 4 d1 must be positive: mean(x) - 5 se(x) > 0.
//    Under log growth mean(x) ~ -3 d1 < 0.
// Five standard errors on a mean of S = 300 iid seeds: by the CLT the chance
// of a false failure is below 1e-6.  Measured when the test was written
// (beta = 2): mean d1 = 131, mean d4 = 151, se(x) ~ 9; p = 4: d1 = 350,
// d4 = 2329, se(x) ~ 39.
#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/regret.hpp>
#include <onlinekf/simulator.hpp>

#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

namespace {

using onlinekf::paper_system;

struct IncrementStats {
  double mean = 0, se = 0;
};

// Mean and standard error over seeds of d4 - c d1 (see the file comment).
IncrementStats increment_statistic(const onlinekf::OnlinePredictorOptions& options, double c) {
  const auto sys = paper_system<double>();
  constexpr int kSeeds = 300;
  const std::array<std::size_t, 5> checkpoints{160, 320, 640, 1280, 2560};
  std::vector<double> x(kSeeds);
  for (int s = 0; s < kSeeds; ++s) {
    onlinekf::Simulator<double> sim(sys, 9000 + static_cast<std::uint64_t>(s));
    onlinekf::SteadyStateKalmanFilter<double> kf(sys);
    onlinekf::OnlinePredictor<double> online(1, options);
    Eigen::VectorXd y(1), y_online(1), y_kalman(1);
    double regret = 0;
    std::array<double, 5> at{};
    std::size_t c_i = 0;
    for (std::size_t k = 0; k < checkpoints.back(); ++k) {
      sim.step_into(y);
      kf.predict(y_kalman);
      // Eq. (4), summed from k = T_init (the warm-up is not scored).
      if (online.predict(y_online)) regret += (y - y_online).squaredNorm() - (y - y_kalman).squaredNorm();
      kf.update(y);
      online.update(y);
      if (k + 1 == checkpoints[c_i]) at[c_i++] = regret;
    }
    x[static_cast<std::size_t>(s)] = (at[4] - at[3]) - c * (at[1] - at[0]);
  }
  IncrementStats st;
  for (double v : x) st.mean += v;
  st.mean /= kSeeds;
  double var = 0;
  for (double v : x) var += (v - st.mean) * (v - st.mean);
  var /= kSeeds - 1;
  st.se = std::sqrt(var / kSeeds);
  return st;
}

}  // namespace

TEST_CASE("paper regret: beta ln T horizon gives logarithmic regret", "[paper][regret][slow]") {
  for (double beta : {1.0, 2.0}) {
    onlinekf::OnlinePredictorOptions o;
    o.beta = beta;
    o.t_init = 20;
    o.lambda = 1;
    const auto st = increment_statistic(o, 2.0);
    INFO("beta = " << beta << ": mean(d4 - 2 d1) = " << st.mean << ", se = " << st.se);
    CHECK(st.mean + 5 * st.se < 0);
  }
}

TEST_CASE("paper regret: constant horizon p = 4 gives linear regret", "[paper][regret]") {
  onlinekf::OnlinePredictorOptions o;
  o.past_horizon = 4;
  o.t_init = 20;
  const auto st = increment_statistic(o, 4.0);
  INFO("p = 4: mean(d4 - 4 d1) = " << st.mean << ", se = " << st.se);
  CHECK(st.mean - 5 * st.se > 0);
}

TEST_CASE("paper regret: default Auto stays polylogarithmic to N = 1e5", "[paper][regret][long][slow]") {
  // Regret at N = 1e5 is a few thousand (about 14 log^2 N, measured); a
  // numerically broken update (explicit inverse, normal equations) gives
  // millions.  Bound it by 100 log^2 N = 13255 for each of several seeds,
  // and check that Auto has moved to the square-root update.
  const auto sys = paper_system<double>();
  const std::size_t N = 100000;
  const double bound = 100.0 * std::log(double(N)) * std::log(double(N));
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    onlinekf::Simulator<double> sim(sys, seed);
    onlinekf::SteadyStateKalmanFilter<double> kf(sys);
    onlinekf::OnlinePredictorOptions o;
    o.t_init = 20;
    onlinekf::OnlinePredictor<double> online(1, o);
    onlinekf::RegretTracker<double> tracker(1, {20, false});
    Eigen::VectorXd y(1), y_online(1), y_kalman(1);
    for (std::size_t k = 0; k < N; ++k) {
      sim.step_into(y);
      kf.predict(y_kalman);
      if (!online.predict(y_online)) y_online = y_kalman;
      tracker.add(y, y_online, y_kalman);
      kf.update(y);
      online.update(y);
    }
    INFO("seed " << seed << ": R_N = " << tracker.regret());
    CHECK(tracker.regret() < bound);
    CHECK(online.active_method() == onlinekf::UpdateMethod::SquareRoot);
  }
}
