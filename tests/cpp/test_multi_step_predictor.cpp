// Tests of MultiStepPredictor (onlinekf/multi_step_predictor.hpp), Section
// VI's f-step-ahead predictor: what is specific to it.  The contract it shares
// with the other predictors is tested in test_predictor.cpp.
//
// Independent references:
//   * the f-step ridge regression re-solved from scratch at checkpoints on
//     the normal equations in long double, on a stable system where V_bar is
//     well conditioned;
//   * OnlinePredictor for f = 0 (the same algorithm, a separate class).
#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>

#include <Eigen/Dense>

#include <cstddef>
#include <string>

#include "support.hpp"

namespace {

using onlinekf::UpdateMethod;
using Ld = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;

// Ridge fit of the targets T (columns) on the regressors Z (columns) with
// lambda I, in long double: G = T Z^T (lambda I + Z Z^T)^{-1}.
Eigen::MatrixXd ridge(const Ld& Z, const Ld& T, double lambda) {
  const Ld V = Ld::Identity(Z.rows(), Z.rows()) * static_cast<long double>(lambda) + Z * Z.transpose();
  const Ld G = V.ldlt().solve(Z * T.transpose()).transpose();
  return G.cast<double>();
}

// The m (f + 1) x m p f-step ridge estimate at time k from Y (rows y_t):
// targets [y_t; ...; y_{t+f}] on Z_t for t = p ... k - 1 - f.
Eigen::MatrixXd multistep_ridge(const Eigen::MatrixXd& Y, std::size_t p, std::size_t f, std::size_t k,
                                double lambda) {
  const Eigen::Index m = Y.cols();
  const Eigen::Index n = static_cast<Eigen::Index>(k - f - p);
  Ld Z(m * static_cast<Eigen::Index>(p), n), T(m * static_cast<Eigen::Index>(f + 1), n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Index t = static_cast<Eigen::Index>(p) + i;
    for (Eigen::Index l = 0; l < static_cast<Eigen::Index>(p); ++l)
      Z.col(i).segment(l * m, m) = Y.row(t - static_cast<Eigen::Index>(p) + l).transpose().cast<long double>();
    for (Eigen::Index j = 0; j <= static_cast<Eigen::Index>(f); ++j)
      T.col(i).segment(j * m, m) = Y.row(t + j).transpose().cast<long double>();
  }
  return ridge(Z, T, lambda);
}

}  // namespace

