// monte_carlo() (onlinekf/monte_carlo.hpp): thread-count independence, and
// agreement with single runs reproduced by hand from derive_seed (independent
// loops over the public Simulator, SteadyStateKalmanFilter and predictors),
// for one-step, f-step, input and aggregated predictors, open and closed
// loop; the one-step predictors, which monte_carlo runs as banks over chunks
// of runs, bit for bit against scalar predictors.
#include <catch2/catch.hpp>

#include <onlinekf/aggregated_predictor.hpp>
#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/monte_carlo.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/riccati.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include "support.hpp"

namespace {

// Two predictors: beta ln T horizons with T_init = 20, and the constant p = 4
// with T_init = 30.
std::vector<onlinekf::OnlinePredictorOptions> two_predictors() {
  onlinekf::OnlinePredictorOptions a, b;
  a.beta = 2;
  a.t_init = 20;
  b.past_horizon = 4;
  b.t_init = 30;
  return {a, b};
}

// ||a - b||^2 entry by entry.  (Eigen's vectorised (a - b).squaredNorm() of
// the 1-vectors below makes GCC 12 report a -Warray-bounds false positive at
// -O3: it cannot see that the 2-double packet path needs two entries.)
double squared_distance(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  double s = 0;
  for (Eigen::Index i = 0; i < a.size(); ++i) s += (a(i) - b(i)) * (a(i) - b(i));
  return s;
}

/// monte_carlo() options: `n_steps` steps and `runs` runs from `seed`, on `threads` threads.
onlinekf::MonteCarloOptions mc_options(std::size_t n_steps, std::size_t runs, std::uint64_t seed, unsigned threads) {
  onlinekf::MonteCarloOptions o;
  o.n_steps = n_steps;
  o.runs = runs;
  o.seed = seed;
  o.threads = threads;
  return o;
}

}  // namespace

/// monte_carlo(sys, predictors, o) with 1 and 3 threads, and split at run
/// `split` into two calls (first_run), equals `res` (the run with o) bit for bit.
template <typename System, typename Predictors>
void check_threads_and_split(const System& sys, const Predictors& predictors, onlinekf::MonteCarloOptions o,
                             const std::vector<onlinekf::MonteCarloSeries>& res, std::size_t split) {
  const std::size_t runs = o.runs;
  o.threads = 1;
  const auto one = onlinekf::monte_carlo(sys, predictors, o);
  o.threads = 3;
  const auto three = onlinekf::monte_carlo(sys, predictors, o);
  o.runs = split;
  const auto head = onlinekf::monte_carlo(sys, predictors, o);
  o.first_run = o.first_run + split;
  o.runs = runs - split;
  const auto tail = onlinekf::monte_carlo(sys, predictors, o);
  const auto h = static_cast<Eigen::Index>(split), t = static_cast<Eigen::Index>(runs - split);
  for (std::size_t j = 0; j < res.size(); ++j) {
    CHECK(one[j].regret == res[j].regret);
    CHECK(three[j].regret == res[j].regret);
    CHECK(three[j].square_loss == res[j].square_loss);
    CHECK(head[j].regret == res[j].regret.topRows(h));
    CHECK(tail[j].regret == res[j].regret.bottomRows(t));
    CHECK(tail[j].square_loss == res[j].square_loss.bottomRows(t));
  }
}

