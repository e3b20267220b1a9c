// Tests of SteadyStateKalmanFilter (onlinekf/kalman_filter.hpp), including
// predict_ahead() (the f-step oracle of Section VI) and its state files.
//
// Expected values come from scipy (the one-line commands are quoted next to
// each literal), from identities of the paper (eq. 6, eq. 23), from a Riccati
// iteration and a Lyapunov iteration written here, and from statistics of long
// seeded simulations with tolerances derived from the variance of the
// statistic (derivations next to each check).

#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/serialization.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "reference.hpp"
#include "support.hpp"

// Every member compiles for float, double and fixed sizes (n = 3, m = 1,
// q = 1: the paper's system with an input; n = 2, m = 2, no inputs; fixed n
// with dynamic m and q).
template class onlinekf::SteadyStateKalmanFilter<float>;
template class onlinekf::SteadyStateKalmanFilter<double>;
template class onlinekf::SteadyStateKalmanFilter<double, 3, 1, 1>;
template class onlinekf::SteadyStateKalmanFilter<float, 3, 1, 1>;
template class onlinekf::SteadyStateKalmanFilter<double, 2, 2, 0>;
template class onlinekf::SteadyStateKalmanFilter<double, 3, Eigen::Dynamic, Eigen::Dynamic>;

namespace {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using Filter = onlinekf::SteadyStateKalmanFilter<double>;
using System = onlinekf::LinearSystem<double>;
using onlinekf_test::close_entries;
using onlinekf_test::lyapunov_iterate;
using onlinekf_test::spectral_radius_of;

// The two systems of this file: the paper's (Section V,
// onlinekf/example_systems.hpp) and a stable two-output one with correlated
// noises (support.hpp); their scipy DARE solutions are in support.hpp.
System paper() { return onlinekf::paper_system<double>(); }
System two_output() { return onlinekf_test::correlated_two_output_system(); }

// scipy's P, K, R_bar and rho(A - K C) of the two systems.
const onlinekf_test::ScipyFilter paper_lit = onlinekf_test::paper_scipy();
const onlinekf_test::ScipyFilter two_lit = onlinekf_test::two_output_scipy();

// Input matrix for the tests with inputs (any full-rank B; it does not enter the DARE).
Mat two_output_B() {
  Mat B(3, 2);
  B << 1, 0, 0.5, 1, 0, -1;
  return B;
}

// two_output() driven through two_output_B().
System two_output_with_inputs() {
  const System s = two_output();
  return System(s.A(), two_output_B(), s.C(), s.Q(), s.R());
}

// Riccati iteration P <- A P A^T + Q - A P C^T (C P C^T + R)^{-1} C P A^T from
// P = 0 (the time-varying Kalman filter); converges to the stabilizing DARE
// solution for a detectable / stabilizable model.
Mat riccati_iterate(const Mat& A, const Mat& C, const Mat& Q, const Mat& R) {
  Mat P = Mat::Zero(A.rows(), A.cols());
  for (int it = 0; it < 100000; ++it) {
    const Mat S = C * P * C.transpose() + R;
    const Mat APC = A * P * C.transpose();
    Mat Pn = A * P * A.transpose() + Q - APC * S.ldlt().solve(APC.transpose());
    Pn = 0.5 * (Pn + Pn.transpose());
    const double change = (Pn - P).norm();
    P = Pn;
    if (change <= 1e-14 * P.norm()) return P;
  }
  FAIL("riccati_iterate did not converge");
  return P;
}

// The checks of P, K, R_bar, rho and eq. (6) shared by both systems.
void check_solution(const Filter& f, const Mat& A, const Mat& C, const Mat& Q, const Mat& R, const Mat& P_lit,
                       const Mat& K_lit, const Mat& Rb_lit, double rho_lit) {
  // scipy's solve_discrete_are is accurate to ~1e-14 relative here; 1e-10
  // leaves room for both solvers' rounding without hiding a real error.
  CHECK(close_entries(f.error_covariance(), P_lit, 1e-10));
  CHECK(close_entries(f.gain(), K_lit, 1e-10));
  CHECK(close_entries(f.innovation_covariance(), Rb_lit, 1e-10));
  CHECK(f.closed_loop_spectral_radius() == Approx(rho_lit).epsilon(1e-9));
  CHECK(close_entries(f.closed_loop_matrix(), Mat(A - K_lit * C), 1e-10));
  // Second algorithm: the Riccati recursion of the time-varying filter.
  CHECK(close_entries(f.error_covariance(), riccati_iterate(A, C, Q, R), 1e-9));
  // Eq. (6): P = (A - K C) P (A - K C)^T + Q + K R K^T, with the library's P
  // and K (an identity independent of how P was computed).
  const Mat& P = f.error_covariance();
  const Mat& K = f.gain();
  const Mat F = A - K * C;
  const Mat res = P - (F * P * F.transpose() + Q + K * R * K.transpose());
  CHECK(res.norm() <= 1e-11 * P.norm());
  // Eq. (23) with the library's P, and K = A P C^T R_bar^{-1}.
  CHECK(close_entries(f.innovation_covariance(), Mat(C * P * C.transpose() + R), 1e-12));
  CHECK(close_entries(K, Mat(A * P * C.transpose() * f.innovation_covariance().inverse()), 1e-12));
  // P is symmetric.
  CHECK((P - P.transpose()).norm() <= 1e-14 * P.norm());
  // An independent spectral radius of the library's closed loop.
  CHECK(spectral_radius_of(F) == Approx(rho_lit).epsilon(1e-9));
}

// ---------------------------------------------------------------------------
// Innovation statistics.
// ---------------------------------------------------------------------------
// Runs the filter on a seeded simulation (Sigma0 = P by default, so the filter
// is in steady state from k = 0 and e_k ~ iid N(0, R_bar) exactly) and checks
//  * sample mean: mean_i has sd sqrt(Rbar_ii / N);
//  * sample covariance S = (1/N) sum e e^T (known zero mean): for iid
//    Gaussians Var(S_ii) = 2 Rbar_ii^2 / N, Var(S_ij) = (Rbar_ij^2 + Rbar_ii Rbar_jj) / N;
//  * whiteness: with e~ = L^{-1} e (L the Cholesky factor of the scipy R_bar)
//    iid N(0, I), each entry of (1/N) sum_k e~_k e~_{k-l}^T, l >= 1, is a sum
//    of N - l uncorrelated unit-variance products, so its sd is <= 1/sqrt(N).
// Every check uses a 5 sigma band: two-sided Gaussian tail 5.7e-7 each; with
// at most 2 + 3 + 5*4 = 25 checks per system the family-wise false-alarm
// probability is below 1.5e-5 (union bound), and the seed is fixed anyway.
void check_innovations(const System& sys, const Mat& Rb_lit, std::uint64_t seed, long N) {
  const Eigen::Index m = sys.m();
  Filter f(sys);
  onlinekf::Simulator<double> sim(sys, seed);
  Mat E(m, N);
  for (long k = 0; k < N; ++k) {
    const Vec y = sim.step();
    E.col(k) = y - f.predict();
    f.update(y);
  }
  REQUIRE(f.n_observed() == static_cast<std::size_t>(N));
  const double dN = static_cast<double>(N);
  const double z = 5.0;
  const Vec mean = E.rowwise().sum() / dN;
  for (Eigen::Index i = 0; i < m; ++i) {
    INFO("mean of innovation component " << i << " = " << mean(i));
    CHECK(std::abs(mean(i)) <= z * std::sqrt(Rb_lit(i, i) / dN));
  }
  const Mat S = E * E.transpose() / dN;
  for (Eigen::Index i = 0; i < m; ++i)
    for (Eigen::Index j = i; j < m; ++j) {
      const double var = (i == j) ? 2.0 * Rb_lit(i, i) * Rb_lit(i, i) / dN
                                  : (Rb_lit(i, j) * Rb_lit(i, j) + Rb_lit(i, i) * Rb_lit(j, j)) / dN;
      INFO("S(" << i << "," << j << ") = " << S(i, j) << ", R_bar = " << Rb_lit(i, j));
      CHECK(std::abs(S(i, j) - Rb_lit(i, j)) <= z * std::sqrt(var));
    }
  const Mat L = Eigen::LLT<Mat>(Rb_lit).matrixL();
  const Mat W = L.triangularView<Eigen::Lower>().solve(E);
  for (long l = 1; l <= 5; ++l) {
    const Mat Rl = W.rightCols(N - l) * W.leftCols(N - l).transpose() / dN;
    for (Eigen::Index i = 0; i < m; ++i)
      for (Eigen::Index j = 0; j < m; ++j) {
        INFO("lag " << l << " whitened autocorrelation (" << i << "," << j << ") = " << Rl(i, j));
        CHECK(std::abs(Rl(i, j)) <= z / std::sqrt(dN));
      }
  }
}

// ---------------------------------------------------------------------------
// Kalman vs a perturbed gain K'.
// ---------------------------------------------------------------------------
// Errors eps = x - x^ (gain K) and eps' = x - x' (gain K') obey
//   eps_{k+1} = (A - K C) eps_k + w_k - K v_k,  and the same with K'.
// The joint xi = (eps, eps') is a stable Gaussian AR(1) process
//   xi_{k+1} = FF xi_k + [I; I] w_k - [K; K'] v_k,  FF = diag(A - KC, A - K'C),
// whose stationary covariance X solves X = FF X FF^T + [I;I] Q [I I] + [K;K'] R [K^T K'^T]
// (diagonal blocks: P and Sigma' of Sigma' = F' Sigma' F'^T + Q + K' R K'^T).
// The prediction errors z = (C eps + v, C eps' + v) have autocovariance
//   Gamma(0) = CC X CC^T + [I;I] R [I I],
//   Gamma(l) = CC FF^{l-1} (FF X CC^T - [K;K'] R [I I])  for l >= 1.
// A quadratic form q_k = z_k^T D z_k of a zero-mean Gaussian process has
// Cov(q_{k+l}, q_k) = 2 tr(D Gamma(l) D Gamma(l)^T), so the sample mean of q
// over N steps has variance ~ (1/N) [c(0) + 2 sum_{l>=1} c(l)] (error O(1/N^2)).
// D = diag(-I, I) gives the difference of squared errors, whose mean is the
// excess tr(C (Sigma' - P) C^T); D = diag(I, 0) and diag(0, I) give each MSE.
struct GainTheory {
  double mse_kalman, sd_kalman;  // tr(C P C^T + R), sd of its sample mean
  double mse_other, sd_other;    // tr(C Sigma' C^T + R), sd of its sample mean
  double excess, sd_excess;      // tr(C (Sigma' - P) C^T), sd of the sample mean difference
};

GainTheory gain_theory(const Mat& A, const Mat& C, const Mat& Q, const Mat& R, const Mat& K, const Mat& Kp,
                            long N) {
  const Eigen::Index n = A.rows(), m = C.rows();
  Mat FF = Mat::Zero(2 * n, 2 * n);
  FF.topLeftCorner(n, n) = A - K * C;
  FF.bottomRightCorner(n, n) = A - Kp * C;
  Mat II(2 * n, n);
  II << Mat::Identity(n, n), Mat::Identity(n, n);
  Mat KK(2 * n, m);
  KK << K, Kp;
  Mat Im(2 * m, m);
  Im << Mat::Identity(m, m), Mat::Identity(m, m);
  Mat CC = Mat::Zero(2 * m, 2 * n);
  CC.topLeftCorner(m, n) = C;
  CC.bottomRightCorner(m, n) = C;
  const Mat X = lyapunov_iterate(FF, II * Q * II.transpose() + KK * R * KK.transpose());
  const Mat G0 = CC * X * CC.transpose() + Im * R * Im.transpose();
  const Mat M = FF * X * CC.transpose() - KK * R * Im.transpose();
  Mat Da = Mat::Zero(2 * m, 2 * m), Db = Mat::Zero(2 * m, 2 * m), Dd = Mat::Zero(2 * m, 2 * m);
  Da.topLeftCorner(m, m).setIdentity();
  Db.bottomRightCorner(m, m).setIdentity();
  Dd = Db - Da;
  auto c = [](const Mat& D, const Mat& G) { return 2.0 * (D * G * D * G.transpose()).trace(); };
  double la = c(Da, G0), lb = c(Db, G0), ld = c(Dd, G0);
  Mat Fl = Mat::Identity(2 * n, 2 * n);  // FF^{l-1}
  for (int l = 1; l < 100000 && Fl.norm() > 1e-20; ++l) {
    const Mat G = CC * Fl * M;
    la += 2.0 * c(Da, G);
    lb += 2.0 * c(Db, G);
    ld += 2.0 * c(Dd, G);
    Fl = Fl * FF;
  }
  const double dN = static_cast<double>(N);
  GainTheory t;
  t.mse_kalman = (Da * G0).trace();
  t.mse_other = (Db * G0).trace();
  t.excess = (Dd * G0).trace();
  t.sd_kalman = std::sqrt(la / dN);
  t.sd_other = std::sqrt(lb / dN);
  t.sd_excess = std::sqrt(ld / dN);
  return t;
}

// Simulates N_burn + N steps; the Kalman prediction comes from the library,
// the K' prediction from a loop written here; scores the last N steps.
void check_perturbed_gain(const System& sys, const Mat& K_lit, const Mat& P_lit, const Mat& Kp, std::uint64_t seed,
                             long N) {
  const Mat& A = sys.A();
  const Mat& C = sys.C();
  const double rho_p = spectral_radius_of(A - Kp * C);
  INFO("rho(A - K'C) = " << rho_p);
  REQUIRE(rho_p < 1.0);
  const GainTheory t = gain_theory(A, C, sys.Q(), sys.R(), K_lit, Kp, N);
  // Sanity of the theory: the Kalman block of the joint Lyapunov solution is
  // P (eq. 6), and the K' MSE equals tr(C Sigma' C^T + R) with Sigma' from the
  // single-block Lyapunov iteration.
  const Mat Fp = A - Kp * C;
  const Mat Sigma_p = lyapunov_iterate(Fp, sys.Q() + Kp * sys.R() * Kp.transpose());
  CHECK(t.mse_kalman == Approx((C * P_lit * C.transpose() + sys.R()).trace()).epsilon(1e-9));
  CHECK(t.mse_other == Approx((C * Sigma_p * C.transpose() + sys.R()).trace()).epsilon(1e-9));
  INFO("theory: Kalman MSE " << t.mse_kalman << " (sd " << t.sd_kalman << "), K' MSE " << t.mse_other << " (sd "
                             << t.sd_other << "), excess " << t.excess << " (sd " << t.sd_excess << ")");
  // Design check: the expected excess is many standard errors, so that the
  // comparison below is meaningful.
  REQUIRE(t.excess >= 10.0 * t.sd_excess);

  Filter f(sys);
  onlinekf::Simulator<double> sim(sys, seed);
  Vec xp = Vec::Zero(A.rows());
  const long burn = 1000;  // rho(A - K'C)^(2*1000) is far below rounding
  double sum_k = 0, sum_p = 0;
  for (long k = 0; k < burn + N; ++k) {
    const Vec y = sim.step();
    const Vec ek = y - f.predict();
    const Vec ep = y - C * xp;
    if (k >= burn) {
      sum_k += ek.squaredNorm();
      sum_p += ep.squaredNorm();
    }
    f.update(y);
    xp = A * xp + Kp * ep;
  }
  const double dN = static_cast<double>(N);
  const double mse_k = sum_k / dN, mse_p = sum_p / dN;
  INFO("empirical: Kalman MSE " << mse_k << ", K' MSE " << mse_p << ", excess " << mse_p - mse_k);
  // 5 sigma bands (3 checks per configuration, 4 configurations: family-wise
  // false-alarm probability < 12 * 5.7e-7).
  CHECK(std::abs(mse_k - t.mse_kalman) <= 5.0 * t.sd_kalman);
  CHECK(std::abs(mse_p - t.mse_other) <= 5.0 * t.sd_other);
  CHECK(std::abs((mse_p - mse_k) - t.excess) <= 5.0 * t.sd_excess);
  // The claim: the Kalman filter's MSE is smaller by more than the noise.
  CHECK(mse_p - mse_k > 5.0 * t.sd_excess);
}

// Deterministic perturbation: entries uniform in [-a, a], from mt19937_64
// (whose output the standard fixes) mapped by hand to [0, 1).
Mat random_perturbation(Eigen::Index rows, Eigen::Index cols, double a, std::uint64_t seed) {
  std::mt19937_64 eng(seed);
  Mat D(rows, cols);
  for (Eigen::Index i = 0; i < rows; ++i)
    for (Eigen::Index j = 0; j < cols; ++j) {
      const double u = static_cast<double>(eng() >> 11) * 0x1.0p-53;
      D(i, j) = a * (2.0 * u - 1.0);
    }
  return D;
}

}  // namespace

