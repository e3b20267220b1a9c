// Tests of solve_dare (onlinekf/riccati.hpp) and DareError (onlinekf/error.hpp).
//
// Expected values come from: the closed-form root of the scalar DARE, scipy
// (literal, command in a comment), and a plain fixed-point Riccati recursion
// (value iteration) written in this file as a second, independent algorithm.

#include <catch2/catch.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "onlinekf/error.hpp"
#include "onlinekf/example_systems.hpp"
#include "onlinekf/riccati.hpp"
#include "reference.hpp"
#include "support.hpp"

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using onlinekf::DareError;
using onlinekf::DareFailure;
using onlinekf::DareOptions;
using onlinekf::solve_dare;
using onlinekf_test::spectral_radius_of;

// ---------------------------------------------------------------------------
// Test-only helpers (independent of the library's detail:: helpers).
// ---------------------------------------------------------------------------

// Standard normal draws: Box-Muller on the raw output of std::mt19937_64 (whose
// output sequence is fixed by the standard), so the random systems below are the
// same on every platform.
class TestRng {
 public:
  explicit TestRng(std::uint64_t seed) : eng_(seed) {}
  double uniform01() {  // in (0, 1)
    return (static_cast<double>(eng_() >> 11) + 0.5) * 0x1.0p-53;
  }
  double normal() {
    const double u1 = uniform01();
    const double u2 = uniform01();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }
  MatrixXd normal(Eigen::Index r, Eigen::Index c) {
    MatrixXd M(r, c);
    for (Eigen::Index j = 0; j < c; ++j)
      for (Eigen::Index i = 0; i < r; ++i) M(i, j) = normal();
    return M;
  }
  int uniform_int(int lo, int hi) {  // inclusive
    return lo + static_cast<int>(eng_() % static_cast<std::uint64_t>(hi - lo + 1));
  }

 private:
  std::mt19937_64 eng_;
};

// Right-hand side of the control-form DARE, A^T X A - A^T X B (R + B^T X B)^{-1} B^T X A + Q.
MatrixXd riccati_map(const MatrixXd& A, const MatrixXd& B, const MatrixXd& Q, const MatrixXd& R, const MatrixXd& X) {
  const MatrixXd S = R + B.transpose() * X * B;
  const MatrixXd BtXA = B.transpose() * X * A;
  return A.transpose() * X * A - BtXA.transpose() * S.llt().solve(BtXA) + Q;
}

// Closed loop A - B (R + B^T X B)^{-1} B^T X A.
MatrixXd closed_loop(const MatrixXd& A, const MatrixXd& B, const MatrixXd& R, const MatrixXd& X) {
  const MatrixXd S = R + B.transpose() * X * B;
  return A - B * S.llt().solve(B.transpose() * X * A);
}

// Relative residual ||X - riccati_map(X)||_F / (||Q||_F + ||X||_F (1 + ||A||_F^2)):
// every term of the map is bounded by ||X|| ||A||^2 or ||Q||, so a backward-stable
// solution has a residual of a modest multiple of eps in this measure.
double relative_residual(const MatrixXd& A, const MatrixXd& B, const MatrixXd& Q, const MatrixXd& R,
                         const MatrixXd& X) {
  const MatrixXd res = X - riccati_map(A, B, Q, R, X);
  return res.norm() / (Q.norm() + X.norm() * (1.0 + A.squaredNorm()));
}

// Second algorithm: the Riccati difference equation X_{k+1} = riccati_map(X_k)
// from X_0 = 0.  For (A, B) stabilizable and (A, Q^{1/2}) detectable it
// converges to the stabilizing solution (Kailath, Sayed & Hassibi, "Linear
// Estimation", Thm. 14.5.1/E.6.1), linearly with rate rho(A_cl)^2.  Returns the
// number of iterations, or -1 if not converged.
int value_iteration(const MatrixXd& A, const MatrixXd& B, const MatrixXd& Q, const MatrixXd& R, MatrixXd& X) {
  X = MatrixXd::Zero(A.rows(), A.rows());
  for (int it = 1; it <= 200000; ++it) {
    MatrixXd Xn = riccati_map(A, B, Q, R, X);
    Xn = 0.5 * (Xn + Xn.transpose());
    const double change = (Xn - X).norm();
    X = Xn;
    if (change <= 1e-15 * X.norm()) return it;
  }
  return -1;
}

// Positive root of the scalar DARE.  With n = q = 1 the DARE
//   x = a^2 x - a^2 b^2 x^2 / (r + b^2 x) + q
// multiplied by (r + b^2 x) becomes
//   b^2 x^2 + c x - q r = 0,   c = r (1 - a^2) - q b^2.
// The product of the roots is -q r / b^2 < 0 (q > 0), so exactly one root is
// positive: x = (-c + sqrt(c^2 + 4 b^2 q r)) / (2 b^2).  For c > 0 this
// subtracts nearly equal numbers, so use the equivalent form
// x = 2 q r / (c + sqrt(c^2 + 4 b^2 q r)) there.
double scalar_dare_root(double a, double b, double q, double r) {
  const double c = r * (1.0 - a * a) - q * b * b;
  const double d = std::sqrt(c * c + 4.0 * b * b * q * r);
  return c > 0 ? 2.0 * q * r / (c + d) : (-c + d) / (2.0 * b * b);
}

// A and C of the paper's system (onlinekf/example_systems.hpp) and scipy's
// solution of its filter DARE (support.hpp).
MatrixXd paper_A() { return onlinekf::paper_system<double>().A(); }
MatrixXd paper_C() { return onlinekf::paper_system<double>().C(); }
MatrixXd paper_P_scipy() { return onlinekf_test::paper_scipy().P; }

