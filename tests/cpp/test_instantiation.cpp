// Explicit instantiation of every public class template of onlinekf with
// float and double and with fixed compile-time sizes.  An explicit
// instantiation compiles every non-template member function, so a member
// that is ill-formed for some Scalar / size combination fails this file's
// build even if no other test calls it.  Each type also gets one small
// run-time check that float and double agree.
#include <catch2/catch.hpp>

#include <onlinekf/onlinekf.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <cstddef>
#include <cstdint>

// --- dynamic sizes, float and double --------------------------------------
template class onlinekf::OnlinePredictor<float>;
template class onlinekf::OnlinePredictor<double>;
template class onlinekf::LinearSystem<float>;
template class onlinekf::LinearSystem<double>;
template class onlinekf::SteadyStateKalmanFilter<float>;
template class onlinekf::SteadyStateKalmanFilter<double>;
template class onlinekf::Simulator<float>;
template class onlinekf::Simulator<double>;
template class onlinekf::RegretTracker<float>;
template class onlinekf::RegretTracker<double>;

// --- fixed sizes -----------------------------------------------------------
// n = 3 states, m = 1 output, q = 1 input (the paper's system with an input).
template class onlinekf::LinearSystem<double, 3, 1, 1>;
template class onlinekf::SteadyStateKalmanFilter<double, 3, 1, 1>;
template class onlinekf::Simulator<double, 3, 1, 1>;
template class onlinekf::LinearSystem<float, 3, 1, 1>;
template class onlinekf::SteadyStateKalmanFilter<float, 3, 1, 1>;
template class onlinekf::Simulator<float, 3, 1, 1>;
// n = 2, m = 2, no inputs (q = 0 at compile time).
template class onlinekf::LinearSystem<double, 2, 2, 0>;
template class onlinekf::SteadyStateKalmanFilter<double, 2, 2, 0>;
template class onlinekf::Simulator<double, 2, 2, 0>;
// Mixed: fixed n, dynamic m and q.
template class onlinekf::LinearSystem<double, 3, Eigen::Dynamic, Eigen::Dynamic>;
template class onlinekf::SteadyStateKalmanFilter<double, 3, Eigen::Dynamic, Eigen::Dynamic>;
template class onlinekf::Simulator<double, 3, Eigen::Dynamic, Eigen::Dynamic>;

namespace {

// The Section V system, in any scalar type and sizes.
template <typename Scalar, int N, int M, int U>
onlinekf::LinearSystem<Scalar, N, M, U> instantiation_paper_system() {
  Eigen::Matrix<Scalar, 3, 3> A;
  A << 1, 1, 0, 0, 1, 1, 0, 0, Scalar(0.9);
  Eigen::Matrix<Scalar, 1, 3> C(1, 0, 0);
  const Eigen::Matrix<Scalar, 3, 3> Q = Eigen::Matrix<Scalar, 3, 3>::Identity();
  // R with the system's own compile-time size M: assigning a fixed 1 x 1 to a
  // dynamic R trips a GCC 12 -O3 -Warray-bounds false positive inside Eigen.
  using RMatrix = Eigen::Matrix<Scalar, M, M>;
  const RMatrix R = RMatrix::Identity(1, 1);
  return onlinekf::LinearSystem<Scalar, N, M, U>(A, C, Q, R);
}

}  // namespace

TEST_CASE("instantiation: OnlinePredictor<float> and <double> have the same schedule", "[instantiation]") {
  onlinekf::OnlinePredictorOptions o;  // beta = 2, default T_init
  const onlinekf::OnlinePredictor<float> f(1, o);
  const onlinekf::OnlinePredictor<double> d(1, o);
  // Default T_init for beta = 2: ceil(4 ln 4) = ceil(5.545) = 6, p_1 = ceil(2 ln 6) = 4 < 6.
  REQUIRE(f.t_init() == 6);
  REQUIRE(d.t_init() == 6);
  for (std::size_t T = 6; T < (std::size_t(1) << 30); T *= 2) REQUIRE(f.horizon_for(T) == d.horizon_for(T));
  // python3 -c "import math; print(math.ceil(2*math.log(6*2**10)))"  -> 18
  REQUIRE(f.horizon_for(6 << 10) == 18);
}

