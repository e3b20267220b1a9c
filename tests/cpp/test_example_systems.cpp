// Tests of the experiment systems (onlinekf/example_systems.hpp) that the
// other tests, the benchmarks, the CLI and the Python package share: their
// matrices are the ones printed in the paper (Section V; Section VI for the
// input) and in the header, and the float versions are their roundings.
#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>

#include <Eigen/Dense>

#include <cmath>

TEST_CASE("example_systems: paper_system() is the Section V system", "[example_systems]") {
  const auto s = onlinekf::paper_system<double>();
  Eigen::MatrixXd A(3, 3), C(1, 3);
  A << 1, 1, 0,  //
      0, 1, 1,   //
      0, 0, 0.9;
  C << 1, 0, 0;
  CHECK(s.A() == A);
  CHECK(s.C() == C);
  CHECK(s.Q() == Eigen::MatrixXd::Identity(3, 3));
  CHECK(s.R() == Eigen::MatrixXd::Identity(1, 1));
  CHECK(s.q() == 0);
  // Marginally stable: a Jordan block at 1 (rho(A) = 1, Assumption 1).
  CHECK(std::abs(s.spectral_radius() - 1.0) <= 1e-6);
  CHECK(s.is_observable());
}

TEST_CASE("example_systems: paper_system_with_input() adds B = [0; 0; 1]", "[example_systems]") {
  const auto p = onlinekf::paper_system<double>();
  const auto s = onlinekf::paper_system_with_input<double>();
  CHECK(s.A() == p.A());
  CHECK(s.C() == p.C());
  CHECK(s.Q() == p.Q());
  CHECK(s.R() == p.R());
  REQUIRE(s.q() == 1);
  CHECK(s.B() == Eigen::Vector3d(0, 0, 1));
}

TEST_CASE("example_systems: stable_two_output_system() is stable with two outputs", "[example_systems]") {
  const auto s = onlinekf::stable_two_output_system<double>();
  Eigen::MatrixXd A(3, 3), C(2, 3);
  A << 0.8, 0.3, 0,  //
      -0.2, 0.7, 0.1,  //
      0, 0.1, 0.5;
  C << 1, 0, 0,  //
      0, 1, 1;
  CHECK(s.A() == A);
  CHECK(s.C() == C);
  CHECK(s.Q() == 0.5 * Eigen::MatrixXd::Identity(3, 3));
  CHECK(s.R() == 0.3 * Eigen::MatrixXd::Identity(2, 2));
  CHECK(s.m() == 2);
  CHECK(s.spectral_radius() < 1.0);
}

TEST_CASE("example_systems: the float systems are the double ones rounded", "[example_systems][float]") {
  CHECK(onlinekf::paper_system<float>().A() == onlinekf::paper_system<double>().A().cast<float>());
  CHECK(onlinekf::paper_system_with_input<float>().B() ==
        onlinekf::paper_system_with_input<double>().B().cast<float>());
  const auto f = onlinekf::stable_two_output_system<float>();
  const auto d = onlinekf::stable_two_output_system<double>();
  CHECK(f.A() == d.A().cast<float>());
  CHECK(f.C() == d.C().cast<float>());
  CHECK(f.Q() == d.Q().cast<float>());
  CHECK(f.R() == d.R().cast<float>());
}
