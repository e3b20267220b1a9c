// Tests of onlinekf::OnlinePredictor (Algorithm 1 of Tsiamis & Pappas 2023,
// onlinekf/online_predictor.hpp): what is specific to the one-step
// predictor.  The contract it shares with the Section VI predictors (warm-up,
// rejected input, predict(out), persistence, float/double) is tested for all
// three in test_predictor.cpp.
//
// Independent sources of expected values used here:
//   * the schedule of Section III (T_i = 2^{i-1} T_init, p_i = max(1,
//     ceil(beta ln T_i))) re-derived in this file with std::log / std::ceil,
//     plus hand-computed literals (python one-liners given next to them);
//   * a batch ridge solve (eq. 10) redone from scratch at every step, on the
//     normal equations with Eigen's LDLT (expected_ridge below);
//   * an exact least-squares solve in long double: a Householder QR written
//     out in this file (exact_ridge_prediction below) of the stacked data
//     [sqrt(lambda) I, 0; Z_t^T, y_t^T].
#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/regret.hpp>
#include <onlinekf/simd.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "reference.hpp"
#include "support.hpp"

namespace {

using onlinekf::OnlinePredictor;
using onlinekf::UpdateMethod;
using Options = onlinekf::OnlinePredictorOptions;
using System = onlinekf::LinearSystem<double>;

// ---------------------------------------------------------------------------
// Independent schedule (Section III).
// ---------------------------------------------------------------------------

// p = max(1, ceil(beta ln T)), natural log, rounded up.
std::size_t schedule_horizon(double beta, std::size_t T) {
  const double p = std::ceil(beta * std::log(static_cast<double>(T)));
  return p < 1.0 ? std::size_t(1) : static_cast<std::size_t>(p);
}

struct Stage {
  std::size_t epoch;   // 0 during warm-up
  std::size_t T;       // T_i (T_init during warm-up)
};

// Epoch i with T_i <= k < 2 T_i, T_i = 2^{i-1} T_init (k = number of
// observations consumed).
Stage schedule_stage(std::size_t t_init, std::size_t k) {
  if (k < t_init) return {0, t_init};
  std::size_t T = t_init, i = 1;
  while (2 * T <= k) {
    T *= 2;
    ++i;
  }
  return {i, T};
}

// ---------------------------------------------------------------------------
// Data.
// ---------------------------------------------------------------------------

// Z_t = [y_{t-p}; ...; y_{t-1}], oldest first (eq. 7).
Eigen::VectorXd regressor(const Eigen::MatrixXd& Y, std::size_t t, std::size_t p) {
  const Eigen::Index m = Y.rows();
  Eigen::VectorXd z(m * static_cast<Eigen::Index>(p));
  for (std::size_t j = 0; j < p; ++j)
    z.segment(static_cast<Eigen::Index>(j) * m, m) = Y.col(static_cast<Eigen::Index>(t - p + j));
  return z;
}

// ---------------------------------------------------------------------------
// Reference 1: batch ridge (eq. 10) over t = p ... k-1, recomputed from
// scratch:  G = (sum y_t Z_t^T)(lambda I + sum Z_t Z_t^T)^{-1}, solved with
// LDLT on the normal equations (fine for a well-conditioned stable system).
// ---------------------------------------------------------------------------
Eigen::MatrixXd expected_ridge(const Eigen::MatrixXd& Y, std::size_t p, std::size_t k, double lambda) {
  const Eigen::Index m = Y.rows();
  const Eigen::Index d = m * static_cast<Eigen::Index>(p);
  Eigen::MatrixXd V = lambda * Eigen::MatrixXd::Identity(d, d);
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(m, d);
  for (std::size_t t = p; t < k; ++t) {
    const Eigen::VectorXd z = regressor(Y, t, p);
    V += z * z.transpose();
    B += Y.col(static_cast<Eigen::Index>(t)) * z.transpose();
  }
  // G V = B  <=>  V G^T = B^T (V symmetric).
  const Eigen::MatrixXd Gt = V.ldlt().solve(B.transpose());
  return Gt.transpose();
}

// ---------------------------------------------------------------------------
// Reference 2: exact ridge least squares in extended precision.  Householder
// QR of  M = [sqrt(lambda) I_d, 0; Z_p^T, y_p^T; ...; Z_{k-1}^T, y_{k-1}^T]
// (d + k - p rows, d + m columns) on the first d columns; then the top rows
// are [R | S] with R^T R = lambda I + sum Z Z^T, R^T S = sum Z y^T, and
// G^T = R^{-1} S by back substitution.  Returns the prediction G Z_k.
// ---------------------------------------------------------------------------
template <typename Real>
Eigen::VectorXd exact_ridge_prediction(const Eigen::MatrixXd& Y, std::size_t p, std::size_t k, double lambda) {
  const std::size_t m = static_cast<std::size_t>(Y.rows());
  const std::size_t d = m * p;
  const std::size_t w = d + m;
  const std::size_t rows = d + (k - p);
  // Column-major storage, column c at M[c * rows].
  std::vector<Real> M(rows * w, Real(0));
  auto at = [&](std::size_t r, std::size_t c) -> Real& { return M[c * rows + r]; };
  for (std::size_t j = 0; j < d; ++j) at(j, j) = std::sqrt(static_cast<Real>(lambda));
  for (std::size_t t = p; t < k; ++t) {
    const std::size_t r = d + (t - p);
    for (std::size_t j = 0; j < p; ++j)
      for (std::size_t i = 0; i < m; ++i)
        at(r, j * m + i) = static_cast<Real>(Y(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(t - p + j)));
    for (std::size_t i = 0; i < m; ++i)
      at(r, d + i) = static_cast<Real>(Y(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(t)));
  }
  std::vector<Real> v(rows);
  for (std::size_t j = 0; j < d; ++j) {
    Real norm2 = 0;
    for (std::size_t r = j; r < rows; ++r) norm2 += at(r, j) * at(r, j);
    const Real norm = std::sqrt(norm2);
    if (norm == Real(0)) continue;
    const Real x0 = at(j, j);
    const Real alpha = x0 >= Real(0) ? -norm : norm;  // avoids cancellation
    for (std::size_t r = j; r < rows; ++r) v[r] = at(r, j);
    v[j] = x0 - alpha;
    const Real vnorm2 = norm2 - x0 * x0 + v[j] * v[j];
    for (std::size_t c = j; c < w; ++c) {
      Real s = 0;
      for (std::size_t r = j; r < rows; ++r) s += v[r] * at(r, c);
      const Real f = Real(2) * s / vnorm2;
      for (std::size_t r = j; r < rows; ++r) at(r, c) -= f * v[r];
    }
  }
  // Back substitution: R X = S, X = G^T (d x m).
  std::vector<Real> X(d * m);
  for (std::size_t i = 0; i < m; ++i) {
    for (std::size_t jj = d; jj-- > 0;) {
      Real s = at(jj, d + i);
      for (std::size_t l = jj + 1; l < d; ++l) s -= at(jj, l) * X[l * m + i];
      X[jj * m + i] = s / at(jj, jj);
    }
  }
  // Prediction G Z_k.
  Eigen::VectorXd out(static_cast<Eigen::Index>(m));
  for (std::size_t i = 0; i < m; ++i) {
    Real s = 0;
    for (std::size_t j = 0; j < p; ++j)
      for (std::size_t l = 0; l < m; ++l)
        s += X[(j * m + l) * m + i] *
             static_cast<Real>(Y(static_cast<Eigen::Index>(l), static_cast<Eigen::Index>(k - p + j)));
    out(static_cast<Eigen::Index>(i)) = static_cast<double>(s);
  }
  return out;
}

}  // namespace