// Runs f, expects a DareError (a std::domain_error, see the static_assert below)
// and returns it (by value) so the caller can inspect reason() and what().
template <typename F>
DareError expect_dare_error(F&& f) {
  try {
    f();
  } catch (const DareError& e) {
    return e;
  } catch (const std::exception& e) {
    FAIL("expected onlinekf::DareError, got another std::exception: " << e.what());
  }
  FAIL("expected onlinekf::DareError, nothing was thrown");
  return DareError(DareFailure::InvalidArgument, "unreachable");
}

}  // namespace

static_assert(std::is_base_of<std::domain_error, DareError>::value,
              "DareError must be a std::domain_error (Python ValueError)");

// ---------------------------------------------------------------------------

TEST_CASE("riccati: scalar DARE matches its closed-form positive root", "[riccati]") {
  struct Case {
    double a, b, q, r;
  };
  // Stable, marginal (a = +-1), unstable but stabilizable (|a| > 1), a = 0
  // (x = q), tiny b with unstable a (x ~ r (a^2 - 1) / b^2, large).
  const Case cases[] = {{0.5, 1.0, 1.0, 1.0},  {1.0, 1.0, 1.0, 1.0},   {-1.0, 0.3, 2.0, 0.5}, {2.0, 1.0, 1.0, 1.0},
                        {-3.0, 0.5, 2.0, 0.1}, {1.0, 2.0, 0.01, 5.0},  {0.0, 1.0, 1.0, 1.0},  {1.2, 0.1, 1.0, 1.0},
                        {0.9, -2.0, 3.0, 1e-3}, {1.05, 1.0, 1e-4, 1e2}, {5.0, 3.0, 0.2, 7.0}};
  for (const auto& c : cases) {
    INFO("a=" << c.a << " b=" << c.b << " q=" << c.q << " r=" << c.r);
    const double expected = scalar_dare_root(c.a, c.b, c.q, c.r);
    REQUIRE(expected > 0);
    MatrixXd A(1, 1), B(1, 1), Q(1, 1), R(1, 1);
    A << c.a;
    B << c.b;
    Q << c.q;
    R << c.r;
    const MatrixXd X = solve_dare(A, B, Q, R);
    REQUIRE(X.rows() == 1);
    REQUIRE(X.cols() == 1);
    CHECK(X(0, 0) == Approx(expected).epsilon(1e-12));
    // The closed loop a - b k, k = b x a / (r + b^2 x), i.e. a r / (r + b^2 x), is stable.
    CHECK(std::abs(c.a * c.r / (c.r + c.b * c.b * X(0, 0))) < 1.0);

    // Same numbers with 1x1 fixed-size inputs.
    const Eigen::Matrix<double, 1, 1> Xf = solve_dare(Eigen::Matrix<double, 1, 1>::Constant(c.a),
                                                      Eigen::Matrix<double, 1, 1>::Constant(c.b),
                                                      Eigen::Matrix<double, 1, 1>::Constant(c.q),
                                                      Eigen::Matrix<double, 1, 1>::Constant(c.r));
    CHECK(Xf(0, 0) == Approx(expected).epsilon(1e-12));
  }
}

TEST_CASE("riccati: paper system, filter form, matches scipy", "[riccati]") {
  const MatrixXd A = paper_A();
  const MatrixXd C = paper_C();
  const MatrixXd P = solve_dare(A.transpose(), C.transpose(), MatrixXd::Identity(3, 3), MatrixXd::Identity(1, 1));
  const MatrixXd Ps = paper_P_scipy();
  REQUIRE(P.rows() == 3);
  REQUIRE(P.cols() == 3);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      INFO("P(" << i << "," << j << ")");
      CHECK(P(i, j) == Approx(Ps(i, j)).epsilon(1e-10));
    }
  // Filter closed loop A - K C, K = A P C^T (C P C^T + R)^{-1}, is stable.  Its
  // eigenvalues, from numpy on the scipy P:
  //   python3 -c "import numpy as np, scipy.linalg as s; A=np.array([[1,1,0],[0,1,1],[0,0,0.9]]);
  //     C=np.array([[1.,0,0]]); P=s.solve_discrete_are(A.T,C.T,np.eye(3),np.eye(1));
  //     print(np.linalg.eigvals(A - A@P@C.T@np.linalg.inv(C@P@C.T+1)@C))"
  //   -> 0.36808044 +- 0.30553938j, 0.37235061
  const double rbar = (C * P * C.transpose())(0, 0) + 1.0;
  const MatrixXd K = A * P * C.transpose() / rbar;
  CHECK(spectral_radius_of(A - K * C) == Approx(std::hypot(0.36808044, 0.30553938)).epsilon(1e-6));
}

