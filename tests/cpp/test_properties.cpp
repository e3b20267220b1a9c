// Randomized property tests over the public API.
//
// Every random input comes from a std::mt19937_64 with a fixed seed taken
// from GENERATE(range(...)), so a failure names its seed and reproduces
// exactly.  The properties, checked for valid and invalid input alike:
//   * nothing crashes, and every value the API returns is finite;
//   * every error is a documented type (std::invalid_argument, or
//     std::domain_error / onlinekf::DareError) whose message names the
//     offending argument;
//   * a rejected call leaves the object bit-for-bit unchanged.
// The expected outcome is derived here, independently of the library: which
// argument is invalid (the corruption is planted by the test), when a DARE is
// guaranteed solvable (Q > 0 and B of full row rank), or guaranteed to fail
// (a planted uncontrollable or unobservable unstable mode).
//
// The predictor properties run for OnlinePredictor, MultiStepPredictor and
// InputPredictor (the cases of predictor_conformance.hpp).
#include <catch2/catch.hpp>

#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/linear_system.hpp>
#include <onlinekf/random.hpp>
#include <onlinekf/riccati.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "predictor_conformance.hpp"
#include "reference.hpp"
#include "support.hpp"

namespace {

using onlinekf_test::InputCase;
using onlinekf_test::MultiStepCase;
using onlinekf_test::OnlineCase;
using onlinekf_test::same_bits;
using onlinekf_test::spectral_radius_of;
using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;

// ---------------------------------------------------------------------------
// Reproducible random numbers (the raw mt19937_64 output is fixed by the
// standard; the distributions below are written out, not std::'s).
// ---------------------------------------------------------------------------
struct Rng {
  explicit Rng(std::uint64_t seed) : engine(seed), normal_gen(seed ^ 0x9e3779b97f4a7c15ULL) {}

  double uniform(double a, double b) { return a + (b - a) * (static_cast<double>(engine() >> 11) * 0x1.0p-53); }
  // Integer in [a, b].
  int integer(int a, int b) { return a + static_cast<int>(engine() % static_cast<std::uint64_t>(b - a + 1)); }
  bool coin(double p_true = 0.5) { return uniform(0.0, 1.0) < p_true; }
  Mat normal(Eigen::Index rows, Eigen::Index cols) {
    Mat M(rows, cols);
    normal_gen.fill(M);
    return M;
  }