TEST_CASE("monte_carlo: bit-identical for 1, 2 and 3 threads and for chunked runs", "[monte_carlo]") {
  const auto sys = onlinekf::paper_system<double>();
  auto o = mc_options(300, 7, 11, 1);
  const auto one = onlinekf::monte_carlo(sys, two_predictors(), o);
  o.threads = 2;
  const auto two = onlinekf::monte_carlo(sys, two_predictors(), o);
  o.threads = 3;
  const auto three = onlinekf::monte_carlo(sys, two_predictors(), o);
  // Runs 0-3 and 4-6 as two chunks.
  o.threads = 2;
  o.runs = 4;
  const auto first = onlinekf::monte_carlo(sys, two_predictors(), o);
  o.first_run = 4;
  o.runs = 3;
  const auto second = onlinekf::monte_carlo(sys, two_predictors(), o);
  REQUIRE(one.size() == 2);
  for (std::size_t j = 0; j < 2; ++j) {
    CHECK(one[j].regret == two[j].regret);
    CHECK(one[j].regret == three[j].regret);
    CHECK(one[j].square_loss == two[j].square_loss);
    CHECK(one[j].regret.topRows(4) == first[j].regret);
    CHECK(one[j].regret.bottomRows(3) == second[j].regret);
  }
  CHECK(one[0].t_init == 20);
  CHECK(one[1].t_init == 30);
  CHECK(one[0].regret.cols() == 280);
  CHECK(one[1].regret.cols() == 270);
  // Different runs see different data.
  CHECK(one[0].regret(0, 279) != one[0].regret(1, 279));
}

TEST_CASE("monte_carlo: a run equals the same run reproduced by hand", "[monte_carlo]") {
  const auto sys = onlinekf::paper_system<double>();
  auto o = mc_options(200, 3, 5, 2);
  const auto preds = two_predictors();
  const auto res = onlinekf::monte_carlo(sys, preds, o);
  const std::size_t r = 2;
  onlinekf::Simulator<double> sim(sys, onlinekf::derive_seed(o.seed, r));
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  std::vector<onlinekf::OnlinePredictor<double>> online;
  for (const auto& p : preds) online.emplace_back(1, p);
  std::vector<double> regret(2, 0.0), loss(2, 0.0);
  for (std::size_t k = 0; k < o.n_steps; ++k) {
    const Eigen::VectorXd y = sim.step();
    const Eigen::VectorXd yk = kf.predict();
    for (std::size_t j = 0; j < 2; ++j) {
      if (const auto yo = online[j].predict()) {
        regret[j] += (y - *yo).squaredNorm() - (y - yk).squaredNorm();  // eq. (4)
        loss[j] += (yk - *yo).squaredNorm();                             // eq. (16)
        const auto col = static_cast<Eigen::Index>(k - res[j].t_init);
        CHECK(res[j].regret(Eigen::Index(r), col) == Approx(regret[j]).epsilon(1e-12));
        CHECK(res[j].square_loss(Eigen::Index(r), col) == Approx(loss[j]).epsilon(1e-12));
      }
      online[j].update(y);
    }
    kf.update(y);
  }
}

TEST_CASE("monte_carlo: invalid arguments", "[monte_carlo]") {
  const auto sys = onlinekf::paper_system<double>();
  onlinekf::MonteCarloOptions o;
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, {}, o), std::invalid_argument);
  o.runs = 0;
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, two_predictors(), o), std::invalid_argument);
  o.runs = 1;
  o.n_steps = 0;
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, two_predictors(), o), std::invalid_argument);
  o.n_steps = 10;
  onlinekf::OnlinePredictorOptions bad;
  bad.beta = -1;
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, {bad}, o), std::invalid_argument);
}

