// The numerical kernels of include/onlinekf/detail/linalg.hpp against Eigen's
// own decompositions, computed here in the test file as the independent
// reference: eigenvalues read off the real Schur form (vs EigenSolver), the
// symmetric eigenvalues and the PSD square root (vs SelfAdjointEigenSolver),
// the plain-loop Cholesky (vs LLT) and LU (vs PartialPivLU), the smallest
// singular value (vs JacobiSVD), and the PBH test's modulus threshold.
#include <catch2/catch.hpp>

#include <onlinekf/detail/linalg.hpp>
#include <onlinekf/random.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <complex>
#include <vector>

#include "../reference.hpp"

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
namespace d = onlinekf::detail;

MatrixXd random_matrix(onlinekf::NormalGenerator& gen, Eigen::Index r, Eigen::Index c) {
  MatrixXd M(r, c);
  gen.fill(M);
  return M;
}

// Random orthogonal matrix (Q of a Householder QR of a Gaussian matrix).
MatrixXd random_orthogonal(onlinekf::NormalGenerator& gen, Eigen::Index n) {
  return Eigen::HouseholderQR<MatrixXd>(random_matrix(gen, n, n)).householderQ();
}

// The eigenvalues sorted by (real, imaginary) part, for comparing two sets.
std::vector<std::complex<double>> sorted(const Eigen::VectorXcd& v) {
  std::vector<std::complex<double>> out(v.data(), v.data() + v.size());
  std::sort(out.begin(), out.end(), [](const std::complex<double>& a, const std::complex<double>& b) {
    return a.real() != b.real() ? a.real() < b.real() : a.imag() < b.imag();
  });
  return out;
}

}  // namespace

TEST_CASE("linalg: eigenvalues from the Schur form match EigenSolver", "[linalg]") {
  onlinekf::NormalGenerator gen(11);
  for (Eigen::Index n : {1, 2, 3, 5, 8, 20}) {
    for (int trial = 0; trial < 5; ++trial) {
      const MatrixXd A = random_matrix(gen, n, n);
      const Eigen::VectorXcd ref = onlinekf_test::eigen_solver_eigenvalues(A);
      const Eigen::VectorXcd got = d::eigenvalues_dynamic<double>(A);
      REQUIRE(got.size() == n);
      // Well-separated random eigenvalues: both are accurate to ~eps ||A||
      // times their condition numbers; 1e-9 ||A|| is far above that.
      const auto a = sorted(ref), b = sorted(got);
      for (std::size_t i = 0; i < a.size(); ++i) {
        INFO("n = " << n << ", " << a[i] << " vs " << b[i]);
        CHECK(std::abs(a[i] - b[i]) <= 1e-9 * A.norm());
      }
      CHECK(std::abs(d::spectral_radius_dynamic<double>(A) - ref.cwiseAbs().maxCoeff()) <= 1e-9 * A.norm());
    }
  }
  // A rotation by 30 degrees scaled by 1.5: the complex pair 1.5 e^{+-i pi/6}.
  MatrixXd R(2, 2);
  const double c = 1.5 * std::cos(M_PI / 6), s = 1.5 * std::sin(M_PI / 6);
  R << c, -s, s, c;
  const auto ev = sorted(d::eigenvalues_dynamic<double>(R));
  CHECK(std::abs(ev[0] - std::complex<double>(c, -s)) <= 1e-14);
  CHECK(std::abs(ev[1] - std::complex<double>(c, s)) <= 1e-14);
  CHECK(d::spectral_radius_dynamic<double>(R) == Approx(1.5).epsilon(1e-14));
  // A Jordan block: eigenvalue 1 (twice), accurate to ~sqrt(eps).
  MatrixXd J(2, 2);
  J << 1, 1, 0, 1;
  for (const auto& l : d::eigenvalues_dynamic<double>(J)) CHECK(std::abs(l - 1.0) <= 1e-7);
}

