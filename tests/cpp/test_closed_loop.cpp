// Tests of ClosedLoopSimulator (onlinekf/closed_loop.hpp): u_k = -L x^_k +
// sigma xi_k, with x^_k the steady-state Kalman filter's estimate.  The
// reference is a SteadyStateKalmanFilter run separately on the same outputs.
#include <catch2/catch.hpp>

#include <onlinekf/closed_loop.hpp>
#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/riccati.hpp>

#include <Eigen/Dense>

#include "support.hpp"

TEST_CASE("closed_loop: u_k = -L x^_k + sigma xi_k, stable loop", "[closed_loop]") {
  const auto sys = onlinekf_test::correlated_input_system();
  // A stabilising L: the LQR gain from the control DARE.
  const Eigen::MatrixXd L =
      onlinekf::lqr_gain(sys.A(), sys.B(), Eigen::MatrixXd::Identity(3, 3), Eigen::MatrixXd::Identity(1, 1));
  onlinekf::ClosedLoopOptions opt;
  opt.excitation = 0.0;
  onlinekf::ClosedLoopSimulator<double> loop(sys, L, 9, opt);
  CHECK(loop.closed_loop_spectral_radius() < 1.0);
  // Without excitation u_k is exactly -L x^_k of a separately run filter.
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  Eigen::VectorXd y(2), u(1);
  for (int k = 0; k < 50; ++k) {
    const Eigen::VectorXd expected = -L * kf.state();
    loop.step_into(y, u);
    CHECK((u - expected).norm() <= 1e-12 * (1.0 + expected.norm()));
    kf.update(y, u);
  }
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] {
               onlinekf::ClosedLoopSimulator<double>(sys, Eigen::MatrixXd::Zero(1, 2), 0);
             }),
             Catch::Contains("L"));
  // A destabilising gain is refused.
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] {
               onlinekf::ClosedLoopSimulator<double>(sys, -10.0 * L, 0);
             }),
             Catch::Contains("rho(A - B L)"));
  CHECK_THROWS_AS(
      onlinekf::ClosedLoopSimulator<double>(onlinekf::paper_system<double>(), Eigen::MatrixXd::Zero(0, 3), 0),
      std::invalid_argument);
}
