// Tests of LinearSystem (onlinekf/linear_system.hpp): validation, accessors,
// spectral radius, observability and noise controllability.
//
// Expected values are closed forms (rotation matrices, Jordan blocks, diagonal
// systems) or hand-computed Kalman/observability ranks, written out below.

#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/linear_system.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "support.hpp"

// Every member compiles for float, double and fixed sizes (n = 3, m = 1,
// q = 1: the paper's system with an input; n = 2, m = 2, no inputs; fixed n
// with dynamic m and q).
template class onlinekf::LinearSystem<float>;
template class onlinekf::LinearSystem<double>;
template class onlinekf::LinearSystem<double, 3, 1, 1>;
template class onlinekf::LinearSystem<float, 3, 1, 1>;
template class onlinekf::LinearSystem<double, 2, 2, 0>;
template class onlinekf::LinearSystem<double, 3, Eigen::Dynamic, Eigen::Dynamic>;

namespace {

using Catch::Matchers::Contains;
using Eigen::MatrixXd;
using onlinekf::LinearSystem;
using System = LinearSystem<double>;

// A valid 2-state, 2-output, 1-input system used as the base for the
// validation tests; each test breaks exactly one argument.
struct Base {
  MatrixXd A{2, 2}, B{2, 1}, C{2, 2}, Q{2, 2}, R{2, 2};
  Base() {
    A << 0.5, 0.2, -0.1, 0.7;
    B << 1, 0;
    C << 1, 0, 0.5, 1;
    Q << 2, 0.5, 0.5, 1;
    R << 1, 0.2, 0.2, 0.5;
  }
};

using onlinekf_test::invalid_argument_message;

// A and C of the paper's system (onlinekf/example_systems.hpp).
MatrixXd paper_A() { return onlinekf::paper_system<double>().A(); }
MatrixXd paper_C() { return onlinekf::paper_system<double>().C(); }

}  // namespace

TEST_CASE("linear_system: a valid system is stored unchanged", "[linear_system]") {
  const Base b;
  const System s(b.A, b.B, b.C, b.Q, b.R);
  CHECK(s.n() == 2);
  CHECK(s.m() == 2);
  CHECK(s.q() == 1);
  // Stored bit for bit: nothing symmetrised or rescaled.
  CHECK(s.A() == b.A);
  CHECK(s.B() == b.B);
  CHECK(s.C() == b.C);
  CHECK(s.Q() == b.Q);
  CHECK(s.R() == b.R);

  // Autonomous system: q() == 0 and B() is n x 0.
  const System a(b.A, b.C, b.Q, b.R);
  CHECK(a.n() == 2);
  CHECK(a.m() == 2);
  CHECK(a.q() == 0);
  CHECK(a.B().rows() == 2);
  CHECK(a.B().cols() == 0);

  // Non-square C (1 output, 3 states) and several inputs.
  const System p(paper_A(), MatrixXd::Ones(3, 2), paper_C(), MatrixXd::Identity(3, 3), MatrixXd::Identity(1, 1));
  CHECK(p.n() == 3);
  CHECK(p.m() == 1);
  CHECK(p.q() == 2);

  // Q = 0 is PSD and allowed.
  CHECK_NOTHROW(System(b.A, b.C, MatrixXd::Zero(2, 2), b.R));
}