// ===========================================================================
// Schedule
// ===========================================================================

TEST_CASE("online_predictor: epoch schedule T_i = 2^{i-1} T_init, p_i = max(1, ceil(beta ln T_i))",
          "[online_predictor][schedule]") {
  const std::size_t t_init = 20;
  const double beta = 2.0;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 1, 700);
  OnlinePredictor<double> pred(1, onlinekf_test::predictor_options(UpdateMethod::Auto, t_init, beta));
  REQUIRE(pred.t_init() == t_init);
  REQUIRE(pred.m() == 1);

  for (std::size_t k = 0; k < 700; ++k) {
    INFO("k = " << k);
    const Stage s = schedule_stage(t_init, k);
    REQUIRE(pred.n_observed() == k);
    REQUIRE(pred.epoch() == s.epoch);
    REQUIRE(pred.epoch_length() == s.T);
    const std::size_t p = s.epoch == 0 ? 0 : schedule_horizon(beta, s.T);
    REQUIRE(pred.past_horizon() == p);
    REQUIRE(pred.dimension() == static_cast<Eigen::Index>(p));
    REQUIRE(pred.ready() == (k >= t_init));
    const auto y = pred.predict();
    REQUIRE(y.has_value() == (k >= t_init));
    if (y) REQUIRE(y->size() == 1);
    if (s.epoch > 0) REQUIRE(pred.coefficients().cols() == static_cast<Eigen::Index>(p));
    pred.update(Y.col(static_cast<Eigen::Index>(k)));
  }
}

TEST_CASE("online_predictor: schedule hand literals for T_init = 20, beta = 2", "[online_predictor][schedule]") {
  // python3 -c "import math; print([(T, math.ceil(2*math.log(T))) for T in (20,40,80,160,320,640)])"
  // -> [(20, 6), (40, 8), (80, 9), (160, 11), (320, 12), (640, 13)]
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 2, 700);
  OnlinePredictor<double> pred(1, onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0));
  REQUIRE(pred.horizon_for(20) == 6);
  REQUIRE(pred.horizon_for(40) == 8);
  REQUIRE(pred.horizon_for(80) == 9);
  REQUIRE(pred.horizon_for(160) == 11);
  REQUIRE(pred.horizon_for(320) == 12);
  REQUIRE(pred.horizon_for(640) == 13);
  // horizon_for(1) = max(1, ceil(0)) = 1.
  REQUIRE(pred.horizon_for(1) == 1);

  struct Point {
    std::size_t k, epoch, T, p;
  };
  const std::vector<Point> points = {{0, 0, 20, 0},    {19, 0, 20, 0},   {20, 1, 20, 6},    {39, 1, 20, 6},
                                     {40, 2, 40, 8},   {79, 2, 40, 8},   {80, 3, 80, 9},    {159, 3, 80, 9},
                                     {160, 4, 160, 11}, {320, 5, 320, 12}, {639, 5, 320, 12}, {640, 6, 640, 13}};
  std::size_t next = 0;
  for (std::size_t k = 0; k <= 640; ++k) {
    if (next < points.size() && points[next].k == k) {
      INFO("k = " << k);
      REQUIRE(pred.n_observed() == k);
      REQUIRE(pred.epoch() == points[next].epoch);
      REQUIRE(pred.epoch_length() == points[next].T);
      REQUIRE(pred.past_horizon() == points[next].p);
      REQUIRE(pred.dimension() == static_cast<Eigen::Index>(points[next].p));
      ++next;
    }
    pred.update(Y.col(static_cast<Eigen::Index>(k)));
  }
  REQUIRE(next == points.size());
}

TEST_CASE("online_predictor: multi-output schedule has dimension m p", "[online_predictor][schedule]") {
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_mimo_system(), 4, 170);
  OnlinePredictor<double> pred(2, onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0));
  for (std::size_t k = 0; k < 170; ++k) {
    INFO("k = " << k);
    const Stage s = schedule_stage(20, k);
    const std::size_t p = s.epoch == 0 ? 0 : schedule_horizon(2.0, s.T);
    REQUIRE(pred.epoch() == s.epoch);
    REQUIRE(pred.past_horizon() == p);
    REQUIRE(pred.dimension() == static_cast<Eigen::Index>(2 * p));
    if (s.epoch > 0) {
      const Eigen::MatrixXd G = pred.coefficients();
      REQUIRE(G.rows() == 2);
      REQUIRE(G.cols() == static_cast<Eigen::Index>(2 * p));
      REQUIRE(pred.predict()->size() == 2);
    }
    pred.update(Y.col(static_cast<Eigen::Index>(k)));
  }
}

