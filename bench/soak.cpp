// Soak run of OnlinePredictor with the default options: a long stream of
// one system, with the prediction compared at checkpoints (every power of
// two times 1000, and the end) with an exact ridge solve of eq. (10) over
// all the data so far.
//
// Reference.  The exact solve needs V_bar = lambda I + sum_{t=p}^{k-1} Z_t Z_t^T
// and sum y_t Z_t^T over the whole stream without storing it: for the
// Hankel regressors Z_t = [y_{t-p}; ...; y_{t-1}] both are made of the lag
// sums C_l(n) = sum_{s<n} y_s y_{s+l}^T (m x m, long double): block (i, j),
// j >= i, of V_bar is C_{j-i}(k-p+i) - C_{j-i}(i), and block i of
// sum y_t Z_t^T is (C_{p-i}(k-p+i) - C_{p-i}(i))^T.  The program keeps
// C_l(n) for n <= P (the first values) and for the last P + 1 values of n,
// l = 0 ... P, with P the largest past horizon of the run: O(P m^2) work per
// step.  At a checkpoint the ridge system is solved in long double (LDLT).
//
// Printed per checkpoint: the largest |prediction - exact| / sqrt(R_bar_ii)
// over the outputs (R_bar the Kalman filter's innovation covariance), the
// update form in use, recoveries(), and the memory held (the history's
// capacity in records, and whether it was released).
//
// Usage: soak [--system stable|paper] [--n-steps N] [--seed S]
//   soak --system stable --n-steps 100000000
//   soak --system paper  --n-steps 10000000
#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace {

using LdMatrix = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;

// The lag sums C_l(n) of the file comment.
class LagSums {
 public:
  LagSums(Eigen::Index m, std::size_t P) : m_(m), P_(P), W_(P + 2) {
    current_.assign(P + 1, LdMatrix::Zero(m, m));
    first_.assign((P + 1) * (P + 2), LdMatrix::Zero(m, m));
    ring_.assign((P + 1) * W_, LdMatrix::Zero(m, m));
    y_.assign(W_, Eigen::VectorXd::Zero(m));
  }

  // Adds y_k (k = the number of observations before it).
  void add(const Eigen::VectorXd& y) {
    const std::size_t k = k_;
    y_[k % W_] = y;
    for (std::size_t l = 0; l <= std::min(P_, k); ++l) {
      // C_l(n + 1) = C_l(n) + y_n y_{n+l}^T with n = k - l (plain loops:
      // no temporaries on this per-step path).
      const std::size_t n = k - l;
      const Eigen::VectorXd& yn = y_[n % W_];
      LdMatrix& C = current_[l];
      for (Eigen::Index b = 0; b < m_; ++b)
        for (Eigen::Index a = 0; a < m_; ++a)
          C(a, b) += static_cast<long double>(yn(a)) * static_cast<long double>(y(b));
      store(l, n + 1);
    }
    ++k_;
  }

  // C_l(n); n must be <= P + 1 or among the last P + 1 values (see store).
  const LdMatrix& at(std::size_t l, std::size_t n) const {
    if (n <= P_ + 1) return first_[l * (P_ + 2) + n];
    return ring_[l * W_ + n % W_];
  }

  std::size_t size() const { return k_; }

 private:
  void store(std::size_t l, std::size_t n) {
    if (n <= P_ + 1) first_[l * (P_ + 2) + n] = current_[l];
    ring_[l * W_ + n % W_] = current_[l];
  }

  Eigen::Index m_;
  std::size_t P_, W_, k_ = 0;
  std::vector<LdMatrix> current_, first_, ring_;
  std::vector<Eigen::VectorXd> y_;
};

// The exact ridge prediction G Z_k for past horizon p after k observations
// (k >= 2 p + 1), from the lag sums; lambda as in the predictor.
Eigen::VectorXd exact_prediction(const LagSums& c, std::size_t p, double lambda, const std::vector<double>& last,
                                 Eigen::Index m) {
  const std::size_t k = c.size();
  const Eigen::Index d = m * static_cast<Eigen::Index>(p);
  LdMatrix V = LdMatrix::Identity(d, d) * static_cast<long double>(lambda);
  LdMatrix B(m, d);
  for (std::size_t i = 0; i < p; ++i) {
    for (std::size_t j = i; j < p; ++j) {
      const LdMatrix blk = c.at(j - i, k - p + i) - c.at(j - i, i);
      V.block(static_cast<Eigen::Index>(i) * m, static_cast<Eigen::Index>(j) * m, m, m) = blk;
      V.block(static_cast<Eigen::Index>(j) * m, static_cast<Eigen::Index>(i) * m, m, m) = blk.transpose();
    }
    V.block(static_cast<Eigen::Index>(i) * m, static_cast<Eigen::Index>(i) * m, m, m).diagonal().array() +=
        static_cast<long double>(lambda);
    B.block(0, static_cast<Eigen::Index>(i) * m, m, m) = (c.at(p - i, k - p + i) - c.at(p - i, i)).transpose();
  }
  // Z_k = [y_{k-p}; ...; y_{k-1}] from the last observations (oldest first).
  Eigen::Matrix<long double, Eigen::Dynamic, 1> z(d);
  for (Eigen::Index r = 0; r < d; ++r) z(r) = last[last.size() - static_cast<std::size_t>(d) + static_cast<std::size_t>(r)];
  const LdMatrix Gt = V.ldlt().solve(B.transpose());
  return (Gt.transpose() * z).cast<double>();
}

