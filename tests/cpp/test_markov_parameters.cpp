// Tests of markov_parameters() (onlinekf/markov_parameters.hpp):
//   G_p = [C (A-KC)^{p-1} K, ..., C (A-KC) K, C K]   (eq. 8)
// and the regression y_k = G_p Z_{k,p} + C (A-KC)^p x^_{k-p} + e_k (eq. 9).
//
// Expected values: scipy literals (command quoted), C (A-KC)^j K built here
// from the system matrices and the scipy gain, and the Kalman recursion run
// in a seeded simulation with its state history stored here.

#include <catch2/catch.hpp>

#include "support.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "onlinekf/onlinekf.hpp"

namespace {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using Filter = onlinekf::SteadyStateKalmanFilter<double>;
using System = onlinekf::LinearSystem<double>;

// Paper system: A = [[1,1,0],[0,1,1],[0,0,0.9]], C = [1,0,0], Q = I, R = 1.
// python3 -c "import numpy as np, scipy.linalg as sl; np.set_printoptions(precision=17); A=np.array([[1,1,0],[0,1,1],[0,0,0.9]]); C=np.array([[1.,0,0]]); Q=np.eye(3); R=np.eye(1); P=sl.solve_discrete_are(A.T,C.T,Q,R); K=A@P@C.T@np.linalg.inv(C@P@C.T+R); print(repr(K))"
Mat mp_paper_K() {
  Mat K(3, 1);
  K << 1.7914885108489929, 1.1067756459018219, 0.19855063048925303;
  return K;
}
// G_3 of the paper system:
// python3 -c "import numpy as np, scipy.linalg as sl; np.set_printoptions(precision=17); A=np.array([[1,1,0],[0,1,1],[0,0,0.9]]); C=np.array([[1.,0,0]]); Q=np.eye(3); R=np.eye(1); P=sl.solve_discrete_are(A.T,C.T,Q,R); K=A@P@C.T@np.linalg.inv(C@P@C.T+R); F=A-K@C; print(repr(np.hstack([C@np.linalg.matrix_power(F,j)@K for j in (2,1,0)])))"
Mat mp_paper_G3() {
  Mat G(1, 3);
  G << -0.4311645290567333, -0.31116692775312726, 1.7914885108489929;
  return G;
}

// Two-output stable system (n = 3, m = 2).
// python3 -c "import numpy as np, scipy.linalg as sl; np.set_printoptions(precision=17); A=np.array([[0.8,0.2,0],[-0.1,0.7,0.3],[0,0.1,0.5]]); C=np.array([[1.,0,0],[0,1,1]]); Q=np.array([[1,0.2,0],[0.2,0.5,0.1],[0,0.1,0.3]]); R=np.array([[1,0.3],[0.3,0.5]]); P=sl.solve_discrete_are(A.T,C.T,Q,R); Rb=C@P@C.T+R; K=A@P@C.T@np.linalg.inv(Rb); print(repr(K), repr(Rb), repr(max(abs(np.linalg.eigvals(A-K@C)))))"
Mat mp_two_K() {
  Mat K(3, 2);
  K << 0.47946102208419306, 0.05611235323000255,  //
      -0.07415832542073718, 0.39337470340076347,  //
      -0.03130014565725993, 0.1910527724602699;
  return K;
}
Mat mp_two_Rbar() {
  Mat Rb(2, 2);
  Rb << 2.4307001640432304, 0.587886113786888, 0.587886113786888, 1.7014739801176617;
  return Rb;
}
const double mp_two_rho = 0.3668767751271897;
// G_3 of the two-output system:
// python3 -c "import numpy as np, scipy.linalg as sl; np.set_printoptions(precision=17); A=np.array([[0.8,0.2,0],[-0.1,0.7,0.3],[0,0.1,0.5]]); C=np.array([[1.,0,0],[0,1,1]]); Q=np.array([[1,0.2,0],[0.2,0.5,0.1],[0,0.1,0.3]]); R=np.array([[1,0.3],[0.3,0.5]]); P=sl.solve_discrete_are(A.T,C.T,Q,R); K=A@P@C.T@np.linalg.inv(C@P@C.T+R); F=A-K@C; print(repr(np.hstack([C@np.linalg.matrix_power(F,j)@K for j in (2,1,0)])))"
Mat mp_two_G3() {
  Mat G(2, 6);
  G << 0.04109255793107395, 0.03365126927163521, 0.14477180386541255, 0.06386753607011535, 0.47946102208419306,
      0.05611235323000255,  //
      -0.00354640196962987, 0.02757387543951415, -0.02011682468004655, 0.12629279380475228, -0.1054584710779971,
      0.5844274758610334;
  return G;
}

template <typename DA, typename DB>
bool mp_close(const Eigen::MatrixBase<DA>& a, const Eigen::MatrixBase<DB>& b, double tol) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) return false;
  for (Eigen::Index i = 0; i < a.rows(); ++i)
    for (Eigen::Index j = 0; j < a.cols(); ++j)
      if (!(std::abs(a(i, j) - b(i, j)) <= tol * std::max(1.0, std::abs(b(i, j))))) return false;
  return true;
}