TEST_CASE("online_predictor: constant past_horizon option keeps p fixed across epochs",
          "[online_predictor][schedule]") {
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 5, 330);
  Options o = onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0);
  o.past_horizon = 4;  // the paper's p = 4 baseline
  OnlinePredictor<double> pred(1, o);
  REQUIRE(pred.horizon_for(20) == 4);
  REQUIRE(pred.horizon_for(1u << 20) == 4);
  for (std::size_t k = 0; k < 330; ++k) {
    INFO("k = " << k);
    const Stage s = schedule_stage(20, k);
    REQUIRE(pred.epoch() == s.epoch);
    REQUIRE(pred.epoch_length() == s.T);
    REQUIRE(pred.past_horizon() == (s.epoch == 0 ? 0u : 4u));
    REQUIRE(pred.dimension() == (s.epoch == 0 ? 0 : 4));
    pred.update(Y.col(static_cast<Eigen::Index>(k)));
  }
  // The largest constant horizon allowed with T_init = 20 is 19.
  o.past_horizon = 19;
  REQUIRE_NOTHROW(OnlinePredictor<double>(1, o));
}

TEST_CASE("online_predictor: default T_init = ceil(2 beta ln 2 beta) raised until p_1 < T_init",
          "[online_predictor][schedule]") {
  // Hand check (python3 -c "import math; b=B; print(2*b*math.log(2*b), math.ceil(b*math.log(T)))"):
  //   beta = 1  : 2 ln 2 = 1.386 -> 2;    p_1 = ceil(ln 2)      = 1 < 2   -> T_init = 2
  //   beta = 2  : 4 ln 4 = 5.545 -> 6;    p_1 = ceil(2 ln 6)    = 4 < 6   -> T_init = 6
  //   beta = 3  : 6 ln 6 = 10.75 -> 11;   p_1 = ceil(3 ln 11)   = 8 < 11  -> T_init = 11
  //   beta = 0.5: 1 ln 1 = 0     -> >= 1; T = 1: p = max(1, 0) = 1, not < 1; T = 2: p = 1 -> T_init = 2
  //   beta = 10 : 20 ln 20 = 59.91 -> 60; p_1 = ceil(10 ln 60) = 41 < 60 -> T_init = 60
  struct Case {
    double beta;
    std::size_t t_init;
  };
  for (const Case c : {Case{1.0, 2}, Case{2.0, 6}, Case{3.0, 11}, Case{0.5, 2}, Case{10.0, 60}}) {
    INFO("beta = " << c.beta);
    Options o;
    o.beta = c.beta;
    OnlinePredictor<double> pred(1, o);
    REQUIRE(pred.t_init() == c.t_init);
    REQUIRE(OnlinePredictor<double>::default_t_init(o) == c.t_init);
    REQUIRE(pred.epoch_length() == c.t_init);
  }
  // And against the rule written out here, over a range of beta.
  for (int i = 1; i <= 400; ++i) {
    const double beta = 0.05 * i;
    const double b2 = 2.0 * beta;
    std::size_t T = b2 > 1.0 ? static_cast<std::size_t>(std::ceil(b2 * std::log(b2))) : 1;
    if (T < 1) T = 1;
    while (schedule_horizon(beta, T) >= T) ++T;
    Options o;
    o.beta = beta;
    INFO("beta = " << beta);
    REQUIRE(OnlinePredictor<double>(1, o).t_init() == T);
  }
}

TEST_CASE("online_predictor: float and double have the documented default T_init and horizons",
          "[online_predictor][schedule][float]") {
  Options o;  // beta = 2, default T_init
  const OnlinePredictor<float> f(1, o);
  const OnlinePredictor<double> d(1, o);
  // Default T_init for beta = 2: ceil(4 ln 4) = ceil(5.545) = 6, p_1 = ceil(2 ln 6) = 4 < 6.
  REQUIRE(f.t_init() == 6);
  REQUIRE(d.t_init() == 6);
  // python3 -c "import math; print(math.ceil(2*math.log(6*2**10)))"  -> 18
  REQUIRE(f.horizon_for(6 << 10) == 18);
}

// ===========================================================================
// Option validation
// ===========================================================================

TEST_CASE("online_predictor: invalid options throw std::invalid_argument naming the option",
          "[online_predictor][options]") {
  using Catch::Matchers::Contains;
  const auto msg = [](Eigen::Index m, const Options& o) {
    return onlinekf_test::invalid_argument_message([&] { OnlinePredictor<double> p(m, o); });
  };
  Options base;
  base.t_init = 20;
  base.beta = 2.0;

  SECTION("beta") {
    for (double b : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
      Options o = base;
      o.beta = b;
      INFO("beta = " << b);
      CHECK_THAT(msg(1, o), Contains("beta"));
    }
  }
  SECTION("lambda") {
    for (double l : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
      Options o = base;
      o.lambda = l;
      INFO("lambda = " << l);
      CHECK_THAT(msg(1, o), Contains("lambda"));
    }
  }
  SECTION("m") {
    CHECK_THAT(msg(0, base), Contains("m must"));
    CHECK_THAT(msg(-1, base), Contains("m must"));
  }
  SECTION("t_init = 0") {
    Options o = base;
    o.t_init = 0;
    CHECK_THAT(msg(1, o), Contains("t_init"));
  }
  SECTION("t_init too small for its horizon") {
    // beta = 2: p(1) = 1, p(2) = ceil(1.386) = 2, p(3) = ceil(2.197) = 3 -- all p >= T;
    // p(4) = ceil(2.773) = 3 < 4 is the smallest valid T_init.
    for (std::size_t t : {1u, 2u, 3u}) {
      Options o = base;
      o.t_init = t;
      INFO("t_init = " << t);
      CHECK_THAT(msg(1, o), Contains("t_init"));
    }
    Options ok = base;
    ok.t_init = 4;
    CHECK_NOTHROW(OnlinePredictor<double>(1, ok));
  }
  SECTION("past_horizon") {
    Options o = base;
    o.past_horizon = 0;
    CHECK_THAT(msg(1, o), Contains("past_horizon"));
    // p >= T_init: the message names t_init (too small for this horizon).
    for (std::size_t p : {20u, 25u}) {
      o.past_horizon = p;
      INFO("past_horizon = " << p);
      CHECK_THAT(msg(1, o), Contains("t_init") && Contains(std::to_string(p)));
    }
  }
  SECTION("auto_condition_threshold") {
    for (double c : {-1.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
      Options o = base;
      o.auto_condition_threshold = c;
      INFO("threshold = " << c);
      CHECK_THAT(msg(1, o), Contains("auto_condition_threshold"));
    }
  }
}

// ===========================================================================
// Rank-one recursion == batch ridge solve
// ===========================================================================

namespace {

// Runs the predictor over Y and compares, at every step k >= T_init, the
// prediction with G Z_k and the coefficients with G, G the batch ridge fit
// over t = p ... k-1 (p from the schedule written in this file).
// Tolerance: relative 1e-9.  The prediction is a matrix-vector product, so
// its error is measured against the scale ||G|| ||Z_k|| (>= ||G Z_k||),
// which is the relative accuracy of a backward-stable evaluation.
void check_against_batch_ridge(const Eigen::MatrixXd& Y, UpdateMethod method) {
  const std::size_t t_init = 20;
  const double beta = 2.0, lambda = 1.0;
  const Eigen::Index m = Y.rows();
  OnlinePredictor<double> pred(m, onlinekf_test::predictor_options(method, t_init, beta));
  const std::size_t N = static_cast<std::size_t>(Y.cols());
  std::size_t compared = 0;
  for (std::size_t k = 0; k < N; ++k) {
    const Stage s = schedule_stage(t_init, k);
    if (s.epoch > 0) {
      INFO("k = " << k << ", method " << onlinekf::to_string(method) << ", m = " << m);
      const std::size_t p = schedule_horizon(beta, s.T);
      const Eigen::MatrixXd G = expected_ridge(Y, p, k, lambda);
      const Eigen::VectorXd z = regressor(Y, k, p);
      const Eigen::VectorXd expected = G * z;
      const auto got = pred.predict();
      REQUIRE(got.has_value());
      REQUIRE(got->size() == m);
      const double scale = G.norm() * z.norm();
      REQUIRE((*got - expected).norm() <= 1e-9 * scale);
      const Eigen::MatrixXd Gl = pred.coefficients();
      REQUIRE(Gl.rows() == G.rows());
      REQUIRE(Gl.cols() == G.cols());
      REQUIRE((Gl - G).norm() <= 1e-9 * G.norm());
      ++compared;
    }
    pred.update(Y.col(static_cast<Eigen::Index>(k)));
  }
  REQUIRE(compared == N - t_init);
}

}  // namespace

TEST_CASE("online_predictor: in-epoch recursion equals a batch ridge solve at every step (m = 1)",
          "[online_predictor][ridge]") {
  // k = 0 ... 329: warm-up and epochs 1-5 (T = 20, 40, 80, 160, 320), four
  // re-fits at the boundaries in between.
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 11, 330);
  SECTION("ShermanMorrison") { check_against_batch_ridge(Y, UpdateMethod::ShermanMorrison); }
  SECTION("SquareRoot") { check_against_batch_ridge(Y, UpdateMethod::SquareRoot); }
  SECTION("Auto") { check_against_batch_ridge(Y, UpdateMethod::Auto); }
}