TEST_CASE("monte_carlo: f-step predictions are scored per step and in sum", "[monte_carlo][section6]") {
  const auto sys = onlinekf_test::correlated_two_output_system();
  auto mo = mc_options(400, 2, 4, 1);
  const std::size_t f = 2;
  std::vector<onlinekf::PredictorSpec> specs{{onlinekf::PredictorKind::MultiStep, {}, f},
                                             {onlinekf::PredictorKind::OneStep, {}, 0}};
  const auto res = onlinekf::monte_carlo(sys, specs, mo);
  REQUIRE(res[0].regret_by_step.size() == f + 1);
  REQUIRE(res[1].regret_by_step.empty());
  // Recompute run 0 by hand: the same seed, predictor and oracle.
  onlinekf::Simulator<double> sim(sys, onlinekf::derive_seed(mo.seed, 0),
                                  onlinekf::SteadyStateKalmanFilter<double>(sys).error_covariance());
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  onlinekf::MultiStepPredictor<double> pred(2, f);
  const std::size_t t0 = pred.t_init();
  REQUIRE(res[0].t_init == t0);
  std::vector<Eigen::MatrixXd> made(mo.n_steps), oracle(mo.n_steps);
  Eigen::VectorXd y(2);
  std::vector<double> per(f + 1, 0.0);
  for (std::size_t k = 0; k < mo.n_steps; ++k) {
    sim.step_into(y);
    oracle[k] = kf.predict_ahead(f);
    if (auto p = pred.predict()) made[k] = *p;
    for (std::size_t j = 0; j <= f && j <= k; ++j) {
      const std::size_t at = k - j;
      if (at >= t0)
        per[j] += (y - made[at].col(static_cast<Eigen::Index>(j))).squaredNorm() -
                  (y - oracle[at].col(static_cast<Eigen::Index>(j))).squaredNorm();
    }
    if (k >= t0) {
      const Eigen::Index col = static_cast<Eigen::Index>(k - t0);
      double total = 0;
      for (std::size_t j = 0; j <= f; ++j) {
        CHECK(res[0].regret_by_step[j](0, col) == Approx(per[j]).epsilon(1e-12).margin(1e-9));
        total += per[j];
      }
      CHECK(res[0].regret(0, col) == Approx(total).epsilon(1e-12).margin(1e-9));
    }
    pred.update(y);
    kf.update(y);
  }
}

TEST_CASE("monte_carlo: with inputs, the input predictor beats the output-only one, open and closed loop",
          "[monte_carlo][section6]") {
  const auto sys = onlinekf_test::correlated_input_system();
  onlinekf::MonteCarloOptions mo;
  mo.n_steps = 3000;
  mo.runs = 8;
  mo.seed = 12;
  mo.inputs.mode = onlinekf::InputMode::OpenLoop;
  mo.inputs.excitation = 3.0;
  std::vector<onlinekf::PredictorSpec> specs{{onlinekf::PredictorKind::Input, {}, 0},
                                             {onlinekf::PredictorKind::OneStep, {}, 0}};
  const Eigen::MatrixXd L =
      onlinekf::lqr_gain(sys.A(), sys.B(), Eigen::MatrixXd::Identity(3, 3), Eigen::MatrixXd::Identity(1, 1));
  for (auto mode : {onlinekf::InputMode::OpenLoop, onlinekf::InputMode::ClosedLoop}) {
    mo.inputs.mode = mode;
    // A feedback gain is refused outside closed loop (it would be ignored).
    mo.inputs.feedback = mode == onlinekf::InputMode::ClosedLoop ? L : Eigen::MatrixXd();
    const auto res = onlinekf::monte_carlo(sys, specs, mo);
    const double with_inputs = res[0].regret.col(res[0].regret.cols() - 1).mean();
    const double without = res[1].regret.col(res[1].regret.cols() - 1).mean();
    // The output-only predictor cannot see u_{k-1}: it loses about
    // ||C B||^2 sigma^2 per step (C B = [0; 1.5]: 2.25 times 9 here), i.e.
    // ~6e4 over 3000 steps, while the input predictor's regret is
    // polylogarithmic (a few hundred).  10% leaves a wide margin.
    INFO("mode " << int(mode) << ": input " << with_inputs << ", output-only " << without);
    CHECK(without > 1e4);
    CHECK(with_inputs < 0.1 * without);
  }
  // An Input predictor without inputs is refused, naming it (and no feedback
  // gain, which monte_carlo refuses outside closed loop).
  mo.inputs.mode = onlinekf::InputMode::None;
  mo.inputs.feedback = Eigen::MatrixXd();
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { onlinekf::monte_carlo(sys, specs, mo); }),
             Catch::Contains("predictors[0]") && Catch::Contains("Input"));
  mo.inputs.mode = onlinekf::InputMode::ClosedLoop;
  mo.inputs.feedback = Eigen::MatrixXd::Zero(2, 3);
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, specs, mo), std::invalid_argument);
}

