// Tests of Simulator (onlinekf/simulator.hpp); NormalGenerator, which draws
// its noises, is tested in test_random.cpp.
//
// Expected values: moments of N(0, 1) (closed form), a reference Marsaglia
// polar generator written here on top of std::mt19937_64 (whose output the C++
// standard fixes), the model equations x_{k+1} = A x_k + B u_k + w_k,
// y_k = C x_k + v_k evaluated in the test, and scipy's DARE solution (literal,
// command in a comment) for the stationary covariance.  Every statistical
// tolerance is derived from the variance of the estimator, in a comment.

#include <catch2/catch.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "onlinekf/error.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/random.hpp"
#include "onlinekf/simulator.hpp"
#include "support.hpp"

// Every member compiles for float, double and fixed sizes (n = 3, m = 1,
// q = 1: the paper's system with an input; n = 2, m = 2, no inputs; fixed n
// with dynamic m and q).
template class onlinekf::Simulator<float>;
template class onlinekf::Simulator<double>;
template class onlinekf::Simulator<double, 3, 1, 1>;
template class onlinekf::Simulator<float, 3, 1, 1>;
template class onlinekf::Simulator<double, 2, 2, 0>;
template class onlinekf::Simulator<double, 3, Eigen::Dynamic, Eigen::Dynamic>;

namespace {

using Catch::Matchers::Contains;
using Eigen::MatrixXd;
using Eigen::VectorXd;
using onlinekf::LinearSystem;
using onlinekf::NormalGenerator;
using onlinekf::Simulator;
using System = LinearSystem<double>;
using Sim = Simulator<double>;

// A stable test system: |eigenvalues of A| = 0.735, one output.
MatrixXd stable_A() {
  MatrixXd A(2, 2);
  A << 0.8, 0.3, -0.2, 0.6;
  return A;
}
MatrixXd stable_C() {
  MatrixXd C(1, 2);
  C << 1.0, 0.5;
  return C;
}
MatrixXd stable_Q() {
  MatrixXd Q(2, 2);
  Q << 1.0, 0.3, 0.3, 0.5;
  return Q;
}
MatrixXd stable_R() { return MatrixXd::Constant(1, 1, 0.4); }
System stable_system() { return System(stable_A(), stable_C(), stable_Q(), stable_R()); }

// Steady-state prediction error covariance of stable_system():
// python3 -c "import numpy as np, scipy.linalg as s; A=np.array([[0.8,0.3],[-0.2,0.6]]);
//   C=np.array([[1.,0.5]]); Q=np.array([[1.,0.3],[0.3,0.5]]); R=np.array([[0.4]]);
//   print([repr(float(v)) for v in s.solve_discrete_are(A.T,C.T,Q,R).ravel()])"   (scipy 1.17.1)
MatrixXd stable_P() {
  MatrixXd P(2, 2);
  P << 1.1913048584212031, 0.2849104413421281, 0.2849104413421281, 0.7369625584730728;
  return P;
}

// Checks a sample second-moment matrix S = (1/N) sum z z^T of N iid
// N(0, Sigma) vectors against Sigma.  S_ij is a mean of N iid products
// z_i z_j with variance E[z_i^2 z_j^2] - Sigma_ij^2 = Sigma_ii Sigma_jj +
// Sigma_ij^2 (Isserlis), so sd(S_ij) = sqrt((Sigma_ij^2 + Sigma_ii Sigma_jj) / N)
// (the Wishart variance).  A 6-sigma band: false alarm < 2e-9 per entry.
void check_sample_covariance(const MatrixXd& S, const MatrixXd& Sigma, double N) {
  for (Eigen::Index i = 0; i < Sigma.rows(); ++i)
    for (Eigen::Index j = i; j < Sigma.cols(); ++j) {
      const double sd = std::sqrt((Sigma(i, j) * Sigma(i, j) + Sigma(i, i) * Sigma(j, j)) / N);
      INFO("entry (" << i << "," << j << "): sample " << S(i, j) << ", expected " << Sigma(i, j) << ", sd " << sd);
      CHECK(std::abs(S(i, j) - Sigma(i, j)) <= 6.0 * sd);
    }
}

using onlinekf_test::invalid_argument_message;

}  // namespace

TEST_CASE("simulator: same seed gives the same trajectory, different seeds differ", "[simulator]") {
  const System sys = stable_system();
  Sim a(sys, 11), b(sys, 11), c(sys, 12);
  CHECK(a.state() == b.state());
  CHECK(a.state() != c.state());
  for (int k = 0; k < 200; ++k) {
    const VectorXd ya = a.step(), yb = b.step(), yc = c.step();
    REQUIRE(ya == yb);
    REQUIRE(a.state() == b.state());
    CHECK(ya != yc);
  }
  CHECK(a.time() == 200);
}