TEST_CASE("riccati: random stabilizable systems (some open-loop unstable)", "[riccati]") {
  TestRng rng(20240611);
  const int n_systems = 120;
  int n_unstable = 0;
  double worst_residual = 0, worst_vs_reference = 0;
  for (int s = 0; s < n_systems; ++s) {
    const int n = rng.uniform_int(1, 6);
    const int q = rng.uniform_int(1, 3);
    // A: Gaussian, rescaled to a spectral radius uniform in [0.5, 1.3].
    const double target_rho = 0.5 + 0.8 * rng.uniform01();
    MatrixXd A = rng.normal(n, n);
    A *= target_rho / spectral_radius_of(A);
    // Full Gaussian B: (A, B) is controllable with probability one.
    const MatrixXd B = rng.normal(n, q);
    // Q = L L^T + 0.01 I (L of random rank), positive definite: detectable.
    const MatrixXd L = rng.normal(n, rng.uniform_int(1, n));
    const MatrixXd Q = L * L.transpose() + 0.01 * MatrixXd::Identity(n, n);
    const MatrixXd M = rng.normal(q, q);
    const MatrixXd R = M * M.transpose() + 0.5 * MatrixXd::Identity(q, q);
    if (target_rho > 1.0) ++n_unstable;

    INFO("system " << s << ": n=" << n << " q=" << q << " rho(A)=" << target_rho << "\nA=\n"
                   << A << "\nB=\n"
                   << B);
    MatrixXd X;
    REQUIRE_NOTHROW(X = solve_dare(A, B, Q, R));
    REQUIRE(X.rows() == n);
    REQUIRE(X.cols() == n);
    REQUIRE(X.allFinite());

    // Riccati residual.
    const double res = relative_residual(A, B, Q, R, X);
    worst_residual = std::max(worst_residual, res);
    CHECK(res <= 1e-12);

    // Symmetric.
    CHECK((X - X.transpose()).cwiseAbs().maxCoeff() <= 1e-14 * X.cwiseAbs().maxCoeff());

    // PSD; in fact X >= Q, since X - Q = A^T (X - X B S^{-1} B^T X) A and
    // X - X B S^{-1} B^T X = (X^{-1} + B R^{-1} B^T)^{-1} >= 0.  Check both, with
    // a rounding allowance of 1e-12 ||X||.
    const MatrixXd Xs = 0.5 * (X + X.transpose());
    const MatrixXd D = 0.5 * ((X - Q) + (X - Q).transpose());
    CHECK(onlinekf_test::self_adjoint_eigenvalues(Xs)(0) > 0.0);
    CHECK(onlinekf_test::self_adjoint_eigenvalues(D)(0) >= -1e-12 * X.norm());

    // Stabilizing.
    const double rho_cl = spectral_radius_of(closed_loop(A, B, R, X));
    CHECK(rho_cl < 1.0);

    // Independent reference: the Riccati difference equation from X_0 = 0.
    // Stopping at a step change <= 1e-15 ||X|| leaves an error of at most
    // about 1e-15 ||X|| rho_cl^2 / (1 - rho_cl^2) plus rounding; allow 1e-9.
    MatrixXd Xref;
    const int iters = value_iteration(A, B, Q, R, Xref);
    REQUIRE(iters > 0);
    const double rel = (X - Xref).norm() / Xref.norm();
    worst_vs_reference = std::max(worst_vs_reference, rel);
    CHECK(rel <= 1e-9);
  }
  // The seed must have produced a good share of open-loop unstable systems.
  CHECK(n_unstable >= 20);
  INFO("worst residual " << worst_residual << ", worst difference to value iteration " << worst_vs_reference);
  CHECK(worst_residual <= 1e-12);
}

TEST_CASE("riccati: float instantiation agrees with double on the paper system", "[riccati]") {
  const Eigen::MatrixXf A = paper_A().cast<float>();
  const Eigen::MatrixXf C = paper_C().cast<float>();
  const Eigen::MatrixXf P =
      solve_dare(A.transpose(), C.transpose(), Eigen::MatrixXf::Identity(3, 3), Eigen::MatrixXf::Identity(1, 1));
  static_assert(std::is_same<decltype(P)::Scalar, float>::value, "float in, float out");
  const MatrixXd Ps = paper_P_scipy();
  // Relative to ||P||: float eps is 1.2e-7, the DARE here is well conditioned
  // (closed-loop radius 0.48), so 1e-4 is a generous bound.
  CHECK((P.cast<double>() - Ps).norm() <= 1e-4 * Ps.norm());
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) CHECK(double(P(i, j)) == Approx(Ps(i, j)).epsilon(1e-4));
}

TEST_CASE("riccati: fixed-size instantiation agrees with the dynamic one", "[riccati]") {
  const Eigen::Matrix3d A = paper_A();
  const Eigen::Matrix<double, 3, 1> Ct = paper_C().transpose();
  const Eigen::Matrix<double, 1, 1> R = Eigen::Matrix<double, 1, 1>::Identity();
  const Eigen::Matrix3d Q = Eigen::Matrix3d::Identity();
  const auto P = solve_dare(A.transpose(), Ct, Q, R);
  static_assert(std::is_same<std::decay_t<decltype(P)>, Eigen::Matrix3d>::value,
                "fixed-size inputs give a fixed-size result");
  // Dynamic R built directly: copying a fixed 1 x 1 into a MatrixXd trips a
  // GCC 12 -O3 -Warray-bounds false positive inside Eigen's vectorised copy.
  const MatrixXd Pdyn = solve_dare(MatrixXd(A.transpose()), MatrixXd(Ct), MatrixXd(Q), MatrixXd::Identity(1, 1));
  CHECK((P - Pdyn).norm() <= 1e-13 * Pdyn.norm());
  CHECK((P - paper_P_scipy()).norm() <= 1e-10 * Pdyn.norm());

  // Control form with a 3x2 fixed-size B.
  Eigen::Matrix<double, 3, 2> B;
  B << 1, 0, 0, 1, 1, 1;
  const Eigen::Matrix2d R2 = Eigen::Vector2d(1.0, 2.0).asDiagonal();
  const Eigen::Matrix3d X = solve_dare(A, B, Q, R2);
  const MatrixXd Xdyn = solve_dare(MatrixXd(A), MatrixXd(B), MatrixXd(Q), MatrixXd(R2));
  CHECK((X - Xdyn).norm() <= 1e-13 * Xdyn.norm());
  CHECK(relative_residual(A, B, Q, R2, X) <= 1e-12);
}

