// Tests of the Section VI predictors (MultiStepPredictor, InputPredictor),
// the f-step Kalman oracle, input Markov parameters, closed-loop simulation
// and the Monte Carlo runner over all three predictor kinds.
//
// Independent references:
//   * ridge regressions (eq. 10 and its Section VI variants) re-solved from
//     scratch at checkpoints on the normal equations in long double, on
//     stable systems where V_bar is well conditioned;
//   * OnlinePredictor for f = 0 (the same algorithm, a separate class);
//   * C A^j x^_k and C (A - K C)^j B formed directly from the model.
#include <catch2/catch.hpp>

#include <onlinekf/onlinekf.hpp>

#include <cmath>
#include <vector>

#include "support.hpp"

namespace {

using onlinekf::UpdateMethod;
using Ld = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;

// A stable system with one input: A of two_output_A, C's first row, B = [0; 0; 1].
onlinekf::LinearSystem<double> s6_input_system() {
  Eigen::MatrixXd B(3, 1);
  B << 0, 0.5, 1;
  return onlinekf::LinearSystem<double>(onlinekf_test::two_output_A(), B, onlinekf_test::two_output_C(),
                                        onlinekf_test::two_output_Q(), onlinekf_test::two_output_R());
}

// Ridge fit of the targets T (columns) on the regressors Z (columns) with
// lambda I, in long double: G = T Z^T (lambda I + Z Z^T)^{-1}.
Eigen::MatrixXd s6_ridge(const Ld& Z, const Ld& T, double lambda) {
  const Ld V = Ld::Identity(Z.rows(), Z.rows()) * static_cast<long double>(lambda) + Z * Z.transpose();
  const Ld G = V.ldlt().solve(Z * T.transpose()).transpose();
  return G.cast<double>();
}

// The m (f + 1) x m p f-step ridge estimate at time k from Y (rows y_t):
// targets [y_t; ...; y_{t+f}] on Z_t for t = p ... k - 1 - f.
Eigen::MatrixXd s6_multistep_ridge(const Eigen::MatrixXd& Y, std::size_t p, std::size_t f, std::size_t k,
                                   double lambda) {
  const Eigen::Index m = Y.cols();
  const Eigen::Index n = static_cast<Eigen::Index>(k - f - p);
  Ld Z(m * static_cast<Eigen::Index>(p), n), T(m * static_cast<Eigen::Index>(f + 1), n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Index t = static_cast<Eigen::Index>(p) + i;
    for (Eigen::Index l = 0; l < static_cast<Eigen::Index>(p); ++l)
      Z.col(i).segment(l * m, m) = Y.row(t - static_cast<Eigen::Index>(p) + l).transpose().cast<long double>();
    for (Eigen::Index j = 0; j <= static_cast<Eigen::Index>(f); ++j)
      T.col(i).segment(j * m, m) = Y.row(t + j).transpose().cast<long double>();
  }
  return s6_ridge(Z, T, lambda);
}

// [G_p G_p^in] at time k from Y (rows y_t) and U (rows u_t), Z^c_t in the
// paper's order: p output lags, then p input lags, oldest first.
Eigen::MatrixXd s6_input_ridge(const Eigen::MatrixXd& Y, const Eigen::MatrixXd& U, std::size_t p, std::size_t k,
                               double lambda) {
  const Eigen::Index m = Y.cols(), q = U.cols(), P = static_cast<Eigen::Index>(p);
  const Eigen::Index n = static_cast<Eigen::Index>(k - p);
  Ld Z(P * (m + q), n), T(m, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Index t = P + i;
    for (Eigen::Index l = 0; l < P; ++l) {
      Z.col(i).segment(l * m, m) = Y.row(t - P + l).transpose().cast<long double>();
      Z.col(i).segment(P * m + l * q, q) = U.row(t - P + l).transpose().cast<long double>();
    }
    T.col(i) = Y.row(t).transpose().cast<long double>();
  }
  return s6_ridge(Z, T, lambda);
}

Eigen::MatrixXd s6_simulate(const onlinekf::LinearSystem<double>& sys, std::size_t n, std::uint64_t seed) {
  onlinekf::Simulator<double> sim(sys, seed);
  Eigen::MatrixXd Y(static_cast<Eigen::Index>(n), sys.m());
  Eigen::VectorXd y(sys.m());
  for (Eigen::Index k = 0; k < Y.rows(); ++k) {
    sim.step_into(y);
    Y.row(k) = y.transpose();
  }
  return Y;
}

}  // namespace