TEST_CASE("linalg: symmetric eigenvalues and the PSD square root match SelfAdjointEigenSolver", "[linalg]") {
  onlinekf::NormalGenerator gen(12);
  for (Eigen::Index n : {1, 2, 3, 6, 15}) {
    for (int trial = 0; trial < 4; ++trial) {
      // trial 0: generic; 1: a repeated eigenvalue (3 three times); 2: PSD of
      // rank n - 1; 3: the identity.
      const MatrixXd U = random_orthogonal(gen, n);
      VectorXd lambda = (random_matrix(gen, n, 1).array().abs() + 0.1).matrix();
      if (trial == 1) lambda.head(std::min<Eigen::Index>(3, n)).setConstant(3.0);
      if (trial == 2) lambda(0) = 0.0;
      MatrixXd M = trial == 3 ? MatrixXd(MatrixXd::Identity(n, n)) : MatrixXd(U * lambda.asDiagonal() * U.transpose());
      M = 0.5 * (M + M.transpose());
      const onlinekf_test::SymmetricEigenPairs es = onlinekf_test::self_adjoint_pairs(M);
      const VectorXd got = d::symmetric_eigenvalues_dynamic<double>(M);
      INFO("n = " << n << ", trial " << trial);
      // Both are backward stable: eigenvalues to O(eps ||M||) (Weyl).
      CHECK((got - es.values).cwiseAbs().maxCoeff() <= 1e-13 * std::max(1.0, M.norm()));
      const MatrixXd ref_sqrt = es.vectors * es.values.cwiseMax(0).cwiseSqrt().asDiagonal() *
                                es.vectors.transpose();
      const MatrixXd X = d::psd_sqrt_dynamic<double>(M);
      CHECK(X == X.transpose());
      CHECK((X * X - M).norm() <= 1e-13 * std::max(1.0, M.norm()));
      // The square root is ill conditioned at a zero eigenvalue (error
      // ~ sqrt(eps ||M||)); elsewhere it is accurate to ~eps ||M|| / sqrt(lambda_min).
      CHECK((X - ref_sqrt).norm() <= (trial == 2 ? 1e-7 : 1e-12) * std::max(1.0, M.norm()));
      CHECK(d::symmetric_eigenvalues_dynamic<double>(X).minCoeff() >= -1e-7);
    }
  }
}

TEST_CASE("linalg: PSD and PD checks accept and refuse by the smallest eigenvalue", "[linalg]") {
  MatrixXd M(2, 2);
  M << 2, 1, 1, 2;  // eigenvalues 1, 3
  CHECK_NOTHROW(d::check_symmetric_pd("t", "M", M));
  CHECK_NOTHROW(d::check_symmetric_psd("t", "M", M));
  M << 1, 1, 1, 1;  // eigenvalues 0, 2
  CHECK_NOTHROW(d::check_symmetric_psd("t", "M", M));
  CHECK_THROWS_AS(d::check_symmetric_pd("t", "M", M), std::invalid_argument);
  M << 1, 2, 2, 1;  // eigenvalues -1, 3
  CHECK_THROWS_WITH(d::check_symmetric_psd("t", "M", M), Catch::Matchers::Contains("smallest eigenvalue -1"));
}

TEST_CASE("linalg: plain-loop Cholesky matches Eigen's LLT and refuses indefinite matrices", "[linalg]") {
  onlinekf::NormalGenerator gen(13);
  for (Eigen::Index n : {1, 2, 4, 9, 30}) {
    const MatrixXd G = random_matrix(gen, n, n);
    const MatrixXd M = G * G.transpose() + 0.1 * MatrixXd::Identity(n, n);
    const Eigen::LLT<MatrixXd> llt(M);
    REQUIRE(llt.info() == Eigen::Success);
    MatrixXd L = M;
    REQUIRE(d::cholesky_in_place<double>(L));
    const MatrixXd Lref = llt.matrixL();
    INFO("n = " << n);
    CHECK((L - Lref).norm() <= 1e-12 * Lref.norm() * double(n));
    CHECK(L.triangularView<Eigen::StrictlyUpper>().toDenseMatrix().isZero(0.0));
    CHECK((d::cholesky_lower_dynamic<double>(M) - Lref).norm() <= 1e-12 * Lref.norm() * double(n));
    const MatrixXd B = random_matrix(gen, n, 3);
    const MatrixXd X = d::cholesky_solve<double>(L, B), Xref = llt.solve(B);
    CHECK((X - Xref).norm() <= 1e-10 * Xref.norm());
  }
  MatrixXd S(2, 2);
  S << 1, 2, 2, 1;  // indefinite
  MatrixXd L = S;
  CHECK_FALSE(d::cholesky_in_place<double>(L));
  CHECK(Eigen::LLT<MatrixXd>(S).info() != Eigen::Success);
  CHECK_THROWS_AS(d::cholesky_lower_dynamic<double>(S), std::domain_error);
  S << 1, 1, 1, 1;  // singular: the second pivot is 0
  L = S;
  CHECK_FALSE(d::cholesky_in_place<double>(L));
}

TEST_CASE("linalg: plain-loop LU solve with partial pivoting matches Eigen's PartialPivLU", "[linalg]") {
  onlinekf::NormalGenerator gen(14);
  for (Eigen::Index n : {1, 2, 3, 7, 25}) {
    MatrixXd W = random_matrix(gen, n, n) + double(n) * MatrixXd::Identity(n, n);
    if (n > 1) W(0, 0) = 0.0;  // needs a row exchange
    const MatrixXd B = random_matrix(gen, n, 4);
    const MatrixXd Xref = Eigen::PartialPivLU<MatrixXd>(W).solve(B);
    const MatrixXd X = d::lu_solve<double>(d::lu_factor<double>(W), B);
    INFO("n = " << n);
    CHECK((X - Xref).norm() <= 1e-11 * Xref.norm());
    CHECK((W * X - B).norm() <= 1e-12 * W.norm() * X.norm() * double(n));
  }
  // Without pivoting, [[1e-20, 1], [1, 1]] loses everything; with it the
  // solution of W x = (1, 2) is (1, 1) to rounding.
  MatrixXd W(2, 2);
  W << 1e-20, 1, 1, 1;
  const MatrixXd x = d::lu_solve<double>(d::lu_factor<double>(W), (MatrixXd(2, 1) << 1, 2).finished());
  CHECK(x(0) == Approx(1.0).epsilon(1e-15));
  CHECK(x(1) == Approx(1.0).epsilon(1e-15));
  // A singular W gives non-finite entries (the DARE's iteration checks for them).
  W << 1, 2, 2, 4;
  CHECK_FALSE(d::lu_solve<double>(d::lu_factor<double>(W), MatrixXd::Identity(2, 2)).allFinite());
}

