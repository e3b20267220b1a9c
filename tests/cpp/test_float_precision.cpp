// Predictor::precision_exhausted() / rounding_error_bound(): the status that
// reports when the working precision (float in particular) no longer
// supports the fit -- sqrt(cond(V_bar)) eps in the square-root form,
// cond(V_bar) eps in the Sherman-Morrison form, above 1e-2.
//
// The reference for cond(V_bar) is independent of the predictor: V_bar =
// lambda I + sum_{t=p}^{T-1} Z_t Z_t^T (eq. 10) accumulated in long double
// from the values the predictor stored (the observations rounded to its
// Scalar) and its extreme eigenvalues from Eigen's SelfAdjointEigenSolver in
// long double.  Their absolute error is about eps_ld |V_bar| (eps_ld =
// 1.1e-19 on x86-64), so the smallest one is good to cond * eps_ld relative:
// < 1e-5 for the cond(V_bar) <= 1e14 met here.
#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/input_predictor.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "reference.hpp"

namespace {

using Ld = long double;
using LdMatrix = Eigen::Matrix<Ld, Eigen::Dynamic, Eigen::Dynamic>;

constexpr double kLimit = 1e-2;  // the documented limit

// cond_2(V_bar) of the ridge fit over t = p ... T - 1 from the stored
// records (m entries each, flat), in long double (file comment).
Ld reference_condition(const std::vector<Ld>& records, std::size_t m, std::size_t p, std::size_t T, double lambda) {
  const Eigen::Index d = static_cast<Eigen::Index>(m * p);
  LdMatrix V = LdMatrix::Identity(d, d) * static_cast<Ld>(lambda);
  for (std::size_t t = p; t < T; ++t) {
    const Eigen::Map<const Eigen::Matrix<Ld, Eigen::Dynamic, 1>> z(&records[(t - p) * m], d);
    V.selfadjointView<Eigen::Lower>().rankUpdate(z);
  }
  // The solver reads the lower triangle, the one rankUpdate wrote.
  const onlinekf_test::LdVector ev = onlinekf_test::self_adjoint_eigenvalues(V);
  return ev.maxCoeff() / ev.minCoeff();
}

// The bound of predictor.hpp from a given cond(V_bar).
template <typename Scalar>
double bound_of(Ld kappa, onlinekf::UpdateMethod method) {
  const Ld eps = std::numeric_limits<Scalar>::epsilon();
  return static_cast<double>(method == onlinekf::UpdateMethod::ShermanMorrison ? kappa * eps : std::sqrt(kappa) * eps);
}

struct EpochRecord {
  std::size_t T;           // epoch start (n_observed after its re-fit)
  std::size_t p;           // its past horizon
  double estimate;         // condition_estimate()
  double reference;        // reference_condition()
  double bound;            // rounding_error_bound()
  bool exhausted;          // precision_exhausted()
  onlinekf::UpdateMethod method;
};

struct RunResult {
  std::vector<EpochRecord> epochs;
  std::size_t first_exhausted = 0;     // n_observed at the first step it held (0: never)
  bool changed_between_refits = false; // the status changed at a step without a re-fit
  double worst_gap_before = 0;         // max |float - double prediction| / sd while not exhausted
  double worst_gap_after = 0;          // the same once exhausted
};

// Feeds one simulated stream to an OnlinePredictor<Scalar> and to an
// OnlinePredictor<double> with the same options; records the status at
// every step and the reference at every epoch start.
template <typename Scalar>
RunResult run(const onlinekf::LinearSystem<double>& sys, std::uint64_t seed, std::size_t n_steps,
              const onlinekf::OnlinePredictorOptions& options, bool with_reference) {
  const Eigen::Index m = sys.C().rows();
  onlinekf::Simulator<double> sim(sys, seed);
  const Eigen::VectorXd sd = onlinekf::SteadyStateKalmanFilter<double>(sys).innovation_covariance().diagonal().cwiseSqrt();
  onlinekf::OnlinePredictor<Scalar> pred(m, options);
  onlinekf::OnlinePredictor<double> exact(m, options);
  std::vector<Ld> records;
  RunResult res;
  Eigen::VectorXd y(m);
  Eigen::Matrix<Scalar, Eigen::Dynamic, 1> ys(m), out(m);
  Eigen::VectorXd out_d(m);
  std::size_t epoch = 0, recoveries = 0;
  bool exhausted = false;
  for (std::size_t k = 0; k < n_steps; ++k) {
    if (pred.predict(out) && exact.predict(out_d)) {
      const double gap = ((out.template cast<double>() - out_d).array() / sd.array()).abs().maxCoeff();
      double& worst = exhausted ? res.worst_gap_after : res.worst_gap_before;
      worst = std::max(worst, gap);
    }
    sim.step_into(y);
    ys = y.cast<Scalar>();
    for (Eigen::Index i = 0; i < m; ++i) records.push_back(static_cast<Ld>(ys(i)));
    pred.update(ys);
    exact.update(y);
    const bool refit = pred.epoch() != epoch || pred.recoveries() != recoveries;
    if (pred.precision_exhausted() != exhausted && !refit) res.changed_between_refits = true;
    exhausted = pred.precision_exhausted();
    if (exhausted && res.first_exhausted == 0) res.first_exhausted = pred.n_observed();
    if (pred.epoch() != epoch) {
      EpochRecord e{pred.n_observed(), pred.past_horizon(), static_cast<double>(pred.condition_estimate()), 0.0,
                    static_cast<double>(pred.rounding_error_bound()), exhausted, pred.active_method()};
      if (with_reference)
        e.reference = static_cast<double>(reference_condition(records, static_cast<std::size_t>(m), e.p, e.T, options.lambda));
      res.epochs.push_back(e);
    }
    epoch = pred.epoch();
    recoveries = pred.recoveries();
  }
  return res;
}

// The status at each epoch start agrees with the bound computed from the
// independent cond(V_bar): set where the reference bound exceeds the limit
// by more than the estimate's possible shortfall, clear where it is below
// the limit (the estimate is a lower bound, see ridge_refit.hpp, so it
// cannot exceed the reference by more than rounding).
template <typename Scalar>
void check_against_reference(const RunResult& res) {
  for (const EpochRecord& e : res.epochs) {
    INFO("T = " << e.T << ", p = " << e.p << ", cond estimate " << e.estimate << ", reference " << e.reference
                << ", bound " << e.bound << ", method " << onlinekf::to_string(e.method));
    const double ref_bound = bound_of<Scalar>(e.reference, e.method);
    // The estimate itself: a lower bound, within a factor 2 of the reference
    // while the bound is small enough for it to be resolved in Scalar.
    if (ref_bound <= kLimit) {
      CHECK(e.estimate <= 1.01 * e.reference);
      CHECK(e.estimate >= 0.5 * e.reference);
    }
    if (ref_bound < kLimit) CHECK_FALSE(e.exhausted);
    if (ref_bound > 4 * kLimit) CHECK(e.exhausted);
    CHECK(e.exhausted == !(e.bound <= kLimit));
  }
}

}  // namespace

