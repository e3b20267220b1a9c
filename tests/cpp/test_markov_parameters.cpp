// Tests of markov_parameters() (onlinekf/markov_parameters.hpp):
//   G_p = [C (A-KC)^{p-1} K, ..., C (A-KC) K, C K]   (eq. 8)
// and the regression y_k = G_p Z_{k,p} + C (A-KC)^p x^_{k-p} + e_k (eq. 9);
// and of input_markov_parameters(), G_p^in = [C (A-KC)^{p-1} B, ..., C B]
// (Section VI, "Prediction with inputs").
//
// Expected values: scipy literals (command quoted), C (A-KC)^j K built here
// from the system matrices and the scipy gain, and the Kalman recursion run
// in a seeded simulation with its state history stored here.

#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/markov_parameters.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "reference.hpp"
#include "support.hpp"

namespace {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using Filter = onlinekf::SteadyStateKalmanFilter<double>;
using System = onlinekf::LinearSystem<double>;

// The two systems of this file: the paper's (Section V,
// onlinekf/example_systems.hpp) and a stable two-output one with correlated
// noises (support.hpp), with scipy's K, R_bar and rho(A - K C) of each.
System paper() { return onlinekf::paper_system<double>(); }
System two_output() { return onlinekf_test::correlated_two_output_system(); }
const onlinekf_test::ScipyFilter paper_lit = onlinekf_test::paper_scipy();
const onlinekf_test::ScipyFilter two_lit = onlinekf_test::two_output_scipy();

// G_3 of the paper system:
// python3 -c "import numpy as np, scipy.linalg as sl; np.set_printoptions(precision=17); A=np.array([[1,1,0],[0,1,1],[0,0,0.9]]); C=np.array([[1.,0,0]]); Q=np.eye(3); R=np.eye(1); P=sl.solve_discrete_are(A.T,C.T,Q,R); K=A@P@C.T@np.linalg.inv(C@P@C.T+R); F=A-K@C; print(repr(np.hstack([C@np.linalg.matrix_power(F,j)@K for j in (2,1,0)])))"
Mat paper_G3() {
  Mat G(1, 3);
  G << -0.4311645290567333, -0.31116692775312726, 1.7914885108489929;
  return G;
}

// G_3 of the two-output system:
// python3 -c "import numpy as np, scipy.linalg as sl; np.set_printoptions(precision=17); A=np.array([[0.8,0.2,0],[-0.1,0.7,0.3],[0,0.1,0.5]]); C=np.array([[1.,0,0],[0,1,1]]); Q=np.array([[1,0.2,0],[0.2,0.5,0.1],[0,0.1,0.3]]); R=np.array([[1,0.3],[0.3,0.5]]); P=sl.solve_discrete_are(A.T,C.T,Q,R); K=A@P@C.T@np.linalg.inv(C@P@C.T+R); F=A-K@C; print(repr(np.hstack([C@np.linalg.matrix_power(F,j)@K for j in (2,1,0)])))"
Mat two_output_G3() {
  Mat G(2, 6);
  G << 0.04109255793107395, 0.03365126927163521, 0.14477180386541255, 0.06386753607011535, 0.47946102208419306,
      0.05611235323000255,  //
      -0.00354640196962987, 0.02757387543951415, -0.02011682468004655, 0.12629279380475228, -0.1054584710779971,
      0.5844274758610334;
  return G;
}

// Hand-built G_p: block i (0-based, from the left) is C F^{p-1-i} K.
Mat hand_G(const Mat& A, const Mat& C, const Mat& K, int p) {
  const Eigen::Index m = C.rows();
  const Mat F = A - K * C;
  Mat G(m, m * p);
  for (int i = 0; i < p; ++i) {
    Mat Fj = Mat::Identity(A.rows(), A.cols());
    for (int j = 0; j < p - 1 - i; ++j) Fj = Fj * F;
    G.middleCols(i * m, m) = C * Fj * K;
  }
  return G;
}

Mat matrix_power(const Mat& F, int p) {
  Mat X = Mat::Identity(F.rows(), F.cols());
  for (int j = 0; j < p; ++j) X = X * F;
  return X;
}

// Runs the filter for N steps on a seeded simulation; stores y_k, e_k (from
// the library's predict()) and x^_k (the library's state before update k).
struct FilterRun {
  std::vector<Vec> y, e, xhat;
};
FilterRun run_filter(const System& sys, std::uint64_t seed, long N) {
  Filter f(sys);
  onlinekf::Simulator<double> sim(sys, seed);
  FilterRun r;
  r.y.reserve(N);
  r.e.reserve(N);
  r.xhat.reserve(N);
  for (long k = 0; k < N; ++k) {
    const Vec y = sim.step();
    r.xhat.push_back(f.state());
    r.e.push_back(y - f.predict());
    r.y.push_back(y);
    f.update(y);
  }
  return r;
}

// Z_{k,p} = [y_{k-p}; ...; y_{k-1}] (eq. 7), oldest first.
Vec regressor(const std::vector<Vec>& y, long k, int p) {
  const Eigen::Index m = y[0].size();
  Vec Z(m * p);
  for (int i = 0; i < p; ++i) Z.segment(i * m, m) = y[static_cast<std::size_t>(k - p + i)];
  return Z;
}

// Eq. (9) at every k in [p, N): y_k - G_p Z_{k,p} - e_k = C F^p x^_{k-p}.
// Rounding: G_p Z is a sum of m p products, so its error is a few eps times
// ||G_p|| ||Z||; 1e-9 relative to ||y_k|| + ||G_p|| ||Z|| + ||e_k|| is far above that.
void check_eq9(const System& sys, const Mat& K_lit, std::uint64_t seed, long N, const std::vector<int>& ps) {
  const FilterRun r = run_filter(sys, seed, N);
  const Filter f(sys);
  const Mat F = sys.A() - K_lit * sys.C();
  for (int p : ps) {
    const Mat G = onlinekf::markov_parameters(f, static_cast<std::size_t>(p));
    const Mat CFp = sys.C() * matrix_power(F, p);
    double worst = 0.0;
    long checked = 0;
    for (long k = p; k < N; ++k) {
      const std::size_t ku = static_cast<std::size_t>(k);
      const Vec Z = regressor(r.y, k, p);
      const Vec lhs = r.y[ku] - G * Z - r.e[ku];
      const Vec rhs = CFp * r.xhat[ku - static_cast<std::size_t>(p)];
      const double scale = r.y[ku].norm() + G.norm() * Z.norm() + r.e[ku].norm();
      worst = std::max(worst, (lhs - rhs).norm() / scale);
      ++checked;
    }
    INFO("p = " << p << ": worst relative eq. (9) residual " << worst << " over " << checked << " steps");
    CHECK(checked == N - p);
    CHECK(worst <= 1e-9);
  }
}

}  // namespace

