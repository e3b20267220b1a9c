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
// The test executable is a unity build: every helper has the prefix prop_
// and lives in the anonymous namespace.
#include <catch2/catch.hpp>

#include <onlinekf/onlinekf.hpp>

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

namespace {

using prop_Mat = Eigen::MatrixXd;
using prop_Vec = Eigen::VectorXd;

// ---------------------------------------------------------------------------
// Reproducible random numbers (the raw mt19937_64 output is fixed by the
// standard; the distributions below are written out, not std::'s).
// ---------------------------------------------------------------------------
struct prop_Rng {
  explicit prop_Rng(std::uint64_t seed) : engine(seed), normal_gen(seed ^ 0x9e3779b97f4a7c15ULL) {}

  double uniform(double a, double b) { return a + (b - a) * (static_cast<double>(engine() >> 11) * 0x1.0p-53); }
  // Integer in [a, b].
  int integer(int a, int b) { return a + static_cast<int>(engine() % static_cast<std::uint64_t>(b - a + 1)); }
  bool coin(double p_true = 0.5) { return uniform(0.0, 1.0) < p_true; }
  prop_Mat normal(Eigen::Index rows, Eigen::Index cols) {
    prop_Mat M(rows, cols);
    normal_gen.fill(M);
    return M;
  }