  std::mt19937_64 engine;
  onlinekf::NormalGenerator normal_gen;
};

// ---------------------------------------------------------------------------
// Random systems.
// ---------------------------------------------------------------------------

// Random n x n A scaled to spectral radius rho (stable, marginal or explosive).
Mat random_A(Rng& rng, Eigen::Index n, double rho) {
  Mat A = rng.normal(n, n);
  double r = spectral_radius_of(A);
  while (!(r > 1e-3)) {  // (almost) nilpotent draw: draw again
    A = rng.normal(n, n);
    r = spectral_radius_of(A);
  }
  return A * (rho / r);
}

// A target spectral radius: stable, exactly 1 (marginal) or explosive.
double random_rho(Rng& rng) {
  switch (rng.integer(0, 3)) {
    case 0: return rng.uniform(0.05, 0.6);
    case 1: return rng.uniform(0.6, 0.99);
    case 2: return 1.0;
    default: return rng.uniform(1.01, 1.6);
  }
}

// Exactly symmetric: (M + M^T) / 2 rounds both triangles the same way.
Mat symmetrized(const Mat& M) { return 0.5 * (M + M.transpose()); }

// Symmetric PSD n x n of rank r (r = 0 gives the zero matrix).
Mat random_psd(Rng& rng, Eigen::Index n, Eigen::Index r) {
  if (r == 0) return Mat::Zero(n, n);
  const Mat L = rng.normal(n, r);
  return symmetrized(L * L.transpose());
}

// Symmetric PD m x m, smallest eigenvalue >= 0.1.
Mat random_pd(Rng& rng, Eigen::Index m) {
  return symmetrized(random_psd(rng, m, m) + 0.1 * Mat::Identity(m, m));
}

struct SystemData {
  Mat A, B, C, Q, R;
  bool q_full_rank = false;
};

SystemData random_system(Rng& rng) {
  SystemData s;
  const Eigen::Index n = rng.integer(1, 4), m = rng.integer(1, 4);
  s.A = random_A(rng, n, random_rho(rng));
  s.C = rng.normal(m, n);
  const Eigen::Index rank = rng.coin(0.6) ? n : rng.integer(0, static_cast<int>(n) - 1);
  s.Q = random_psd(rng, n, rank);
  s.q_full_rank = rank == n;
  if (s.q_full_rank) s.Q = symmetrized(s.Q + 0.1 * Mat::Identity(n, n));
  s.R = random_pd(rng, m);
  s.B = Mat(n, 0);
  return s;
}

// ---------------------------------------------------------------------------
// Helpers for the assertions.
// ---------------------------------------------------------------------------

bool contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

// What f threw: "" when nothing.  Any exception type other than the allowed
// ones fails the test.
enum class Thrown { Nothing, InvalidArgument, DomainError, DareError };

struct Outcome {
  Thrown kind = Thrown::Nothing;
  std::string message;
  onlinekf::DareFailure reason = onlinekf::DareFailure::InvalidArgument;
};

template <typename F>
Outcome run_catching(F&& f) {
  Outcome out;
  try {
    f();
  } catch (const onlinekf::DareError& e) {
    out.kind = Thrown::DareError;
    out.message = e.what();
    out.reason = e.reason();
  } catch (const std::invalid_argument& e) {
    out.kind = Thrown::InvalidArgument;
    out.message = e.what();
  } catch (const std::domain_error& e) {
    out.kind = Thrown::DomainError;
    out.message = e.what();
  } catch (const std::exception& e) {
    FAIL("undocumented exception type, what(): " << e.what());
  } catch (...) {
    FAIL("a non-std exception");
  }
  return out;
}

// Relative residual of the control DARE, recomputed in long double.
double dare_residual(const Mat& A, const Mat& B, const Mat& Q, const Mat& R,
                          const Mat& X) {
  using L = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
  const L a = A.cast<long double>(), b = B.cast<long double>(), q = Q.cast<long double>(),
          r = R.cast<long double>(), x = X.cast<long double>();
  const L btxa = b.transpose() * x * a;
  const L s = r + b.transpose() * x * b;
  const L res = a.transpose() * x * a - btxa.transpose() * s.fullPivLu().solve(btxa) + q - x;
  const long double denom = q.norm() + x.norm() * (1 + a.squaredNorm());
  return static_cast<double>(res.norm() / (denom > 0 ? denom : 1));
}

// Plants an unstable mode lambda_u of A that B cannot reach:
// A = T diag(lambda_u, A2) T^{-1}, B = T [0; B2].
void plant_uncontrollable(Rng& rng, Eigen::Index n, Eigen::Index q, Mat& A, Mat& B) {
  Mat T = rng.normal(n, n) + 2.0 * Mat::Identity(n, n);
  Mat J = Mat::Zero(n, n);
  J(0, 0) = rng.coin() ? rng.uniform(1.05, 1.8) : -rng.uniform(1.05, 1.8);
  if (n > 1) J.bottomRightCorner(n - 1, n - 1) = random_A(rng, n - 1, rng.uniform(0.1, 1.5));
  Mat B0 = rng.normal(n, q);
  B0.row(0).setZero();
  A = T * J * T.inverse();
  B = T * B0;
}

// ---------------------------------------------------------------------------
// Predictors: the options model.
// ---------------------------------------------------------------------------

// p_i of the schedule (Section III), re-derived: max(1, ceil(beta ln T)).
std::size_t schedule_horizon(const onlinekf::OnlinePredictorOptions& o, std::size_t T) {
  if (o.past_horizon) return *o.past_horizon;
  const double p = std::ceil(o.beta * std::log(static_cast<double>(T)));
  return p < 1.0 ? std::size_t(1) : static_cast<std::size_t>(p);
}

// The options the documentation rejects for a predictor of m outputs and f =
// lead future steps, as the names that a message may use for them ("" when
// all is valid).  Several can be invalid at once; the message must name one
// of them.
std::vector<std::string> invalid_options(Eigen::Index m, const onlinekf::OnlinePredictorOptions& o,
                                              std::size_t lead = 0) {
  std::vector<std::string> bad;
  if (m < 1) bad.push_back("m");
  if (!(o.beta > 0.0) || !std::isfinite(o.beta)) bad.push_back("beta");
  if (!(o.lambda > 0.0) || !std::isfinite(o.lambda)) bad.push_back("lambda");
  if (!(o.auto_condition_threshold >= 0.0) || !std::isfinite(o.auto_condition_threshold))
    bad.push_back("auto_condition_threshold");
  if (o.past_horizon && *o.past_horizon == 0) bad.push_back("past_horizon");
  if (o.t_init && *o.t_init == 0) bad.push_back("t_init");
  // p_i + f >= T_i for some epoch (only decidable here when beta is valid).
  if (bad.empty() && o.t_init) {
    for (std::size_t T = *o.t_init; T <= std::numeric_limits<std::size_t>::max() / 4; T *= 2) {
      if (schedule_horizon(o, T) + lead >= T) {
        bad.push_back("t_init");
        bad.push_back("past_horizon");
        break;
      }
    }
  }
  return bad;
}

onlinekf::UpdateMethod random_method(Rng& rng) {
  switch (rng.integer(0, 2)) {
    case 0: return onlinekf::UpdateMethod::Auto;
    case 1: return onlinekf::UpdateMethod::ShermanMorrison;
    default: return onlinekf::UpdateMethod::SquareRoot;
  }
}

// Random options, about one in three with an invalid value.
onlinekf::OnlinePredictorOptions random_options(Rng& rng) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  onlinekf::OnlinePredictorOptions o;
  o.beta = rng.uniform(0.05, 4.0);
  o.lambda = std::pow(10.0, rng.uniform(-6.0, 6.0));
  o.method = random_method(rng);
  if (rng.coin(0.5)) o.t_init = static_cast<std::size_t>(rng.integer(1, 40));
  if (rng.coin(0.3)) o.past_horizon = static_cast<std::size_t>(rng.integer(1, 8));
  if (rng.coin(0.2)) o.auto_condition_threshold = std::pow(10.0, rng.uniform(0.0, 12.0));
  if (rng.coin(0.35)) {
    switch (rng.integer(0, 8)) {
      case 0: o.beta = rng.coin() ? 0.0 : -rng.uniform(0.1, 3.0); break;
      case 1: o.beta = rng.coin() ? nan : inf; break;
      case 2: o.lambda = rng.coin() ? 0.0 : -1.0; break;
      case 3: o.lambda = rng.coin() ? nan : inf; break;
      case 4: o.t_init = 0; break;
      case 5: o.past_horizon = 0; break;
      case 6: o.t_init = static_cast<std::size_t>(rng.integer(1, 3)); o.past_horizon = 5; break;
      case 7: o.auto_condition_threshold = rng.coin() ? -1.0 : nan; break;
      default: o.t_init = 2; o.beta = 3.0; break;  // p_1 = ceil(3 ln 2) = 3 >= 2
    }
  }
  return o;
}