// ===========================================================================

TEST_CASE("markov_parameters: G_3 matches scipy for both systems", "[markov_parameters]") {
  const Filter fp(paper());
  CHECK(onlinekf_test::close_entries(onlinekf::markov_parameters(fp, 3), paper_G3(), 1e-10));
  const Filter f2(two_output());
  CHECK(onlinekf_test::close_entries(onlinekf::markov_parameters(f2, 3), two_output_G3(), 1e-10));
}

TEST_CASE("markov_parameters: layout matches C (A-KC)^j K built by hand, p = 1..12", "[markov_parameters]") {
  const Filter fp(paper());
  const Filter f2(two_output());
  for (int p = 1; p <= 12; ++p) {
    INFO("p = " << p);
    const Mat Gp = onlinekf::markov_parameters(fp, static_cast<std::size_t>(p));
    CHECK(Gp.rows() == 1);
    CHECK(Gp.cols() == p);
    CHECK(onlinekf_test::close_entries(Gp, hand_G(fp.system().A(), fp.system().C(), paper_lit.K, p), 1e-10));
    const Mat G2 = onlinekf::markov_parameters(f2, static_cast<std::size_t>(p));
    CHECK(G2.rows() == 2);
    CHECK(G2.cols() == 2 * p);
    CHECK(onlinekf_test::close_entries(G2, hand_G(f2.system().A(), f2.system().C(), two_lit.K, p), 1e-10));
    // The newest lag (C K) is the last block; G_{p+1} = [C F^p K, G_p].
    CHECK(onlinekf_test::close_entries(G2.rightCols(2), Mat(f2.system().C() * two_lit.K), 1e-10));
    const Mat G2n = onlinekf::markov_parameters(f2, static_cast<std::size_t>(p + 1));
    CHECK(onlinekf_test::close_entries(G2n.rightCols(2 * p), G2, 1e-13));
  }
}