TEST_CASE("simulator: draws x0, then v_k then w_k per step, as documented", "[simulator]") {
  // Diagonal Sigma0, Q and R so that their square roots are the entrywise
  // square roots; the trajectory is then rebuilt here from the reference
  // generator: x0 = Sigma0^{1/2} xi, y_k = C x_k + R^{1/2} v, x_{k+1} = A x_k + Q^{1/2} w.
  MatrixXd A(2, 2), C(2, 2);
  A << 0.9, 0.4, -0.3, 0.5;
  C << 1, 2, -1, 0.5;
  const VectorXd q = Eigen::Vector2d(0.5, 2.0), r = Eigen::Vector2d(0.1, 0.3), s0 = Eigen::Vector2d(4.0, 0.25);
  const System sys(A, C, MatrixXd(q.asDiagonal()), MatrixXd(r.asDiagonal()));
  const std::uint64_t seed = 31337;
  Sim sim(sys, seed, MatrixXd(s0.asDiagonal()));
  onlinekf_test::ReferencePolar ref(seed);
  VectorXd x(2);
  x(0) = std::sqrt(s0(0)) * ref();
  x(1) = std::sqrt(s0(1)) * ref();
  CHECK((sim.state() - x).norm() <= 1e-14 * x.norm());
  for (int k = 0; k < 100; ++k) {
    INFO("k = " << k);
    VectorXd y = C * x;
    y(0) += std::sqrt(r(0)) * ref();
    y(1) += std::sqrt(r(1)) * ref();
    VectorXd xn = A * x;
    xn(0) += std::sqrt(q(0)) * ref();
    xn(1) += std::sqrt(q(1)) * ref();
    x = xn;
    const VectorXd ys = sim.step();
    // Rounding only; the trajectory is stable so errors do not grow.
    CHECK((ys - y).norm() <= 1e-12 * (1.0 + y.norm()));
    CHECK((sim.state() - x).norm() <= 1e-12 * (1.0 + x.norm()));
    CHECK(sim.time() == std::size_t(k + 1));
  }
}

TEST_CASE("simulator: Q = 0, tiny R: y_k = C A^k x0 up to the measurement noise", "[simulator]") {
  MatrixXd A(3, 3), C(2, 3);
  A << 0.9, 0.5, 0, -0.5, 0.9, 0, 0, 0, 1.02;  // rotation part and a slowly growing mode
  C << 1, 0, 1, 0, 1, -1;
  const double r = 1e-12;
  const System sys(A, C, MatrixXd::Zero(3, 3), r * MatrixXd::Identity(2, 2));
  // Sigma0 = v v^T (rank one): x0 = v * xi with xi ~ N(0,1).
  const Eigen::Vector3d v(1.0, -2.0, 0.5);
  Sim sim(sys, 5, MatrixXd(v * v.transpose()));
  const VectorXd x0 = sim.state();
  // x0 lies on the line spanned by v, and is not zero (xi = 0 has probability 0).
  // Up to rounding of the square root: the two zero eigenvalues of v v^T come
  // out as O(eps ||v||^2), and their square roots (if positive) as
  // O(sqrt(eps) ||v||) ~ 1e-7, times |xi| <= 6: allow 1e-6 off the line.
  const double c = v.dot(x0) / v.squaredNorm();
  CHECK((x0 - c * v).norm() <= 1e-6);
  CHECK(std::abs(c) > 1e-6);
  VectorXd x = x0;
  for (int k = 0; k < 60; ++k) {
    INFO("k = " << k);
    const VectorXd y = sim.step();
    // |v_k,i| = sqrt(r) |N(0,1)| <= 7 sqrt(r) except with probability 2.6e-12 per
    // draw; plus rounding of C x.
    CHECK((y - C * x).cwiseAbs().maxCoeff() <= 7.0 * std::sqrt(r) + 1e-13 * (C * x).norm());
    x = A * x;  // Q = 0: no process noise at all.
    CHECK((sim.state() - x).norm() <= 1e-13 * x.norm());
  }
}

