// Tests of NormalGenerator (onlinekf/random.hpp): the documented algorithm
// (Marsaglia's polar method on std::mt19937_64, whose output the C++
// standard fixes) against a reference written in support.hpp, determinism,
// and the moments of N(0, 1) over 1e6 draws (tolerances derived from the
// variance of each estimator, in a comment).
#include <catch2/catch.hpp>

#include <onlinekf/random.hpp>

#include <Eigen/Core>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "support.hpp"

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using onlinekf::NormalGenerator;

}  // namespace

TEST_CASE("random: NormalGenerator is the documented polar method on mt19937_64", "[random]") {
  for (std::uint64_t seed : {std::uint64_t(0), std::uint64_t(1), std::uint64_t(42), std::uint64_t(0xdeadbeefcafeULL)}) {
    INFO("seed " << seed);
    NormalGenerator g(seed);
    onlinekf_test::ReferencePolar ref(seed);
    int mismatches = 0;
    for (int i = 0; i < 10001; ++i)  // odd count: ends on a fresh pair
      if (g() != ref()) ++mismatches;
    CHECK(mismatches == 0);
  }
  // The default seed is 0.
  NormalGenerator d, z(0);
  for (int i = 0; i < 100; ++i) REQUIRE(d() == z());
}

TEST_CASE("random: NormalGenerator same seed same sequence, different seeds differ", "[random]") {
  NormalGenerator a(7), b(7), c(8);
  std::vector<double> va, vb, vc;
  for (int i = 0; i < 1000; ++i) {
    va.push_back(a());
    vb.push_back(b());
    vc.push_back(c());
  }
  CHECK(va == vb);
  int equal = 0;
  for (int i = 0; i < 1000; ++i) equal += (va[std::size_t(i)] == vc[std::size_t(i)]);
  CHECK(equal == 0);

  // fill() draws the same numbers, in index order, as repeated operator().
  NormalGenerator f(7);
  VectorXd x(1000);
  f.fill(x);
  for (int i = 0; i < 1000; ++i) REQUIRE(x(i) == va[std::size_t(i)]);
  // ... into a float vector (rounded) and into a matrix (column-major order).
  NormalGenerator ff(7), fm(7);
  Eigen::VectorXf xf(10);
  ff.fill(xf);
  MatrixXd M(2, 5);
  fm.fill(M);
  for (int i = 0; i < 10; ++i) {
    CHECK(xf(i) == static_cast<float>(va[std::size_t(i)]));
    CHECK(M(i % 2, i / 2) == va[std::size_t(i)]);
  }
  // ... and into an expression such as a block.
  NormalGenerator fb(7);
  MatrixXd Z = MatrixXd::Zero(3, 3);
  fb.fill(Z.col(1));
  CHECK(Z.col(1) == Eigen::Vector3d(va[0], va[1], va[2]));
  CHECK(Z.col(0).isZero(0));
  CHECK(Z.col(2).isZero(0));
}

TEST_CASE("random: NormalGenerator moments over 1e6 draws", "[random]") {
  // For x ~ N(0,1): E x = 0, E x^2 = 1, E x^3 = 0, E x^4 = 3, E x^6 = 15,
  // E x^8 = 105.  The sample mean of N iid copies of g(x) has sd
  // sqrt(Var g(x) / N):
  //   g = x   : Var 1              -> sd 1e-3 at N = 1e6
  //   g = x^2 : Var 3 - 1   = 2    -> sd 1.41e-3
  //   g = x^3 : Var 15 - 0  = 15   -> sd 3.87e-3
  //   g = x^4 : Var 105 - 9 = 96   -> sd 9.80e-3
  //   g = 1{x > 1}: p = Phi(-1) = 0.15865525393145707
  //       (python3 -c "import scipy.stats as st; print(repr(st.norm.sf(1)))"),
  //       Var p (1 - p)            -> sd 3.65e-4
  // Each is checked in a 6-sigma band.  The fourth moment (E x^4 = 3, i.e.
  // kurtosis 3) is the test against a wrong, non-Gaussian transform.
  const double N = 1e6;
  NormalGenerator g(2024);
  double s1 = 0, s2 = 0, s3 = 0, s4 = 0, tail = 0;
  for (int i = 0; i < 1000000; ++i) {
    const double x = g();
    const double x2 = x * x;
    s1 += x;
    s2 += x2;
    s3 += x2 * x;
    s4 += x2 * x2;
    tail += (x > 1.0);
  }
  const double p = 0.15865525393145707;
  CHECK(std::abs(s1 / N) <= 6.0 * std::sqrt(1.0 / N));
  CHECK(std::abs(s2 / N - 1.0) <= 6.0 * std::sqrt(2.0 / N));
  CHECK(std::abs(s3 / N) <= 6.0 * std::sqrt(15.0 / N));
  CHECK(std::abs(s4 / N - 3.0) <= 6.0 * std::sqrt(96.0 / N));
  CHECK(std::abs(tail / N - p) <= 6.0 * std::sqrt(p * (1 - p) / N));

  // Consecutive draws are uncorrelated (the two values of a polar pair too):
  // the mean of x_{2i} x_{2i+1} over N/2 pairs has sd sqrt(1 / (N/2)) = 1.41e-3.
  NormalGenerator h(99);
  double s = 0;
  for (int i = 0; i < 500000; ++i) s += h() * h();
  CHECK(std::abs(s / 5e5) <= 6.0 * std::sqrt(1.0 / 5e5));
}

// ---------------------------------------------------------------------------
// Simulator
// ---------------------------------------------------------------------------