bool names_one_of(const std::string& message, const std::string& who, const std::vector<std::string>& names) {
  for (const auto& name : names)
    if (contains(message, who + name + " ")) return true;
  return false;
}

// Feeds N observations to a predictor, with bad ones mixed in, and checks
// the contract at every step.  Y holds the good observations as columns, U
// the inputs (no rows for a case without inputs).
template <typename Case>
void drive_predictor(typename Case::Predictor& pred, const Mat& Y, const Mat& U, Rng& rng) {
  using Scalar = typename Case::Scalar;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  const std::string who = Case::name;
  const Eigen::Index m = pred.m();
  const Scalar big = Case::Predictor::max_observation();
  for (Eigen::Index k = 0; k < Y.cols(); ++k) {
    const Vector u = U.col(k).template cast<Scalar>();
    if (rng.coin(0.15)) {
      // A rejected update: wrong size, NaN, +-Inf, or beyond max_observation().
      Vector bad = Y.col(k).template cast<Scalar>();
      const int kind = rng.integer(0, 4);
      if (kind == 0) {
        bad = Vector::Zero(rng.coin() ? m + 1 : m - 1);
      } else {
        const Eigen::Index i = rng.integer(0, static_cast<int>(m) - 1);
        bad(i) = kind == 1   ? std::numeric_limits<Scalar>::quiet_NaN()
                 : kind == 2 ? (rng.coin() ? 1 : -1) * std::numeric_limits<Scalar>::infinity()
                 : kind == 3 ? (rng.coin() ? Scalar(2) : Scalar(-1.5)) * big
                             : std::numeric_limits<Scalar>::max();
      }
      const auto before = onlinekf_test::snapshot(pred);
      const Outcome out = run_catching([&] { Case::update(pred, bad, u); });
      INFO("k = " << k << ", bad kind " << kind << ": " << out.message);
      REQUIRE(out.kind == Thrown::InvalidArgument);
      REQUIRE(contains(out.message, who + "::update: y "));
      onlinekf_test::require_same(before, onlinekf_test::snapshot(pred));
      // predict(out) with a wrong-sized out: invalid_argument naming out.
      auto wrong = Case::wrong_outputs(pred).front();
      const Outcome pout = run_catching([&] { pred.predict(wrong); });
      REQUIRE(pout.kind == Thrown::InvalidArgument);
      REQUIRE(contains(pout.message, who + "::predict: out "));
      onlinekf_test::require_same(before, onlinekf_test::snapshot(pred));
    }
    Vector y = Y.col(k).template cast<Scalar>();
    if (rng.coin(0.03)) y(0) = rng.coin() ? big : -big;  // the largest accepted value
    const auto before = onlinekf_test::snapshot(pred);
    const Outcome out = run_catching([&] { Case::update(pred, y, u); });
    INFO("k = " << k << ", y = " << y.transpose() << ": " << out.message);
    if (out.kind == Thrown::Nothing) {
      REQUIRE(pred.n_observed() == before.n_observed + 1);
    } else {
      // Documented: std::domain_error when the re-fit overflows, and then
      // nothing changes.
      REQUIRE(out.kind == Thrown::DomainError);
      REQUIRE(contains(out.message, who + "::update: "));
      onlinekf_test::require_same(before, onlinekf_test::snapshot(pred));
    }
    const auto p = pred.predict();
    REQUIRE(p.has_value() == pred.ready());
    if (p) {
      REQUIRE(p->rows() == m);
      REQUIRE(p->cols() == Eigen::Index(Case::lead + 1));
      REQUIRE(p->allFinite());
      REQUIRE(pred.coefficients().allFinite());
      REQUIRE(pred.coefficients().rows() == m * Eigen::Index(Case::lead + 1));
      REQUIRE(pred.coefficients().cols() == pred.dimension());
    }
  }
}

}  // namespace