TEST_CASE("linear_system: wrong shapes and empty matrices are rejected, naming the argument", "[linear_system]") {
  const Base b;
  SECTION("A") {
    CHECK_THAT(invalid_argument_message([&] { System(MatrixXd::Ones(2, 3), b.B, b.C, b.Q, b.R); }),
               Contains("LinearSystem: A "));
    CHECK_THAT(invalid_argument_message([&] { System(MatrixXd(0, 0), MatrixXd(0, 1), MatrixXd(1, 0), MatrixXd(0, 0),
                                                     MatrixXd::Identity(1, 1)); }),
               Contains("LinearSystem: A must not be empty"));
  }
  SECTION("B") {
    CHECK_THAT(invalid_argument_message([&] { System(b.A, MatrixXd::Ones(3, 1), b.C, b.Q, b.R); }),
               Contains("LinearSystem: B "));
  }
  SECTION("C") {
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, MatrixXd::Ones(2, 3), b.Q, b.R); }),
               Contains("LinearSystem: C "));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, MatrixXd(0, 2), b.Q, MatrixXd(0, 0)); }),
               Contains("LinearSystem: C must not be empty"));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.C.leftCols(1), b.Q, b.R); }),
               Contains("LinearSystem: C "));
  }
  SECTION("Q") {
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, MatrixXd::Identity(3, 3), b.R); }),
               Contains("LinearSystem: Q "));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, MatrixXd::Identity(2, 1), b.R); }),
               Contains("LinearSystem: Q "));
  }
  SECTION("R") {
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, b.Q, MatrixXd::Identity(1, 1)); }),
               Contains("LinearSystem: R "));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, b.Q, MatrixXd::Identity(2, 3)); }),
               Contains("LinearSystem: R "));
  }
}

TEST_CASE("linear_system: NaN and Inf entries are rejected, naming the argument", "[linear_system]") {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (double bad : {nan, inf, -inf}) {
    INFO("bad value " << bad);
    Base b;
    MatrixXd A = b.A, B = b.B, C = b.C, Q = b.Q, R = b.R;
    A(1, 0) = bad;
    B(1, 0) = bad;
    C(0, 1) = bad;
    Q(1, 1) = bad;  // on the diagonal: still "symmetric"
    R(0, 0) = bad;
    CHECK_THAT(invalid_argument_message([&] { System(A, b.B, b.C, b.Q, b.R); }), Contains("LinearSystem: A has a NaN"));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, B, b.C, b.Q, b.R); }), Contains("LinearSystem: B has a NaN"));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, C, b.Q, b.R); }), Contains("LinearSystem: C has a NaN"));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, Q, b.R); }), Contains("LinearSystem: Q has a NaN"));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, b.Q, R); }), Contains("LinearSystem: R has a NaN"));
    // Off-diagonal, symmetric placement in Q and R.
    Q = b.Q;
    Q(0, 1) = Q(1, 0) = bad;
    R = b.R;
    R(0, 1) = R(1, 0) = bad;
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, Q, b.R); }), Contains("LinearSystem: Q "));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, b.Q, R); }), Contains("LinearSystem: R "));
  }
}

TEST_CASE("linear_system: Q and R must be symmetric, Q PSD, R PD", "[linear_system]") {
  const Base b;
  SECTION("Q not symmetric") {
    MatrixXd Q(2, 2);
    Q << 2, 0.5, 0.4, 1;
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, Q, b.R); }),
               Contains("LinearSystem: Q must be symmetric"));
  }
  SECTION("nearly symmetric Q (asymmetry 1e-3) is rejected, not fixed") {
    MatrixXd Q = b.Q;
    Q(0, 1) += 1e-3;
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, Q, b.R); }),
               Contains("LinearSystem: Q must be symmetric"));
  }
  SECTION("Q with a negative eigenvalue") {
    MatrixXd Q(2, 2);
    Q << 1, 2, 2, 1;  // eigenvalues 3 and -1
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, Q, b.R); }),
               Contains("LinearSystem: Q must be positive semidefinite"));
    // A small negative eigenvalue (-1e-6 relative), far above rounding level.
    Q << 1, 0, 0, -1e-6;
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, Q, b.R); }),
               Contains("LinearSystem: Q must be positive semidefinite"));
  }
  SECTION("R singular") {
    MatrixXd R(2, 2);
    R << 1, 1, 1, 1;  // eigenvalues 2 and 0
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, b.Q, R); }),
               Contains("LinearSystem: R must be positive definite"));
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, b.Q, MatrixXd::Zero(2, 2)); }),
               Contains("LinearSystem: R must be positive definite"));
    R << 1, 0, 0, -1;
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, b.Q, R); }),
               Contains("LinearSystem: R must be positive definite"));
  }
  SECTION("R not symmetric") {
    MatrixXd R(2, 2);
    R << 1, 0.2, 0.1, 0.5;
    CHECK_THAT(invalid_argument_message([&] { System(b.A, b.B, b.C, b.Q, R); }),
               Contains("LinearSystem: R must be symmetric"));
  }
}