// ===========================================================================

TEST_CASE("kalman_filter: paper system P, K, R_bar, rho(A-KC) match scipy and eq. (6)", "[kalman_filter]") {
  const System sys = paper();
  const Filter f(sys);
  check_solution(f, sys.A(), sys.C(), sys.Q(), sys.R(), paper_lit.P, paper_lit.K, paper_lit.Rbar, paper_lit.rho);
  CHECK(f.n_observed() == 0);
  CHECK(f.state().size() == 3);
  CHECK(f.state().isZero(0.0));
  CHECK(f.system().A() == paper().A());
}

TEST_CASE("kalman_filter: two-output stable system P, K, R_bar, rho(A-KC) match scipy and eq. (6)",
          "[kalman_filter]") {
  const System sys = two_output();
  const Filter f(sys);
  check_solution(f, sys.A(), sys.C(), sys.Q(), sys.R(), two_lit.P, two_lit.K, two_lit.Rbar, two_lit.rho);
  // B does not enter the DARE: the same filter with inputs.
  const System sysB = two_output_with_inputs();
  const Filter fB(sysB);
  CHECK(close_entries(fB.error_covariance(), two_lit.P, 1e-10));
  CHECK(close_entries(fB.gain(), two_lit.K, 1e-10));
}

TEST_CASE("kalman_filter: innovations of the paper system are white with covariance R_bar", "[kalman_filter][stat]") {
  const System sys = paper();
  check_innovations(sys, paper_lit.Rbar, 20240611u, 200000);
}