TEST_CASE("markov_parameters: p = 1 gives C K, p = 0 throws", "[markov_parameters]") {
  const Filter f2(two_output());
  const Mat G1 = onlinekf::markov_parameters(f2, 1);
  CHECK(G1.rows() == 2);
  CHECK(G1.cols() == 2);
  CHECK(onlinekf_test::close_entries(G1, Mat(f2.system().C() * two_lit.K), 1e-10));
  CHECK(onlinekf_test::close_entries(G1, Mat(f2.system().C() * f2.gain()), 1e-15));
  CHECK_THROWS_AS(onlinekf::markov_parameters(f2, 0), std::invalid_argument);
  const Filter fp(paper());
  CHECK(onlinekf::markov_parameters(fp, 1)(0, 0) == Approx(1.7914885108489929).epsilon(1e-10));
  CHECK_THROWS_AS(onlinekf::markov_parameters(fp, 0), std::invalid_argument);
}

TEST_CASE("markov_parameters: fixed-size filter gives the same G_p", "[markov_parameters]") {
  const Eigen::Matrix3d A = paper().A(), Q = Eigen::Matrix3d::Identity();
  const Eigen::Matrix<double, 1, 3> C = paper().C();
  const Eigen::Matrix<double, 1, 1> R = Eigen::Matrix<double, 1, 1>::Identity();
  const onlinekf::LinearSystem<double, 3, 1> sys(A, C, Q, R);
  const onlinekf::SteadyStateKalmanFilter<double, 3, 1> f(sys);
  const Eigen::Matrix<double, 1, Eigen::Dynamic> G = onlinekf::markov_parameters(f, 3);
  CHECK(onlinekf_test::close_entries(G, paper_G3(), 1e-10));
  CHECK_THROWS_AS(onlinekf::markov_parameters(f, 0), std::invalid_argument);
}

TEST_CASE("markov_parameters: eq. (9) y_k = G_p Z_{k,p} + C(A-KC)^p x^_{k-p} + e_k in simulation",
          "[markov_parameters]") {
  SECTION("paper system (marginally stable), 5000 steps") {
    const System sys = paper();
    check_eq9(sys, paper_lit.K, 31u, 5000, {1, 2, 5, 10, 20});
  }
  SECTION("two-output system, 5000 steps") {
    const System sys = two_output();
    check_eq9(sys, two_lit.K, 32u, 5000, {1, 2, 5, 10, 20});
  }
}