TEST_CASE("float on the paper's system reports exhausted precision by the epoch the reference cond(V_bar) gives",
          "[precision]") {
  // Outputs grow like k^1.5 (rho(A) = 1, a double integrator), so cond(V_bar)
  // grows polynomially in T; with float's eps = 1.2e-7 the square-root
  // form's bound sqrt(cond) eps passes 1e-2 at cond = 7e9.
  const onlinekf::OnlinePredictorOptions options{};
  const RunResult f = run<float>(onlinekf::paper_system<double>(), 11, 10000, options, true);
  check_against_reference<float>(f);
  // It trips within N = 1e4 ...
  REQUIRE(f.first_exhausted > 0);
  // ... exactly at the first epoch start whose reference bound exceeds the
  // limit (up to the estimate's factor 2 in cond: a factor sqrt(2) in the
  // square-root form's bound, 2 in Sherman-Morrison's).
  std::size_t expected = 0, expected_late = 0;
  for (const EpochRecord& e : f.epochs) {
    const double b = bound_of<float>(e.reference, e.method);
    if (expected == 0 && b > kLimit) expected = e.T;
    if (expected_late == 0 && b > 2 * kLimit) expected_late = e.T;
  }
  INFO("first exhausted at " << f.first_exhausted << "; reference crossing at " << expected << " (late bound "
                             << expected_late << ")");
  CHECK(f.first_exhausted >= expected);
  CHECK(f.first_exhausted <= expected_late);
  // Only a re-fit changes the status.
  CHECK_FALSE(f.changed_between_refits);
  // The status is meaningful: after it, float's prediction is far from
  // double's on the same data; before it, close.
  INFO("float vs double prediction / sd: before " << f.worst_gap_before << ", after " << f.worst_gap_after);
  CHECK(f.worst_gap_before < 0.1);
  CHECK(f.worst_gap_after > 10 * f.worst_gap_before);

  // double on the same stream and seeds never trips (its limit is
  // cond = 2e27 for the square-root form, and Auto keeps Sherman-Morrison
  // only while cond eps <= 1e-2).
  const RunResult d = run<double>(onlinekf::paper_system<double>(), 11, 10000, options, true);
  CHECK(d.first_exhausted == 0);
  check_against_reference<double>(d);
}