TEST_CASE("riccati: lqr_gain is (R + B^T X B)^{-1} B^T X A and stabilises A - B L", "[riccati][lqr]") {
  // The paper's plant driven through B = [0; 0; 1]: (A, B) controllable.
  const auto sys = onlinekf::paper_system_with_input<double>();
  const MatrixXd A = sys.A(), B = sys.B();
  const MatrixXd Q = MatrixXd::Identity(3, 3), R = MatrixXd::Constant(1, 1, 0.5);
  const MatrixXd X = solve_dare(A, B, Q, R);
  const MatrixXd L = onlinekf::lqr_gain(A, B, Q, R);
  REQUIRE(L.rows() == 1);
  REQUIRE(L.cols() == 3);
  // The formula, with an LDLT solve written here.
  const MatrixXd expected = (R + B.transpose() * X * B).ldlt().solve(B.transpose() * X * A);
  CHECK((L - expected).norm() <= 1e-10 * (1.0 + expected.norm()));
  CHECK((A - B * L - closed_loop(A, B, R, X)).norm() <= 1e-10 * (1.0 + A.norm()));
  CHECK(spectral_radius_of(A - B * L) < 1.0);
  // The fixed-size front end computes the same gain.
  const Eigen::Matrix<double, 1, 3> Lf =
      onlinekf::lqr_gain(Eigen::Matrix3d(A), Eigen::Vector3d(B), Eigen::Matrix3d(Q), Eigen::Matrix<double, 1, 1>(R));
  CHECK((Lf - L).norm() <= 1e-12 * L.norm());
  // The preconditions are solve_dare's: no input reaches the unstable modes.
  const DareError e = expect_dare_error([&] { (void)onlinekf::lqr_gain(A, MatrixXd::Zero(3, 1), Q, R); });
  CHECK(e.reason() == DareFailure::NotStabilizable);
}

TEST_CASE("riccati: each failed precondition has its own DareFailure", "[riccati][errors]") {
  MatrixXd A(2, 2), B(2, 1), Q(2, 2), R(1, 1);
  A << 0.5, 0.1, 0.0, 0.8;
  B << 0, 1;
  Q.setIdentity();
  R << 1;
  // Sanity: the base problem is fine (A stable, Q > 0, R > 0).
  REQUIRE_NOTHROW(solve_dare(A, B, Q, R));

  SECTION("R not positive definite") {
    MatrixXd Rn(1, 1);
    Rn << -1;
    const DareError e1 = expect_dare_error([&] { solve_dare(A, B, Q, Rn); });
    CHECK(e1.reason() == DareFailure::RNotPositiveDefinite);
    CHECK_THAT(std::string(e1.what()), Catch::Matchers::Contains("R must be positive definite"));
    Rn << 0;
    CHECK(expect_dare_error([&] { solve_dare(A, B, Q, Rn); }).reason() == DareFailure::RNotPositiveDefinite);
    // 2x2 R, indefinite (eigenvalues 3, -1) and singular (eigenvalues 2, 0).
    MatrixXd B2 = MatrixXd::Identity(2, 2), R2(2, 2);
    R2 << 1, 2, 2, 1;
    CHECK(expect_dare_error([&] { solve_dare(A, B2, Q, R2); }).reason() == DareFailure::RNotPositiveDefinite);
    R2 << 1, 1, 1, 1;
    CHECK(expect_dare_error([&] { solve_dare(A, B2, Q, R2); }).reason() == DareFailure::RNotPositiveDefinite);
    // Not symmetric.
    R2 << 2, 0.5, 0, 2;
    const DareError e = expect_dare_error([&] { solve_dare(A, B2, Q, R2); });
    CHECK(e.reason() == DareFailure::RNotPositiveDefinite);
    CHECK_THAT(std::string(e.what()), Catch::Matchers::Contains("R must be symmetric"));
    CHECK_THROWS_AS(solve_dare(A, B2, Q, R2), std::domain_error);
  }
  SECTION("Q with a negative eigenvalue") {
    MatrixXd Qn(2, 2);
    Qn << 1, 0, 0, -1e-3;
    const DareError e = expect_dare_error([&] { solve_dare(A, B, Qn, R); });
    CHECK(e.reason() == DareFailure::QNotPositiveSemidefinite);
    CHECK_THAT(std::string(e.what()), Catch::Matchers::Contains("Q must be positive semidefinite"));
  }
  SECTION("Q not symmetric") {
    MatrixXd Qn(2, 2);
    Qn << 1, 0.5, 0, 1;
    const DareError e = expect_dare_error([&] { solve_dare(A, B, Qn, R); });
    CHECK(e.reason() == DareFailure::QNotPositiveSemidefinite);
    CHECK_THAT(std::string(e.what()), Catch::Matchers::Contains("Q must be symmetric"));
    // Also through the std::domain_error interface (what Python maps to ValueError).
    CHECK_THROWS_AS(solve_dare(A, B, Qn, R), std::domain_error);
  }
  SECTION("(A, B) not stabilizable; the message names the mode") {
    MatrixXd Au(2, 2);
    Au << 1.5, 0, 0, 0.5;
    const DareError e = expect_dare_error([&] { solve_dare(Au, B, Q, R); });
    CHECK(e.reason() == DareFailure::NotStabilizable);
    CHECK_THAT(std::string(e.what()), Catch::Matchers::Contains("stabilizable"));
    CHECK_THAT(std::string(e.what()), Catch::Matchers::Contains("1.5"));
    // Marginal uncontrollable mode |lambda| = 1 is also not stabilizable.
    Au << 1.0, 0, 0, 0.5;
    CHECK(expect_dare_error([&] { solve_dare(Au, B, Q, R); }).reason() == DareFailure::NotStabilizable);
  }
  SECTION("(A, Q) not detectable; the message names the mode") {
    MatrixXd Au(2, 2), Qs(2, 2), Bf(2, 2);
    Au << 1.5, 0, 0, 0.5;
    Qs << 0, 0, 0, 1;
    Bf.setIdentity();
    const DareError e = expect_dare_error([&] { solve_dare(Au, Bf, Qs, MatrixXd::Identity(2, 2)); });
    CHECK(e.reason() == DareFailure::NotDetectable);
    CHECK_THAT(std::string(e.what()), Catch::Matchers::Contains("detectable"));
    CHECK_THAT(std::string(e.what()), Catch::Matchers::Contains("1.5"));
    // A stable undetectable mode is fine: Q = diag(0, 1) with A = diag(0.5, 0.5)... the
    // first mode has |lambda| < 1, so the problem is detectable and X(0,0) = 0.
    MatrixXd As(2, 2);
    As << 0.5, 0, 0, 0.5;
    const MatrixXd X = solve_dare(As, Bf, Qs, MatrixXd::Identity(2, 2));
    CHECK(std::abs(X(0, 0)) <= 1e-14);
    // Decoupled scalar problems: X(1,1) solves the scalar DARE with a = 0.5, b = q = r = 1.
    CHECK(X(1, 1) == Approx(scalar_dare_root(0.5, 1.0, 1.0, 1.0)).epsilon(1e-12));
  }
  SECTION("wrong shapes") {
    CHECK(expect_dare_error([&] { solve_dare(MatrixXd(2, 3), B, Q, R); }).reason() == DareFailure::InvalidArgument);
    CHECK(expect_dare_error([&] { solve_dare(MatrixXd(0, 0), MatrixXd(0, 1), MatrixXd(0, 0), R); }).reason() ==
          DareFailure::InvalidArgument);
    CHECK(expect_dare_error([&] { solve_dare(A, MatrixXd::Ones(3, 1), Q, R); }).reason() ==
          DareFailure::InvalidArgument);
    CHECK(expect_dare_error([&] { solve_dare(A, MatrixXd(2, 0), Q, MatrixXd(0, 0)); }).reason() ==
          DareFailure::InvalidArgument);
    CHECK(expect_dare_error([&] { solve_dare(A, B, MatrixXd::Identity(3, 3), R); }).reason() ==
          DareFailure::InvalidArgument);
    CHECK(expect_dare_error([&] { solve_dare(A, B, Q, MatrixXd::Identity(2, 2)); }).reason() ==
          DareFailure::InvalidArgument);
    // The message says which argument.
    const DareError e = expect_dare_error([&] { solve_dare(A, B, MatrixXd::Identity(3, 3), R); });
    CHECK_THAT(std::string(e.what()), Catch::Matchers::Contains("Q must be 2x2"));
  }
  SECTION("NaN or infinite entries") {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    const double inf = std::numeric_limits<double>::infinity();
    for (double bad : {nan, inf, -inf}) {
      MatrixXd An = A, Bn = B, Qn = Q, Rn = R;
      An(1, 0) = bad;
      Bn(0, 0) = bad;
      Qn(1, 1) = bad;
      Rn(0, 0) = bad;
      CHECK(expect_dare_error([&] { solve_dare(An, B, Q, R); }).reason() == DareFailure::InvalidArgument);
      CHECK(expect_dare_error([&] { solve_dare(A, Bn, Q, R); }).reason() == DareFailure::InvalidArgument);
      CHECK(expect_dare_error([&] { solve_dare(A, B, Qn, R); }).reason() == DareFailure::InvalidArgument);
      CHECK(expect_dare_error([&] { solve_dare(A, B, Q, Rn); }).reason() == DareFailure::InvalidArgument);
    }
  }
  SECTION("NoStabilizingSolution when the precondition checks are off") {
    MatrixXd Au(2, 2);
    Au << 1.5, 0, 0, 0.5;
    DareOptions off;
    off.check_preconditions = false;
    // Not stabilizable: no stabilizing solution exists at all.
    const DareError e = expect_dare_error([&] { solve_dare(Au, B, Q, R, off); });
    CHECK(e.reason() == DareFailure::NoStabilizingSolution);
    // Same call with the checks on reports the precondition instead.
    CHECK(expect_dare_error([&] { solve_dare(Au, B, Q, R); }).reason() == DareFailure::NotStabilizable);
    // With the checks off, bad shapes / non-finite entries are still refused.
    CHECK(expect_dare_error([&] { solve_dare(A, B, MatrixXd::Identity(3, 3), R, off); }).reason() ==
          DareFailure::InvalidArgument);
  }
  SECTION("NoStabilizingSolution when the iteration budget is too small") {
    // The paper's filter DARE needs several doubling steps; with none (X = Q)
    // or one the residual check must fail rather than return a wrong X.
    const MatrixXd Ap = paper_A(), Cp = paper_C();
    for (int iters : {0, 1}) {
      DareOptions few;
      few.max_iterations = iters;
      INFO("max_iterations = " << iters);
      CHECK(expect_dare_error([&] {
              solve_dare(Ap.transpose(), Cp.transpose(), MatrixXd::Identity(3, 3), MatrixXd::Identity(1, 1), few);
            }).reason() == DareFailure::NoStabilizingSolution);
    }
  }
}