// ===========================================================================
// LinearSystem
// ===========================================================================

TEST_CASE("properties: LinearSystem accepts valid random systems and stores them exactly", "[properties]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 41));
  INFO("seed " << seed);
  Rng rng(seed);
  const SystemData s = random_system(rng);
  const Outcome out = run_catching([&] {
    const onlinekf::LinearSystem<double> sys(s.A, s.C, s.Q, s.R);
    REQUIRE(sys.n() == s.A.rows());
    REQUIRE(sys.m() == s.C.rows());
    REQUIRE(sys.q() == 0);
    REQUIRE(same_bits(sys.A(), s.A));
    REQUIRE(same_bits(sys.C(), s.C));
    REQUIRE(same_bits(sys.Q(), s.Q));
    REQUIRE(same_bits(sys.R(), s.R));
    const double rho = sys.spectral_radius();
    REQUIRE(std::isfinite(rho));
    REQUIRE(rho == Approx(spectral_radius_of(s.A)).epsilon(1e-9));
  });
  INFO(out.message);
  REQUIRE(out.kind == Thrown::Nothing);
}

TEST_CASE("properties: LinearSystem rejects one corrupted argument with invalid_argument naming it",
          "[properties]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 81));
  INFO("seed " << seed);
  Rng rng(seed);
  SystemData s = random_system(rng);
  const Eigen::Index n = s.A.rows(), m = s.C.rows();
  const double bad_value = rng.coin() ? std::numeric_limits<double>::quiet_NaN()
                                      : (rng.coin() ? 1 : -1) * std::numeric_limits<double>::infinity();
  std::string name;
  bool with_b = false;
  switch (rng.integer(0, 13)) {
    case 0: name = "A"; s.A = rng.normal(n, n + 1); break;
    case 1: name = "A"; s.A = Mat(0, 0); break;
    case 2: name = "A"; s.A(rng.integer(0, static_cast<int>(n) - 1), 0) = bad_value; break;
    case 3: name = "C"; s.C = rng.normal(m, n + 1); break;
    case 4: name = "C"; s.C(0, rng.integer(0, static_cast<int>(n) - 1)) = bad_value; break;
    case 5: name = "Q"; s.Q = random_psd(rng, n + 1, n + 1); break;
    case 6: name = "Q"; s.Q(0, 0) = bad_value; break;
    case 7:  // Q indefinite: a negative eigenvalue of order 1
      name = "Q";
      s.Q = symmetrized(s.Q - (s.Q.norm() + 1.0) * Mat::Identity(n, n));
      break;
    case 8:  // Q not symmetric
      name = "Q";
      if (n == 1) {
        s.Q = Mat(2, 2);  // shape error instead: still names Q
      } else {
        s.Q(0, 1) += 0.5;
      }
      break;
    case 9: name = "R"; s.R = random_pd(rng, m + 1); break;
    case 10: name = "R"; s.R(0, 0) = bad_value; break;
    case 11: {  // R singular (PSD, not PD)
      name = "R";
      s.R = random_psd(rng, m, m - 1);
      break;
    }
    case 12:  // B with the wrong number of rows
      name = "B";
      with_b = true;
      s.B = rng.normal(n + 1, rng.integer(1, 3));
      break;
    default:  // B with a non-finite entry
      name = "B";
      with_b = true;
      s.B = rng.normal(n, rng.integer(1, 3));
      s.B(0, 0) = bad_value;
      break;
  }
  const Outcome out = run_catching([&] {
    if (with_b)
      (void)onlinekf::LinearSystem<double>(s.A, s.B, s.C, s.Q, s.R);
    else
      (void)onlinekf::LinearSystem<double>(s.A, s.C, s.Q, s.R);
  });
  INFO("corrupted " << name << ", message: " << out.message);
  REQUIRE(out.kind == Thrown::InvalidArgument);
  REQUIRE(contains(out.message, "LinearSystem: " + name + " "));
}

// ===========================================================================
// solve_dare
// ===========================================================================