TEST_CASE("simulator: x0 = 0 and Q = 0 leave pure measurement noise with covariance R", "[simulator]") {
  MatrixXd A(2, 2), C(2, 2), R(2, 2);
  A << 0.5, 0.1, 0, 0.3;
  C << 1, 0, 0, 1;
  R << 0.5, 0.2, 0.2, 0.3;
  const System sys(A, C, MatrixXd::Zero(2, 2), R);
  Sim sim(sys, 77, MatrixXd::Zero(2, 2));
  CHECK(sim.state().isZero(0));
  const int N = 200000;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  MatrixXd S = MatrixXd::Zero(2, 2);
  bool state_stayed_zero = true;
  for (int k = 0; k < N; ++k) {
    const VectorXd y = sim.step();
    mean += y;
    S += y * y.transpose();
    state_stayed_zero = state_stayed_zero && sim.state().isZero(0);
  }
  CHECK(state_stayed_zero);
  mean /= N;
  S /= N;
  // Sample mean of N iid N(0, R_ii): sd sqrt(R_ii / N); 6-sigma band.
  CHECK(std::abs(mean(0)) <= 6.0 * std::sqrt(R(0, 0) / N));
  CHECK(std::abs(mean(1)) <= 6.0 * std::sqrt(R(1, 1) / N));
  // Second moments about the known mean 0 against R (Wishart variance).
  check_sample_covariance(S, R, N);
}

TEST_CASE("simulator: by default x0 ~ N(0, P) and the filter error stays N(0, P)", "[simulator]") {
  const System sys = stable_system();
  const MatrixXd A = stable_A(), C = stable_C(), P = stable_P();
  const double rbar = (C * P * C.transpose())(0, 0) + stable_R()(0, 0);
  const MatrixXd K = A * P * C.transpose() / rbar;  // K = A P C^T (C P C^T + R)^{-1}

  SECTION("deterministic: the default Sigma0 is P") {
    // Same seed, Sigma0 given explicitly as scipy's P: the same draws, so the
    // same x0 up to the rounding of P and of its square root.
    for (std::uint64_t seed = 1; seed <= 20; ++seed) {
      Sim d(sys, seed), e(sys, seed, P);
      CHECK((d.state() - e.state()).norm() <= 1e-10 * (1.0 + e.state().norm()));
      const VectorXd yd = d.step(), ye = e.step();
      CHECK((yd - ye).norm() <= 1e-10 * (1.0 + ye.norm()));
    }
  }
  SECTION("statistical: sample covariances of x0 and of x_k - x^_k over many seeds") {
    // x^_k is the steady-state predictor x^_{k+1} = A x^_k + K (y_k - C x^_k),
    // x^_0 = 0, with K from scipy's P.  The error e_k = x_k - x^_k obeys
    // e_{k+1} = (A - K C) e_k + w_k - K v_k, so Cov e_{k+1} =
    // (A-KC) P (A-KC)^T + Q + K R K^T = P when Cov e_k = P: the stationary filter.
    const int N = 20000;
    MatrixXd S0 = MatrixXd::Zero(2, 2), S5 = MatrixXd::Zero(2, 2);
    for (int s = 0; s < N; ++s) {
      Sim sim(sys, 1000003ULL + std::uint64_t(s));
      const VectorXd x0 = sim.state();
      S0 += x0 * x0.transpose();
      VectorXd xhat = VectorXd::Zero(2);
      for (int k = 0; k < 5; ++k) {
        const VectorXd y = sim.step();
        // (Written in two statements: GCC 12's -Wuse-after-free misfires on the
        // one-expression form inside Eigen.)
        const VectorXd innovation = y - C * xhat;
        const VectorXd next = A * xhat + K * innovation;
        xhat = next;
      }
      const VectorXd e = sim.state() - xhat;
      S5 += e * e.transpose();
    }
    S0 /= N;
    S5 /= N;
    INFO("x_0 second moment");
    check_sample_covariance(S0, P, N);
    INFO("e_5 second moment");
    check_sample_covariance(S5, P, N);
  }
}

TEST_CASE("simulator: step(u) adds B u_k exactly", "[simulator]") {
  MatrixXd A(2, 2), B(2, 2), C(1, 2);
  A << 0.9, 0.2, -0.1, 0.8;
  B << 1, 0.5, 0, -2;
  C << 1, 1;
  const double r = 1e-14;
  const System sys(A, B, C, MatrixXd::Zero(2, 2), MatrixXd::Constant(1, 1, r));
  Sim sim(sys, 3, MatrixXd::Zero(2, 2));
  VectorXd x = VectorXd::Zero(2);
  CHECK(sim.state() == x);
  for (int k = 0; k < 50; ++k) {
    INFO("k = " << k);
    const Eigen::Vector2d u(std::sin(0.3 * k), std::cos(0.7 * k) - 0.5);
    const VectorXd xk = sim.state();
    const VectorXd y = sim.step(u);
    // One step from the simulator's own state: x_{k+1} = A x_k + B u_k (Q = 0).
    const VectorXd one_step = A * xk + B * u;
    CHECK((sim.state() - one_step).norm() <= 1e-14 * (1.0 + one_step.norm()));
    // The whole recursion, run here from x_0 = 0.
    x = A * x + B * u;
    CHECK((sim.state() - x).norm() <= 1e-12 * (1.0 + x.norm()));
    // y_k = C x_k + v_k with |v_k| <= 7 sqrt(r).
    CHECK(std::abs(y(0) - (C * xk)(0)) <= 7.0 * std::sqrt(r) + 1e-14 * (1.0 + xk.norm()));
  }
  CHECK(sim.time() == 50);
}