// The PBH test on a complex pair of unstable modes: A = T diag(r R(theta), 0.5)
// T^{-1}, R(theta) a rotation, so lambda = r e^{+-i theta}.  By PBH, (A, B) is
// stabilizable iff B reaches the rotation block: B = T e3 (the stable mode
// only) is not, B = T e1 is (a rotation is controllable from any nonzero
// vector when sin theta != 0).  Dually, (A, Q = C^T C) with C = e3^T T^{-1}
// observes only the stable mode.
TEST_CASE("riccati: stabilizability and detectability of a complex pair of unstable modes", "[riccati][errors]") {
  const double theta = 0.7;
  MatrixXd T(3, 3);
  T << 1, 0.3, -0.2, 0.1, 1, 0.4, -0.3, 0.2, 1;
  const MatrixXd Tinv = T.inverse();
  const auto system_with_radius = [&](double r) {
    MatrixXd A0 = MatrixXd::Zero(3, 3);
    A0.topLeftCorner(2, 2) << r * std::cos(theta), -r * std::sin(theta), r * std::sin(theta), r * std::cos(theta);
    A0(2, 2) = 0.5;
    return MatrixXd(T * A0 * Tinv);
  };
  const MatrixXd Q = MatrixXd::Identity(3, 3), R = MatrixXd::Identity(1, 1);
  const MatrixXd B_stable_only = T.col(2), B_rotation = T.col(0);
  for (const double r : {1.2, 1.0}) {
    INFO("r = " << r);
    const MatrixXd A = system_with_radius(r);
    const DareError e = expect_dare_error([&] { solve_dare(A, B_stable_only, Q, R); });
    CHECK(e.reason() == DareFailure::NotStabilizable);
    CHECK_THAT(std::string(e.what()), Catch::Matchers::Contains("is uncontrollable"));

    const MatrixXd X = solve_dare(A, B_rotation, Q, R);
    CHECK(relative_residual(A, B_rotation, Q, R, X) <= 1e-12);
    const MatrixXd Kc = (R + B_rotation.transpose() * X * B_rotation)
                            .llt()
                            .solve(B_rotation.transpose() * X * A);
    CHECK(onlinekf_test::spectral_radius_of(A - B_rotation * Kc) < 1.0);

    const MatrixXd C = Tinv.row(2);
    const DareError d = expect_dare_error(
        [&] { solve_dare(A, MatrixXd::Identity(3, 3), MatrixXd(C.transpose() * C), MatrixXd::Identity(3, 3)); });
    CHECK(d.reason() == DareFailure::NotDetectable);
    CHECK_THAT(std::string(d.what()), Catch::Matchers::Contains("is unobservable"));
  }
}