TEST_CASE("MultiStepPredictor with f = 0 is OnlinePredictor bit for bit", "[section6]") {
  const auto sys = onlinekf_test::paper_system();
  const Eigen::MatrixXd Y = s6_simulate(sys, 3000, 11);
  for (UpdateMethod method : {UpdateMethod::Auto, UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
    onlinekf::OnlinePredictorOptions o;
    o.method = method;
    onlinekf::OnlinePredictor<double> one(1, o);
    onlinekf::MultiStepPredictor<double> multi(1, 0, o);
    REQUIRE(multi.t_init() == one.t_init());
    Eigen::VectorXd a(1);
    Eigen::MatrixXd b(1, 1);
    std::size_t compared = 0;
    for (Eigen::Index k = 0; k < Y.rows(); ++k) {
      const bool ra = one.predict(a), rb = multi.predict(b);
      REQUIRE(ra == rb);
      if (ra) {
        // Exact equality, not a tolerance: the same operations in the same order.
        REQUIRE(a(0) == b(0, 0));
        ++compared;
      }
      one.update(Y.row(k).transpose());
      multi.update(Y.row(k).transpose());
    }
    REQUIRE(compared == static_cast<std::size_t>(Y.rows()) - one.t_init());
    REQUIRE(multi.active_method() == one.active_method());
  }
}

TEST_CASE("MultiStepPredictor equals the f-step ridge regression of Section VI", "[section6]") {
  const onlinekf::LinearSystem<double> sys(onlinekf_test::two_output_A(), onlinekf_test::two_output_C(),
                                           onlinekf_test::two_output_Q(), onlinekf_test::two_output_R());
  const Eigen::MatrixXd Y = s6_simulate(sys, 700, 3);
  for (std::size_t f : {std::size_t(1), std::size_t(3)}) {
    for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
      onlinekf::OnlinePredictorOptions o;
      o.method = method;
      o.lambda = 0.5;
      onlinekf::MultiStepPredictor<double> pred(2, f, o);
      // p_1 + f < T_init for the default T_init.
      REQUIRE(pred.horizon_for(pred.t_init()) + f < pred.t_init());
      std::size_t checked = 0;
      for (Eigen::Index k = 0; k < Y.rows(); ++k) {
        const std::size_t kk = static_cast<std::size_t>(k);
        if (pred.ready() && kk % 41 == 0) {
          const std::size_t p = pred.past_horizon();
          const Eigen::MatrixXd G = s6_multistep_ridge(Y, p, f, kk, o.lambda);
          const Eigen::MatrixXd Gc = pred.coefficients();
          REQUIRE(Gc.rows() == 2 * static_cast<Eigen::Index>(f + 1));
          REQUIRE(Gc.cols() == 2 * static_cast<Eigen::Index>(p));
          // Well-conditioned data (stable system, cond(V_bar) < 1e3): 1e-9 relative.
          CHECK((Gc - G).norm() <= 1e-9 * G.norm());
          // The prediction of y_k ... y_{k+f} is G Z_k, column j for y_{k+j}.
          Eigen::VectorXd z(2 * static_cast<Eigen::Index>(p));
          for (Eigen::Index l = 0; l < static_cast<Eigen::Index>(p); ++l)
            z.segment(2 * l, 2) = Y.row(k - static_cast<Eigen::Index>(p) + l).transpose();
          const Eigen::VectorXd expected = G * z;
          const Eigen::MatrixXd got = *pred.predict();
          REQUIRE(got.rows() == 2);
          REQUIRE(got.cols() == static_cast<Eigen::Index>(f + 1));
          CHECK((Eigen::Map<const Eigen::VectorXd>(got.data(), got.size()) - expected).norm() <=
                1e-9 * (1.0 + expected.norm()));
          ++checked;
        }
        pred.update(Y.row(k).transpose());
      }
      REQUIRE(checked >= 10);
    }
  }
}