TEST_CASE("instantiation: LinearSystem float / double / fixed-size agree", "[instantiation]") {
  const auto d = instantiation_paper_system<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>();
  const auto f = instantiation_paper_system<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>();
  const auto x = instantiation_paper_system<double, 3, 1, 1>();
  REQUIRE(d.n() == 3);
  REQUIRE(f.n() == 3);
  REQUIRE(x.n() == 3);
  REQUIRE(d.q() == 0);
  REQUIRE(x.q() == 1);  // fixed U = 1: the autonomous constructor gives B = 0 (3 x 1)
  REQUIRE(x.B().isZero(0.0));
  // rho(A) = 1 (Jordan block at 1); the float value is within float rounding.
  REQUIRE(std::abs(d.spectral_radius() - 1.0) <= 1e-6);
  REQUIRE(std::abs(f.spectral_radius() - 1.0f) <= 1e-3f);
  REQUIRE(d.is_observable() == f.is_observable());
  REQUIRE(x.is_observable());
}

TEST_CASE("instantiation: SteadyStateKalmanFilter float / double / fixed-size agree", "[instantiation]") {
  // python3 -c "import numpy as np, scipy.linalg as sl; A=np.array([[1,1,0],[0,1,1],[0,0,0.9]]);
  //   C=np.array([[1.,0,0]]); P=sl.solve_discrete_are(A.T,C.T,np.eye(3),np.eye(1)); Rb=C@P@C.T+1;
  //   print(A@P@C.T/Rb, Rb)"
  // -> K = [1.79148851, 1.10677565, 0.19855063], R_bar = 10.56241441
  const Eigen::Vector3d K_scipy(1.79148851, 1.10677565, 0.19855063);
  const onlinekf::SteadyStateKalmanFilter<double> d(
      instantiation_paper_system<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>());
  const onlinekf::SteadyStateKalmanFilter<float> f(
      instantiation_paper_system<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>());
  const onlinekf::SteadyStateKalmanFilter<double, 3, 1, 1> x(instantiation_paper_system<double, 3, 1, 1>());
  // scipy's literals carry 9 significant digits.
  REQUIRE((d.gain() - K_scipy).norm() <= 1e-7);
  REQUIRE((x.gain() - K_scipy).norm() <= 1e-7);
  REQUIRE((f.gain().cast<double>() - K_scipy).norm() <= 1e-3);
  REQUIRE(std::abs(d.innovation_covariance()(0, 0) - 10.56241441) <= 1e-7);
  REQUIRE(std::abs(double(f.innovation_covariance()(0, 0)) - 10.56241441) <= 1e-2);
}

TEST_CASE("instantiation: Simulator float / double / fixed-size give the same draws", "[instantiation]") {
  // Same seed, same NormalGenerator stream: the float simulation differs from
  // the double one only by rounding over a few steps, the fixed-size one not
  // at all beyond rounding.
  const auto sd = instantiation_paper_system<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>();
  onlinekf::Simulator<double> d(sd, 7);
  onlinekf::Simulator<float> f(instantiation_paper_system<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>(),
                               7);
  onlinekf::Simulator<double, 3, 1, 1> x(instantiation_paper_system<double, 3, 1, 1>(), 7);
  for (int k = 0; k < 5; ++k) {
    const Eigen::VectorXd yd = d.step();
    const Eigen::VectorXf yf = f.step();
    const Eigen::Matrix<double, 1, 1> yx = x.step();
    INFO("k = " << k);
    REQUIRE(std::abs(double(yf(0)) - yd(0)) <= 1e-4 * (1.0 + std::abs(yd(0))));
    REQUIRE(std::abs(yx(0) - yd(0)) <= 1e-12 * (1.0 + std::abs(yd(0))));
  }
  REQUIRE(f.time() == 5);
  REQUIRE(x.time() == 5);
}

TEST_CASE("instantiation: RegretTracker<float> and <double> accumulate the same sums", "[instantiation]") {
  // y = 1, online = 0.5, kalman = 0.75: regret = 0.25 - 0.0625 = 0.1875,
  // square loss = 0.0625 (exact in binary).
  onlinekf::RegretTracker<float> f(1);
  onlinekf::RegretTracker<double> d(1);
  const Eigen::VectorXf yf = Eigen::VectorXf::Constant(1, 1.0f), of = Eigen::VectorXf::Constant(1, 0.5f),
                        kf = Eigen::VectorXf::Constant(1, 0.75f);
  f.add(yf, of, kf);
  d.add(yf.cast<double>(), of.cast<double>(), kf.cast<double>());
  REQUIRE(f.regret() == 0.1875f);
  REQUIRE(d.regret() == 0.1875);
  REQUIRE(f.square_loss() == 0.0625f);
  REQUIRE(d.square_loss() == 0.0625);
}