TEST_CASE("online_predictor: in-epoch recursion equals a batch ridge solve at every step (m = 2)",
          "[online_predictor][ridge]") {
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_mimo_system(), 12, 330);
  SECTION("ShermanMorrison") { check_against_batch_ridge(Y, UpdateMethod::ShermanMorrison); }
  SECTION("SquareRoot") { check_against_batch_ridge(Y, UpdateMethod::SquareRoot); }
  SECTION("Auto") { check_against_batch_ridge(Y, UpdateMethod::Auto); }
}

TEST_CASE("online_predictor: ridge lambda enters as lambda I (lambda = 10, constant p = 3)",
          "[online_predictor][ridge]") {
  // Same comparison with a non-default lambda and a constant past horizon.
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 13, 100);
  for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
    Options o = onlinekf_test::predictor_options(method, 20, 2.0);
    o.lambda = 10.0;
    o.past_horizon = 3;
    OnlinePredictor<double> pred(1, o);
    for (std::size_t k = 0; k < 100; ++k) {
      if (k >= 20) {
        INFO("k = " << k << ", method " << onlinekf::to_string(method));
        const Eigen::MatrixXd G = expected_ridge(Y, 3, k, 10.0);
        const Eigen::VectorXd z = regressor(Y, k, 3);
        REQUIRE((*pred.predict() - G * z).norm() <= 1e-9 * G.norm() * z.norm());
        REQUIRE((pred.coefficients() - G).norm() <= 1e-9 * G.norm());
      }
      pred.update(Y.col(static_cast<Eigen::Index>(k)));
    }
  }
}

// ===========================================================================
// Methods agree with each other and with an exact (long double) solve
// ===========================================================================

TEST_CASE("online_predictor: all update methods agree on a stable system and match an exact solve",
          "[online_predictor][ridge]") {
  const std::size_t t_init = 20, N = 10000;
  const double beta = 2.0;
  for (const System& sys : {onlinekf_test::stable_siso_system(), onlinekf_test::stable_mimo_system()}) {
    const Eigen::Index m = sys.m();
    const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(sys, 21, N + 1);
    OnlinePredictor<double> sm(m, onlinekf_test::predictor_options(UpdateMethod::ShermanMorrison, t_init, beta));
    OnlinePredictor<double> sr(m, onlinekf_test::predictor_options(UpdateMethod::SquareRoot, t_init, beta));
    OnlinePredictor<double> au(m, onlinekf_test::predictor_options(UpdateMethod::Auto, t_init, beta));
    const std::vector<std::size_t> checkpoints = {20, 100, 1000, 5119, 5120, 10000};
    std::size_t next = 0;
    for (std::size_t k = 0; k <= N; ++k) {
      if (k >= t_init) {
        INFO("m = " << m << ", k = " << k);
        const Eigen::VectorXd a = *sm.predict(), b = *sr.predict(), c = *au.predict();
        // Scale: ||y_k|| of the data (the predictions are of that size).
        const double scale = std::max(1.0, Y.col(static_cast<Eigen::Index>(k)).norm());
        REQUIRE((a - b).norm() <= 1e-9 * scale);
        REQUIRE((a - c).norm() <= 1e-9 * scale);
        if (next < checkpoints.size() && checkpoints[next] == k) {
          const std::size_t p = schedule_horizon(beta, schedule_stage(t_init, k).T);
          const Eigen::VectorXd exact = exact_ridge_prediction<long double>(Y, p, k, 1.0);
          REQUIRE((a - exact).norm() <= 1e-9 * scale);
          REQUIRE((b - exact).norm() <= 1e-9 * scale);
          REQUIRE((c - exact).norm() <= 1e-9 * scale);
          ++next;
        }
      }
      const auto y = Y.col(static_cast<Eigen::Index>(k));
      sm.update(y);
      sr.update(y);
      au.update(y);
    }
    REQUIRE(next == checkpoints.size());
  }
}