TEST_CASE("linear_system: spectral_radius matches closed forms", "[linear_system]") {
  const MatrixXd C = MatrixXd::Ones(1, 2);
  const MatrixXd R = MatrixXd::Identity(1, 1);
  SECTION("scaled rotation: eigenvalues r e^{+-i theta}, radius r") {
    for (double r : {0.3, 0.95, 1.0, 1.3}) {
      for (double theta : {0.1, 1.0, 2.5}) {
        MatrixXd A(2, 2);
        A << std::cos(theta), -std::sin(theta), std::sin(theta), std::cos(theta);
        A *= r;
        const System s(A, C, MatrixXd::Identity(2, 2), R);
        CHECK(s.spectral_radius() == Approx(r).epsilon(1e-13));
      }
    }
  }
  SECTION("Jordan block: radius |lambda|") {
    // J = lambda I + N (3x3, N the shift).  A perturbation of size delta moves
    // the eigenvalues of a 3x3 Jordan block by up to delta^{1/3}; with delta ~
    // eps ||J|| ~ 2e-16 that is ~6e-6, so allow 1e-4 relative.
    for (double lambda : {0.7, -0.9, 1.0}) {
      MatrixXd J(3, 3);
      J << lambda, 1, 0, 0, lambda, 1, 0, 0, lambda;
      const System s(J, MatrixXd::Ones(1, 3), MatrixXd::Identity(3, 3), R);
      CHECK(s.spectral_radius() == Approx(std::abs(lambda)).epsilon(1e-4));
    }
  }
  SECTION("similarity transform of a diagonal matrix") {
    // A = T diag(0.2, -0.85, 0.5) T^{-1}: radius 0.85.
    MatrixXd T(3, 3);
    T << 1, 2, 0, 0, 1, 3, 1, 0, 1;  // det = 7
    const MatrixXd A = T * Eigen::Vector3d(0.2, -0.85, 0.5).asDiagonal() * T.inverse();
    const System s(A, MatrixXd::Ones(1, 3), MatrixXd::Identity(3, 3), R);
    CHECK(s.spectral_radius() == Approx(0.85).epsilon(1e-12));
  }
  SECTION("paper system: eigenvalues 1, 1, 0.9") {
    const System s(paper_A(), paper_C(), MatrixXd::Identity(3, 3), R);
    CHECK(s.spectral_radius() == Approx(1.0).epsilon(1e-6));  // double eigenvalue: ~sqrt(eps) accurate
  }
}