TEST_CASE("properties: solve_dare returns a finite stabilizing solution or a DareError", "[properties][riccati]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 61));
  INFO("seed " << seed);
  Rng rng(seed);
  const Eigen::Index n = rng.integer(1, 4), q = rng.integer(1, 4);
  const Mat A = random_A(rng, n, random_rho(rng));
  const Eigen::Index qrank = rng.coin(0.6) ? n : rng.integer(0, static_cast<int>(n) - 1);
  const Mat Q = qrank == n ? symmetrized(random_psd(rng, n, n) + 0.1 * Mat::Identity(n, n))
                                : random_psd(rng, n, qrank);
  const Mat R = random_pd(rng, q);
  // B of full row rank (q >= n): (A, B) is controllable.  Otherwise random.
  const Mat B = rng.normal(n, q);
  const bool b_full_row_rank = q >= n && onlinekf_test::jacobi_singular_values(B)(n - 1) > 0.05;
  // Sufficient for a stabilizing solution: (A, B) stabilizable and (A, Q)
  // detectable; Q > 0 and B of full row rank give both.
  const bool must_succeed = qrank == n && b_full_row_rank;

  Mat X;
  const Outcome out = run_catching([&] { X = onlinekf::solve_dare(A, B, Q, R); });
  INFO("n = " << n << ", q = " << q << ", rank Q = " << qrank << ", rho(A) = " << spectral_radius_of(A) << ": "
              << out.message);
  if (out.kind == Thrown::Nothing) {
    REQUIRE(X.rows() == n);
    REQUIRE(X.cols() == n);
    REQUIRE(X.allFinite());
    REQUIRE(same_bits(X, X.transpose()));
    REQUIRE(onlinekf_test::self_adjoint_eigenvalues(X)(0) >= -1e-9 * (1.0 + X.norm()));
    REQUIRE(dare_residual(A, B, Q, R, X) <= 1e-10);
    const Mat K = (R + B.transpose() * X * B).ldlt().solve(B.transpose() * X * A);
    REQUIRE(spectral_radius_of(A - B * K) < 1.0);
  } else {
    REQUIRE_FALSE(must_succeed);
    REQUIRE(out.kind == Thrown::DareError);
    REQUIRE(contains(out.message, "solve_dare: "));
    using F = onlinekf::DareFailure;
    REQUIRE((out.reason == F::NotStabilizable || out.reason == F::NotDetectable ||
             out.reason == F::NoStabilizingSolution));
  }

  // The float instantiation on the same data (its PBH test runs on complex
  // eigenvalues of a float matrix): a finite, symmetric result or a
  // DareError, never anything else.
  Eigen::MatrixXf Xf;
  const Outcome fout = run_catching([&] {
    Xf = onlinekf::solve_dare(Eigen::MatrixXf(A.cast<float>()), Eigen::MatrixXf(B.cast<float>()),
                              Eigen::MatrixXf(Q.cast<float>()), Eigen::MatrixXf(R.cast<float>()));
  });
  INFO("float: " << fout.message);
  if (fout.kind == Thrown::Nothing) {
    REQUIRE(Xf.allFinite());
    REQUIRE(Xf.isApprox(Xf.transpose(), 0.0f));
  } else {
    REQUIRE(fout.kind == Thrown::DareError);
    REQUIRE(contains(fout.message, "solve_dare: "));
  }
}

TEST_CASE("properties: solve_dare reports planted uncontrollable and undetectable unstable modes",
          "[properties][riccati]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 31));
  INFO("seed " << seed);
  Rng rng(seed);
  const Eigen::Index n = rng.integer(1, 4), q = rng.integer(1, 4);
  Mat A, B;
  plant_uncontrollable(rng, n, q, A, B);
  const Mat Q = symmetrized(random_psd(rng, n, n) + 0.1 * Mat::Identity(n, n));
  const Mat R = random_pd(rng, q);
  const Outcome out = run_catching([&] { (void)onlinekf::solve_dare(A, B, Q, R); });
  INFO("rho(A) = " << spectral_radius_of(A) << ": " << out.message);
  REQUIRE(out.kind == Thrown::DareError);
  REQUIRE(out.reason == onlinekf::DareFailure::NotStabilizable);
  REQUIRE(contains(out.message, "solve_dare: (A, B) is not stabilizable"));

  // Dual: (A^T, Q) with Q = T [0, 0; 0, Q2] T^T is not detectable, while B
  // of full row rank keeps (A^T, B) controllable.
  Mat At, T0;
  plant_uncontrollable(rng, n, n, At, T0);  // At = T J T^{-1}, T0 = T [0; *]
  const Mat Qd = symmetrized(T0 * T0.transpose());
  const Mat Bf = rng.normal(n, n) + 3.0 * Mat::Identity(n, n);
  const Outcome dout =
      run_catching([&] { (void)onlinekf::solve_dare(Mat(At.transpose()), Bf, Qd, random_pd(rng, n)); });
  INFO("dual: " << dout.message);
  REQUIRE(dout.kind == Thrown::DareError);
  REQUIRE(dout.reason == onlinekf::DareFailure::NotDetectable);
  REQUIRE(contains(dout.message, "solve_dare: (A, Q) is not detectable"));
}