TEST_CASE("simulator: step_into overloads give the same numbers as step()", "[simulator]") {
  MatrixXd A(2, 2), B(2, 1), C(2, 2);
  A << 0.7, 0.2, 0.1, 0.6;
  B << 1, -1;
  C << 1, 0, 0.5, 1;
  const System sys(A, B, C, stable_Q(), 0.3 * MatrixXd::Identity(2, 2));
  Sim s1(sys, 9), s2(sys, 9), s3(sys, 9);
  MatrixXd Y(2, 40);
  VectorXd y2(2);
  for (int k = 0; k < 40; ++k) {
    const VectorXd u = VectorXd::Constant(1, 0.1 * k);
    const VectorXd y1 = (k % 2 == 0) ? s1.step() : s1.step(u);
    if (k % 2 == 0) {
      s2.step_into(y2);
      s3.step_into(Y.col(k));
    } else {
      s2.step_into(y2, u);
      s3.step_into(Y.col(k), u);
    }
    REQUIRE(y1 == y2);
    REQUIRE(y1 == Y.col(k));
    REQUIRE(s1.state() == s2.state());
    REQUIRE(s1.state() == s3.state());
  }
  CHECK(s1.time() == 40);
  CHECK(s2.time() == 40);
  CHECK(s3.time() == 40);

  // step() on a system with inputs means u_k = 0.
  Sim z1(sys, 4), z2(sys, 4);
  for (int k = 0; k < 10; ++k) {
    REQUIRE(z1.step() == z2.step(VectorXd::Zero(1)));
    REQUIRE(z1.state() == z2.state());
  }

  // A fixed-size simulator of the same system gives the same numbers.
  const LinearSystem<double, 2, 2, 1> sysf(Eigen::Matrix2d(A), Eigen::Vector2d(B), Eigen::Matrix2d(C),
                                           Eigen::Matrix2d(stable_Q()), Eigen::Matrix2d(0.3 * MatrixXd::Identity(2, 2)));
  Simulator<double, 2, 2, 1> f(sysf, 9);
  Sim d(sys, 9);
  for (int k = 0; k < 20; ++k) {
    const Eigen::Matrix<double, 1, 1> u = Eigen::Matrix<double, 1, 1>::Constant(0.05 * k);
    const Eigen::Vector2d yf = f.step(u);
    const VectorXd yd = d.step(u);
    CHECK((yf - yd).norm() <= 1e-12 * (1.0 + yd.norm()));
    CHECK((f.state() - d.state()).norm() <= 1e-12 * (1.0 + d.state().norm()));
  }
}