TEST_CASE("kalman_filter: innovations of the two-output system are white with covariance R_bar",
          "[kalman_filter][stat]") {
  const System sys = two_output();
  check_innovations(sys, two_lit.Rbar, 777u, 200000);
}

TEST_CASE("kalman_filter: Kalman gain beats K' = 1.2 K and K' = K + random perturbation", "[kalman_filter][stat]") {
  const long N = 200000;
  SECTION("paper system, K' = 1.2 K") {
    const System sys = paper();
    check_perturbed_gain(sys, paper_lit.K, paper_lit.P, 1.2 * paper_lit.K, 11u, N);
  }
  SECTION("paper system, K' = K + uniform[-0.15, 0.15] perturbation") {
    const System sys = paper();
    const Mat Kp = paper_lit.K + random_perturbation(3, 1, 0.15, 5u);
    check_perturbed_gain(sys, paper_lit.K, paper_lit.P, Kp, 12u, N);
  }
  SECTION("two-output system, K' = 1.2 K") {
    const System sys = two_output();
    check_perturbed_gain(sys, two_lit.K, two_lit.P, 1.2 * two_lit.K, 13u, N);
  }
  SECTION("two-output system, K' = K + uniform[-0.1, 0.1] perturbation") {
    const System sys = two_output();
    const Mat Kp = two_lit.K + random_perturbation(3, 2, 0.1, 6u);
    check_perturbed_gain(sys, two_lit.K, two_lit.P, Kp, 14u, N);
  }
}