TEST_CASE("properties: solve_dare rejects bad shapes, non-finite entries, R not PD, Q not PSD",
          "[properties][riccati]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 41));
  INFO("seed " << seed);
  Rng rng(seed);
  const Eigen::Index n = rng.integer(1, 4), q = rng.integer(1, 4);
  Mat A = random_A(rng, n, random_rho(rng));
  Mat B = rng.normal(n, q);
  Mat Q = random_pd(rng, n);
  Mat R = random_pd(rng, q);
  using F = onlinekf::DareFailure;
  F reason = F::InvalidArgument;
  std::string name;
  switch (rng.integer(0, 8)) {
    case 0: name = "A"; A = rng.normal(n, n + 1); break;
    case 1: name = "B"; B = rng.normal(n + 1, q); break;
    case 2: name = "B"; B = Mat(n, 0); break;
    case 3: name = "Q"; Q = random_pd(rng, n + 1); break;
    case 4: name = "R"; R = random_pd(rng, q + 1); break;
    case 5: name = "A, B, Q and R"; (rng.coin() ? A : Q)(0, 0) = std::numeric_limits<double>::quiet_NaN(); break;
    case 6: name = "R"; reason = F::RNotPositiveDefinite; R = random_psd(rng, q, q - 1); break;
    case 7: name = "R"; reason = F::RNotPositiveDefinite; R(0, 0) = -1.0 - R.norm(); R = symmetrized(R); break;
    default:
      name = "Q";
      reason = F::QNotPositiveSemidefinite;
      Q = symmetrized(Q - (Q.norm() + 1.0) * Mat::Identity(n, n));
      break;
  }
  const Outcome out = run_catching([&] { (void)onlinekf::solve_dare(A, B, Q, R); });
  INFO("corrupted " << name << ": " << out.message);
  REQUIRE(out.kind == Thrown::DareError);
  REQUIRE(out.reason == reason);
  REQUIRE(contains(out.message, "solve_dare: " + name + " "));
}

// ===========================================================================
// SteadyStateKalmanFilter and Simulator
// ===========================================================================