TEST_CASE("simulator: bad u or y is rejected and changes nothing", "[simulator]") {
  MatrixXd A(2, 2), B(2, 2), C(1, 2);
  A << 0.7, 0.2, 0.1, 0.6;
  B << 1, 0, 0, 1;
  C << 1, 1;
  const System sys(A, B, C, stable_Q(), MatrixXd::Constant(1, 1, 0.5));
  Sim sim(sys, 21), twin(sys, 21);
  sim.step(Eigen::Vector2d(1, 2));
  twin.step(Eigen::Vector2d(1, 2));
  const VectorXd x_before = sim.state();
  const std::size_t t_before = sim.time();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();

  const auto unchanged = [&] {
    CHECK(sim.time() == t_before);
    CHECK(sim.state() == x_before);
  };
  CHECK_THAT(invalid_argument_message([&] { sim.step(VectorXd::Ones(3)); }), Contains("u must have 2 entries"));
  unchanged();
  CHECK_THAT(invalid_argument_message([&] { sim.step(VectorXd::Ones(1)); }), Contains("u must have 2 entries"));
  unchanged();
  CHECK_THAT(invalid_argument_message([&] { sim.step(Eigen::Vector2d(nan, 0)); }), Contains("NaN or infinite"));
  unchanged();
  CHECK_THAT(invalid_argument_message([&] { sim.step(Eigen::Vector2d(0, -inf)); }), Contains("NaN or infinite"));
  unchanged();
  VectorXd y = VectorXd::Constant(1, 123.0);
  CHECK_THAT(invalid_argument_message([&] { sim.step_into(y, VectorXd::Ones(3)); }), Contains("u must have"));
  CHECK(y(0) == 123.0);
  unchanged();
  CHECK_THAT(invalid_argument_message([&] { sim.step_into(y, Eigen::Vector2d(inf, 0)); }), Contains("NaN"));
  CHECK(y(0) == 123.0);
  unchanged();
  VectorXd ybad = VectorXd::Constant(2, 123.0);
  CHECK_THAT(invalid_argument_message([&] { sim.step_into(ybad); }), Contains("y must have 1 entries"));
  CHECK_THAT(invalid_argument_message([&] { sim.step_into(ybad, Eigen::Vector2d(0, 0)); }),
             Contains("y must have 1 entries"));
  CHECK(ybad == VectorXd::Constant(2, 123.0));
  unchanged();
  // No random numbers were consumed either: the next step equals the twin's.
  const Eigen::Vector2d u(0.5, -0.25);
  CHECK(sim.step(u) == twin.step(u));
  CHECK(sim.state() == twin.state());
  CHECK(sim.time() == t_before + 1);

  // An autonomous system takes no input: a size-0 u is u = 0, size 1 is wrong.
  const System aut(A, C, stable_Q(), MatrixXd::Constant(1, 1, 0.5));
  Sim a1(aut, 2), a2(aut, 2);
  CHECK(a1.step(VectorXd(0)) == a2.step());
  CHECK_THAT(invalid_argument_message([&] { a1.step(VectorXd::Ones(1)); }), Contains("u must have 0 entries"));
  CHECK(a1.time() == 1);
}

TEST_CASE("simulator: Sigma0 must be an n x n finite symmetric PSD matrix", "[simulator]") {
  const System sys = stable_system();
  CHECK_THAT(invalid_argument_message([&] { Sim(sys, 1, MatrixXd::Identity(3, 3)); }), Contains("Sigma0 must be 2x2"));
  CHECK_THAT(invalid_argument_message([&] { Sim(sys, 1, MatrixXd::Identity(2, 1)); }), Contains("Sigma0 must be 2x2"));
  MatrixXd S(2, 2);
  S << 1, 2, 2, 1;  // eigenvalues 3, -1
  CHECK_THAT(invalid_argument_message([&] { Sim(sys, 1, S); }), Contains("Sigma0 must be positive semidefinite"));
  S << 1, 0.5, 0.4, 1;
  CHECK_THAT(invalid_argument_message([&] { Sim(sys, 1, S); }), Contains("Sigma0 must be symmetric"));
  S << 1, 0, 0, std::numeric_limits<double>::quiet_NaN();
  CHECK_THAT(invalid_argument_message([&] { Sim(sys, 1, S); }), Contains("Sigma0 has a NaN"));
  // PSD but singular is fine (x0 on a line), and so is zero.
  S << 1, 1, 1, 1;
  CHECK_NOTHROW(Sim(sys, 1, S));
  CHECK_NOTHROW(Sim(sys, 1, MatrixXd::Zero(2, 2)));
}

TEST_CASE("simulator: default Sigma0 needs a stabilizing filter DARE", "[simulator]") {
  // A = diag(1.5, 0.5), C = [0 1]: the unstable mode is unobservable, so the
  // filter DARE (A^T, C^T) is not stabilizable and there is no P.
  MatrixXd A(2, 2), C(1, 2);
  A << 1.5, 0, 0, 0.5;
  C << 0, 1;
  const System sys(A, C, MatrixXd::Identity(2, 2), MatrixXd::Identity(1, 1));
  try {
    Sim s(sys, 1);
    FAIL("expected DareError");
  } catch (const onlinekf::DareError& e) {
    CHECK(e.reason() == onlinekf::DareFailure::NotStabilizable);
  }
  // An explicit Sigma0 does not need the DARE.
  CHECK_NOTHROW(Sim(sys, 1, MatrixXd::Identity(2, 2)));
}

TEST_CASE("simulator: float / double / fixed-size simulators give the same draws", "[simulator][instantiation]") {
  // Same seed, same NormalGenerator stream: the float simulation differs from
  // the double one only by rounding over a few steps, the fixed-size one not
  // at all beyond rounding.
  Simulator<double> d(onlinekf_test::paper_system_sized<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>(), 7);
  Simulator<float> f(onlinekf_test::paper_system_sized<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>(), 7);
  Simulator<double, 3, 1, 1> x(onlinekf_test::paper_system_sized<double, 3, 1, 1>(), 7);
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