TEST_CASE("kalman_filter: update follows x^_{k+1} = A x^_k + K (y_k - C x^_k)", "[kalman_filter]") {
  const System sys = two_output();
  Filter f(sys);
  onlinekf::Simulator<double> sim(sys, 3u);
  const Mat A = sys.A(), C = sys.C(), K = two_lit.K;
  Vec x = Vec::Zero(3);
  for (int k = 0; k < 200; ++k) {
    const Vec y = sim.step();
    CHECK(close_entries(f.predict(), Vec(C * x), 1e-10));
    f.update(y);
    x = A * x + K * (y - C * x);
    CHECK(close_entries(f.state(), x, 1e-10));
    CHECK(f.n_observed() == static_cast<std::size_t>(k + 1));
  }
  f.reset();
  CHECK(f.n_observed() == 0);
  CHECK(f.state().isZero(0.0));
}

TEST_CASE("kalman_filter: update(y, u) follows x^_{k+1} = A x^ + B u + K e", "[kalman_filter]") {
  const System sys = two_output_with_inputs();
  Filter f(sys);
  Filter f0(sys);  // update(y) must equal update(y, 0)
  Filter fz(sys);
  onlinekf::Simulator<double> sim(sys, 4u);
  const Mat A = sys.A(), B = sys.B(), C = sys.C(), K = two_lit.K;
  Vec x = Vec::Zero(3);
  for (int k = 0; k < 300; ++k) {
    Vec u(2);
    u << std::sin(0.1 * k), 2.0 * std::cos(0.07 * k);
    const Vec y = sim.step(u);
    const Vec e = y - C * x;
    CHECK(close_entries(f.predict(), Vec(C * x), 1e-10));
    f.update(y, u);
    x = A * x + B * u + K * e;
    CHECK(close_entries(f.state(), x, 1e-10));
    f0.update(y);
    fz.update(y, Vec::Zero(2));
    CHECK(close_entries(f0.state(), fz.state(), 1e-13));
  }
  CHECK(f.n_observed() == 300);
  // A filter that ignores the inputs ends elsewhere (B u is O(1) per step),
  // so the input path above was really exercised.
  CHECK((f.state() - f0.state()).norm() > 0.1);
}