TEST_CASE("properties: Kalman filter and Simulator on random systems", "[properties][kalman_filter][simulator]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 61));
  INFO("seed " << seed);
  Rng rng(seed);
  const SystemData s = random_system(rng);
  const onlinekf::LinearSystem<double> sys(s.A, s.C, s.Q, s.R);
  const Eigen::Index n = sys.n(), m = sys.m();
  // (A, C) observable when C has full column rank; with Q > 0 the filter
  // DARE then has a stabilizing solution.
  const bool must_succeed =
      s.q_full_rank && m >= n && onlinekf_test::jacobi_singular_values(s.C)(n - 1) > 0.05;
  INFO("n = " << n << ", m = " << m << ", rho(A) = " << spectral_radius_of(s.A));

  std::optional<onlinekf::SteadyStateKalmanFilter<double>> kf;
  const Outcome out = run_catching([&] { kf.emplace(sys); });
  INFO(out.message);
  const std::uint64_t sim_seed = seed * 7919;
  if (out.kind != Thrown::Nothing) {
    REQUIRE_FALSE(must_succeed);
    REQUIRE(out.kind == Thrown::DareError);
    REQUIRE(contains(out.message, "SteadyStateKalmanFilter: "));
    // The simulator's default x_0 ~ N(0, P) needs the same P: same error.
    const Outcome sout = run_catching([&] { (void)onlinekf::Simulator<double>(sys, sim_seed); });
    REQUIRE(sout.kind == Thrown::DareError);
    REQUIRE(sout.reason == out.reason);
    return;
  }
  REQUIRE(kf->error_covariance().allFinite());
  REQUIRE(kf->gain().allFinite());
  REQUIRE(kf->gain().rows() == n);
  REQUIRE(kf->gain().cols() == m);
  const double rho_cl = spectral_radius_of(s.A - kf->gain() * s.C);
  REQUIRE(rho_cl < 1.0);
  REQUIRE(kf->closed_loop_spectral_radius() == Approx(rho_cl).margin(1e-9));

  onlinekf::Simulator<double> sim(sys, sim_seed);
  onlinekf::Simulator<double> twin(sys, sim_seed);
  Vec y(m), y2(m);
  for (int k = 0; k < 40; ++k) {
    if (rng.coin(0.2)) {
      // Rejected calls change nothing.
      const Mat x_before = sim.state(), kf_before = kf->state();
      const std::size_t t_before = sim.time(), k_before = kf->n_observed();
      Vec wrong(rng.coin() ? m + 1 : m - 1);
      const Outcome so = run_catching([&] { sim.step_into(wrong); });
      REQUIRE(so.kind == Thrown::InvalidArgument);
      REQUIRE(contains(so.message, "Simulator::step: y "));
      const Outcome ko = run_catching([&] { kf->update(wrong); });
      REQUIRE(ko.kind == Thrown::InvalidArgument);
      REQUIRE(contains(ko.message, "SteadyStateKalmanFilter::update: y "));
      Vec nonfinite = Vec::Zero(m);
      nonfinite(rng.integer(0, static_cast<int>(m) - 1)) =
          rng.coin() ? std::numeric_limits<double>::quiet_NaN() : std::numeric_limits<double>::infinity();
      const Outcome no = run_catching([&] { kf->update(nonfinite); });
      REQUIRE(no.kind == Thrown::InvalidArgument);
      REQUIRE(contains(no.message, "SteadyStateKalmanFilter::update: y "));
      const Outcome po = run_catching([&] { kf->predict(wrong); });
      REQUIRE(po.kind == Thrown::InvalidArgument);
      REQUIRE(contains(po.message, "SteadyStateKalmanFilter::predict: out "));
      REQUIRE(same_bits(sim.state(), x_before));
      REQUIRE(same_bits(kf->state(), kf_before));
      REQUIRE(sim.time() == t_before);
      REQUIRE(kf->n_observed() == k_before);
    }
    sim.step_into(y);
    twin.step_into(y2);
    REQUIRE(same_bits(y, y2));  // same seed, same sequence
    REQUIRE(y.allFinite());
    const Vec yhat = kf->predict();
    REQUIRE(yhat.allFinite());
    kf->update(y);
    REQUIRE(kf->state().allFinite());
  }
  REQUIRE(sim.time() == 40);
  REQUIRE(kf->n_observed() == 40);

  // An explicit Sigma0 is validated: shape, finiteness, symmetry, PSD.
  Mat S0 = random_psd(rng, n, rng.integer(0, static_cast<int>(n)));
  const int kind = rng.integer(0, 3);
  if (kind == 0) S0 = random_psd(rng, n + 1, n + 1);
  if (kind == 1) S0(0, 0) = std::numeric_limits<double>::infinity();
  if (kind == 2) S0 = symmetrized(S0 - (S0.norm() + 1.0) * Mat::Identity(n, n));
  if (kind == 3 && n > 1) S0(1, 0) += 1.0;
  if (kind == 3 && n == 1) S0 = Mat(0, 0);
  const Outcome s0 = run_catching([&] { (void)onlinekf::Simulator<double>(sys, sim_seed, S0); });
  INFO("Sigma0 corruption " << kind << ": " << s0.message);
  REQUIRE(s0.kind == Thrown::InvalidArgument);
  REQUIRE(contains(s0.message, "Simulator: Sigma0 "));
}

// ===========================================================================
// OnlinePredictor, MultiStepPredictor, InputPredictor
// ===========================================================================

TEMPLATE_TEST_CASE("properties: predictor options are accepted or rejected naming the option",
                   "[properties][predictor]", OnlineCase<double>, MultiStepCase<double>, InputCase<double>) {
  using Case = TestType;
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 201));
  INFO("seed " << seed);
  Rng rng(seed);
  const Eigen::Index m = rng.coin(0.1) ? rng.integer(-1, 0) : rng.integer(1, 4);
  const onlinekf::OnlinePredictorOptions o = random_options(rng);
  const std::vector<std::string> bad = invalid_options(m, o, Case::lead);
  INFO("m = " << m << ", beta = " << o.beta << ", lambda = " << o.lambda << ", t_init = "
              << (o.t_init ? std::to_string(*o.t_init) : "default") << ", past_horizon = "
              << (o.past_horizon ? std::to_string(*o.past_horizon) : "schedule")
              << ", threshold = " << o.auto_condition_threshold);
  std::optional<typename Case::Predictor> pred;
  const Outcome out = run_catching([&] { pred.emplace(Case::make(m, o)); });
  INFO(out.message);
  if (!bad.empty()) {
    REQUIRE(out.kind == Thrown::InvalidArgument);
    REQUIRE(names_one_of(out.message, std::string(Case::name) + ": ", bad));
    return;
  }
  REQUIRE(out.kind == Thrown::Nothing);
  // The schedule the predictor reports is a valid one: p_1 + f < T_init, and
  // the explicit T_init is kept.
  REQUIRE(pred->t_init() >= 1);
  if (o.t_init) REQUIRE(pred->t_init() == *o.t_init);
  REQUIRE(pred->horizon_for(pred->t_init()) == schedule_horizon(o, pred->t_init()));
  REQUIRE(pred->horizon_for(pred->t_init()) + Case::lead < pred->t_init());
  REQUIRE_FALSE(pred->ready());
  REQUIRE_FALSE(pred->predict().has_value());
}