TEST_CASE("monte_carlo: one-step predictors run as banks equal scalar predictors driven by hand",
          "[monte_carlo][bank]") {
  // The Fig. 1 predictors (beta = 1, 2, 3 and p = 4, T_init = 20, lambda =
  // 1) over 64 runs: monte_carlo runs them as OnlinePredictorBanks over
  // chunks of runs; here every run is simulated from derive_seed and scored
  // with its own scalar OnlinePredictor.  Up to 300 steps every regressor
  // dimension is <= 16 (p = ceil(3 ln 160) = 16 at most), where a bank lane
  // performs the scalar predictor's operations in the same order, with
  // either update form: bit for bit.  (At d > 16 Sherman-Morrison agrees to
  // rounding only; see predictor_bank.hpp.)
  const auto sys = onlinekf::paper_system<double>();
  std::vector<onlinekf::OnlinePredictorOptions> preds(4);
  for (std::size_t j = 0; j < 4; ++j) {
    preds[j].t_init = 20;
    preds[j].lambda = 1;
    if (j < 3)
      preds[j].beta = double(j + 1);
    else
      preds[j].past_horizon = 4;
  }
  auto o = mc_options(300, 64, 3, 2);
  const auto res = onlinekf::monte_carlo(sys, preds, o);
  REQUIRE(res.size() == 4);
  const onlinekf::SteadyStateKalmanFilter<double> kf0(sys);
  double worst = 0;
  std::size_t differ = 0;
  for (std::size_t r = 0; r < o.runs; ++r) {
    onlinekf::Simulator<double> sim(sys, onlinekf::derive_seed(o.seed, r), kf0.error_covariance());
    onlinekf::SteadyStateKalmanFilter<double> kf = kf0;
    std::vector<onlinekf::OnlinePredictor<double>> online;
    for (const auto& p : preds) online.emplace_back(1, p);
    std::vector<double> regret(4, 0.0), loss(4, 0.0);
    Eigen::VectorXd y(1);
    for (std::size_t k = 0; k < o.n_steps; ++k) {
      sim.step_into(y);
      const Eigen::VectorXd yk = kf.predict();
      for (std::size_t j = 0; j < 4; ++j) {
        if (const auto yo = online[j].predict()) {
          regret[j] += squared_distance(y, *yo) - squared_distance(y, yk);  // eq. (4)
          loss[j] += squared_distance(yk, *yo);                              // eq. (16)
          const Eigen::Index row = Eigen::Index(r), col = static_cast<Eigen::Index>(k - res[j].t_init);
          const double got = res[j].regret(row, col), l = res[j].square_loss(row, col);
          if (got != regret[j] || l != loss[j]) ++differ;
          worst = std::max(worst, std::abs(got - regret[j]) / std::max(1.0, std::abs(regret[j])));
        }
        online[j].update(y);
      }
      kf.update(y);
    }
  }
  INFO("cells that differ: " << differ << ", largest relative difference " << worst);
  CHECK(differ == 0);
  // Neither the threads nor the chunks nor a split of the runs at a run that
  // is not a multiple of the bank's lanes change a bit.
  check_threads_and_split(sys, preds, o, res, 13);
}