TEST_CASE("kalman_filter: invalid y or u throws std::invalid_argument and changes nothing", "[kalman_filter]") {
  const System sys = two_output_with_inputs();
  Filter f(sys);
  onlinekf::Simulator<double> sim(sys, 9u);
  for (int k = 0; k < 10; ++k) f.update(sim.step());
  const Vec x_before = f.state();
  const std::size_t k_before = f.n_observed();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const Vec good_u = Vec::Ones(2);
  const Vec good_y = Vec::Ones(2);
  auto unchanged = [&] {
    CHECK(f.state() == x_before);
    CHECK(f.n_observed() == k_before);
  };
  CHECK_THROWS_AS(f.update(Vec::Ones(3)), std::invalid_argument);
  unchanged();
  CHECK_THROWS_AS(f.update(Vec::Ones(1)), std::invalid_argument);
  unchanged();
  CHECK_THROWS_AS(f.update(Vec(0)), std::invalid_argument);
  unchanged();
  Vec ynan(2);
  ynan << 1.0, nan;
  CHECK_THROWS_AS(f.update(ynan), std::invalid_argument);
  unchanged();
  Vec yinf(2);
  yinf << -inf, 0.0;
  CHECK_THROWS_AS(f.update(yinf), std::invalid_argument);
  unchanged();
  // Two-argument form: bad y, bad u size, non-finite u.
  CHECK_THROWS_AS(f.update(ynan, good_u), std::invalid_argument);
  unchanged();
  CHECK_THROWS_AS(f.update(Vec::Ones(3), good_u), std::invalid_argument);
  unchanged();
  CHECK_THROWS_AS(f.update(good_y, Vec::Ones(3)), std::invalid_argument);
  unchanged();
  Vec unan(2);
  unan << nan, 1.0;
  CHECK_THROWS_AS(f.update(good_y, unan), std::invalid_argument);
  unchanged();
  Vec uinf(2);
  uinf << 0.0, inf;
  CHECK_THROWS_AS(f.update(good_y, uinf), std::invalid_argument);
  unchanged();
  // predict(out) with a wrong-size out.
  Vec out3(3);
  CHECK_THROWS_AS(f.predict(out3), std::invalid_argument);
  unchanged();
  // A valid update still works afterwards.
  f.update(good_y, good_u);
  CHECK(f.n_observed() == k_before + 1);
  const Vec expect = sys.A() * x_before + sys.B() * good_u + two_lit.K * (good_y - sys.C() * x_before);
  CHECK(close_entries(f.state(), expect, 1e-10));
}

