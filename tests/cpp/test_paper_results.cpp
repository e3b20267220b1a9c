// Section V of Tsiamis & Pappas: on the paper's system, regret grows like a
// polylogarithm when the past horizon follows p_i = ceil(beta ln T_i), and
// linearly for a constant p = 4 (Fig. 1).
//
// Growth law.  Over S = 300 independent seeds we record R_t at t = 160, 320,
// 2560 and 5120 and take the per-seed increments d_first = R_320 - R_160 and
// d_last = R_5120 - R_2560 (four doublings later).  The growth laws predict
// the ratio E d_last / E d_first (the offset of R_t cancels):
//   R_t = a + b (ln t)^2:   rho_log = ((ln 5120)^2 - (ln 2560)^2) / ((ln 320)^2 - (ln 160)^2) = 1.511
//   R_t = a + c t^0.25:     rho_pow = 16^0.25 = 2
//   R_t = a + c t:          rho_lin = 16
// A threshold c between two of them separates those two laws by the sign of
// E x, x = d_last - c d_first: c = sqrt(rho_log rho_pow) = 1.738 for polylog
// against t^0.25 (x < 0 under log^2 growth, > 0 under t^0.25), c =
// sqrt(rho_log rho_lin) = 4.917 for linear against polylog.  The check is
// mean(x) + k se(x) < 0 (or mean(x) - k se(x) > 0), se(x) = sd(x) / sqrt(S)
// estimated from the seeds, with k = 4.849, the upper 1e-6 quantile of
// Student's t with S - 1 = 299 degrees of freedom
// (scipy.stats.t.isf(1e-6, 299)): the false-failure rate is 1e-6 per check
// when the mean is close to normal (300 iid seeds).  Measured when the test
// was written (seeds 9000 ... 9299): see the INFO of each check.
//
// Schedule.  The growth law does not see a schedule one epoch late, or one
// that uses log2 instead of ln (both still give polylog regret, with other
// constants), so the regret itself is compared, on a few seeds, with that of
// an independent Algorithm 1 written here: epochs T_i = 2^{i-1} T_init, p_i =
// max(1, ceil(beta ln T_i)), the ridge fit of eq. (10) over all samples so
// far, solved from the long-double normal equations at every step.
#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/regret.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

