// monte_carlo(): thread-count independence and agreement with a single run
// reproduced by hand from derive_seed (an independent loop over the public
// Simulator, SteadyStateKalmanFilter and OnlinePredictor).
#include <catch2/catch.hpp>

#include <onlinekf/onlinekf.hpp>

namespace {

onlinekf::LinearSystem<double> mc_paper_system() {
  Eigen::Matrix3d A;
  A << 1, 1, 0, 0, 1, 1, 0, 0, 0.9;
  return onlinekf::LinearSystem<double>(A, Eigen::RowVector3d(1, 0, 0), Eigen::Matrix3d::Identity(),
                                        Eigen::Matrix<double, 1, 1>::Identity());
}

std::vector<onlinekf::OnlinePredictorOptions> mc_predictors() {
  onlinekf::OnlinePredictorOptions a, b;
  a.beta = 2;
  a.t_init = 20;
  b.past_horizon = 4;
  b.t_init = 30;
  return {a, b};
}

}  // namespace

TEST_CASE("monte_carlo: bit-identical for 1, 2 and 3 threads and for chunked runs", "[monte_carlo]") {
  const auto sys = mc_paper_system();
  onlinekf::MonteCarloOptions o;
  o.n_steps = 300;
  o.runs = 7;
  o.seed = 11;
  o.threads = 1;
  const auto one = onlinekf::monte_carlo(sys, mc_predictors(), o);
  o.threads = 2;
  const auto two = onlinekf::monte_carlo(sys, mc_predictors(), o);
  o.threads = 3;
  const auto three = onlinekf::monte_carlo(sys, mc_predictors(), o);
  // Runs 0-3 and 4-6 as two chunks.
  o.threads = 2;
  o.runs = 4;
  const auto first = onlinekf::monte_carlo(sys, mc_predictors(), o);
  o.first_run = 4;
  o.runs = 3;
  const auto second = onlinekf::monte_carlo(sys, mc_predictors(), o);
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
  const auto sys = mc_paper_system();
  onlinekf::MonteCarloOptions o;
  o.n_steps = 200;
  o.runs = 3;
  o.seed = 5;
  o.threads = 2;
  const auto preds = mc_predictors();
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
  const auto sys = mc_paper_system();
  onlinekf::MonteCarloOptions o;
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, {}, o), std::invalid_argument);
  o.runs = 0;
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, mc_predictors(), o), std::invalid_argument);
  o.runs = 1;
  o.n_steps = 0;
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, mc_predictors(), o), std::invalid_argument);
  o.n_steps = 10;
  onlinekf::OnlinePredictorOptions bad;
  bad.beta = -1;
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, {bad}, o), std::invalid_argument);
}