TEMPLATE_TEST_CASE("properties: predictors on random systems with bad observations mixed in",
                   "[properties][predictor]", OnlineCase<double>, MultiStepCase<double>, InputCase<double>) {
  using Case = TestType;
  using FloatCase = typename Case::template With<float>;
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 41));
  INFO("seed " << seed);
  Rng rng(seed);
  const SystemData s = random_system(rng);
  // Marginal and explosive systems too: a finite, reproducible output
  // sequence from the simulator started at x_0 = 0 (no DARE needed).
  const onlinekf::LinearSystem<double> sys(s.A, s.C, s.Q, s.R);
  onlinekf::Simulator<double> sim(sys, seed, Mat::Zero(sys.n(), sys.n()));
  const Eigen::Index N = rng.integer(20, 140);
  Mat Y(sys.m(), N);
  Vec y(sys.m());
  for (Eigen::Index k = 0; k < N; ++k) {
    sim.step_into(y);
    Y.col(k) = y;
  }
  REQUIRE(Y.allFinite());
  // Inputs from their own stream, so that the draws of rng are the same for
  // every predictor.
  const Mat U = onlinekf_test::normal_inputs(Case::inputs, N, seed);

  onlinekf::OnlinePredictorOptions o = random_options(rng);
  // Valid options only here (the previous test covers the invalid ones).
  while (!invalid_options(sys.m(), o, Case::lead).empty()) o = random_options(rng);
  INFO("m = " << sys.m() << ", rho(A) = " << spectral_radius_of(s.A) << ", N = " << N
              << ", beta = " << o.beta << ", lambda = " << o.lambda << ", method " << onlinekf::to_string(o.method));
  auto pred = Case::make(sys.m(), o);
  drive_predictor<Case>(pred, Y, U, rng);
  REQUIRE(pred.n_observed() == static_cast<std::size_t>(N));

  // The float instantiation on the same data (scaled into float range).
  const double scale = std::max(1.0, Y.cwiseAbs().maxCoeff() / 1e6);
  auto predf = FloatCase::make(sys.m(), o);
  drive_predictor<FloatCase>(predf, Y / scale, U, rng);
  REQUIRE(predf.n_observed() == static_cast<std::size_t>(N));
}

TEMPLATE_TEST_CASE("properties: predictors with beta, t_init or past_horizon near the size_t range",
                   "[properties][predictor]", OnlineCase<double>, MultiStepCase<double>, InputCase<double>) {
  using Case = TestType;
  // Documented: the constructor throws std::invalid_argument for invalid
  // options and accepts every finite beta > 0 and every T_init with p_1 + f <
  // T_init.  Values whose schedule does not fit in memory must be refused
  // with a documented error type, never with std::length_error/bad_alloc.
  // Sizes are chosen above vector::max_size() so that nothing is allocated.
  onlinekf::OnlinePredictorOptions o;
  const int which = GENERATE(0, 1, 2, 3);
  if (which == 0) o.beta = 1e300;                                          // ceil(beta ln T) overflows size_t
  if (which == 1) o.beta = 1e17;                                           // default T_init ~ 7.9e18
  if (which == 2) o.t_init = std::numeric_limits<std::size_t>::max() / 2;  // reserve(t_init * m)
  if (which == 3) o.past_horizon = std::size_t(1) << 60;                   // default T_init = p + f + 1
  INFO("case " << which);
  std::optional<typename Case::Predictor> pred;
  const Outcome out = run_catching([&] { pred.emplace(Case::make(1, o)); });
  INFO(out.message);
  REQUIRE((out.kind == Thrown::Nothing || out.kind == Thrown::InvalidArgument));
  if (out.kind == Thrown::InvalidArgument) {
    REQUIRE(names_one_of(out.message, std::string(Case::name) + ": ", {"beta", "t_init", "past_horizon"}));
    return;
  }
  // Accepted: then the schedule must be the documented one, 1 <= p_1 and p_1 + f < T_init.
  REQUIRE(pred->horizon_for(pred->t_init()) >= 1);
  REQUIRE(pred->horizon_for(pred->t_init()) + Case::lead < pred->t_init());
  if (pred->t_init() < 100) {
    const Eigen::VectorXd u = Eigen::VectorXd::Zero(Case::inputs);
    for (std::size_t k = 0; k <= pred->t_init(); ++k) Case::update(*pred, Vec::Constant(1, 1.0 + double(k % 3)), u);
    REQUIRE(pred->ready());
    REQUIRE(pred->past_horizon() >= 1);
  }
}