// ---------------------------------------------------------------------------
// A stable mode close to the unit circle with a tiny input column.  The PBH
// test with its sqrt(eps) eigenvalue and rank tolerances used to refuse this
// as "(A, B) is not stabilizable: the mode lambda = (1,0) is uncontrollable";
// the problem is stabilizable (the mode is stable) and has the closed-form
// solution of the scalar DARE.
// ---------------------------------------------------------------------------
TEST_CASE("riccati: a stable mode close to the unit circle with a tiny input is solved, not refused",
          "[riccati]") {
  for (const double gap : {1e-9, 1e-12}) {
    for (const double b : {1e-10, 1e-14}) {
      INFO("a = 1 - " << gap << ", b = " << b);
      const double a = 1.0 - gap;
      MatrixXd A(1, 1), B(1, 1), Q(1, 1), R(1, 1);
      A << a;
      B << b;
      Q << 1;
      R << 1;
      // The closed form with 1 - a^2 = d (2 - d), d = 1 - a exact (Sterbenz),
      // written without cancellation: x = 2 q r / (c + sqrt(c^2 + 4 b^2 q r)).
      const double d = 1.0 - a;
      const double c = d * (2.0 - d) - b * b;
      const double expected = 2.0 / (c + std::sqrt(c * c + 4.0 * b * b));
      const MatrixXd X = solve_dare(A, B, Q, R);
      CHECK(X(0, 0) == Approx(expected).epsilon(1e-6));
      CHECK(spectral_radius_of(closed_loop(A, B, R, X)) < 1.0);
    }
  }
  // The nearest wrong problems are still refused with their reasons: the
  // mode on the unit circle and uncontrollable, and unstable and unobservable.
  MatrixXd A(2, 2), B(2, 1), Q = MatrixXd::Identity(2, 2), R = MatrixXd::Identity(1, 1);
  A << 1.0, 0.0, 0.0, 0.5;
  B << 0.0, 1.0;
  CHECK(expect_dare_error([&] { solve_dare(A, B, Q, R); }).reason() == DareFailure::NotStabilizable);
  A(0, 0) = 1.0 + 1e-6;
  CHECK(expect_dare_error([&] { solve_dare(A, B, Q, R); }).reason() == DareFailure::NotStabilizable);
  MatrixXd Qs(2, 2);
  Qs << 0, 0, 0, 1;
  const MatrixXd Bf = MatrixXd::Identity(2, 2);
  A(0, 0) = 1.0;  // marginal and unobservable: no stabilizing solution
  CHECK(expect_dare_error([&] { solve_dare(A, Bf, Qs, MatrixXd::Identity(2, 2)); }).reason() ==
        DareFailure::NotDetectable);
  A(0, 0) = 1.0 + 1e-6;  // unstable and unobservable: a stabilizing X exists, refused as documented
  CHECK(expect_dare_error([&] { solve_dare(A, Bf, Qs, MatrixXd::Identity(2, 2)); }).reason() ==
        DareFailure::NotDetectable);
  A(0, 0) = 1.0 - 1e-12;  // stable and unobservable: detectable, X(0, 0) = 0
  const MatrixXd X = solve_dare(A, Bf, Qs, MatrixXd::Identity(2, 2));
  CHECK(std::abs(X(0, 0)) <= 1e-12);
}