// ===========================================================================
// The paper's Section V system: Auto must end up on the square-root form and
// the square-root form must stay accurate to N = 1e5.
// ===========================================================================

TEST_CASE("online_predictor: paper system to N = 1e5, square-root form tracks the exact solve",
          "[online_predictor][paper][slow]") {
  const std::size_t t_init = 20, N = 100000;
  const double beta = 2.0;
  const System sys = onlinekf::paper_system<double>();
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(sys, 31, N + 1);
  // Tolerance scale: the innovation standard deviation sqrt(R_bar), the
  // size of the irreducible prediction error.
  const double rbar = onlinekf::SteadyStateKalmanFilter<double>(sys).innovation_covariance()(0, 0);
  REQUIRE(rbar >= 1.0);  // R_bar = C P C^T + R >= R = 1
  const double tol = 0.01 * std::sqrt(rbar);

  OnlinePredictor<double> sr(1, onlinekf_test::predictor_options(UpdateMethod::SquareRoot, t_init, beta));
  OnlinePredictor<double> au(1, onlinekf_test::predictor_options(UpdateMethod::Auto, t_init, beta));
  const std::vector<std::size_t> checkpoints = {1000, 10000, 100000};
  std::size_t next = 0;
  for (std::size_t k = 0; k <= N; ++k) {
    if (next < checkpoints.size() && checkpoints[next] == k) {
      INFO("k = " << k);
      const std::size_t p = schedule_horizon(beta, schedule_stage(t_init, k).T);
      const Eigen::VectorXd exact = exact_ridge_prediction<long double>(Y, p, k, 1.0);
      REQUIRE(std::abs((*sr.predict())(0) - exact(0)) <= tol);
      // Auto exists to pick an accurate form: it must be as good.
      REQUIRE(std::abs((*au.predict())(0) - exact(0)) <= tol);
      ++next;
    }
    if (k >= t_init) {
      // A square-root run must never switch form.
      REQUIRE(sr.active_method() == UpdateMethod::SquareRoot);
    }
    const auto y = Y.col(static_cast<Eigen::Index>(k));
    sr.update(y);
    const std::size_t epoch_before = au.epoch();
    au.update(y);
    if (au.epoch() != epoch_before) {
      // Auto's rule: Sherman-Morrison only while the predicted end-of-epoch
      // cond(V_bar) = cond * max(1, growth) <= 0.01 / eps; so a re-fit
      // whose own condition estimate already exceeds 0.01 / eps must pick
      // the square-root form.
      INFO("re-fit at k = " << k + 1 << ", cond estimate " << au.condition_estimate());
      if (au.condition_estimate() > 0.01 / std::numeric_limits<double>::epsilon())
        REQUIRE(au.active_method() == UpdateMethod::SquareRoot);
    }
  }
  REQUIRE(next == checkpoints.size());
  // 1e5 + 1 observations: epoch 13 (T_13 = 20 * 2^12 = 81920 <= 100001 < 163840).
  REQUIRE(au.epoch() == 13);
  REQUIRE(au.active_method() == UpdateMethod::SquareRoot);
  REQUIRE(std::isfinite(au.condition_estimate()));
  REQUIRE(au.condition_estimate() > 0.01 / std::numeric_limits<double>::epsilon());
  // Auto switched at a re-fit, not through a Sherman-Morrison breakdown.
  REQUIRE(au.recoveries() == 0);
}

TEST_CASE("online_predictor: Auto stays Sherman-Morrison on a stable system to N = 1e5",
          "[online_predictor][auto]") {
  const std::size_t t_init = 20, N = 100000;
  const System sys = onlinekf_test::stable_siso_system();
  onlinekf::Simulator<double> sim(sys, 41);
  OnlinePredictor<double> au(1, onlinekf_test::predictor_options(UpdateMethod::Auto, t_init, 2.0));
  Eigen::VectorXd y(1);
  std::size_t last_epoch = 0;
  for (std::size_t k = 0; k < N; ++k) {
    sim.step_into(y);
    au.update(y);
    if (au.epoch() != last_epoch) {
      INFO("epoch " << au.epoch() << " at k = " << au.n_observed());
      REQUIRE(au.active_method() == UpdateMethod::ShermanMorrison);
      REQUIRE(au.condition_estimate() >= 1.0);
      last_epoch = au.epoch();
    }
  }
  REQUIRE(au.epoch() == 13);
  REQUIRE(au.active_method() == UpdateMethod::ShermanMorrison);
  REQUIRE(au.recoveries() == 0);
}

// ===========================================================================
// Observations near max_observation()
// ===========================================================================

TEST_CASE("online_predictor: observations up to max_observation() keep every state finite and accurate",
          "[online_predictor][exceptions]") {
  // update() accepts |y| <= sqrt(numeric max) * 1e-6 (documented: 1.3e148 in
  // double, 1.8e13 in float) so that no square can overflow.
  REQUIRE(OnlinePredictor<double>::max_observation() ==
          Approx(std::sqrt(std::numeric_limits<double>::max()) * 1e-6).epsilon(1e-12));
  REQUIRE(double(OnlinePredictor<float>::max_observation()) ==
          Approx(std::sqrt(double(std::numeric_limits<float>::max())) * 1e-6).epsilon(1e-6));
  REQUIRE(OnlinePredictor<double>::max_observation() > 1.3e148);

  // One outlier of +-1.3e148 (just below the limit) at k = 10 (warm-up), 19
  // (last warm-up observation: the re-fit at k + 1 = T_1 sees it) or 25
  // (inside epoch 1), then ordinary data through the re-fits at k = 39 and
  // 79.  Every prediction and coefficient must stay finite, no exception,
  // and the prediction must match the exact (long double, whose range holds
  // 1.3e148^2) ridge solve.  Tolerance: a normwise backward-stable solve is
  // accurate relative to the size of its data, so the error is measured
  // against |exact| + max_t |y_t| (t < k), with the usual factor 1e-9.
  const Eigen::MatrixXd base = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 53, 101);
  for (double big : {1.3e148, -1.3e148}) {
    for (std::size_t at : {10u, 19u, 25u}) {
      Eigen::MatrixXd Y = base;
      Y(0, static_cast<Eigen::Index>(at)) = big;
      for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot, UpdateMethod::Auto}) {
        OnlinePredictor<double> pred(1, onlinekf_test::predictor_options(method, 20, 2.0));
        double max_abs_y = 0.0;
        for (std::size_t k = 0; k <= 100; ++k) {
          INFO("method " << onlinekf::to_string(method) << ", outlier " << big << " at " << at << ", k = " << k);
          if (k >= 20) {
            const std::size_t p = schedule_horizon(2.0, schedule_stage(20, k).T);
            const double exact = exact_ridge_prediction<long double>(Y, p, k, 1.0)(0);
            const double got = (*pred.predict())(0);
            REQUIRE(std::isfinite(got));
            REQUIRE(pred.coefficients().allFinite());
            REQUIRE(std::abs(got - exact) <= 1e-9 * (std::abs(exact) + max_abs_y));
          }
          REQUIRE_NOTHROW(pred.update(Y.col(static_cast<Eigen::Index>(k))));
          max_abs_y = std::max(max_abs_y, std::abs(Y(0, static_cast<Eigen::Index>(k))));
        }
      }
    }
  }
}