namespace {

using onlinekf::paper_system;

constexpr int kSeeds = 300;
constexpr double kTQuantile = 4.848837853148718;  // scipy.stats.t.isf(1e-6, 299)
constexpr std::array<std::size_t, 4> kCheckpoints{160, 320, 2560, 5120};

struct IncrementStats {
  double mean = 0, se = 0, d_first = 0, d_last = 0;
};

double rho_log() {
  const auto sq = [](double t) { return std::log(t) * std::log(t); };
  return (sq(5120) - sq(2560)) / (sq(320) - sq(160));
}

// Mean and standard error over seeds of d_last - c d_first (see the file comment).
IncrementStats increment_statistic(const onlinekf::OnlinePredictorOptions& options, double c) {
  const auto sys = paper_system<double>();
  std::vector<double> x(kSeeds);
  IncrementStats st;
  for (int s = 0; s < kSeeds; ++s) {
    onlinekf::Simulator<double> sim(sys, 9000 + static_cast<std::uint64_t>(s));
    onlinekf::SteadyStateKalmanFilter<double> kf(sys);
    onlinekf::OnlinePredictor<double> online(1, options);
    Eigen::VectorXd y(1), y_online(1), y_kalman(1);
    double regret = 0;
    std::array<double, kCheckpoints.size()> at{};
    std::size_t c_i = 0;
    for (std::size_t k = 0; k < kCheckpoints.back(); ++k) {
      sim.step_into(y);
      kf.predict(y_kalman);
      // Eq. (4), summed from k = T_init (the warm-up is not scored).
      if (online.predict(y_online)) regret += (y - y_online).squaredNorm() - (y - y_kalman).squaredNorm();
      kf.update(y);
      online.update(y);
      if (k + 1 == kCheckpoints[c_i]) at[c_i++] = regret;
    }
    const double d_first = at[1] - at[0], d_last = at[3] - at[2];
    st.d_first += d_first / kSeeds;
    st.d_last += d_last / kSeeds;
    x[static_cast<std::size_t>(s)] = d_last - c * d_first;
  }
  for (double v : x) st.mean += v;
  st.mean /= kSeeds;
  double var = 0;
  for (double v : x) var += (v - st.mean) * (v - st.mean);
  var /= kSeeds - 1;
  st.se = std::sqrt(var / kSeeds);
  return st;
}

// The schedules the reference can follow: the paper's, and the two nearest
// wrong ones (horizon p_i from T_{i-1}, one epoch late; log2 for ln).
enum class Schedule { Paper, OneEpochLate, Log2 };

// The independent Algorithm 1 of the file comment: regret R_t (eq. 4, from
// k = T_init) at every t = 1 ... N, on the data of seed `seed`.
std::vector<double> reference_regret(double beta, std::size_t t_init, double lambda, std::uint64_t seed,
                                     std::size_t N, Schedule schedule = Schedule::Paper) {
  using LdMatrix = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
  using LdVector = Eigen::Matrix<long double, Eigen::Dynamic, 1>;
  const auto sys = paper_system<double>();
  onlinekf::Simulator<double> sim(sys, seed);
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  std::vector<double> y(N), out(N, 0.0);
  Eigen::VectorXd yk(1), y_kalman(1);
  std::size_t T = 0, p = 0;
  LdMatrix V;
  LdVector b;
  auto z_of = [&](std::size_t t) {  // Z_t = [y_{t-p}; ...; y_{t-1}]
    LdVector z(static_cast<Eigen::Index>(p));
    for (std::size_t j = 0; j < p; ++j) z(static_cast<Eigen::Index>(j)) = y[t - p + j];
    return z;
  };
  double regret = 0;
  for (std::size_t k = 0; k < N; ++k) {
    sim.step_into(yk);
    y[k] = yk(0);
    kf.predict(y_kalman);
    if (k >= t_init) {
      if (k == t_init || k == 2 * T) {  // a new epoch: T_i = k, p_i = max(1, ceil(beta ln T_i))
        const std::size_t previous = T == 0 ? k : T;
        T = k;
        const double horizon_T = static_cast<double>(schedule == Schedule::OneEpochLate ? previous : T);
        const double ph = std::ceil(beta * (schedule == Schedule::Log2 ? std::log2(horizon_T) : std::log(horizon_T)));
        p = ph < 1.0 ? 1 : static_cast<std::size_t>(ph);
        V = LdMatrix::Identity(static_cast<Eigen::Index>(p), static_cast<Eigen::Index>(p)) *
            static_cast<long double>(lambda);
        b = LdVector::Zero(static_cast<Eigen::Index>(p));
        for (std::size_t t = p; t < k; ++t) {
          const LdVector z = z_of(t);
          V += z * z.transpose();
          b += z * static_cast<long double>(y[t]);
        }
      }
      const LdVector g = V.ldlt().solve(b);
      const double prediction = static_cast<double>(g.dot(z_of(k)));
      regret += (y[k] - prediction) * (y[k] - prediction) - (y[k] - y_kalman(0)) * (y[k] - y_kalman(0));
      // The sample t = k is complete once y_k is known.
      const LdVector z = z_of(k);
      V += z * z.transpose();
      b += z * static_cast<long double>(y[k]);
    }
    kf.update(yk);
    out[k] = regret;
  }
  return out;
}

}  // namespace

TEST_CASE("paper regret: beta ln T horizon gives polylogarithmic regret, not t^0.25", "[paper][regret][slow]") {
  const double c = std::sqrt(rho_log() * 2.0);
  for (double beta : {1.0, 2.0}) {
    onlinekf::OnlinePredictorOptions o;
    o.beta = beta;
    o.t_init = 20;
    o.lambda = 1;
    const auto st = increment_statistic(o, c);
    INFO("beta = " << beta << ": mean d_first = " << st.d_first << ", mean d_last = " << st.d_last
                   << " (ratio " << st.d_last / st.d_first << "; log^2: " << rho_log() << ", t^0.25: 2); mean(x) = "
                   << st.mean << ", se = " << st.se << ", c = " << c);
    CHECK(st.d_first > 0);  // the learner does pay regret
    CHECK(st.mean + kTQuantile * st.se < 0);
  }
}