TEST_CASE("linear_system: observability and noise controllability of hand-built cases", "[linear_system]") {
  const MatrixXd R1 = MatrixXd::Identity(1, 1);
  const MatrixXd I2 = MatrixXd::Identity(2, 2);
  SECTION("paper system is observable and noise-controllable") {
    // O_3 = [1 0 0; 1 1 0; 1 2 1], rank 3; Q = I.
    const System s(paper_A(), paper_C(), MatrixXd::Identity(3, 3), R1);
    CHECK(s.is_observable());
    CHECK(s.is_noise_controllable());
  }
  SECTION("observable and unobservable pairs") {
    MatrixXd A(2, 2), C(1, 2);
    A << 0.5, 0, 0, 0.7;
    C << 1, 1;  // O = [1 1; 0.5 0.7], det 0.2
    CHECK(System(A, C, I2, R1).is_observable());
    C << 1, 0;  // the second mode is invisible
    CHECK_FALSE(System(A, C, I2, R1).is_observable());
    A << 0.5, 0, 0, 0.5;  // repeated eigenvalue, one output: never observable
    C << 1, 1;
    CHECK_FALSE(System(A, C, I2, R1).is_observable());
    A << 0.5, 1, 0, 0.5;  // Jordan block seen from the chain's end: O = [1 0; 0.5 1]
    C << 1, 0;
    CHECK(System(A, C, I2, R1).is_observable());
    C << 0, 1;  // ... and from its start: O = [0 1; 0 0.5], rank 1
    CHECK_FALSE(System(A, C, I2, R1).is_observable());
  }
  SECTION("the rank tolerance argument of is_observable") {
    // O = [1 1e-10; 0.5 0.7e-10]: det 2e-11, sigma_max ~ 1.118, so sigma_min ~
    // 1.8e-11.  Full rank at numpy's default tolerance (2 * 1.118 * eps ~ 5e-16),
    // rank 1 at tol = 1e-6.
    MatrixXd A(2, 2), C(1, 2);
    A << 0.5, 0, 0, 0.7;
    C << 1, 1e-10;
    const System s(A, C, I2, R1);
    CHECK(s.is_observable());
    CHECK_FALSE(s.is_observable(1e-6));
  }
  SECTION("noise controllability") {
    MatrixXd A(2, 2), Q(2, 2);
    const MatrixXd C = MatrixXd::Ones(1, 2);
    Q << 0, 0, 0, 1;  // singular Q: noise enters the second state only
    A << 1, 1, 0, 1;  // ... and A carries it to the first: [e2, A e2] = [0 1; 1 1]
    CHECK(System(A, C, Q, R1).is_noise_controllable());
    A << 0.5, 0, 0, 0.7;  // decoupled: the first state never sees noise
    CHECK_FALSE(System(A, C, Q, R1).is_noise_controllable());
    CHECK_FALSE(System(A, C, MatrixXd::Zero(2, 2), R1).is_noise_controllable());
    CHECK(System(A, C, I2, R1).is_noise_controllable());
    // Rank-one non-diagonal Q = v v^T, v = (1, 1): [v, A v] = [1 0.5; 1 0.7], det 0.2.
    Q << 1, 1, 1, 1;
    CHECK(System(A, C, Q, R1).is_noise_controllable());
    // ... but with A = 0.5 I, A v is parallel to v.
    CHECK_FALSE(System(0.5 * I2, C, Q, R1).is_noise_controllable());
  }
}

TEST_CASE("linear_system: float instantiation", "[linear_system]") {
  using SystemF = LinearSystem<float>;
  const Eigen::MatrixXf A = paper_A().cast<float>();
  const Eigen::MatrixXf C = paper_C().cast<float>();
  const SystemF s(A, C, Eigen::MatrixXf::Identity(3, 3), Eigen::MatrixXf::Identity(1, 1));
  static_assert(std::is_same<decltype(s.spectral_radius()), float>::value, "float system, float results");
  CHECK(s.n() == 3);
  CHECK(s.m() == 1);
  CHECK(s.q() == 0);
  CHECK(s.A() == A);
  // Double eigenvalue at 1: float eigenvalues accurate to ~sqrt(1.2e-7) ~ 3.5e-4.
  CHECK(s.spectral_radius() == Approx(1.0).epsilon(2e-3));
  CHECK(s.is_observable());
  CHECK(s.is_noise_controllable());
  // Validation also works in float.
  Eigen::MatrixXf Q = Eigen::MatrixXf::Identity(3, 3);
  Q(0, 2) = 1e-3f;
  CHECK_THAT(invalid_argument_message([&] { SystemF(A, C, Q, Eigen::MatrixXf::Identity(1, 1)); }),
             Contains("LinearSystem: Q must be symmetric"));
}