unsigned long long parse(const char* text) {
  char* end = nullptr;
  const unsigned long long v = std::strtoull(text, &end, 10);
  if (end == text || *end != '\0') {
    std::fprintf(stderr, "soak: not a number: '%s'\n", text);
    std::exit(2);
  }
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  std::string system = "stable";
  unsigned long long n_steps = 1000000, seed = 1;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--system")) {
      system = argv[i + 1];
    } else if (!std::strcmp(argv[i], "--n-steps")) {
      n_steps = parse(argv[i + 1]);
    } else if (!std::strcmp(argv[i], "--seed")) {
      seed = parse(argv[i + 1]);
    } else {
      std::fprintf(stderr, "usage: soak [--system stable|paper] [--n-steps N] [--seed S]\n");
      return 2;
    }
  }
  if ((system != "stable" && system != "paper") || n_steps < 1000) {
    std::fprintf(stderr, "soak: --system is stable or paper, --n-steps at least 1000\n");
    return 2;
  }
  const onlinekf::LinearSystem<double> sys =
      system == "paper" ? onlinekf::paper_system<double>() : onlinekf::stable_two_output_system<double>();
  const Eigen::Index m = sys.C().rows();
  onlinekf::Simulator<double> sim(sys, seed);
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const onlinekf::OnlinePredictorOptions options{};  // the defaults
  onlinekf::OnlinePredictor<double> pred(m, options);
  const Eigen::VectorXd sd = kf.innovation_covariance().diagonal().cwiseSqrt();
  // The largest past horizon of the run: that of the last epoch start.
  std::size_t T_last = pred.t_init();
  while (2 * T_last <= n_steps) T_last *= 2;
  const std::size_t P = pred.horizon_for(T_last);
  LagSums sums(m, P);
  std::vector<double> last(static_cast<std::size_t>(m) * (P + 1), 0.0);  // the last P + 1 observations, flattened

  std::printf("# soak: %s system (m = %ld), default options (T_init %zu), seed %llu, N = %llu, largest p %zu\n",
              system.c_str(), static_cast<long>(m), pred.t_init(), seed, n_steps, P);
  std::printf("# %12s %6s %4s %14s %14s %11s %12s %9s %8s\n", "k", "epoch", "p", "max|e|/sd", "form",
              "recoveries", "history", "released", "seconds");
  const auto start = std::chrono::steady_clock::now();
  double worst = 0;
  std::size_t next = 1000;
  Eigen::VectorXd y(m), out(m);
  for (unsigned long long k = 0; k < n_steps; ++k) {
    sim.step_into(y);
    pred.update(y);
    sums.add(y);
    std::rotate(last.begin(), last.begin() + m, last.end());
    for (Eigen::Index i = 0; i < m; ++i) last[last.size() - static_cast<std::size_t>(m) + static_cast<std::size_t>(i)] = y(i);
    const unsigned long long n = k + 1;
    if (n == next || n == n_steps) {
      next *= 2;
      const std::size_t p = pred.past_horizon();
      double err = 0;
      if (pred.predict(out) && n > 2 * p + 1) {
        const Eigen::VectorXd exact = exact_prediction(sums, p, options.lambda, last, m);
        err = ((out - exact).array() / sd.array()).abs().maxCoeff();
        worst = std::max(worst, err);
      }
      const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      std::printf("  %12llu %6zu %4zu %14.3e %14s %11zu %12zu %9s %8.1f\n", n, pred.epoch(), p, err,
                  onlinekf::to_string(pred.active_method()), pred.recoveries(),
                  pred.history().capacity() / static_cast<std::size_t>(m), pred.history_released() ? "yes" : "no",
                  secs);
      std::fflush(stdout);
    }
  }
  std::printf("# largest error / sqrt(R_bar_ii) at the checkpoints: %.3e (bound 1e-2: %s)\n", worst,
              worst <= 1e-2 ? "met" : "EXCEEDED");
  return worst <= 1e-2 ? 0 : 1;
}