TEST_CASE("online_predictor: float predictor rejects |y| > max_observation() unchanged", "[online_predictor][exceptions]") {
  onlinekf::OnlinePredictorOptions o;
  o.t_init = 20;
  OnlinePredictor<float> pred(1, o);
  Eigen::VectorXf y(1);
  for (int k = 0; k < 30; ++k) {
    y(0) = 0.5f * static_cast<float>(k % 5) - 1.0f;
    pred.update(y);
  }
  const Eigen::VectorXf before = *pred.predict();
  const std::vector<float> history = pred.history();
  y(0) = 1e14f;  // > 1.8e13
  REQUIRE_THROWS_AS(pred.update(y), std::invalid_argument);
  REQUIRE(pred.n_observed() == 30);
  REQUIRE(pred.history() == history);
  REQUIRE((*pred.predict() - before).cwiseAbs().maxCoeff() == 0.0f);
  y(0) = 1e13f;  // accepted
  REQUIRE_NOTHROW(pred.update(y));
  REQUIRE(pred.n_observed() == 31);
  REQUIRE(pred.predict()->allFinite());
}

// ===========================================================================
// float instantiation
// ===========================================================================

TEST_CASE("online_predictor: float predictor on the paper system to N = 1e4", "[online_predictor][float]") {
  // The same data (simulated in double) is fed to a double and a float
  // predictor; both are scored against the double Kalman filter.
  //
  // Finite predictions are required to N = 1e4.  The regret is compared
  // with the double run's (factor 3, "a few times") up to the end of epoch 6
  // (N = 1280) only: on this nonexplosive system |y_k| grows like k^{3/2}
  // and cond(V_bar) reaches ~2e11 at N = 1280 and ~2e13 at N = 1e4, so the
  // float fit's relative error sqrt(cond) * eps_f (the square-root form's
  // error model, detail/rank_one.hpp) grows from ~0.03 to ~0.3: an
  // O(1) error in G that no float QR-based fit can avoid.  Over 20 seeds the
  // float/double regret ratio at N = 1280 was 0.97 ... 1.11.
  const std::size_t t_init = 20, N = 10000, compare_at = 1280;
  const System sys = onlinekf::paper_system<double>();
  onlinekf::Simulator<double> sim(sys, 71);
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  OnlinePredictor<double> pd(1, onlinekf_test::predictor_options(UpdateMethod::Auto, t_init, 2.0));
  OnlinePredictor<float> pf(1, onlinekf_test::predictor_options(UpdateMethod::Auto, t_init, 2.0));
  onlinekf::RegretTrackerOptions ro;
  ro.start = t_init;
  onlinekf::RegretTracker<double> rd(1, ro), rf(1, ro);
  Eigen::VectorXd y(1);
  for (std::size_t k = 0; k < N; ++k) {
    sim.step_into(y);
    const Eigen::VectorXd yk = kf.predict();
    if (k >= t_init) {
      const Eigen::VectorXd od = *pd.predict();
      const auto of = pf.predict();
      INFO("k = " << k);
      REQUIRE(of.has_value());
      REQUIRE(of->size() == 1);
      REQUIRE(of->allFinite());
      rd.add(y, od, yk);
      rf.add(y, of->cast<double>(), yk);
    } else {
      REQUIRE_FALSE(pf.predict().has_value());
      rd.add(y, yk, yk);
      rf.add(y, yk, yk);
    }
    kf.update(y);
    pd.update(y);
    pf.update(y.cast<float>());
    if (k + 1 == compare_at) {
      INFO("N = " << compare_at << ": regret double = " << rd.regret() << ", float = " << rf.regret());
      REQUIRE(rd.regret() > 0.0);
      REQUIRE(rf.regret() <= 3.0 * rd.regret());
      REQUIRE(rf.regret() >= rd.regret() / 3.0);
    }
  }
  REQUIRE(pf.epoch() == pd.epoch());
  REQUIRE(pf.past_horizon() == pd.past_horizon());
  REQUIRE(std::isfinite(rf.regret()));
  REQUIRE(std::isfinite(rf.square_loss()));
}