TEST_CASE("paper regret: constant horizon p = 4 gives linear regret, not polylog", "[paper][regret]") {
  onlinekf::OnlinePredictorOptions o;
  o.past_horizon = 4;
  o.t_init = 20;
  const double c = std::sqrt(rho_log() * 16.0);
  const auto st = increment_statistic(o, c);
  INFO("p = 4: mean d_first = " << st.d_first << ", mean d_last = " << st.d_last << " (ratio "
                                << st.d_last / st.d_first << "; linear: 16); mean(x) = " << st.mean
                                << ", se = " << st.se << ", c = " << c);
  CHECK(st.mean - kTQuantile * st.se > 0);
}

TEST_CASE("paper regret: the regret is that of an independent Algorithm 1 (schedule with ln, on time)",
          "[paper][regret]") {
  // The schedules one epoch late or with log2 (the reference run with them)
  // change the regret by far more than the rounding differences between
  // the library and the long-double reference (see the INFO).
  const std::size_t N = 2560, t_init = 20;
  for (const double beta : {1.0, 2.0}) {
    for (const std::uint64_t seed : {1u, 2u, 3u}) {
      const std::vector<double> expected = reference_regret(beta, t_init, 1.0, seed, N);
      const std::vector<double> late = reference_regret(beta, t_init, 1.0, seed, N, Schedule::OneEpochLate);
      const std::vector<double> log2 = reference_regret(beta, t_init, 1.0, seed, N, Schedule::Log2);
      const auto sys = paper_system<double>();
      onlinekf::Simulator<double> sim(sys, seed);
      onlinekf::SteadyStateKalmanFilter<double> kf(sys);
      onlinekf::OnlinePredictorOptions o;
      o.beta = beta;
      o.t_init = t_init;
      onlinekf::OnlinePredictor<double> online(1, o);
      Eigen::VectorXd y(1), y_online(1), y_kalman(1);
      double regret = 0, worst = 0, off_late = 0, off_log2 = 0;
      for (std::size_t k = 0; k < N; ++k) {
        sim.step_into(y);
        kf.predict(y_kalman);
        if (online.predict(y_online)) regret += (y - y_online).squaredNorm() - (y - y_kalman).squaredNorm();
        kf.update(y);
        online.update(y);
        worst = std::max(worst, std::abs(regret - expected[k]));
        off_late = std::max(off_late, std::abs(regret - late[k]));
        off_log2 = std::max(off_log2, std::abs(regret - log2[k]));
      }
      const double nearest_wrong = std::min(off_late, off_log2);
      INFO("beta = " << beta << ", seed " << seed << ": R_N = " << regret << ", reference " << expected.back()
                     << " (one epoch late " << late.back() << ", log2 " << log2.back() << "), largest difference "
                     << worst << ", from the nearest wrong schedule " << nearest_wrong);
      // Rounding: the reference's normal equations in long double against the
      // library's updates in double, on a marginally stable system whose
      // cond(V_bar) reaches ~1e10 by t = 2560 (measured differences up to
      // 0.006 in R_t ~ 1000).
      const double tol = 0.02;
      CHECK(worst <= tol);
      CHECK(nearest_wrong > 100 * tol);
    }
  }
}

TEST_CASE("paper regret: default Auto stays polylogarithmic to N = 1e5", "[paper][regret][long][slow]") {
  // Regret at N = 1e5 is a few thousand (about 14 log^2 N, measured); a
  // numerically broken update (explicit inverse, normal equations) gives
  // millions.  Bound it by 100 log^2 N = 13255 for each of several seeds,
  // and check that Auto has moved to the square-root update.
  const auto sys = paper_system<double>();
  const std::size_t N = 100000;
  const double bound = 100.0 * std::log(double(N)) * std::log(double(N));
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    onlinekf::Simulator<double> sim(sys, seed);
    onlinekf::SteadyStateKalmanFilter<double> kf(sys);
    onlinekf::OnlinePredictorOptions o;
    o.t_init = 20;
    onlinekf::OnlinePredictor<double> online(1, o);
    onlinekf::RegretTracker<double> tracker(1, {20, false});
    Eigen::VectorXd y(1), y_online(1), y_kalman(1);
    for (std::size_t k = 0; k < N; ++k) {
      sim.step_into(y);
      kf.predict(y_kalman);
      if (!online.predict(y_online)) y_online = y_kalman;
      tracker.add(y, y_online, y_kalman);
      kf.update(y);
      online.update(y);
    }
    INFO("seed " << seed << ": R_N = " << tracker.regret());
    CHECK(tracker.regret() < bound);
    CHECK(online.active_method() == onlinekf::UpdateMethod::SquareRoot);
  }
}