TEST_CASE("MultiStepPredictor validates its options and observations", "[section6]") {
  onlinekf::OnlinePredictorOptions o;
  o.past_horizon = 4;
  o.t_init = 6;
  // p + f < T_init: f = 1 fits, f = 2 does not.
  REQUIRE_NOTHROW(onlinekf::MultiStepPredictor<double>(1, 1, o));
  const std::string msg = onlinekf_test::invalid_argument_message([&] { onlinekf::MultiStepPredictor<double>(1, 2, o); });
  CHECK_THAT(msg, Catch::Contains("past_horizon") && Catch::Contains("horizon f = 2"));
  // The default T_init grows with f.
  onlinekf::MultiStepPredictor<double> far(1, 50);
  REQUIRE(far.t_init() > far.horizon_for(far.t_init()) + 50);
  // A horizon no storable T_init can hold: the message names f, not beta.
  const std::string huge = onlinekf_test::invalid_argument_message(
      [&] { onlinekf::MultiStepPredictor<double>(1, (std::size_t(1) << 40) - 10); });
  CHECK_THAT(huge, Catch::Contains("horizon f = ") && !Catch::Contains("beta"));
  onlinekf::MultiStepPredictor<double> pred(2, 2);
  const std::string bad = onlinekf_test::invalid_argument_message([&] { pred.update(Eigen::VectorXd::Zero(3)); });
  CHECK_THAT(bad, Catch::Contains("y must have 2 entries"));
  Eigen::MatrixXd wrong(2, 2);
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { pred.predict(wrong); }), Catch::Contains("2x3"));
  REQUIRE(pred.n_observed() == 0);
}

TEST_CASE("predict_ahead is C A^j x^_k", "[section6]") {
  const auto sys = onlinekf_test::paper_system();
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const Eigen::MatrixXd Y = s6_simulate(sys, 20, 5);
  for (Eigen::Index k = 0; k < Y.rows(); ++k) kf.update(Y.row(k).transpose());
  const Eigen::MatrixXd got = kf.predict_ahead(4);
  REQUIRE(got.cols() == 5);
  Eigen::MatrixXd Aj = Eigen::MatrixXd::Identity(3, 3);
  Eigen::MatrixXd out(1, 5);
  for (int j = 0; j <= 4; ++j) {
    const Eigen::VectorXd expected = sys.C() * Aj * kf.state();
    CHECK((got.col(j) - expected).norm() <= 1e-12 * (1.0 + expected.norm()));
    Aj = sys.A() * Aj;
  }
  kf.predict_ahead(out);
  REQUIRE(out == got);  // the allocation-free form computes the same
  CHECK((got.col(0) - kf.predict()).norm() == 0.0);
}

TEST_CASE("input_markov_parameters is [C (A-KC)^{p-1} B ... C B]", "[section6]") {
  const auto sys = s6_input_system();
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const Eigen::MatrixXd G = onlinekf::input_markov_parameters(kf, 3);
  REQUIRE(G.rows() == 2);
  REQUIRE(G.cols() == 3);
  const Eigen::MatrixXd F = sys.A() - kf.gain() * sys.C();
  CHECK((G.col(2) - sys.C() * sys.B()).norm() <= 1e-14);
  CHECK((G.col(1) - sys.C() * F * sys.B()).norm() <= 1e-14);
  CHECK((G.col(0) - sys.C() * F * F * sys.B()).norm() <= 1e-14);
  CHECK_THROWS_AS(onlinekf::input_markov_parameters(onlinekf::SteadyStateKalmanFilter<double>(onlinekf_test::paper_system()), 2),
                  std::invalid_argument);
}

TEST_CASE("InputPredictor equals the ridge regression on Z^c and learns G_p^in", "[section6]") {
  const auto sys = s6_input_system();
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const Eigen::Index N = 40000;
  Eigen::MatrixXd Y(N, 2), U(N, 1);
  Eigen::VectorXd y(2), u(1);
  for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
    onlinekf::OnlinePredictorOptions o;
    o.method = method;
    o.past_horizon = 10;
    o.t_init = 20;
    onlinekf::InputPredictor<double> pred(2, 1, o);
    onlinekf::Simulator<double> s(sys, 17);
    onlinekf::NormalGenerator r(23);
    std::vector<double> gin_error;
    for (Eigen::Index k = 0; k < N; ++k) {
      r.fill(u);
      s.step_into(y, u);
      Y.row(k) = y.transpose();
      U.row(k) = u.transpose();
      if (k == 500) {
        // Exact against the independent ridge solve on the paper's Z^c order.
        const Eigen::MatrixXd G = s6_input_ridge(Y, U, 10, 500, o.lambda);
        const Eigen::MatrixXd Gc = pred.coefficients();
        REQUIRE(Gc.rows() == 2);
        REQUIRE(Gc.cols() == 30);
        CHECK((Gc - G).norm() <= 1e-9 * G.norm());
        CHECK(pred.output_coefficients() == Gc.leftCols(20));
        CHECK(pred.input_coefficients() == Gc.rightCols(10));
      }
      if (k == 1000 || k == 4000 || k == 16000 || k == N - 1) {
        const Eigen::MatrixXd truth = onlinekf::input_markov_parameters(kf, 10);
        gin_error.push_back((pred.input_coefficients() - truth).norm() / truth.norm());
      }
      pred.update(y, u);
    }
    // Least-squares error ~ N^{-1/2} (plus the (A-KC)^p bias, here
    // rho(A-KC)^10 ~ 1e-3): a 4x longer run must shrink it, and by N = 4e4 it
    // is a few percent.
    REQUIRE(gin_error.size() == 4);
    CHECK(gin_error[1] < gin_error[0]);
    CHECK(gin_error[2] < gin_error[1]);
    CHECK(gin_error[3] < gin_error[2]);
    CHECK(gin_error[3] < 0.05);
  }
}