// ---------------------------------------------------------------------------
// Sherman-Morrison breakdown and its recovery (recoveries()).  With p = 1, a
// tiny lambda and a warm-up of zeros, the first epoch starts with V_bar =
// lambda, P = 1 / lambda = 1e300; the first nonzero regressor z = 1e10 then
// gives z^T P z = 1e320, which overflows: the step breaks down and the epoch
// is re-fitted from the stored history.  Reference: the batch ridge fit of
// eq. (10) in closed form for d = 1, G = sum y_t y_{t-1} / (lambda + sum
// y_{t-1}^2) over t = 1 ... k - 1, in long double.
// ---------------------------------------------------------------------------
TEST_CASE("online_predictor: a Sherman-Morrison breakdown is recovered to the batch ridge fit",
          "[online_predictor][recovery]") {
  const UpdateMethod method = GENERATE(UpdateMethod::ShermanMorrison, UpdateMethod::Auto);
  INFO("method " << onlinekf::to_string(method));
  Options o;
  o.method = method;
  o.lambda = 1e-300;
  // p = ceil(0.1 ln T_i) = 1 for every epoch here, through the schedule (a
  // constant past_horizon is final at once, and Auto then never uses
  // Sherman-Morrison).
  o.beta = 0.1;
  o.t_init = 4;
  OnlinePredictor<double> pred(1, o);
  const std::size_t N = 40;  // epochs start at 4, 8, 16, 32
  std::vector<double> y(N, 0.0);
  for (std::size_t k = o.t_init.value(); k < N; ++k)
    y[k] = 1e10 * (1.0 + 0.3 * std::sin(0.7 * static_cast<double>(k)));
  std::size_t recovered_at = 0;
  UpdateMethod method_after_recovery = UpdateMethod::Auto;
  for (std::size_t k = 0; k < N; ++k) {
    if (k >= *o.t_init) {
      long double num = 0, den = static_cast<long double>(o.lambda);
      for (std::size_t t = 1; t < k; ++t) {
        num += static_cast<long double>(y[t]) * y[t - 1];
        den += static_cast<long double>(y[t - 1]) * y[t - 1];
      }
      const double expected = static_cast<double>(num / den * static_cast<long double>(y[k - 1]));
      const auto got = pred.predict();
      REQUIRE(got.has_value());
      INFO("k = " << k << ": predicted " << (*got)(0) << ", batch ridge " << expected);
      CHECK(std::abs((*got)(0) - expected) <= 1e-10 * std::abs(expected) + 1e-300);
    }
    Eigen::VectorXd yk(1);
    yk << y[k];
    pred.update(yk);
    if (recovered_at == 0 && pred.recoveries() > 0) {
      recovered_at = k;
      method_after_recovery = pred.active_method();
    }
  }
  // The breakdown happened where constructed: the update of k = 5 adds the
  // sample t = 5 with the first nonzero regressor y_4.
  CHECK(recovered_at == 5);
  CHECK(pred.recoveries() == 1);
  // Auto finishes the epoch in the square-root form; an explicit
  // ShermanMorrison rebuilds P and stays.
  CHECK(method_after_recovery ==
        (method == UpdateMethod::Auto ? UpdateMethod::SquareRoot : UpdateMethod::ShermanMorrison));
}

// ---------------------------------------------------------------------------
// Auto's switching threshold: documented as 0.01 / eps on the predicted
// cond(V_bar) at the end of the epoch, kappa_end = kappa * max(1, kappa /
// kappa_half) (kappa over the samples t = p ... T - 1, kappa_half over t <
// T / 2), Sherman-Morrison while kappa_end <= threshold.  The streams y_t = 1
// + delta e_t (e_t standard normal) with p = 2 have V_bar close to rank one,
// kappa ~ 2 / delta^2; kappa_end is computed here independently (singular
// values of the stacked ridge data [sqrt(lambda) I; Z^T], Jacobi SVD) and
// the two streams are placed a factor ~3 below and above 0.01 / eps, so a
// threshold of 0.001 / eps or 0.1 / eps (or 1 / eps) fails one of them.
// ---------------------------------------------------------------------------
namespace {

// kappa_end of the first re-fit at T for p = 2 (see above).
double predicted_condition(const std::vector<double>& y, std::size_t T, double lambda) {
  const std::size_t p = 2;
  auto cond = [&](std::size_t end) {
    Eigen::MatrixXd M = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(p + end - p), 2);
    M(0, 0) = M(1, 1) = std::sqrt(lambda);
    for (std::size_t t = p; t < end; ++t) {
      M(static_cast<Eigen::Index>(t), 0) = y[t - 2];
      M(static_cast<Eigen::Index>(t), 1) = y[t - 1];
    }
    const Eigen::VectorXd s = onlinekf_test::jacobi_singular_values(M);
    return (s(0) / s(1)) * (s(0) / s(1));
  };
  const double all = cond(T), half = cond(T / 2);
  return all * std::max(1.0, all / half);
}

std::vector<double> near_rank_one_stream(double delta, std::size_t n, std::uint64_t seed) {
  std::mt19937_64 eng(seed);
  auto uniform = [&] { return (static_cast<double>(eng() >> 11) + 0.5) * 0x1.0p-53; };
  std::vector<double> y(n);
  for (double& v : y) v = 1.0 + delta * std::sqrt(-2.0 * std::log(uniform())) * std::cos(6.283185307179586 * uniform());
  return y;
}

// The update form Auto picks at the first re-fit (k = T_init) for threshold
// `threshold` (0: the default).
UpdateMethod auto_choice(const std::vector<double>& y, std::size_t t_init, double lambda, double threshold) {
  Options o;
  o.method = UpdateMethod::Auto;
  o.t_init = t_init;
  o.beta = 0.3;  // p = ceil(0.3 ln 256) = 2, and p grows later (not final)
  o.lambda = lambda;
  o.auto_condition_threshold = threshold;
  OnlinePredictor<double> pred(1, o);
  for (std::size_t k = 0; k < t_init; ++k) pred.update(Eigen::VectorXd::Constant(1, y[k]));
  REQUIRE(pred.epoch() == 1);
  REQUIRE(pred.past_horizon() == 2);
  return pred.active_method();
}

}  // namespace

TEST_CASE("online_predictor: Auto's documented threshold 0.01 / eps, in both directions",
          "[online_predictor][auto]") {
  const double eps = std::numeric_limits<double>::epsilon();
  const double documented = 0.01 / eps;
  CHECK(OnlinePredictor<double>(1).condition_threshold() == documented);
  CHECK(OnlinePredictor<float>(1).condition_threshold() == 0.01f / std::numeric_limits<float>::epsilon());
  Options explicit_threshold;
  explicit_threshold.auto_condition_threshold = 1234.5;
  CHECK(OnlinePredictor<double>(1, explicit_threshold).condition_threshold() == 1234.5);

  const std::size_t T = 256;
  const double lambda = 1e-20;
  // kappa ~ 2 / delta^2 (times the growth ~1): 3 times below, 3 times above.
  const std::vector<double> below = near_rank_one_stream(std::sqrt(2.0 * 3.0 / documented), T, 5);
  const std::vector<double> above = near_rank_one_stream(std::sqrt(2.0 / (3.0 * documented)), T, 6);
  const double k_below = predicted_condition(below, T, lambda);
  const double k_above = predicted_condition(above, T, lambda);
  INFO("kappa_end below: " << k_below << ", above: " << k_above << ", 0.01 / eps = " << documented);
  // The construction: each stream is within a factor 2 ... 8 of the threshold.
  REQUIRE(k_below > documented / 8);
  REQUIRE(k_below < documented / 2);
  REQUIRE(k_above > documented * 2);
  REQUIRE(k_above < documented * 8);
  // The default threshold: Sherman-Morrison below it, square root above.
  CHECK(auto_choice(below, T, lambda, 0.0) == UpdateMethod::ShermanMorrison);
  CHECK(auto_choice(above, T, lambda, 0.0) == UpdateMethod::SquareRoot);
  // An explicit threshold just above and just below kappa_end (5%: the
  // library's power-iteration estimate is accurate to ~0.1%) flips it.
  CHECK(auto_choice(below, T, lambda, k_below * 1.05) == UpdateMethod::ShermanMorrison);
  CHECK(auto_choice(below, T, lambda, k_below / 1.05) == UpdateMethod::SquareRoot);
  CHECK(auto_choice(above, T, lambda, k_above * 1.05) == UpdateMethod::ShermanMorrison);
  CHECK(auto_choice(above, T, lambda, k_above / 1.05) == UpdateMethod::SquareRoot);
}