TEST_CASE("kalman_filter: predict(out) equals predict()", "[kalman_filter]") {
  const System sys = two_output();
  Filter f(sys);
  onlinekf::Simulator<double> sim(sys, 21u);
  Vec out(2);
  Eigen::MatrixXd buf = Eigen::MatrixXd::Zero(2, 3);  // write into a column block too
  for (int k = 0; k < 50; ++k) {
    f.update(sim.step());
    f.predict(out);
    CHECK(out == f.predict());
    f.predict(buf.col(1));
    CHECK(Vec(buf.col(1)) == f.predict());
    CHECK(buf.col(0).isZero(0.0));
    CHECK(buf.col(2).isZero(0.0));
    CHECK(close_entries(out, Vec(sys.C() * f.state()), 1e-14));
  }
}

TEST_CASE("kalman_filter: float instantiation matches the scipy solution", "[kalman_filter]") {
  using Vf = Eigen::VectorXf;
  // The float systems hold the float roundings of the same literals.
  const onlinekf::LinearSystem<float> sys = onlinekf_test::correlated_two_output_system<float>();
  const System two = two_output();
  onlinekf::SteadyStateKalmanFilter<float> f(sys);
  // float eps = 1.2e-7; the DARE here is well conditioned (rho(A-KC) = 0.37),
  // so 1e-5 (~100 eps) bounds the rounding of the float solve.
  CHECK(close_entries(f.error_covariance(), two_lit.P, 1e-5));
  CHECK(close_entries(f.gain(), two_lit.K, 1e-5));
  CHECK(close_entries(f.innovation_covariance(), two_lit.Rbar, 1e-5));
  CHECK(static_cast<double>(f.closed_loop_spectral_radius()) == Approx(two_lit.rho).epsilon(1e-5));
  // Paper system (marginally stable) in float: P has entries up to 14 and the
  // DARE is less well conditioned; 1e-4 is ~1000 float eps.
  const onlinekf::LinearSystem<float> sysp = onlinekf::paper_system<float>();
  onlinekf::SteadyStateKalmanFilter<float> fp(sysp);
  CHECK(close_entries(fp.error_covariance(), paper_lit.P, 1e-4));
  CHECK(close_entries(fp.gain(), paper_lit.K, 1e-4));
  // The float update follows the recursion computed in double with the float gain.
  Vf y(2);
  Vec x = Vec::Zero(3);
  const Mat Kd = f.gain().cast<double>();
  for (int k = 0; k < 20; ++k) {
    y << static_cast<float>(std::sin(0.3 * k)), static_cast<float>(std::cos(0.2 * k));
    CHECK(close_entries(f.predict().cast<double>(), Vec(two.C() * x), 1e-5));
    f.update(y);
    x = two.A() * x + Kd * (y.cast<double>() - two.C() * x);
    CHECK(close_entries(f.state().cast<double>(), x, 1e-5));
  }
}