  std::mt19937_64 engine;
  onlinekf::NormalGenerator normal_gen;
};

// ---------------------------------------------------------------------------
// Random systems.
// ---------------------------------------------------------------------------

double prop_rho(const prop_Mat& A) {
  Eigen::EigenSolver<prop_Mat> es(A, false);
  return es.eigenvalues().cwiseAbs().maxCoeff();
}

// Random n x n A scaled to spectral radius rho (stable, marginal or explosive).
prop_Mat prop_random_A(prop_Rng& rng, Eigen::Index n, double rho) {
  prop_Mat A = rng.normal(n, n);
  double r = prop_rho(A);
  while (!(r > 1e-3)) {  // (almost) nilpotent draw: draw again
    A = rng.normal(n, n);
    r = prop_rho(A);
  }
  return A * (rho / r);
}

// A target spectral radius: stable, exactly 1 (marginal) or explosive.
double prop_random_rho(prop_Rng& rng) {
  switch (rng.integer(0, 3)) {
    case 0: return rng.uniform(0.05, 0.6);
    case 1: return rng.uniform(0.6, 0.99);
    case 2: return 1.0;
    default: return rng.uniform(1.01, 1.6);
  }
}

// Exactly symmetric: (M + M^T) / 2 rounds both triangles the same way.
prop_Mat prop_sym(const prop_Mat& M) { return 0.5 * (M + M.transpose()); }

// Symmetric PSD n x n of rank r (r = 0 gives the zero matrix).
prop_Mat prop_random_psd(prop_Rng& rng, Eigen::Index n, Eigen::Index r) {
  if (r == 0) return prop_Mat::Zero(n, n);
  const prop_Mat L = rng.normal(n, r);
  return prop_sym(L * L.transpose());
}

// Symmetric PD m x m, smallest eigenvalue >= 0.1.
prop_Mat prop_random_pd(prop_Rng& rng, Eigen::Index m) {
  return prop_sym(prop_random_psd(rng, m, m) + 0.1 * prop_Mat::Identity(m, m));
}

struct prop_SystemData {
  prop_Mat A, B, C, Q, R;
  bool q_full_rank = false;
};

prop_SystemData prop_random_system(prop_Rng& rng) {
  prop_SystemData s;
  const Eigen::Index n = rng.integer(1, 4), m = rng.integer(1, 4);
  s.A = prop_random_A(rng, n, prop_random_rho(rng));
  s.C = rng.normal(m, n);
  const Eigen::Index rank = rng.coin(0.6) ? n : rng.integer(0, static_cast<int>(n) - 1);
  s.Q = prop_random_psd(rng, n, rank);
  s.q_full_rank = rank == n;
  if (s.q_full_rank) s.Q = prop_sym(s.Q + 0.1 * prop_Mat::Identity(n, n));
  s.R = prop_random_pd(rng, m);
  s.B = prop_Mat(n, 0);
  return s;
}

// ---------------------------------------------------------------------------
// Helpers for the assertions.
// ---------------------------------------------------------------------------

bool prop_same_bits(const prop_Mat& a, const prop_Mat& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         (a.size() == 0 ||
          std::memcmp(a.data(), b.data(), sizeof(double) * static_cast<std::size_t>(a.size())) == 0);
}

bool prop_contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

// What f threw: "" when nothing.  Any exception type other than the allowed
// ones fails the test.
enum class prop_Thrown { Nothing, InvalidArgument, DomainError, DareError };

struct prop_Outcome {
  prop_Thrown kind = prop_Thrown::Nothing;
  std::string message;
  onlinekf::DareFailure reason = onlinekf::DareFailure::InvalidArgument;
};

template <typename F>
prop_Outcome prop_run(F&& f) {
  prop_Outcome out;
  try {
    f();
  } catch (const onlinekf::DareError& e) {
    out.kind = prop_Thrown::DareError;
    out.message = e.what();
    out.reason = e.reason();
  } catch (const std::invalid_argument& e) {
    out.kind = prop_Thrown::InvalidArgument;
    out.message = e.what();
  } catch (const std::domain_error& e) {
    out.kind = prop_Thrown::DomainError;
    out.message = e.what();
  } catch (const std::exception& e) {
    FAIL("undocumented exception type, what(): " << e.what());
  } catch (...) {
    FAIL("a non-std exception");
  }
  return out;
}

// Relative residual of the control DARE, recomputed in long double.
double prop_dare_residual(const prop_Mat& A, const prop_Mat& B, const prop_Mat& Q, const prop_Mat& R,
                          const prop_Mat& X) {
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
void prop_plant_uncontrollable(prop_Rng& rng, Eigen::Index n, Eigen::Index q, prop_Mat& A, prop_Mat& B) {
  prop_Mat T = rng.normal(n, n) + 2.0 * prop_Mat::Identity(n, n);
  prop_Mat J = prop_Mat::Zero(n, n);
  J(0, 0) = rng.coin() ? rng.uniform(1.05, 1.8) : -rng.uniform(1.05, 1.8);
  if (n > 1) J.bottomRightCorner(n - 1, n - 1) = prop_random_A(rng, n - 1, rng.uniform(0.1, 1.5));
  prop_Mat B0 = rng.normal(n, q);
  B0.row(0).setZero();
  A = T * J * T.inverse();
  B = T * B0;
}

// ---------------------------------------------------------------------------
// OnlinePredictor: snapshot for the bit-for-bit comparisons, options model.
// ---------------------------------------------------------------------------

template <typename Scalar>
struct prop_PredictorSnapshot {
  std::size_t n_observed = 0, epoch = 0, p = 0, recoveries = 0;
  bool has_prediction = false;
  prop_Mat prediction, coefficients;
  std::vector<Scalar> history;
};

template <typename Scalar>
prop_PredictorSnapshot<Scalar> prop_snapshot(const onlinekf::OnlinePredictor<Scalar>& pred) {
  prop_PredictorSnapshot<Scalar> s;
  s.n_observed = pred.n_observed();
  s.epoch = pred.epoch();
  s.p = pred.past_horizon();
  s.recoveries = pred.recoveries();
  const auto y = pred.predict();
  s.has_prediction = y.has_value();
  if (y) s.prediction = y->template cast<double>();
  s.coefficients = pred.coefficients().template cast<double>();
  s.history = pred.history();
  return s;
}

template <typename Scalar>
bool prop_same(const prop_PredictorSnapshot<Scalar>& a, const prop_PredictorSnapshot<Scalar>& b) {
  return a.n_observed == b.n_observed && a.epoch == b.epoch && a.p == b.p && a.recoveries == b.recoveries &&
         a.has_prediction == b.has_prediction && prop_same_bits(a.prediction, b.prediction) &&
         prop_same_bits(a.coefficients, b.coefficients) && a.history.size() == b.history.size() &&
         (a.history.empty() ||
          std::memcmp(a.history.data(), b.history.data(), sizeof(Scalar) * a.history.size()) == 0);
}

// p_i of the schedule (Section III), re-derived: max(1, ceil(beta ln T)).
std::size_t prop_horizon(const onlinekf::OnlinePredictorOptions& o, std::size_t T) {
  if (o.past_horizon) return *o.past_horizon;
  const double p = std::ceil(o.beta * std::log(static_cast<double>(T)));
  return p < 1.0 ? std::size_t(1) : static_cast<std::size_t>(p);
}

// The options the documentation rejects, as the names that a message may
// use for them ("" when all is valid).  Several can be invalid at once; the
// message must name one of them.
std::vector<std::string> prop_invalid_options(Eigen::Index m, const onlinekf::OnlinePredictorOptions& o) {
  std::vector<std::string> bad;
  if (m < 1) bad.push_back("m");
  if (!(o.beta > 0.0) || !std::isfinite(o.beta)) bad.push_back("beta");
  if (!(o.lambda > 0.0) || !std::isfinite(o.lambda)) bad.push_back("lambda");
  if (!(o.auto_condition_threshold >= 0.0) || !std::isfinite(o.auto_condition_threshold))
    bad.push_back("auto_condition_threshold");
  if (o.past_horizon && *o.past_horizon == 0) bad.push_back("past_horizon");
  if (o.t_init && *o.t_init == 0) bad.push_back("t_init");
  // p_i >= T_i for some epoch (only decidable here when beta is valid).
  if (bad.empty() && o.t_init) {
    for (std::size_t T = *o.t_init; T <= std::numeric_limits<std::size_t>::max() / 4; T *= 2) {
      if (prop_horizon(o, T) >= T) {
        bad.push_back("t_init");
        bad.push_back("past_horizon");
        break;
      }
    }
  }
  return bad;
}

onlinekf::UpdateMethod prop_random_method(prop_Rng& rng) {
  switch (rng.integer(0, 2)) {
    case 0: return onlinekf::UpdateMethod::Auto;
    case 1: return onlinekf::UpdateMethod::ShermanMorrison;
    default: return onlinekf::UpdateMethod::SquareRoot;
  }
}

// Random options, about one in three with an invalid value.
onlinekf::OnlinePredictorOptions prop_random_options(prop_Rng& rng) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  onlinekf::OnlinePredictorOptions o;
  o.beta = rng.uniform(0.05, 4.0);
  o.lambda = std::pow(10.0, rng.uniform(-6.0, 6.0));
  o.method = prop_random_method(rng);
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

bool prop_names_one_of(const std::string& message, const std::string& who, const std::vector<std::string>& names) {
  for (const auto& name : names)
    if (prop_contains(message, who + name + " ")) return true;
  return false;
}

// Feeds N observations to a predictor, with bad ones mixed in, and checks
// the contract at every step.  Y holds the good observations as columns.
template <typename Scalar>
void prop_drive_predictor(onlinekf::OnlinePredictor<Scalar>& pred, const prop_Mat& Y, prop_Rng& rng) {
  using Vec = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  const Eigen::Index m = pred.m();
  const Scalar big = onlinekf::OnlinePredictor<Scalar>::max_observation();
  for (Eigen::Index k = 0; k < Y.cols(); ++k) {
    if (rng.coin(0.15)) {
      // A rejected update: wrong size, NaN, +-Inf, or beyond max_observation().
      Vec bad = Y.col(k).template cast<Scalar>();
      const int kind = rng.integer(0, 4);
      if (kind == 0) {
        bad = Vec::Zero(rng.coin() ? m + 1 : m - 1);
      } else {
        const Eigen::Index i = rng.integer(0, static_cast<int>(m) - 1);
        bad(i) = kind == 1   ? std::numeric_limits<Scalar>::quiet_NaN()
                 : kind == 2 ? (rng.coin() ? 1 : -1) * std::numeric_limits<Scalar>::infinity()
                 : kind == 3 ? (rng.coin() ? Scalar(2) : Scalar(-1.5)) * big
                             : std::numeric_limits<Scalar>::max();
      }
      const auto before = prop_snapshot(pred);
      const prop_Outcome out = prop_run([&] { pred.update(bad); });
      INFO("k = " << k << ", bad kind " << kind << ": " << out.message);
      REQUIRE(out.kind == prop_Thrown::InvalidArgument);
      REQUIRE(prop_contains(out.message, "OnlinePredictor::update: y "));
      REQUIRE(prop_same(before, prop_snapshot(pred)));
      // predict(out) with a wrong-sized out: invalid_argument naming out.
      Vec wrong(m + 1);
      const prop_Outcome pout = prop_run([&] { pred.predict(wrong); });
      REQUIRE(pout.kind == prop_Thrown::InvalidArgument);
      REQUIRE(prop_contains(pout.message, "OnlinePredictor::predict: out "));
      REQUIRE(prop_same(before, prop_snapshot(pred)));
    }
    Vec y = Y.col(k).template cast<Scalar>();
    if (rng.coin(0.03)) y(0) = rng.coin() ? big : -big;  // the largest accepted value
    const auto before = prop_snapshot(pred);
    const prop_Outcome out = prop_run([&] { pred.update(y); });
    INFO("k = " << k << ", y = " << y.transpose() << ": " << out.message);
    if (out.kind == prop_Thrown::Nothing) {
      REQUIRE(pred.n_observed() == before.n_observed + 1);
    } else {
      // Documented: std::domain_error when the re-fit overflows, and then
      // nothing changes.
      REQUIRE(out.kind == prop_Thrown::DomainError);
      REQUIRE(prop_contains(out.message, "OnlinePredictor::update: "));
      REQUIRE(prop_same(before, prop_snapshot(pred)));
    }
    const auto p = pred.predict();
    REQUIRE(p.has_value() == pred.ready());
    if (p) {
      REQUIRE(p->size() == m);
      REQUIRE(p->allFinite());
      REQUIRE(pred.coefficients().allFinite());
      REQUIRE(pred.coefficients().rows() == m);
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
  prop_Rng rng(seed);
  const prop_SystemData s = prop_random_system(rng);
  const prop_Outcome out = prop_run([&] {
    const onlinekf::LinearSystem<double> sys(s.A, s.C, s.Q, s.R);
    REQUIRE(sys.n() == s.A.rows());
    REQUIRE(sys.m() == s.C.rows());
    REQUIRE(sys.q() == 0);
    REQUIRE(prop_same_bits(sys.A(), s.A));
    REQUIRE(prop_same_bits(sys.C(), s.C));
    REQUIRE(prop_same_bits(sys.Q(), s.Q));
    REQUIRE(prop_same_bits(sys.R(), s.R));
    const double rho = sys.spectral_radius();
    REQUIRE(std::isfinite(rho));
    REQUIRE(rho == Approx(prop_rho(s.A)).epsilon(1e-9));
  });
  INFO(out.message);
  REQUIRE(out.kind == prop_Thrown::Nothing);
}

TEST_CASE("properties: LinearSystem rejects one corrupted argument with invalid_argument naming it",
          "[properties]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 81));
  INFO("seed " << seed);
  prop_Rng rng(seed);
  prop_SystemData s = prop_random_system(rng);
  const Eigen::Index n = s.A.rows(), m = s.C.rows();
  const double bad_value = rng.coin() ? std::numeric_limits<double>::quiet_NaN()
                                      : (rng.coin() ? 1 : -1) * std::numeric_limits<double>::infinity();
  std::string name;
  bool with_b = false;
  switch (rng.integer(0, 13)) {
    case 0: name = "A"; s.A = rng.normal(n, n + 1); break;
    case 1: name = "A"; s.A = prop_Mat(0, 0); break;
    case 2: name = "A"; s.A(rng.integer(0, static_cast<int>(n) - 1), 0) = bad_value; break;
    case 3: name = "C"; s.C = rng.normal(m, n + 1); break;
    case 4: name = "C"; s.C(0, rng.integer(0, static_cast<int>(n) - 1)) = bad_value; break;
    case 5: name = "Q"; s.Q = prop_random_psd(rng, n + 1, n + 1); break;
    case 6: name = "Q"; s.Q(0, 0) = bad_value; break;
    case 7:  // Q indefinite: a negative eigenvalue of order 1
      name = "Q";
      s.Q = prop_sym(s.Q - (s.Q.norm() + 1.0) * prop_Mat::Identity(n, n));
      break;
    case 8:  // Q not symmetric
      name = "Q";
      if (n == 1) {
        s.Q = prop_Mat(2, 2);  // shape error instead: still names Q
      } else {
        s.Q(0, 1) += 0.5;
      }
      break;
    case 9: name = "R"; s.R = prop_random_pd(rng, m + 1); break;
    case 10: name = "R"; s.R(0, 0) = bad_value; break;
    case 11: {  // R singular (PSD, not PD)
      name = "R";
      s.R = prop_random_psd(rng, m, m - 1);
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
  const prop_Outcome out = prop_run([&] {
    if (with_b)
      (void)onlinekf::LinearSystem<double>(s.A, s.B, s.C, s.Q, s.R);
    else
      (void)onlinekf::LinearSystem<double>(s.A, s.C, s.Q, s.R);
  });
  INFO("corrupted " << name << ", message: " << out.message);
  REQUIRE(out.kind == prop_Thrown::InvalidArgument);
  REQUIRE(prop_contains(out.message, "LinearSystem: " + name + " "));
}

// ===========================================================================
// solve_dare
// ===========================================================================

TEST_CASE("properties: solve_dare returns a finite stabilizing solution or a DareError", "[properties][riccati]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 61));
  INFO("seed " << seed);
  prop_Rng rng(seed);
  const Eigen::Index n = rng.integer(1, 4), q = rng.integer(1, 4);
  const prop_Mat A = prop_random_A(rng, n, prop_random_rho(rng));
  const Eigen::Index qrank = rng.coin(0.6) ? n : rng.integer(0, static_cast<int>(n) - 1);
  const prop_Mat Q = qrank == n ? prop_sym(prop_random_psd(rng, n, n) + 0.1 * prop_Mat::Identity(n, n))
                                : prop_random_psd(rng, n, qrank);
  const prop_Mat R = prop_random_pd(rng, q);
  // B of full row rank (q >= n): (A, B) is controllable.  Otherwise random.
  const prop_Mat B = rng.normal(n, q);
  const bool b_full_row_rank = q >= n && Eigen::JacobiSVD<prop_Mat>(B).singularValues()(n - 1) > 0.05;
  // Sufficient for a stabilizing solution: (A, B) stabilizable and (A, Q)
  // detectable; Q > 0 and B of full row rank give both.
  const bool must_succeed = qrank == n && b_full_row_rank;

  prop_Mat X;
  const prop_Outcome out = prop_run([&] { X = onlinekf::solve_dare(A, B, Q, R); });
  INFO("n = " << n << ", q = " << q << ", rank Q = " << qrank << ", rho(A) = " << prop_rho(A) << ": "
              << out.message);
  if (out.kind == prop_Thrown::Nothing) {
    REQUIRE(X.rows() == n);
    REQUIRE(X.cols() == n);
    REQUIRE(X.allFinite());
    REQUIRE(prop_same_bits(X, X.transpose()));
    const Eigen::SelfAdjointEigenSolver<prop_Mat> es(X, Eigen::EigenvaluesOnly);
    REQUIRE(es.eigenvalues()(0) >= -1e-9 * (1.0 + X.norm()));
    REQUIRE(prop_dare_residual(A, B, Q, R, X) <= 1e-10);
    const prop_Mat K = (R + B.transpose() * X * B).ldlt().solve(B.transpose() * X * A);
    REQUIRE(prop_rho(A - B * K) < 1.0);
  } else {
    REQUIRE_FALSE(must_succeed);
    REQUIRE(out.kind == prop_Thrown::DareError);
    REQUIRE(prop_contains(out.message, "solve_dare: "));
    using F = onlinekf::DareFailure;
    REQUIRE((out.reason == F::NotStabilizable || out.reason == F::NotDetectable ||
             out.reason == F::NoStabilizingSolution));
  }

  // The float instantiation on the same data (its PBH test runs on complex
  // eigenvalues of a float matrix): a finite, symmetric result or a
  // DareError, never anything else.
  Eigen::MatrixXf Xf;
  const prop_Outcome fout = prop_run([&] {
    Xf = onlinekf::solve_dare(Eigen::MatrixXf(A.cast<float>()), Eigen::MatrixXf(B.cast<float>()),
                              Eigen::MatrixXf(Q.cast<float>()), Eigen::MatrixXf(R.cast<float>()));
  });
  INFO("float: " << fout.message);
  if (fout.kind == prop_Thrown::Nothing) {
    REQUIRE(Xf.allFinite());
    REQUIRE(Xf.isApprox(Xf.transpose(), 0.0f));
  } else {
    REQUIRE(fout.kind == prop_Thrown::DareError);
    REQUIRE(prop_contains(fout.message, "solve_dare: "));
  }
}

TEST_CASE("properties: solve_dare reports planted uncontrollable and undetectable unstable modes",
          "[properties][riccati]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 31));
  INFO("seed " << seed);
  prop_Rng rng(seed);
  const Eigen::Index n = rng.integer(1, 4), q = rng.integer(1, 4);
  prop_Mat A, B;
  prop_plant_uncontrollable(rng, n, q, A, B);
  const prop_Mat Q = prop_sym(prop_random_psd(rng, n, n) + 0.1 * prop_Mat::Identity(n, n));
  const prop_Mat R = prop_random_pd(rng, q);
  const prop_Outcome out = prop_run([&] { (void)onlinekf::solve_dare(A, B, Q, R); });
  INFO("rho(A) = " << prop_rho(A) << ": " << out.message);
  REQUIRE(out.kind == prop_Thrown::DareError);
  REQUIRE(out.reason == onlinekf::DareFailure::NotStabilizable);
  REQUIRE(prop_contains(out.message, "solve_dare: (A, B) is not stabilizable"));

  // Dual: (A^T, Q) with Q = T [0, 0; 0, Q2] T^T is not detectable, while B
  // of full row rank keeps (A^T, B) controllable.
  prop_Mat At, T0;
  prop_plant_uncontrollable(rng, n, n, At, T0);  // At = T J T^{-1}, T0 = T [0; *]
  const prop_Mat Qd = prop_sym(T0 * T0.transpose());
  const prop_Mat Bf = rng.normal(n, n) + 3.0 * prop_Mat::Identity(n, n);
  const prop_Outcome dout =
      prop_run([&] { (void)onlinekf::solve_dare(prop_Mat(At.transpose()), Bf, Qd, prop_random_pd(rng, n)); });
  INFO("dual: " << dout.message);
  REQUIRE(dout.kind == prop_Thrown::DareError);
  REQUIRE(dout.reason == onlinekf::DareFailure::NotDetectable);
  REQUIRE(prop_contains(dout.message, "solve_dare: (A, Q) is not detectable"));
}

TEST_CASE("properties: solve_dare rejects bad shapes, non-finite entries, R not PD, Q not PSD",
          "[properties][riccati]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 41));
  INFO("seed " << seed);
  prop_Rng rng(seed);
  const Eigen::Index n = rng.integer(1, 4), q = rng.integer(1, 4);
  prop_Mat A = prop_random_A(rng, n, prop_random_rho(rng));
  prop_Mat B = rng.normal(n, q);
  prop_Mat Q = prop_random_pd(rng, n);
  prop_Mat R = prop_random_pd(rng, q);
  using F = onlinekf::DareFailure;
  F reason = F::InvalidArgument;
  std::string name;
  switch (rng.integer(0, 8)) {
    case 0: name = "A"; A = rng.normal(n, n + 1); break;
    case 1: name = "B"; B = rng.normal(n + 1, q); break;
    case 2: name = "B"; B = prop_Mat(n, 0); break;
    case 3: name = "Q"; Q = prop_random_pd(rng, n + 1); break;
    case 4: name = "R"; R = prop_random_pd(rng, q + 1); break;
    case 5: name = "A, B, Q and R"; (rng.coin() ? A : Q)(0, 0) = std::numeric_limits<double>::quiet_NaN(); break;
    case 6: name = "R"; reason = F::RNotPositiveDefinite; R = prop_random_psd(rng, q, q - 1); break;
    case 7: name = "R"; reason = F::RNotPositiveDefinite; R(0, 0) = -1.0 - R.norm(); R = prop_sym(R); break;
    default:
      name = "Q";
      reason = F::QNotPositiveSemidefinite;
      Q = prop_sym(Q - (Q.norm() + 1.0) * prop_Mat::Identity(n, n));
      break;
  }
  const prop_Outcome out = prop_run([&] { (void)onlinekf::solve_dare(A, B, Q, R); });
  INFO("corrupted " << name << ": " << out.message);
  REQUIRE(out.kind == prop_Thrown::DareError);
  REQUIRE(out.reason == reason);
  REQUIRE(prop_contains(out.message, "solve_dare: " + name + " "));
}

// ===========================================================================
// SteadyStateKalmanFilter and Simulator
// ===========================================================================

TEST_CASE("properties: Kalman filter and Simulator on random systems", "[properties][kalman_filter][simulator]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 61));
  INFO("seed " << seed);
  prop_Rng rng(seed);
  const prop_SystemData s = prop_random_system(rng);
  const onlinekf::LinearSystem<double> sys(s.A, s.C, s.Q, s.R);
  const Eigen::Index n = sys.n(), m = sys.m();
  // (A, C) observable when C has full column rank; with Q > 0 the filter
  // DARE then has a stabilizing solution.
  const bool must_succeed =
      s.q_full_rank && m >= n && Eigen::JacobiSVD<prop_Mat>(s.C).singularValues()(n - 1) > 0.05;
  INFO("n = " << n << ", m = " << m << ", rho(A) = " << prop_rho(s.A));

  std::optional<onlinekf::SteadyStateKalmanFilter<double>> kf;
  const prop_Outcome out = prop_run([&] { kf.emplace(sys); });
  INFO(out.message);
  const std::uint64_t sim_seed = seed * 7919;
  if (out.kind != prop_Thrown::Nothing) {
    REQUIRE_FALSE(must_succeed);
    REQUIRE(out.kind == prop_Thrown::DareError);
    REQUIRE(prop_contains(out.message, "SteadyStateKalmanFilter: "));
    // The simulator's default x_0 ~ N(0, P) needs the same P: same error.
    const prop_Outcome sout = prop_run([&] { (void)onlinekf::Simulator<double>(sys, sim_seed); });
    REQUIRE(sout.kind == prop_Thrown::DareError);
    REQUIRE(sout.reason == out.reason);
    return;
  }
  REQUIRE(kf->error_covariance().allFinite());
  REQUIRE(kf->gain().allFinite());
  REQUIRE(kf->gain().rows() == n);
  REQUIRE(kf->gain().cols() == m);
  const double rho_cl = prop_rho(s.A - kf->gain() * s.C);
  REQUIRE(rho_cl < 1.0);
  REQUIRE(kf->closed_loop_spectral_radius() == Approx(rho_cl).margin(1e-9));

  onlinekf::Simulator<double> sim(sys, sim_seed);
  onlinekf::Simulator<double> twin(sys, sim_seed);
  prop_Vec y(m), y2(m);
  for (int k = 0; k < 40; ++k) {
    if (rng.coin(0.2)) {
      // Rejected calls change nothing.
      const prop_Mat x_before = sim.state(), kf_before = kf->state();
      const std::size_t t_before = sim.time(), k_before = kf->n_observed();
      prop_Vec wrong(rng.coin() ? m + 1 : m - 1);
      const prop_Outcome so = prop_run([&] { sim.step_into(wrong); });
      REQUIRE(so.kind == prop_Thrown::InvalidArgument);
      REQUIRE(prop_contains(so.message, "Simulator::step: y "));
      const prop_Outcome ko = prop_run([&] { kf->update(wrong); });
      REQUIRE(ko.kind == prop_Thrown::InvalidArgument);
      REQUIRE(prop_contains(ko.message, "SteadyStateKalmanFilter::update: y "));
      prop_Vec nonfinite = prop_Vec::Zero(m);
      nonfinite(rng.integer(0, static_cast<int>(m) - 1)) =
          rng.coin() ? std::numeric_limits<double>::quiet_NaN() : std::numeric_limits<double>::infinity();
      const prop_Outcome no = prop_run([&] { kf->update(nonfinite); });
      REQUIRE(no.kind == prop_Thrown::InvalidArgument);
      REQUIRE(prop_contains(no.message, "SteadyStateKalmanFilter::update: y "));
      const prop_Outcome po = prop_run([&] { kf->predict(wrong); });
      REQUIRE(po.kind == prop_Thrown::InvalidArgument);
      REQUIRE(prop_contains(po.message, "SteadyStateKalmanFilter::predict: out "));
      REQUIRE(prop_same_bits(sim.state(), x_before));
      REQUIRE(prop_same_bits(kf->state(), kf_before));
      REQUIRE(sim.time() == t_before);
      REQUIRE(kf->n_observed() == k_before);
    }
    sim.step_into(y);
    twin.step_into(y2);
    REQUIRE(prop_same_bits(y, y2));  // same seed, same sequence
    REQUIRE(y.allFinite());
    const prop_Vec yhat = kf->predict();
    REQUIRE(yhat.allFinite());
    kf->update(y);
    REQUIRE(kf->state().allFinite());
  }
  REQUIRE(sim.time() == 40);
  REQUIRE(kf->n_observed() == 40);

  // An explicit Sigma0 is validated: shape, finiteness, symmetry, PSD.
  prop_Mat S0 = prop_random_psd(rng, n, rng.integer(0, static_cast<int>(n)));
  const int kind = rng.integer(0, 3);
  if (kind == 0) S0 = prop_random_psd(rng, n + 1, n + 1);
  if (kind == 1) S0(0, 0) = std::numeric_limits<double>::infinity();
  if (kind == 2) S0 = prop_sym(S0 - (S0.norm() + 1.0) * prop_Mat::Identity(n, n));
  if (kind == 3 && n > 1) S0(1, 0) += 1.0;
  if (kind == 3 && n == 1) S0 = prop_Mat(0, 0);
  const prop_Outcome s0 = prop_run([&] { (void)onlinekf::Simulator<double>(sys, sim_seed, S0); });
  INFO("Sigma0 corruption " << kind << ": " << s0.message);
  REQUIRE(s0.kind == prop_Thrown::InvalidArgument);
  REQUIRE(prop_contains(s0.message, "Simulator: Sigma0 "));
}

// ===========================================================================
// OnlinePredictor
// ===========================================================================

TEST_CASE("properties: OnlinePredictor options are accepted or rejected naming the option",
          "[properties][online_predictor]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 201));
  INFO("seed " << seed);
  prop_Rng rng(seed);
  const Eigen::Index m = rng.coin(0.1) ? rng.integer(-1, 0) : rng.integer(1, 4);
  const onlinekf::OnlinePredictorOptions o = prop_random_options(rng);
  const std::vector<std::string> bad = prop_invalid_options(m, o);
  INFO("m = " << m << ", beta = " << o.beta << ", lambda = " << o.lambda << ", t_init = "
              << (o.t_init ? std::to_string(*o.t_init) : "default") << ", past_horizon = "
              << (o.past_horizon ? std::to_string(*o.past_horizon) : "schedule")
              << ", threshold = " << o.auto_condition_threshold);
  std::optional<onlinekf::OnlinePredictor<double>> pred;
  const prop_Outcome out = prop_run([&] { pred.emplace(m, o); });
  INFO(out.message);
  if (!bad.empty()) {
    REQUIRE(out.kind == prop_Thrown::InvalidArgument);
    REQUIRE(prop_names_one_of(out.message, "OnlinePredictor: ", bad));
    return;
  }
  REQUIRE(out.kind == prop_Thrown::Nothing);
  // The schedule the predictor reports is a valid one: p_1 < T_init, and the
  // explicit T_init is kept.
  REQUIRE(pred->t_init() >= 1);
  if (o.t_init) REQUIRE(pred->t_init() == *o.t_init);
  REQUIRE(pred->horizon_for(pred->t_init()) == prop_horizon(o, pred->t_init()));
  REQUIRE(pred->horizon_for(pred->t_init()) < pred->t_init());
  REQUIRE_FALSE(pred->ready());
  REQUIRE_FALSE(pred->predict().has_value());
}

TEST_CASE("properties: OnlinePredictor on random systems with bad observations mixed in",
          "[properties][online_predictor]") {
  const std::uint64_t seed = GENERATE(range<std::uint64_t>(1, 41));
  INFO("seed " << seed);
  prop_Rng rng(seed);
  const prop_SystemData s = prop_random_system(rng);
  // Marginal and explosive systems too: a finite, reproducible output
  // sequence from the simulator started at x_0 = 0 (no DARE needed).
  const onlinekf::LinearSystem<double> sys(s.A, s.C, s.Q, s.R);
  onlinekf::Simulator<double> sim(sys, seed, prop_Mat::Zero(sys.n(), sys.n()));
  const Eigen::Index N = rng.integer(20, 140);
  prop_Mat Y(sys.m(), N);
  prop_Vec y(sys.m());
  for (Eigen::Index k = 0; k < N; ++k) {
    sim.step_into(y);
    Y.col(k) = y;
  }
  REQUIRE(Y.allFinite());

  onlinekf::OnlinePredictorOptions o = prop_random_options(rng);
  // Valid options only here (the previous test covers the invalid ones).
  while (!prop_invalid_options(sys.m(), o).empty()) o = prop_random_options(rng);
  INFO("m = " << sys.m() << ", rho(A) = " << prop_rho(s.A) << ", N = " << N << ", beta = " << o.beta
              << ", lambda = " << o.lambda << ", method " << onlinekf::to_string(o.method));
  onlinekf::OnlinePredictor<double> pred(sys.m(), o);
  prop_drive_predictor(pred, Y, rng);
  REQUIRE(pred.n_observed() == static_cast<std::size_t>(N));

  // The float instantiation on the same data (scaled into float range).
  const double scale = std::max(1.0, Y.cwiseAbs().maxCoeff() / 1e6);
  onlinekf::OnlinePredictor<float> predf(sys.m(), o);
  prop_drive_predictor(predf, Y / scale, rng);
  REQUIRE(predf.n_observed() == static_cast<std::size_t>(N));
}

TEST_CASE("properties: OnlinePredictor with beta, t_init or past_horizon near the size_t range",
          "[properties][online_predictor]") {
  // Documented: the constructor throws std::invalid_argument for invalid
  // options and accepts every finite beta > 0 and every T_init with p_1 <
  // T_init.  Values whose schedule does not fit in memory must be refused
  // with a documented error type, never with std::length_error/bad_alloc.
  // Sizes are chosen above vector::max_size() so that nothing is allocated.
  onlinekf::OnlinePredictorOptions o;
  const int which = GENERATE(0, 1, 2, 3);
  if (which == 0) o.beta = 1e300;                                          // ceil(beta ln T) overflows size_t
  if (which == 1) o.beta = 1e17;                                           // default T_init ~ 7.9e18
  if (which == 2) o.t_init = std::numeric_limits<std::size_t>::max() / 2;  // reserve(t_init * m)
  if (which == 3) o.past_horizon = std::size_t(1) << 60;                   // default T_init = p + 1
  INFO("case " << which);
  std::optional<onlinekf::OnlinePredictor<double>> pred;
  const prop_Outcome out = prop_run([&] { pred.emplace(1, o); });
  INFO(out.message);
  REQUIRE((out.kind == prop_Thrown::Nothing || out.kind == prop_Thrown::InvalidArgument));
  if (out.kind == prop_Thrown::InvalidArgument) {
    REQUIRE(prop_names_one_of(out.message, "OnlinePredictor: ", {"beta", "t_init", "past_horizon"}));
    return;
  }
  // Accepted: then the schedule must be the documented one, 1 <= p_1 < T_init.
  REQUIRE(pred->horizon_for(pred->t_init()) >= 1);
  REQUIRE(pred->horizon_for(pred->t_init()) < pred->t_init());
  if (pred->t_init() < 100) {
    for (std::size_t k = 0; k <= pred->t_init(); ++k) pred->update(prop_Vec::Constant(1, 1.0 + double(k % 3)));
    REQUIRE(pred->ready());
    REQUIRE(pred->past_horizon() >= 1);
  }
}