TEST_CASE("multi_step_predictor: f = 0 is OnlinePredictor bit for bit", "[multi_step_predictor]") {
  const auto sys = onlinekf::paper_system<double>();
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(sys, 11, 3000).transpose();  // rows y_k
  for (UpdateMethod method : {UpdateMethod::Auto, UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
    onlinekf::OnlinePredictorOptions o;
    o.method = method;
    onlinekf::OnlinePredictor<double> one(1, o);
    onlinekf::MultiStepPredictor<double> multi(1, 0, o);
    REQUIRE(multi.t_init() == one.t_init());
    Eigen::VectorXd a(1);
    Eigen::MatrixXd b(1, 1);
    std::size_t compared = 0;
    for (Eigen::Index k = 0; k < Y.rows(); ++k) {
      const bool ra = one.predict(a), rb = multi.predict(b);
      REQUIRE(ra == rb);
      if (ra) {
        // Exact equality, not a tolerance: the same operations in the same order.
        REQUIRE(a(0) == b(0, 0));
        ++compared;
      }
      one.update(Y.row(k).transpose());
      multi.update(Y.row(k).transpose());
    }
    REQUIRE(compared == static_cast<std::size_t>(Y.rows()) - one.t_init());
    REQUIRE(multi.active_method() == one.active_method());
  }
}

TEST_CASE("multi_step_predictor: equals the f-step ridge regression of Section VI", "[multi_step_predictor]") {
  const auto sys = onlinekf_test::correlated_two_output_system();
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(sys, 3, 700).transpose();  // rows y_k
  for (std::size_t f : {std::size_t(1), std::size_t(3)}) {
    for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
      onlinekf::OnlinePredictorOptions o;
      o.method = method;
      o.lambda = 0.5;
      onlinekf::MultiStepPredictor<double> pred(2, f, o);
      // p_1 + f < T_init for the default T_init.
      REQUIRE(pred.horizon_for(pred.t_init()) + f < pred.t_init());
      std::size_t checked = 0;
      for (Eigen::Index k = 0; k < Y.rows(); ++k) {
        const std::size_t kk = static_cast<std::size_t>(k);
        if (pred.ready() && kk % 41 == 0) {
          const std::size_t p = pred.past_horizon();
          const Eigen::MatrixXd G = multistep_ridge(Y, p, f, kk, o.lambda);
          const Eigen::MatrixXd Gc = pred.coefficients();
          REQUIRE(Gc.rows() == 2 * static_cast<Eigen::Index>(f + 1));
          REQUIRE(Gc.cols() == 2 * static_cast<Eigen::Index>(p));
          // Well-conditioned data (stable system, cond(V_bar) < 1e3): 1e-9 relative.
          CHECK((Gc - G).norm() <= 1e-9 * G.norm());
          // The prediction of y_k ... y_{k+f} is G Z_k, column j for y_{k+j}.
          Eigen::VectorXd z(2 * static_cast<Eigen::Index>(p));
          for (Eigen::Index l = 0; l < static_cast<Eigen::Index>(p); ++l)
            z.segment(2 * l, 2) = Y.row(k - static_cast<Eigen::Index>(p) + l).transpose();
          const Eigen::VectorXd expected = G * z;
          const Eigen::MatrixXd got = *pred.predict();
          REQUIRE(got.rows() == 2);
          REQUIRE(got.cols() == static_cast<Eigen::Index>(f + 1));
          CHECK((Eigen::Map<const Eigen::VectorXd>(got.data(), got.size()) - expected).norm() <=
                1e-9 * (1.0 + expected.norm()));
          ++checked;
        }
        pred.update(Y.row(k).transpose());
      }
      REQUIRE(checked >= 10);
    }
  }
}

TEST_CASE("multi_step_predictor: validates its options and observations", "[multi_step_predictor]") {
  onlinekf::OnlinePredictorOptions o;
  o.past_horizon = 4;
  o.t_init = 6;
  // p + f < T_init: f = 1 fits, f = 2 does not.
  REQUIRE_NOTHROW(onlinekf::MultiStepPredictor<double>(1, 1, o));
  const std::string msg = onlinekf_test::invalid_argument_message([&] { onlinekf::MultiStepPredictor<double>(1, 2, o); });
  CHECK_THAT(msg, Catch::Contains("past_horizon") && Catch::Contains("horizon f = 2"));
  // The default T_init grows with f.
  onlinekf::MultiStepPredictor<double> far(1, 50);
  REQUIRE(far.t_init() > far.horizon_for(far.t_init()) + 50);
  // A horizon no storable T_init can hold: the message names f, not beta.
  const std::string huge = onlinekf_test::invalid_argument_message(
      [&] { onlinekf::MultiStepPredictor<double>(1, (std::size_t(1) << 40) - 10); });
  CHECK_THAT(huge, Catch::Contains("horizon f = ") && !Catch::Contains("beta"));
  onlinekf::MultiStepPredictor<double> pred(2, 2);
  const std::string bad = onlinekf_test::invalid_argument_message([&] { pred.update(Eigen::VectorXd::Zero(3)); });
  CHECK_THAT(bad, Catch::Contains("y must have 2 entries"));
  Eigen::MatrixXd wrong(2, 2);
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { pred.predict(wrong); }), Catch::Contains("2x3"));
  REQUIRE(pred.n_observed() == 0);
}