TEST_CASE("kalman_filter: fixed-size instantiations match the dynamic filter", "[kalman_filter]") {
  using M3 = Eigen::Matrix3d;
  SECTION("SteadyStateKalmanFilter<double, 3, 1> (U defaulted)") {
    const M3 A = paper().A();
    const Eigen::Matrix<double, 1, 3> C = paper().C();
    const Eigen::Matrix<double, 1, 1> R = paper().R();
    const M3 Q = paper().Q();
    const onlinekf::LinearSystem<double, 3, 1> sys(A, C, Q, R);
    onlinekf::SteadyStateKalmanFilter<double, 3, 1> f(sys);
    CHECK(close_entries(f.error_covariance(), paper_lit.P, 1e-10));
    CHECK(close_entries(f.gain(), paper_lit.K, 1e-10));
    CHECK(close_entries(f.innovation_covariance(), paper_lit.Rbar, 1e-10));
    CHECK(f.closed_loop_spectral_radius() == Approx(paper_lit.rho).epsilon(1e-9));
    onlinekf::Simulator<double, 3, 1> sim(sys, 5u);
    Eigen::Vector3d x = Eigen::Vector3d::Zero();
    Eigen::Matrix<double, 1, 1> out;
    for (int k = 0; k < 100; ++k) {
      const Eigen::Matrix<double, 1, 1> y = sim.step();
      f.predict(out);
      CHECK(close_entries(out, C * x, 1e-10));
      f.update(y);
      x = A * x + paper_lit.K * (y - C * x);
      CHECK(close_entries(f.state(), x, 1e-9));
    }
  }
  SECTION("SteadyStateKalmanFilter<double, 3, 1, 0> (no inputs)") {
    const M3 A = paper().A(), Q = paper().Q();
    const Eigen::Matrix<double, 1, 3> C = paper().C();
    const Eigen::Matrix<double, 1, 1> R = paper().R();
    const onlinekf::LinearSystem<double, 3, 1, 0> sys(A, C, Q, R);
    onlinekf::SteadyStateKalmanFilter<double, 3, 1, 0> f(sys);
    CHECK(sys.q() == 0);
    CHECK(close_entries(f.error_covariance(), paper_lit.P, 1e-10));
    CHECK(close_entries(f.gain(), paper_lit.K, 1e-10));
  }
  SECTION("SteadyStateKalmanFilter<double, 3, 2, 2> (with inputs)") {
    const M3 A = two_output().A(), Q = two_output().Q();
    const Eigen::Matrix<double, 3, 2> B = two_output_B();
    const Eigen::Matrix<double, 2, 3> C = two_output().C();
    const Eigen::Matrix2d R = two_output().R();
    const onlinekf::LinearSystem<double, 3, 2, 2> sys(A, B, C, Q, R);
    onlinekf::SteadyStateKalmanFilter<double, 3, 2, 2> f(sys);
    CHECK(close_entries(f.error_covariance(), two_lit.P, 1e-10));
    CHECK(close_entries(f.gain(), two_lit.K, 1e-10));
    Eigen::Vector3d x = Eigen::Vector3d::Zero();
    for (int k = 0; k < 50; ++k) {
      const Eigen::Vector2d y(std::sin(0.5 * k), std::cos(0.3 * k));
      const Eigen::Vector2d u(1.0, -0.5 * k / 50.0);
      f.update(y, u);
      x = A * x + B * u + two_lit.K * (y - C * x);
      CHECK(close_entries(f.state(), x, 1e-10));
    }
    CHECK_THROWS_AS(f.update(Eigen::Vector2d(std::numeric_limits<double>::quiet_NaN(), 0.0), Eigen::Vector2d(0, 0)),
                    std::invalid_argument);
  }
}