TEST_CASE("InputPredictor rejects inputs of the wrong size and keeps its state", "[section6]") {
  onlinekf::InputPredictor<double> pred(2, 3);
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { onlinekf::InputPredictor<double>(2, 0); }),
             Catch::Contains("q must be >= 1"));
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { pred.update(Eigen::VectorXd::Zero(2), Eigen::VectorXd::Zero(2)); }),
             Catch::Contains("u must have 3 entries, got 2"));
  Eigen::VectorXd u = Eigen::VectorXd::Zero(3);
  u(1) = std::nan("");
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { pred.update(Eigen::VectorXd::Zero(2), u); }),
             Catch::Contains("u has a NaN"));
  REQUIRE(pred.n_observed() == 0);
  REQUIRE(pred.history().empty());
}

TEST_CASE("ClosedLoopSimulator: u_k = -L x^_k + sigma xi_k, stable loop", "[section6]") {
  const auto sys = s6_input_system();
  // A stabilising L: the LQR gain from the control DARE.
  const Eigen::MatrixXd X = onlinekf::solve_dare(sys.A(), sys.B(), Eigen::MatrixXd::Identity(3, 3),
                                                 Eigen::MatrixXd::Identity(1, 1));
  const Eigen::MatrixXd L =
      (Eigen::MatrixXd::Identity(1, 1) + sys.B().transpose() * X * sys.B()).ldlt().solve(sys.B().transpose() * X * sys.A());
  onlinekf::ClosedLoopOptions opt;
  opt.excitation = 0.0;
  onlinekf::ClosedLoopSimulator<double> loop(sys, L, 9, opt);
  CHECK(loop.closed_loop_spectral_radius() < 1.0);
  // Without excitation u_k is exactly -L x^_k of a separately run filter.
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  Eigen::VectorXd y(2), u(1);
  for (int k = 0; k < 50; ++k) {
    const Eigen::VectorXd expected = -L * kf.state();
    loop.step_into(y, u);
    CHECK((u - expected).norm() <= 1e-12 * (1.0 + expected.norm()));
    kf.update(y, u);
  }
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] {
               onlinekf::ClosedLoopSimulator<double>(sys, Eigen::MatrixXd::Zero(1, 2), 0);
             }),
             Catch::Contains("L"));
  // A destabilising gain is refused.
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] {
               onlinekf::ClosedLoopSimulator<double>(sys, -10.0 * L, 0);
             }),
             Catch::Contains("rho(A - B L)"));
  CHECK_THROWS_AS(onlinekf::ClosedLoopSimulator<double>(onlinekf_test::paper_system(), Eigen::MatrixXd::Zero(0, 3), 0),
                  std::invalid_argument);
}