// Hand-built G_p: block i (0-based, from the left) is C F^{p-1-i} K.
Mat mp_hand_G(const Mat& A, const Mat& C, const Mat& K, int p) {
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

Mat mp_power(const Mat& F, int p) {
  Mat X = Mat::Identity(F.rows(), F.cols());
  for (int j = 0; j < p; ++j) X = X * F;
  return X;
}

// Fixed point of X = F X F^T + W by plain iteration (F stable).
Mat mp_lyapunov_iterate(const Mat& F, const Mat& W) {
  Mat X = W;
  for (int it = 0; it < 100000; ++it) {
    Mat Xn = F * X * F.transpose() + W;
    const double change = (Xn - X).norm();
    X = Xn;
    if (change <= 1e-14 * X.norm()) return X;
  }
  FAIL("mp_lyapunov_iterate did not converge");
  return X;
}

// Runs the filter for N steps on a seeded simulation; stores y_k, e_k (from
// the library's predict()) and x^_k (the library's state before update k).
struct MpRun {
  std::vector<Vec> y, e, xhat;
};
MpRun mp_run(const System& sys, std::uint64_t seed, long N) {
  Filter f(sys);
  onlinekf::Simulator<double> sim(sys, seed);
  MpRun r;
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
Vec mp_Z(const std::vector<Vec>& y, long k, int p) {
  const Eigen::Index m = y[0].size();
  Vec Z(m * p);
  for (int i = 0; i < p; ++i) Z.segment(i * m, m) = y[static_cast<std::size_t>(k - p + i)];
  return Z;
}

// Eq. (9) at every k in [p, N): y_k - G_p Z_{k,p} - e_k = C F^p x^_{k-p}.
// Rounding: G_p Z is a sum of m p products, so its error is a few eps times
// ||G_p|| ||Z||; 1e-9 relative to ||y_k|| + ||G_p|| ||Z|| + ||e_k|| is far above that.
void mp_check_eq9(const System& sys, const Mat& K_lit, std::uint64_t seed, long N, const std::vector<int>& ps) {
  const MpRun r = mp_run(sys, seed, N);
  const Filter f(sys);
  const Mat F = sys.A() - K_lit * sys.C();
  for (int p : ps) {
    const Mat G = onlinekf::markov_parameters(f, static_cast<std::size_t>(p));
    const Mat CFp = sys.C() * mp_power(F, p);
    double worst = 0.0;
    long checked = 0;
    for (long k = p; k < N; ++k) {
      const std::size_t ku = static_cast<std::size_t>(k);
      const Vec Z = mp_Z(r.y, k, p);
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
  const Filter fp(System(onlinekf_test::paper_A(), onlinekf_test::paper_C(), Mat::Identity(3, 3), Mat::Identity(1, 1)));
  CHECK(mp_close(onlinekf::markov_parameters(fp, 3), mp_paper_G3(), 1e-10));
  const Filter f2(System(onlinekf_test::two_output_A(), onlinekf_test::two_output_C(), onlinekf_test::two_output_Q(), onlinekf_test::two_output_R()));
  CHECK(mp_close(onlinekf::markov_parameters(f2, 3), mp_two_G3(), 1e-10));
}

TEST_CASE("markov_parameters: layout matches C (A-KC)^j K built by hand, p = 1..12", "[markov_parameters]") {
  const Filter fp(System(onlinekf_test::paper_A(), onlinekf_test::paper_C(), Mat::Identity(3, 3), Mat::Identity(1, 1)));
  const Filter f2(System(onlinekf_test::two_output_A(), onlinekf_test::two_output_C(), onlinekf_test::two_output_Q(), onlinekf_test::two_output_R()));
  for (int p = 1; p <= 12; ++p) {
    INFO("p = " << p);
    const Mat Gp = onlinekf::markov_parameters(fp, static_cast<std::size_t>(p));
    CHECK(Gp.rows() == 1);
    CHECK(Gp.cols() == p);
    CHECK(mp_close(Gp, mp_hand_G(onlinekf_test::paper_A(), onlinekf_test::paper_C(), mp_paper_K(), p), 1e-10));
    const Mat G2 = onlinekf::markov_parameters(f2, static_cast<std::size_t>(p));
    CHECK(G2.rows() == 2);
    CHECK(G2.cols() == 2 * p);
    CHECK(mp_close(G2, mp_hand_G(onlinekf_test::two_output_A(), onlinekf_test::two_output_C(), mp_two_K(), p), 1e-10));
    // The newest lag (C K) is the last block; G_{p+1} = [C F^p K, G_p].
    CHECK(mp_close(G2.rightCols(2), Mat(onlinekf_test::two_output_C() * mp_two_K()), 1e-10));
    const Mat G2n = onlinekf::markov_parameters(f2, static_cast<std::size_t>(p + 1));
    CHECK(mp_close(G2n.rightCols(2 * p), G2, 1e-13));
  }
}

TEST_CASE("markov_parameters: p = 1 gives C K, p = 0 throws", "[markov_parameters]") {
  const Filter f2(System(onlinekf_test::two_output_A(), onlinekf_test::two_output_C(), onlinekf_test::two_output_Q(), onlinekf_test::two_output_R()));
  const Mat G1 = onlinekf::markov_parameters(f2, 1);
  CHECK(G1.rows() == 2);
  CHECK(G1.cols() == 2);
  CHECK(mp_close(G1, Mat(onlinekf_test::two_output_C() * mp_two_K()), 1e-10));
  CHECK(mp_close(G1, Mat(f2.system().C() * f2.gain()), 1e-15));
  CHECK_THROWS_AS(onlinekf::markov_parameters(f2, 0), std::invalid_argument);
  const Filter fp(System(onlinekf_test::paper_A(), onlinekf_test::paper_C(), Mat::Identity(3, 3), Mat::Identity(1, 1)));
  CHECK(onlinekf::markov_parameters(fp, 1)(0, 0) == Approx(1.7914885108489929).epsilon(1e-10));
  CHECK_THROWS_AS(onlinekf::markov_parameters(fp, 0), std::invalid_argument);
}

TEST_CASE("markov_parameters: fixed-size filter gives the same G_p", "[markov_parameters]") {
  const Eigen::Matrix3d A = onlinekf_test::paper_A(), Q = Eigen::Matrix3d::Identity();
  const Eigen::Matrix<double, 1, 3> C = onlinekf_test::paper_C();
  const Eigen::Matrix<double, 1, 1> R = Eigen::Matrix<double, 1, 1>::Identity();
  const onlinekf::LinearSystem<double, 3, 1> sys(A, C, Q, R);
  const onlinekf::SteadyStateKalmanFilter<double, 3, 1> f(sys);
  const Eigen::Matrix<double, 1, Eigen::Dynamic> G = onlinekf::markov_parameters(f, 3);
  CHECK(mp_close(G, mp_paper_G3(), 1e-10));
  CHECK_THROWS_AS(onlinekf::markov_parameters(f, 0), std::invalid_argument);
}

TEST_CASE("markov_parameters: eq. (9) y_k = G_p Z_{k,p} + C(A-KC)^p x^_{k-p} + e_k in simulation",
          "[markov_parameters]") {
  SECTION("paper system (marginally stable), 5000 steps") {
    const System sys(onlinekf_test::paper_A(), onlinekf_test::paper_C(), Mat::Identity(3, 3), Mat::Identity(1, 1));
    mp_check_eq9(sys, mp_paper_K(), 31u, 5000, {1, 2, 5, 10, 20});
  }
  SECTION("two-output system, 5000 steps") {
    const System sys(onlinekf_test::two_output_A(), onlinekf_test::two_output_C(), onlinekf_test::two_output_Q(), onlinekf_test::two_output_R());
    mp_check_eq9(sys, mp_two_K(), 32u, 5000, {1, 2, 5, 10, 20});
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
  const System sys(onlinekf_test::two_output_A(), onlinekf_test::two_output_C(), onlinekf_test::two_output_Q(), onlinekf_test::two_output_R());
  const Filter f(sys);
  const long N = 200000, burn = 200;
  const MpRun r = mp_run(sys, 33u, N + burn);
  const Mat A = onlinekf_test::two_output_A(), C = onlinekf_test::two_output_C(), K = mp_two_K();
  const Mat F = A - K * C;
  Eigen::EigenSolver<Mat> es(F);
  const double rho = es.eigenvalues().cwiseAbs().maxCoeff();
  CHECK(rho == Approx(mp_two_rho).epsilon(1e-9));
  const Eigen::MatrixXcd V = es.eigenvectors();
  const Eigen::MatrixXcd Vinv = V.inverse();
  const Eigen::MatrixXcd CV = C.cast<std::complex<double>>() * V;
  const double kappa = Eigen::JacobiSVD<Eigen::MatrixXcd>(CV).singularValues()(0) *
                       Eigen::JacobiSVD<Eigen::MatrixXcd>(Vinv).singularValues()(0);
  const Mat Gamma = mp_lyapunov_iterate(A, K * mp_two_Rbar() * K.transpose());
  const double dN = static_cast<double>(N);
  double prev_rms = 0.0;
  for (int p = 1; p <= 12; ++p) {
    const Mat G = onlinekf::markov_parameters(f, static_cast<std::size_t>(p));
    double sum_b2 = 0.0, sum_x2 = 0.0;
    for (long k = burn; k < burn + N; ++k) {
      const std::size_t ku = static_cast<std::size_t>(k);
      const Vec b = r.y[ku] - G * mp_Z(r.y, k, p) - r.e[ku];
      sum_b2 += b.squaredNorm();
      sum_x2 += r.xhat[ku - static_cast<std::size_t>(p)].squaredNorm();
    }
    const double ms = sum_b2 / dN;
    // Theory for E ||b||^2 and the sd of its sample mean.
    const Mat CFp = C * mp_power(F, p);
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
