// Tests of InputPredictor (onlinekf/input_predictor.hpp), Section VI's
// predictor with exogenous inputs: what is specific to it.  The contract it
// shares with the other predictors is tested in test_predictor.cpp.
//
// Independent references: the ridge regression on Z^c (eq. 10 with the
// inputs' lags appended) re-solved from scratch on the normal equations in
// long double, in the paper's order of Z^c; and G_p^in = [C (A - K C)^{p-1} B,
// ..., C B] from input_markov_parameters() (itself checked against the model
// in test_markov_parameters.cpp).
#include <catch2/catch.hpp>

#include <onlinekf/input_predictor.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/markov_parameters.hpp>
#include <onlinekf/random.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <cstddef>
#include <vector>

#include "support.hpp"

namespace {

using onlinekf::UpdateMethod;
using Ld = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;

// [G_p G_p^in] at time k from Y (rows y_t) and U (rows u_t), Z^c_t in the
// paper's order: p output lags, then p input lags, oldest first; the ridge
// fit G = T Z^T (lambda I + Z Z^T)^{-1} in long double.
Eigen::MatrixXd input_ridge(const Eigen::MatrixXd& Y, const Eigen::MatrixXd& U, std::size_t p, std::size_t k,
                            double lambda) {
  const Eigen::Index m = Y.cols(), q = U.cols(), P = static_cast<Eigen::Index>(p);
  const Eigen::Index n = static_cast<Eigen::Index>(k - p);
  Ld Z(P * (m + q), n), T(m, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Index t = P + i;
    for (Eigen::Index l = 0; l < P; ++l) {
      Z.col(i).segment(l * m, m) = Y.row(t - P + l).transpose().cast<long double>();
      Z.col(i).segment(P * m + l * q, q) = U.row(t - P + l).transpose().cast<long double>();
    }
    T.col(i) = Y.row(t).transpose().cast<long double>();
  }
  const Ld V = Ld::Identity(Z.rows(), Z.rows()) * static_cast<long double>(lambda) + Z * Z.transpose();
  const Ld G = V.ldlt().solve(Z * T.transpose()).transpose();
  return G.cast<double>();
}

}  // namespace

TEST_CASE("input_predictor: equals the ridge regression on Z^c and learns G_p^in", "[input_predictor]") {
  const auto sys = onlinekf_test::correlated_input_system();
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const Eigen::Index N = 40000;
  Eigen::MatrixXd Y(N, 2), U(N, 1);
  Eigen::VectorXd y(2), u(1);
  for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
    onlinekf::OnlinePredictorOptions o;
    o.method = method;
    o.past_horizon = 10;
    o.t_init = 20;
    onlinekf::InputPredictor<double> pred(2, 1, o);
    onlinekf::Simulator<double> s(sys, 17);
    onlinekf::NormalGenerator r(23);
    std::vector<double> gin_error;
    for (Eigen::Index k = 0; k < N; ++k) {
      r.fill(u);
      s.step_into(y, u);
      Y.row(k) = y.transpose();
      U.row(k) = u.transpose();
      if (k == 500) {
        // Exact against the independent ridge solve on the paper's Z^c order.
        const Eigen::MatrixXd G = input_ridge(Y, U, 10, 500, o.lambda);
        const Eigen::MatrixXd Gc = pred.coefficients();
        REQUIRE(Gc.rows() == 2);
        REQUIRE(Gc.cols() == 30);
        CHECK((Gc - G).norm() <= 1e-9 * G.norm());
        CHECK(pred.output_coefficients() == Gc.leftCols(20));
        CHECK(pred.input_coefficients() == Gc.rightCols(10));
      }
      if (k == 1000 || k == 4000 || k == 16000 || k == N - 1) {
        const Eigen::MatrixXd truth = onlinekf::input_markov_parameters(kf, 10);
        gin_error.push_back((pred.input_coefficients() - truth).norm() / truth.norm());
      }
      pred.update(y, u);
    }
    // Least-squares error ~ N^{-1/2} (plus the (A-KC)^p bias, here
    // rho(A-KC)^10 ~ 1e-3): a 4x longer run must shrink it, and by N = 4e4 it
    // is a few percent.
    REQUIRE(gin_error.size() == 4);
    CHECK(gin_error[1] < gin_error[0]);
    CHECK(gin_error[2] < gin_error[1]);
    CHECK(gin_error[3] < gin_error[2]);
    CHECK(gin_error[3] < 0.05);
  }
}

TEST_CASE("input_predictor: rejects inputs of the wrong size and keeps its state", "[input_predictor]") {
  onlinekf::InputPredictor<double> pred(2, 3);
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { onlinekf::InputPredictor<double>(2, 0); }),
             Catch::Contains("q must be >= 1"));
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { pred.update(Eigen::VectorXd::Zero(2), Eigen::VectorXd::Zero(2)); }),
             Catch::Contains("u must have 3 entries, got 2"));
  Eigen::VectorXd u = Eigen::VectorXd::Zero(3);
  u(1) = std::nan("");
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { pred.update(Eigen::VectorXd::Zero(2), u); }),
             Catch::Contains("u has a NaN"));
  REQUIRE(pred.n_observed() == 0);
  REQUIRE(pred.history().empty());
}