TEST_CASE("kalman_filter: float / double / fixed-size filters of the paper system agree with scipy",
          "[kalman_filter][float]") {
  // python3 -c "import numpy as np, scipy.linalg as sl; A=np.array([[1,1,0],[0,1,1],[0,0,0.9]]);
  //   C=np.array([[1.,0,0]]); P=sl.solve_discrete_are(A.T,C.T,np.eye(3),np.eye(1)); Rb=C@P@C.T+1;
  //   print(A@P@C.T/Rb, Rb)"
  // -> K = [1.79148851, 1.10677565, 0.19855063], R_bar = 10.56241441
  const Eigen::Vector3d K_scipy(1.79148851, 1.10677565, 0.19855063);
  const onlinekf::SteadyStateKalmanFilter<double> d(onlinekf::paper_system<double>());
  const onlinekf::SteadyStateKalmanFilter<float> f(onlinekf::paper_system<float>());
  const onlinekf::SteadyStateKalmanFilter<double, 3, 1, 1> x(onlinekf_test::paper_system_sized<double, 3, 1, 1>());
  // scipy's literals carry 9 significant digits.
  REQUIRE((d.gain() - K_scipy).norm() <= 1e-7);
  REQUIRE((x.gain() - K_scipy).norm() <= 1e-7);
  REQUIRE((f.gain().cast<double>() - K_scipy).norm() <= 1e-3);
  REQUIRE(std::abs(d.innovation_covariance()(0, 0) - 10.56241441) <= 1e-7);
  REQUIRE(std::abs(double(f.innovation_covariance()(0, 0)) - 10.56241441) <= 1e-2);
}

TEST_CASE("kalman_filter: predict_ahead is C A^j x^_k", "[kalman_filter]") {
  const System sys = paper();
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const Mat Y = onlinekf_test::simulate_outputs(sys, 5, 20);
  for (Eigen::Index k = 0; k < Y.cols(); ++k) kf.update(Y.col(k));
  const Mat got = kf.predict_ahead(4);
  REQUIRE(got.cols() == 5);
  Mat Aj = Mat::Identity(3, 3);
  Mat out(1, 5);
  for (int j = 0; j <= 4; ++j) {
    const Vec expected = sys.C() * Aj * kf.state();
    CHECK((got.col(j) - expected).norm() <= 1e-12 * (1.0 + expected.norm()));
    Aj = sys.A() * Aj;
  }
  kf.predict_ahead(out);
  REQUIRE(out == got);  // the allocation-free form computes the same
  CHECK((got.col(0) - kf.predict()).norm() == 0.0);
}

TEST_CASE("kalman_filter: serialize() round-trips and bad files are rejected", "[kalman_filter][persistence]") {
  const System sys = onlinekf::paper_system_with_input<double>();
  const Mat Y = onlinekf_test::simulate_outputs(sys, 4, 60);
  Filter a(sys);
  for (Eigen::Index k = 0; k < 30; ++k) a.update(Y.col(k), Vec::Constant(1, 0.1 * double(k)));
  auto b = Filter::deserialize(a.serialize());
  REQUIRE(b.n_observed() == 30);
  REQUIRE(b.gain() == a.gain());
  for (Eigen::Index k = 30; k < Y.cols(); ++k) {
    REQUIRE(b.predict() == a.predict());
    a.update(Y.col(k));
    b.update(Y.col(k));
  }
  const std::string image = a.serialize();
  for (std::size_t n = 0; n < image.size(); n += 5)
    REQUIRE_THROWS_AS(Filter::deserialize(image.substr(0, n)), onlinekf::StateFormatError);
  CHECK_THROWS_AS(onlinekf::OnlinePredictor<double>::deserialize(image), onlinekf::StateFormatError);
}