// ---------------------------------------------------------------------------
// The DAREX collection: P. Benner, A. J. Laub, V. Mehrmann, "A collection of
// benchmark examples for the numerical solution of algebraic Riccati
// equations II: discrete-time case", Tech. Rep. SPC 95_23, TU Chemnitz-Zwickau,
// 1995, examples 1 ... 15, with the data (and example 4 without its cross term
// S) as carried by scipy's test suite, scipy/linalg/tests/test_solvers.py,
// TestSolveDiscreteAre.cases[4:19].  The tolerance of each example is the one
// scipy's test asserts on max |residual entry| (its max_tol, with its relaxed
// values for examples 8, 12 and 13).
//
// Residuals, max |A^T X A - X + Q - A^T X B (R + B^T X B)^{-1} B^T X A|, of
// scipy 1.17.1 (numpy 2.4.6, OpenBLAS; a one-off script that imports the
// cases from scipy's tests) and of solve_dare here (g++ 12 -O2, x86-64 Linux;
// the INFO of a failing check prints it):
//
//   example  n    R>0  Q>=0  tolerance  scipy     onlinekf  here
//   1        2    yes  yes   1.5e-13    1.24e-14  1.69e-14  solved
//   2        2    yes  yes   1.5e-16    1.73e-17  3.47e-18  solved
//   3        2    no   yes   1.5e-18    0         -         RNotPositiveDefinite
//   4        2    no   no    1.5e-14    1.55e-15  -         RNotPositiveDefinite
//   5        2    yes  yes   1.5e-14    4.44e-16  6.66e-16  solved
//   6        4    yes  yes   1.5e-13    6.92e-14  3.11e-15  solved
//   7        4    yes  yes   1.5e-14    1.38e-15  7.81e-16  solved
//   8        4    yes  yes   2.5e-13    7.11e-15  1.42e-14  solved
//   9        5    yes  yes   1.5e-13    5.86e-14  1.72e-14  solved
//   10       6    yes  yes   1.5e-14    6.66e-16  1.11e-16  solved
//   11       9    yes  yes   1.5e-12    2.20e-13  9.95e-14  solved
//   12       2    yes  yes   2.0e-2     8.54e-4   0         solved
//   13       3    yes  yes   2.0e-4     1.61e-6   3.73e-9   solved
//   14       4    yes  yes   1.5e-6     2.47e-8   1.32e-10  solved (refused before: "not stabilizable")
//   15       100  yes  yes   1.5e-10    5.78e-12  0         solved
//
// onlinekf's residual is at most scipy's on 10 of the 13 solved examples and
// within a factor 2 on the other three (1, 5 and 8).  (`test_riccati
// "[darex]" -s` prints them.)
//
// (Example 3 has R = 0 and example 4 the singular R = [9 3; 3 1] and an
// indefinite Q: both outside the problem class; scipy solves them anyway.)
// ---------------------------------------------------------------------------
namespace {

struct Darex {
  int number;
  MatrixXd A, B, Q, R;
  double tolerance;
  DareFailure refused;  // InvalidArgument: must be solved
};

MatrixXd mat(Eigen::Index r, Eigen::Index c, std::initializer_list<double> v) {
  MatrixXd M(r, c);
  auto it = v.begin();
  for (Eigen::Index i = 0; i < r; ++i)
    for (Eigen::Index j = 0; j < c; ++j) M(i, j) = *it++;
  return M;
}

std::vector<Darex> darex_cases() {
  std::vector<Darex> out;
  const DareFailure solve = DareFailure::InvalidArgument;
  out.push_back({1, mat(2, 2, {4, 3, -4.5, -3.5}), mat(2, 1, {1, -1}), mat(2, 2, {9, 6, 6, 4}), mat(1, 1, {1}),
                 1.5e-13, solve});
  out.push_back({2, mat(2, 2, {0.9512, 0, 0, 0.9048}), mat(2, 2, {4.877, 4.877, -1.1895, 3.569}),
                 mat(2, 2, {0.005, 0, 0, 0.02}), mat(2, 2, {1.0 / 3.0, 0, 0, 3}), 1.5e-16, solve});
  out.push_back({3, mat(2, 2, {2, -1, 1, 0}), mat(2, 1, {1, 0}), mat(2, 2, {0, 0, 0, 1}), mat(1, 1, {0}), 1.5e-18,
                 DareFailure::RNotPositiveDefinite});
  out.push_back({4, mat(2, 2, {0, 1, 0, -1}), mat(2, 2, {1, 0, 2, 1}),
                 mat(2, 2, {-4.0 / 11, -4.0 / 11, -4.0 / 11, 7.0 / 11}), mat(2, 2, {9, 3, 3, 1}), 1.5e-14,
                 DareFailure::RNotPositiveDefinite});
  out.push_back({5, mat(2, 2, {0, 1, 0, 0}), mat(2, 1, {0, 1}), mat(2, 2, {1, 2, 2, 4}), mat(1, 1, {1}), 1.5e-14,
                 solve});
  out.push_back({6,
                 mat(4, 4, {0.998, 0.067, 0, 0, -.067, 0.998, 0, 0, 0, 0, 0.998, 0.153, 0, 0, -.153, 0.998}),
                 mat(4, 2, {0.0033, 0.0200, 0.1000, -.0007, 0.0400, 0.0073, -.0028, 0.1000}),
                 mat(4, 4, {1.87, 0, 0, -0.244, 0, 0.744, 0.205, 0, 0, 0.205, 0.589, 0, -0.244, 0, 0, 1.048}),
                 MatrixXd::Identity(2, 2), 1.5e-13, solve});
  out.push_back({7,
                 mat(4, 4, {0.984750, -.079903, 0.0009054, -.0010765, 0.041588, 0.998990, -.0358550, 0.0126840,
                            -.546620, 0.044916, -.3299100, 0.1931800, 2.662400, -.100450, -.9245500, -.2632500}),
                 mat(4, 2, {0.0037112, 0.0007361, -.0870510, 9.3411e-6, -1.198440, -4.1378e-4, -3.192700, 9.2535e-4}),
                 1e-2 * MatrixXd::Identity(4, 4), MatrixXd::Identity(2, 2), 1.5e-14, solve});
  out.push_back({8,
                 mat(4, 4, {-0.6, -2.2, -3.6, -5.400018, 1.0, 0.6, 0.8, 3.399982, 0.0, 1.0, 1.8, 3.799982, 0.0, 0.0,
                            0.0, -0.999982}),
                 mat(4, 4, {1, -1, -1, -1, 0, 1, -1, -1, 0, 0, 1, -1, 0, 0, 0, 1}),
                 mat(4, 4, {2, 1, 3, 6, 1, 2, 2, 5, 3, 2, 6, 11, 6, 5, 11, 22}), MatrixXd::Identity(4, 4), 2.5e-13,
                 solve});
  out.push_back({9,
                 0.01 * mat(5, 5, {95.4070, 1.9643, 0.3597, 0.0673, 0.0190, 40.8490, 41.3170, 16.0840, 4.4679,
                                   1.1971, 12.2170, 26.3260, 36.1490, 15.9300, 12.3830, 4.1118, 12.8580, 27.2090,
                                   21.4420, 40.9760, 0.1305, 0.5808, 1.8750, 3.6162, 94.2800}),
                 0.01 * mat(5, 2, {0.0434, -0.0122, 2.6606, -1.0453, 3.7530, -5.5100, 3.6076, -6.6000, 0.4617,
                                   -0.9148}),
                 MatrixXd::Identity(5, 5), MatrixXd::Identity(2, 2), 1.5e-13, solve});
  {
    // Example 10: A = I_2 (x) J_3 (J_3 the 3x3 shift with ones above the
    // diagonal), B = I_2 (x) e_3.
    MatrixXd A = MatrixXd::Zero(6, 6), B = MatrixXd::Zero(6, 2);
    A(0, 1) = A(1, 2) = A(3, 4) = A(4, 5) = 1;
    B(2, 0) = B(5, 1) = 1;
    const MatrixXd Q = mat(6, 6, {1, 1, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                  0, 0, 0, 1, -1, 0, 0, 0, 0, -1, 1, 0, 0, 0, 0, 0, 0, 0});
    out.push_back({10, A, B, Q, mat(2, 2, {3, 0, 0, 1}), 1.5e-14, solve});
  }
  out.push_back(
      {11,
       0.001 * mat(9, 9, {870.1,  135.0,  11.59,  .5014,  -37.22, .3484, 0,     4.242, 7.249,   // row 1
                          76.55,  897.4,  12.72,  0.5504, -40.16, .3743, 0,     4.53,  7.499,   // row 2
                          -127.2, 357.5,  817,    1.455,  -102.8, .987,  0,     11.85, 18.72,   // row 3
                          -363.5, 633.9,  74.91,  796.6,  -273.5, 2.653, 0,     31.72, 48.82,   // row 4
                          -960,   1645.9, -128.9, -5.597, 71.42,  7.108, 0,     84.52, 125.9,   // row 5
                          -664.4, 112.96, -88.89, -3.854, 84.47,  13.6,  0,     144.3, 101.6,   // row 6
                          -410.2, 693,    -54.71, -2.371, 66.49,  12.49, .1063, 99.97, 69.67,   // row 7
                          -179.9, 301.7,  -23.93, -1.035, 60.59,  22.16, 0,     213.9, 35.54,   // row 8
                          -345.1, 580.4,  -45.96, -1.989, 105.6,  19.86, 0,     219.1, 215.2}),  // row 9
       0.001 * mat(9, 3, {4.7600, -0.5701, -83.6800, 0.8790, -4.7730, -2.7300, 1.4820, -13.1200, 8.8760,
                          3.8920, -35.1300, 24.8000, 10.3400, -92.7500, 66.8000, 7.2030, -61.5900, 38.3400,
                          4.4540, -36.8300, 20.2900, 1.9710, -15.5400, 6.9370, 3.7730, -30.2800, 14.6900}),
       MatrixXd(Eigen::VectorXd((Eigen::VectorXd(9) << 50, 0, 0, 0, 50, 0, 0, 0, 0).finished()).asDiagonal()),
       MatrixXd::Identity(3, 3), 1.5e-12, solve});
  out.push_back({12, mat(2, 2, {0, 1e6, 0, 0}), mat(2, 1, {0, 1}), MatrixXd::Identity(2, 2), mat(1, 1, {1}), 2.0e-2,
                 solve});
  out.push_back({13, (1.0 / 9.0) * mat(3, 3, {16, 10, -2, 10, 13, -8, -2, -8, 7}), MatrixXd::Identity(3, 3),
                 1e6 * MatrixXd::Identity(3, 3), 1e6 * MatrixXd::Identity(3, 3), 2.0e-4, solve});
  out.push_back({14, mat(4, 4, {1 - 1 / 1e8, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0}),
                 mat(4, 1, {1e-08, 0, 0, 0}), mat(4, 4, {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1}),
                 mat(1, 1, {0.25}), 1.5e-6, solve});
  {
    // Example 15: A = the 100 x 100 shift with ones above the diagonal, B =
    // e_100, Q = I, R = 1.
    MatrixXd A = MatrixXd::Zero(100, 100), B = MatrixXd::Zero(100, 1);
    for (Eigen::Index i = 0; i + 1 < 100; ++i) A(i, i + 1) = 1;
    B(99, 0) = 1;
    out.push_back({15, A, B, MatrixXd::Identity(100, 100), mat(1, 1, {1}), 1.5e-10, solve});
  }
  return out;
}

// max |entry| of A^T X A - X + Q - A^T X B (R + B^T X B)^{-1} B^T X A, the
// residual scipy's test bounds, with an LU solve (as scipy.linalg.solve).
double darex_residual(const Darex& c, const MatrixXd& X) {
  const MatrixXd S = c.R + c.B.transpose() * X * c.B;
  const MatrixXd BtXA = c.B.transpose() * X * c.A;
  const MatrixXd res =
      c.A.transpose() * X * c.A - X + c.Q - BtXA.transpose() * S.partialPivLu().solve(BtXA);
  return res.cwiseAbs().maxCoeff();
}

}  // namespace

TEST_CASE("riccati: the DAREX benchmark collection (Benner, Laub & Mehrmann) within its tolerances",
          "[riccati][darex]") {
  for (const Darex& c : darex_cases()) {
    INFO("DAREX example " << c.number);
    if (c.refused != DareFailure::InvalidArgument) {
      CHECK(expect_dare_error([&] { solve_dare(c.A, c.B, c.Q, c.R); }).reason() == c.refused);
      continue;
    }
    MatrixXd X;
    REQUIRE_NOTHROW(X = solve_dare(c.A, c.B, c.Q, c.R));
    const double res = darex_residual(c, X);
    UNSCOPED_INFO("DAREX " << c.number << ": max |residual| = " << res << " (tolerance " << c.tolerance << ")");
    CHECK(res <= c.tolerance);
    // Stabilizing: the closed loop, computed here, is stable.
    CHECK(spectral_radius_of(closed_loop(c.A, c.B, c.R, X)) < 1.0);
    CHECK((X - X.transpose()).norm() <= 1e-12 * X.norm());
  }
}