TEST_CASE("float with an explicit Sherman-Morrison form trips earlier, at cond(V_bar) eps > 1e-2", "[precision]") {
  onlinekf::OnlinePredictorOptions options{};
  options.method = onlinekf::UpdateMethod::ShermanMorrison;
  const RunResult sm = run<float>(onlinekf::paper_system<double>(), 11, 10000, options, true);
  check_against_reference<float>(sm);
  const RunResult sr = run<float>(onlinekf::paper_system<double>(), 11, 10000, onlinekf::OnlinePredictorOptions{}, false);
  REQUIRE(sm.first_exhausted > 0);
  REQUIRE(sr.first_exhausted > 0);
  CHECK(sm.first_exhausted < sr.first_exhausted);
}

TEST_CASE("float and double on the stable two-output system never report exhausted precision to N = 1e5",
          "[precision]") {
  // cond(V_bar) stays bounded on a stable system (the regressor covariance
  // converges); the bound stays orders below the limit.
  for (std::uint64_t seed : {3u, 4u}) {
    const RunResult f = run<float>(onlinekf::stable_two_output_system<double>(), seed, 100000,
                                   onlinekf::OnlinePredictorOptions{}, false);
    const RunResult d = run<double>(onlinekf::stable_two_output_system<double>(), seed, 100000,
                                    onlinekf::OnlinePredictorOptions{}, false);
    CHECK(f.first_exhausted == 0);
    CHECK(d.first_exhausted == 0);
    REQUIRE_FALSE(f.epochs.empty());
    INFO("last float bound " << f.epochs.back().bound);
    CHECK(f.epochs.back().bound < kLimit / 10);
  }
}

TEST_CASE("the status survives serialization and does not stop update()", "[precision]") {
  const onlinekf::LinearSystem<double> sys = onlinekf::paper_system<double>();
  onlinekf::Simulator<double> sim(sys, 11);
  onlinekf::OnlinePredictor<float> pred(1);
  Eigen::VectorXd y(1);
  for (int k = 0; k < 10000; ++k) {
    sim.step_into(y);
    pred.update(y.cast<float>());  // never throws for the status
  }
  REQUIRE(pred.precision_exhausted());
  const auto copy = onlinekf::OnlinePredictor<float>::deserialize(pred.serialize());
  CHECK(copy.precision_exhausted());
  CHECK(copy.rounding_error_bound() == pred.rounding_error_bound());
  CHECK(onlinekf::OnlinePredictor<float>(1).rounding_error_bound() == 0.0f);  // warm-up
  CHECK_FALSE(onlinekf::OnlinePredictor<float>(1).precision_exhausted());
}

TEST_CASE("MultiStepPredictor and InputPredictor report it too: float trips on the paper's system, double does not",
          "[precision]") {
  const onlinekf::LinearSystem<double> sys = onlinekf::paper_system_with_input<double>();
  onlinekf::Simulator<double> sim(sys, 5);
  onlinekf::MultiStepPredictor<float> msf(1, 2);
  onlinekf::MultiStepPredictor<double> msd(1, 2);
  onlinekf::InputPredictor<float> inf(1, 1);
  onlinekf::InputPredictor<double> ind(1, 1);
  std::mt19937_64 rng(9);
  std::normal_distribution<double> normal;
  Eigen::VectorXd y(1), u(1);
  bool consistent = true;
  for (int k = 0; k < 10000; ++k) {
    u(0) = normal(rng);
    sim.step_into(y, u);
    msf.update(y.cast<float>());
    msd.update(y);
    inf.update(y.cast<float>(), u.cast<float>());
    ind.update(y, u);
    consistent = consistent && msf.precision_exhausted() == !(msf.rounding_error_bound() <= 1e-2f) &&
                 inf.precision_exhausted() == !(inf.rounding_error_bound() <= 1e-2f);
  }
  CHECK(consistent);
  CHECK(msf.precision_exhausted());
  CHECK(inf.precision_exhausted());
  CHECK_FALSE(msd.precision_exhausted());
  CHECK_FALSE(ind.precision_exhausted());
}