TEST_CASE("monte_carlo: an aggregated predictor equals an AggregatedPredictor driven by hand",
          "[monte_carlo][aggregated]") {
  // The aggregate of four betas next to a one-step predictor (so that the
  // scalar and the banked paths share the chunks), on the paper's system:
  // each run is simulated here from derive_seed with its own Kalman filter
  // and AggregatedPredictor, and eq. (4) / eq. (16) are summed by hand.
  const auto sys = onlinekf::paper_system<double>();
  onlinekf::PredictorSpec agg{onlinekf::PredictorKind::Aggregated, {}, 0, {0.5, 1.0, 2.0, 4.0}};
  agg.options.t_init = 20;
  agg.options.lambda = 1;
  onlinekf::PredictorSpec one{onlinekf::PredictorKind::OneStep, {}, 0};
  one.options.t_init = 20;
  const std::vector<onlinekf::PredictorSpec> specs{agg, one};
  auto o = mc_options(400, 6, 21, 2);
  const auto res = onlinekf::monte_carlo(sys, specs, o);
  REQUIRE(res.size() == 2);
  const onlinekf::AggregationOptions ao{agg.betas, agg.options};
  REQUIRE(res[0].t_init == onlinekf::AggregatedPredictor<double>(1, ao).t_init());
  REQUIRE(res[0].regret.cols() == static_cast<Eigen::Index>(o.n_steps - res[0].t_init));
  CHECK(res[0].regret_by_step.empty());
  const onlinekf::SteadyStateKalmanFilter<double> kf0(sys);
  std::size_t checked = 0;
  for (std::size_t r = 0; r < o.runs; ++r) {
    onlinekf::Simulator<double> sim(sys, onlinekf::derive_seed(o.seed, r), kf0.error_covariance());
    onlinekf::SteadyStateKalmanFilter<double> kf = kf0;
    onlinekf::AggregatedPredictor<double> pred(1, ao);
    double regret = 0, loss = 0;
    Eigen::VectorXd y(1);
    for (std::size_t k = 0; k < o.n_steps; ++k) {
      sim.step_into(y);
      const Eigen::VectorXd yk = kf.predict();
      if (const auto yo = pred.predict()) {
        regret += squared_distance(y, *yo) - squared_distance(y, yk);  // eq. (4)
        loss += squared_distance(yk, *yo);                              // eq. (16)
        const Eigen::Index row = Eigen::Index(r), col = static_cast<Eigen::Index>(k - res[0].t_init);
        CHECK(res[0].regret(row, col) == Approx(regret).epsilon(1e-12).margin(1e-12));
        CHECK(res[0].square_loss(row, col) == Approx(loss).epsilon(1e-12).margin(1e-12));
        ++checked;
      }
      pred.update(y);
      kf.update(y);
    }
  }
  CHECK(checked == o.runs * (o.n_steps - res[0].t_init));
  // The runs differ, and the aggregate is not its one-step neighbour.
  CHECK(res[0].regret(0, 299) != res[0].regret(1, 299));
  CHECK(res[0].regret(0, 299) != res[1].regret(0, 299 + res[0].t_init - res[1].t_init));
  // Neither the threads nor a split of the runs change a bit.
  check_threads_and_split(sys, specs, o, res, 2);
}

TEST_CASE("monte_carlo: bad betas of an aggregated predictor are refused, naming them", "[monte_carlo][aggregated]") {
  const auto sys = onlinekf::paper_system<double>();
  onlinekf::MonteCarloOptions o;
  o.n_steps = 50;
  o.runs = 2;
  onlinekf::PredictorSpec one{onlinekf::PredictorKind::OneStep, {}, 0};
  onlinekf::PredictorSpec agg{onlinekf::PredictorKind::Aggregated, {}, 0};
  auto message = [&](const onlinekf::PredictorSpec& bad) {
    return onlinekf_test::invalid_argument_message([&] { onlinekf::monte_carlo(sys, {one, bad}, o); });
  };
  agg.betas = {};
  CHECK_THAT(message(agg), Catch::Contains("predictors[1]") && Catch::Contains("betas must not be empty"));
  agg.betas = {1.0, -2.0};
  CHECK_THAT(message(agg), Catch::Contains("predictors[1]") && Catch::Contains("betas[1]") &&
                               Catch::Contains("positive and finite"));
  agg.betas = {std::numeric_limits<double>::quiet_NaN()};
  CHECK_THAT(message(agg), Catch::Contains("betas[0]"));
  agg.betas = {1.0, 2.0};
  agg.options.past_horizon = 4;
  CHECK_THAT(message(agg), Catch::Contains("predictors[1]") && Catch::Contains("past_horizon"));
  // Betas are a setting of the aggregate: the other kinds ignore them.
  one.betas = {};
  agg.options.past_horizon.reset();
  CHECK(onlinekf::monte_carlo(sys, {one, agg}, o).size() == 2);
}