// The bias b_k(p) = y_k - G_p Z_{k,p} - e_k = C F^p x^_{k-p} (F = A - KC).
// For the stable two-output system started in steady state, x^ is a zero-mean
// Gaussian AR(1) process x^_{k+1} = A x^_k + K e_k with e_k ~ iid N(0, R_bar);
// after the burn-in its covariance is Gamma = A Gamma A^T + K R_bar K^T
// (the transient A^k Gamma A^kT, rho(A) = 0.80, is < 1e-30 after 200 steps), and
// Cov(x^_{j+l}, x^_j) = A^l Gamma.  With M = F^pT C^T C F^p,
//   E ||b||^2 = tr(C F^p Gamma F^pT C^T),
//   Cov(||b_{j+l}||^2, ||b_j||^2) = 2 tr(M A^l Gamma M Gamma A^lT) =: c(l),
// so the sample mean over N steps has sd ~ sqrt((c(0) + 2 sum_{l>=1} c(l)) / N).
// 5 sigma bands, 12 checks: family-wise false-alarm probability < 12 * 5.7e-7.
// E ||b||^2 is then ~ rho^{2p}: with F = V Lambda V^{-1},
//   ||C F^p x|| <= ||C V|| ||V^{-1}|| rho^p ||x||,
// which bounds the sample RMS bias by kappa rho^p RMS(x^) (Cauchy-Schwarz).
TEST_CASE("markov_parameters: eq. (9) bias shrinks like rho(A-KC)^p", "[markov_parameters][stat]") {
  const System sys = two_output();
  const Filter f(sys);
  const long N = 200000, burn = 200;
  const FilterRun r = run_filter(sys, 33u, N + burn);
  const Mat A = sys.A(), C = sys.C(), K = two_lit.K;
  const Mat F = A - K * C;
  const onlinekf_test::EigenPairs es = onlinekf_test::eigen_solver_pairs(F);
  const double rho = es.values.cwiseAbs().maxCoeff();
  CHECK(rho == Approx(two_lit.rho).epsilon(1e-9));
  const Eigen::MatrixXcd V = es.vectors;
  const Eigen::MatrixXcd Vinv = V.inverse();
  const Eigen::MatrixXcd CV = C.cast<std::complex<double>>() * V;
  const double kappa =
      onlinekf_test::jacobi_singular_values(CV)(0) * onlinekf_test::jacobi_singular_values(Vinv)(0);
  const Mat Gamma = onlinekf_test::lyapunov_iterate(A, K * two_lit.Rbar * K.transpose());
  const double dN = static_cast<double>(N);
  double prev_rms = 0.0;
  for (int p = 1; p <= 12; ++p) {
    const Mat G = onlinekf::markov_parameters(f, static_cast<std::size_t>(p));
    double sum_b2 = 0.0, sum_x2 = 0.0;
    for (long k = burn; k < burn + N; ++k) {
      const std::size_t ku = static_cast<std::size_t>(k);
      const Vec b = r.y[ku] - G * regressor(r.y, k, p) - r.e[ku];
      sum_b2 += b.squaredNorm();
      sum_x2 += r.xhat[ku - static_cast<std::size_t>(p)].squaredNorm();
    }
    const double ms = sum_b2 / dN;
    // Theory for E ||b||^2 and the sd of its sample mean.
    const Mat CFp = C * matrix_power(F, p);
    const Mat M = CFp.transpose() * CFp;
    const double ms_theory = (CFp * Gamma * CFp.transpose()).trace();
    double lrv = 0.0;
    Mat Al = Mat::Identity(3, 3);
    for (int l = 0; l < 100000 && Al.norm() > 1e-20; ++l) {
      const Mat S = Al * Gamma;
      const double c = 2.0 * (M * S * M * S.transpose()).trace();
      lrv += (l == 0 ? 1.0 : 2.0) * c;
      Al = Al * A;
    }
    const double sd = std::sqrt(lrv / dN);
    const double rms = std::sqrt(ms);
    INFO("p = " << p << ": mean ||bias||^2 = " << ms << ", theory " << ms_theory << " (sd " << sd
                << "), RMS/rho^p = " << rms / std::pow(rho, p));
    CHECK(std::abs(ms - ms_theory) <= 5.0 * sd);
    CHECK(rms <= kappa * std::pow(rho, p) * std::sqrt(sum_x2 / dN));
    // And it does not shrink faster than rho^p: theory gives RMS/rho^p in
    // [0.80, 1.65] for p = 1..20 (E ||b||^2 from Gamma above), so 0.5 is safe.
    CHECK(rms / std::pow(rho, p) >= 0.5);
    if (p > 1) CHECK(rms < prev_rms);
    prev_rms = rms;
  }
}

TEST_CASE("markov_parameters: input_markov_parameters is [C (A-KC)^{p-1} B ... C B]", "[markov_parameters]") {
  const auto sys = onlinekf_test::correlated_input_system();
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const Mat G = onlinekf::input_markov_parameters(kf, 3);
  REQUIRE(G.rows() == 2);
  REQUIRE(G.cols() == 3);
  const Mat F = sys.A() - kf.gain() * sys.C();
  CHECK((G.col(2) - sys.C() * sys.B()).norm() <= 1e-14);
  CHECK((G.col(1) - sys.C() * F * sys.B()).norm() <= 1e-14);
  CHECK((G.col(0) - sys.C() * F * F * sys.B()).norm() <= 1e-14);
  CHECK_THROWS_AS(onlinekf::input_markov_parameters(onlinekf::SteadyStateKalmanFilter<double>(paper()), 2),
                  std::invalid_argument);
}