TEST_CASE("monte_carlo scores f-step predictions per step and in sum", "[section6]") {
  const onlinekf::LinearSystem<double> sys(onlinekf_test::two_output_A(), onlinekf_test::two_output_C(),
                                           onlinekf_test::two_output_Q(), onlinekf_test::two_output_R());
  onlinekf::MonteCarloOptions mo;
  mo.n_steps = 400;
  mo.runs = 2;
  mo.threads = 1;
  mo.seed = 4;
  const std::size_t f = 2;
  std::vector<onlinekf::PredictorSpec> specs{{onlinekf::PredictorKind::MultiStep, {}, f},
                                             {onlinekf::PredictorKind::OneStep, {}, 0}};
  const auto res = onlinekf::monte_carlo(sys, specs, mo);
  REQUIRE(res[0].regret_by_step.size() == f + 1);
  REQUIRE(res[1].regret_by_step.empty());
  // Recompute run 0 by hand: the same seed, predictor and oracle.
  onlinekf::Simulator<double> sim(sys, onlinekf::derive_seed(mo.seed, 0),
                                  onlinekf::SteadyStateKalmanFilter<double>(sys).error_covariance());
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  onlinekf::MultiStepPredictor<double> pred(2, f);
  const std::size_t t0 = pred.t_init();
  REQUIRE(res[0].t_init == t0);
  std::vector<Eigen::MatrixXd> made(mo.n_steps), oracle(mo.n_steps);
  Eigen::MatrixXd Y(static_cast<Eigen::Index>(mo.n_steps), 2);
  Eigen::VectorXd y(2);
  std::vector<double> per(f + 1, 0.0);
  for (std::size_t k = 0; k < mo.n_steps; ++k) {
    sim.step_into(y);
    Y.row(static_cast<Eigen::Index>(k)) = y.transpose();
    oracle[k] = kf.predict_ahead(f);
    if (auto p = pred.predict()) made[k] = *p;
    for (std::size_t j = 0; j <= f && j <= k; ++j) {
      const std::size_t at = k - j;
      if (at >= t0)
        per[j] += (y - made[at].col(static_cast<Eigen::Index>(j))).squaredNorm() -
                  (y - oracle[at].col(static_cast<Eigen::Index>(j))).squaredNorm();
    }
    if (k >= t0) {
      const Eigen::Index col = static_cast<Eigen::Index>(k - t0);
      double total = 0;
      for (std::size_t j = 0; j <= f; ++j) {
        CHECK(res[0].regret_by_step[j](0, col) == Approx(per[j]).epsilon(1e-12).margin(1e-9));
        total += per[j];
      }
      CHECK(res[0].regret(0, col) == Approx(total).epsilon(1e-12).margin(1e-9));
    }
    pred.update(y);
    kf.update(y);
  }
}

TEST_CASE("monte_carlo with inputs: input predictor vs output-only, open and closed loop", "[section6]") {
  const auto sys = s6_input_system();
  onlinekf::MonteCarloOptions mo;
  mo.n_steps = 3000;
  mo.runs = 8;
  mo.seed = 12;
  mo.inputs.mode = onlinekf::InputMode::OpenLoop;
  mo.inputs.excitation = 3.0;
  std::vector<onlinekf::PredictorSpec> specs{{onlinekf::PredictorKind::Input, {}, 0},
                                             {onlinekf::PredictorKind::OneStep, {}, 0}};
  const Eigen::MatrixXd X = onlinekf::solve_dare(sys.A(), sys.B(), Eigen::MatrixXd::Identity(3, 3),
                                                 Eigen::MatrixXd::Identity(1, 1));
  const Eigen::MatrixXd L =
      (Eigen::MatrixXd::Identity(1, 1) + sys.B().transpose() * X * sys.B()).ldlt().solve(sys.B().transpose() * X * sys.A());
  for (auto mode : {onlinekf::InputMode::OpenLoop, onlinekf::InputMode::ClosedLoop}) {
    mo.inputs.mode = mode;
    mo.inputs.feedback = L;
    const auto res = onlinekf::monte_carlo(sys, specs, mo);
    const double with_inputs = res[0].regret.col(res[0].regret.cols() - 1).mean();
    const double without = res[1].regret.col(res[1].regret.cols() - 1).mean();
    // The output-only predictor cannot see u_{k-1}: it loses about
    // ||C B||^2 sigma^2 per step (C B = [0; 1.5]: 2.25 times 9 here), i.e.
    // ~6e4 over 3000 steps, while the input predictor's regret is
    // polylogarithmic (a few hundred).  10% leaves a wide margin.
    INFO("mode " << int(mode) << ": input " << with_inputs << ", output-only " << without);
    CHECK(without > 1e4);
    CHECK(with_inputs < 0.1 * without);
  }
  mo.inputs.mode = onlinekf::InputMode::None;
  CHECK_THAT(onlinekf_test::invalid_argument_message([&] { onlinekf::monte_carlo(sys, specs, mo); }),
             Catch::Contains("predictors[0]") && Catch::Contains("Input"));
  mo.inputs.mode = onlinekf::InputMode::ClosedLoop;
  mo.inputs.feedback = Eigen::MatrixXd::Zero(2, 3);
  CHECK_THROWS_AS(onlinekf::monte_carlo(sys, specs, mo), std::invalid_argument);
}