// ===========================================================================
// Vector levels (onlinekf/simd.hpp): the dynamic-size kernels (d > 16)
// ===========================================================================

namespace {

// Restores the default level at the end of a test case.
struct SimdLevelGuard {
  ~SimdLevelGuard() { onlinekf::set_simd_level("auto"); }
};

}  // namespace

TEST_CASE("online_predictor: dynamic-size kernels (d > 16) give the same bits at every SIMD level",
          "[online_predictor][simd]") {
  // With onlinekf::precompiled a step at d = p m > kMaxFixedDimension runs
  // the copy of the rank-one kernels compiled for simd_level().  Those are
  // plain loops of elementwise work and fixed-order partial sums, compiled
  // without FMA contraction (rank_one.hpp, src/simd_dispatch.cpp), so every
  // level must reproduce the first level's predictions and coefficients bit
  // for bit: a level whose copy contracted a * b + c into an FMA, or summed
  // in its packets' order, differs in the last bits within a few steps.
  // The runs cross two re-fits (t_init = 60: epochs start at k = 60, 120,
  // 240), and each ends within 1e-9 of the exact (long double) ridge solve.
  // With the headers alone there is one level, and it is checked alone.
  static_assert(onlinekf::detail::kMaxFixedDimension < 24, "the cases below must use the dynamic kernels");
  struct Case {
    System sys;
    std::size_t p;
    UpdateMethod method;
  };
  const std::vector<Case> cases = {{onlinekf_test::stable_siso_system(), 24, UpdateMethod::ShermanMorrison},
                                   {onlinekf_test::stable_siso_system(), 24, UpdateMethod::SquareRoot},
                                   {onlinekf_test::stable_mimo_system(), 12, UpdateMethod::ShermanMorrison},
                                   {onlinekf_test::stable_mimo_system(), 12, UpdateMethod::SquareRoot}};
  const std::size_t t_init = 60, N = 400;
  const std::vector<std::string> levels = onlinekf::simd_levels();
  for (const std::string l : {"sse2", "avx2", "avx512"})
    if (std::find(levels.begin(), levels.end(), l) == levels.end())
      WARN("SIMD level '" << l << "' is not available on this CPU / build: not tested");
  SimdLevelGuard guard;
  for (std::size_t c = 0; c < cases.size(); ++c) {
    const Case& cs = cases[c];
    const Eigen::Index m = cs.sys.m();
    const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(cs.sys, 31 + c, N + 1);
    Options o = onlinekf_test::predictor_options(cs.method, t_init);
    o.past_horizon = cs.p;
    Eigen::MatrixXd first_pred, first_coef;
    for (const std::string& level : levels) {
      INFO("case " << c << " (m = " << m << ", p = " << cs.p << ", " << onlinekf::to_string(cs.method)
                   << "), level " << level);
      onlinekf::set_simd_level(level);
      REQUIRE(onlinekf::simd_level() == level);
      OnlinePredictor<double> pred(m, o);
      Eigen::MatrixXd out(m, static_cast<Eigen::Index>(N - t_init + 1));
      for (std::size_t k = 0; k <= N; ++k) {
        if (k >= t_init) out.col(static_cast<Eigen::Index>(k - t_init)) = *pred.predict();
        if (k < N) pred.update(Y.col(static_cast<Eigen::Index>(k)));
      }
      const Eigen::VectorXd exact = exact_ridge_prediction<long double>(Y, cs.p, N, 1.0);
      const double scale = std::max(1.0, Y.col(static_cast<Eigen::Index>(N)).norm());
      REQUIRE(pred.active_method() == cs.method);
      REQUIRE((out.col(out.cols() - 1) - exact).norm() <= 1e-9 * scale);
      if (first_pred.size() == 0) {
        first_pred = out;
        first_coef = pred.coefficients();
        continue;
      }
      CHECK(onlinekf_test::same_bits(out, first_pred));
      CHECK(onlinekf_test::same_bits(pred.coefficients(), first_coef));
    }
  }
}

TEST_CASE("online_predictor: predict(out) into a segment of a longer vector writes exactly its m entries",
          "[online_predictor][api]") {
  // predict(out) copies an m-vector prediction entry by entry (the first
  // entry, then the rest): into the middle of a longer vector it must write
  // the m entries of predict() (Eigen's assignment, an independent copy) and
  // nothing around them; m = 1 (the first entry alone) and m = 2, both forms.
  const double kSentinel = -12345.5;
  for (const System& sys : {onlinekf_test::stable_siso_system(), onlinekf_test::stable_mimo_system()}) {
    const Eigen::Index m = sys.m();
    const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(sys, 21, 60);
    for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
      OnlinePredictor<double> pred(m, onlinekf_test::predictor_options(method, 20, 2.0));
      Eigen::VectorXd big = Eigen::VectorXd::Constant(m + 4, kSentinel);
      for (Eigen::Index k = 0; k < Y.cols(); ++k) {
        INFO("m = " << m << ", method " << onlinekf::to_string(method) << ", k = " << k);
        const auto y = pred.predict();
        REQUIRE(pred.predict(big.segment(2, m)) == y.has_value());
        if (y) {
          REQUIRE(onlinekf_test::same_bits(big.segment(2, m).eval(), *y));
        } else {
          REQUIRE((big.segment(2, m).array() == kSentinel).all());  // untouched in the warm-up
        }
        REQUIRE((big.head(2).array() == kSentinel).all());
        REQUIRE((big.tail(2).array() == kSentinel).all());
        pred.update(Y.col(k));
      }
      REQUIRE(pred.ready());
    }
  }
}