TEST_CASE("linalg: smallest singular value matches JacobiSVD, tall, wide and rank-deficient", "[linalg]") {
  onlinekf::NormalGenerator gen(15);
  for (auto shape : std::vector<std::pair<Eigen::Index, Eigen::Index>>{{1, 1}, {3, 3}, {4, 7}, {7, 4}, {10, 16}}) {
    for (int deficient = 0; deficient < 2; ++deficient) {
      MatrixXd M = random_matrix(gen, shape.first, shape.second);
      if (deficient && std::min(shape.first, shape.second) > 1) {
        // Rank min(r, c) - 1: one row (or column) a combination of the others.
        if (M.rows() <= M.cols())
          M.row(0) = 0.5 * M.row(1) - 2.0 * M.row(M.rows() - 1);
        else
          M.col(0) = 0.5 * M.col(1) - 2.0 * M.col(M.cols() - 1);
      }
      const VectorXd sv = onlinekf_test::jacobi_singular_values(M);
      const double got = d::smallest_singular_value_dynamic<double>(M);
      INFO(M.rows() << "x" << M.cols() << ", deficient " << deficient << ": " << got << " vs "
                    << sv(sv.size() - 1));
      // Absolute accuracy O(eps ||M||) for both.
      CHECK(std::abs(got - sv(sv.size() - 1)) <= 1e-13 * sv(0));
      const VectorXd all = d::singular_values_dynamic<double>(M);
      CHECK((all - sv).cwiseAbs().maxCoeff() <= 1e-13 * sv(0));
    }
  }
}

TEST_CASE("linalg: PBH test, with and without its modulus threshold", "[linalg]") {
  // A = diag(1, 0.5, 1.2), B = e_2: the modes 1 and 1.2 are uncontrollable.
  MatrixXd A = MatrixXd::Zero(3, 3), B = MatrixXd::Zero(3, 1);
  A.diagonal() << 1.0, 0.5, 1.2;
  B(1, 0) = 1.0;
  std::complex<double> mode;
  // Default: |lambda| >= 1 - sqrt(eps): the marginal mode 1 is found first.
  REQUIRE(d::find_uncontrollable_unstable_mode_dynamic<double>(A, B, &mode));
  CHECK(std::abs(mode - 1.0) <= 1e-12);
  // From 1 + sqrt(eps): only the unstable mode 1.2 counts.
  const double from = 1.0 + std::sqrt(d::eps<double>());
  REQUIRE(d::find_uncontrollable_unstable_mode_dynamic<double>(A, B, &mode, from));
  CHECK(std::abs(mode - 1.2) <= 1e-12);
  // Both reachable through B = [e_1, e_3]: nothing is found.
  MatrixXd B2 = MatrixXd::Zero(3, 2);
  B2(0, 0) = B2(2, 1) = 1.0;
  CHECK_FALSE(d::find_uncontrollable_unstable_mode_dynamic<double>(A, B2, &mode));
  // Only the marginal mode uncontrollable: found by default, not from 1 + sqrt(eps).
  MatrixXd B3 = MatrixXd::Zero(3, 1);
  B3(2, 0) = 1.0;
  CHECK(d::find_uncontrollable_unstable_mode_dynamic<double>(A, B3, &mode));
  CHECK_FALSE(d::find_uncontrollable_unstable_mode_dynamic<double>(A, B3, &mode, from));
  // A complex pair 1.5 e^{+-i pi/6} not reached by a zero input.
  MatrixXd Ar(2, 2);
  Ar << 1.5 * std::cos(M_PI / 6), -1.5 * std::sin(M_PI / 6), 1.5 * std::sin(M_PI / 6), 1.5 * std::cos(M_PI / 6);
  REQUIRE(d::find_uncontrollable_unstable_mode_dynamic<double>(Ar, MatrixXd::Zero(2, 1), &mode));
  CHECK(std::abs(std::abs(mode) - 1.5) <= 1e-12);
  CHECK_FALSE(d::find_uncontrollable_unstable_mode_dynamic<double>(Ar, MatrixXd::Identity(2, 1), &mode));
  // float input (tested in double, with float tolerances).
  std::complex<float> fmode;
  CHECK(d::find_uncontrollable_unstable_mode_dynamic<float>(A.cast<float>(), B.cast<float>(), &fmode));
  CHECK(std::abs(fmode - 1.0f) <= 1e-5f);
}