TEST_CASE("linear_system: fixed-size instantiations", "[linear_system]") {
  const Eigen::Matrix3d A = paper_A();
  const Eigen::Matrix<double, 1, 3> C = paper_C();
  const Eigen::Matrix3d Q = Eigen::Matrix3d::Identity();
  const Eigen::Matrix<double, 1, 1> R = Eigen::Matrix<double, 1, 1>::Identity();

  SECTION("N = 3, M = 1, U dynamic (autonomous)") {
    const LinearSystem<double, 3, 1> s(A, C, Q, R);
    static_assert(std::is_same<std::decay_t<decltype(s.A())>, Eigen::Matrix3d>::value, "fixed-size A");
    CHECK(s.n() == 3);
    CHECK(s.m() == 1);
    CHECK(s.q() == 0);
    CHECK(s.A() == A);
    CHECK(s.is_observable());
    CHECK(s.is_noise_controllable());
    CHECK(s.spectral_radius() == Approx(1.0).epsilon(1e-6));
  }
  SECTION("N = 3, M = 1, U = 0 (no inputs)") {
    const LinearSystem<double, 3, 1, 0> s(A, C, Q, R);
    static_assert(std::is_same<std::decay_t<decltype(s.B())>, Eigen::Matrix<double, 3, 0>>::value, "3x0 B");
    CHECK(s.q() == 0);
    CHECK(s.is_observable());
  }
  SECTION("N = 3, M = 1, U = 2") {
    Eigen::Matrix<double, 3, 2> B;
    B << 1, 0, 0, 1, 1, 1;
    const LinearSystem<double, 3, 1, 2> s(A, B, C, Q, R);
    CHECK(s.q() == 2);
    CHECK(s.B() == B);
    // The wrong number of inputs for U = 2 is rejected, naming B.
    CHECK_THAT(invalid_argument_message([&] { LinearSystem<double, 3, 1, 2>(A, MatrixXd::Ones(3, 1), C, Q, R); }),
               Contains("LinearSystem: B "));
  }
}

TEST_CASE("linear_system: dynamic inputs of the wrong size for a fixed-size system are rejected",
          "[linear_system]") {
  const Eigen::Matrix3d Q = Eigen::Matrix3d::Identity();
  const MatrixXd A2 = MatrixXd::Identity(2, 2) * 0.5;
  const MatrixXd C2 = MatrixXd::Ones(1, 2);
  const MatrixXd Q2 = MatrixXd::Identity(2, 2);
  const MatrixXd R1 = MatrixXd::Identity(1, 1);
  // With B: a 2-state system for N = 3 is refused, naming A.
  CHECK_THAT(invalid_argument_message([&] { LinearSystem<double, 3, 1>(A2, MatrixXd::Ones(2, 1), C2, Q2, R1); }),
             Contains("LinearSystem: A "));
  // Two outputs for M = 1, naming C.
  CHECK_THAT(invalid_argument_message([&] {
               LinearSystem<double, 3, 1>(paper_A(), MatrixXd::Ones(2, 3), MatrixXd(Q), MatrixXd::Identity(2, 2));
             }),
             Contains("LinearSystem: C "));
  // Autonomous constructor: the same 2-state system for N = 3 must also be
  // refused with std::invalid_argument naming A (not an Eigen assertion, and not
  // a complaint about the B the constructor made up itself).
  CHECK_THAT(invalid_argument_message([&] { LinearSystem<double, 3, 1>(A2, C2, Q2, R1); }),
             Contains("LinearSystem: A "));
}

TEST_CASE("linear_system: float / double / fixed-size paper systems agree", "[linear_system][instantiation]") {
  const auto d = onlinekf_test::paper_system_sized<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>();
  const auto f = onlinekf_test::paper_system_sized<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>();
  const auto x = onlinekf_test::paper_system_sized<double, 3, 1, 1>();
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
