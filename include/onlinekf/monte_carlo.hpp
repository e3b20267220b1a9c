// onlinekf: Monte Carlo regret experiments (the paper's Section V), run on
// std::threads.  Each run simulates the system once and scores every
// predictor and the Kalman oracle on the same data.  Run r uses the seed
// derive_seed(seed, r), so results do not depend on the number of threads.
#pragma once

#include <Eigen/Dense>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

#include "onlinekf/error.hpp"
#include "onlinekf/kalman_filter.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/online_predictor.hpp"
#include "onlinekf/simulator.hpp"

namespace onlinekf {

/// Settings of monte_carlo().
struct MonteCarloOptions {
  /// Time steps per run (N).
  std::size_t n_steps = 1000;
  /// Number of runs.
  std::size_t runs = 100;
  /// Base seed; run r is simulated with derive_seed(seed, first_run + r).
  std::uint64_t seed = 0;
  /// Index of the first run (to split one experiment into chunks).
  std::size_t first_run = 0;
  /// Worker threads; 0 means std::thread::hardware_concurrency().
  unsigned threads = 0;
};

/// Per-predictor output of monte_carlo(): one row per run, one column per
/// scored step k = t_init ... n_steps - 1.
struct MonteCarloSeries {
  /// Row-major runs x steps matrix of doubles.
  using Table = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  /// First scored step (the predictor's T_init).
  std::size_t t_init = 0;
  /// Cumulative regret R_k (eq. 4) from k = t_init.
  Table regret;
  /// Cumulative square loss L_k (eq. 16) from k = t_init.
  Table square_loss;
};

/// The seed of run r: a SplitMix64 hash of (seed, r), so neighbouring runs
/// get unrelated mt19937_64 streams.
inline std::uint64_t derive_seed(std::uint64_t seed, std::uint64_t run) {
  std::uint64_t z = seed + 0x9E3779B97F4A7C15ull * (run + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

/// Runs options.runs independent simulations of `system` for options.n_steps
/// steps and scores each predictor against the Kalman filter.  Throws
/// std::invalid_argument for an empty predictor list, zero runs or steps, or
/// invalid predictor options; DareError if the Kalman filter does not exist.
template <typename Scalar, int N, int M, int U>
std::vector<MonteCarloSeries> monte_carlo(const LinearSystem<Scalar, N, M, U>& system,
                                          const std::vector<OnlinePredictorOptions>& predictors,
                                          const MonteCarloOptions& options) {
  if (predictors.empty()) detail::throw_invalid_argument("monte_carlo: predictors must not be empty");
  if (options.runs == 0) detail::throw_invalid_argument("monte_carlo: runs must be >= 1");
  if (options.n_steps == 0) detail::throw_invalid_argument("monte_carlo: n_steps must be >= 1");
  const Eigen::Index m = system.m();
  // Validates the options and the model before any thread starts.
  const SteadyStateKalmanFilter<Scalar, N, M, U> kalman_proto(system);
  std::vector<MonteCarloSeries> out(predictors.size());
  for (std::size_t j = 0; j < predictors.size(); ++j) {
    const OnlinePredictor<Scalar> probe(m, predictors[j]);
    const std::size_t t0 = std::min(probe.t_init(), options.n_steps);
    out[j].t_init = probe.t_init();
    out[j].regret.setZero(static_cast<Eigen::Index>(options.runs), static_cast<Eigen::Index>(options.n_steps - t0));
    out[j].square_loss.setZero(out[j].regret.rows(), out[j].regret.cols());
  }

  auto run_one = [&](std::size_t r) {
    Simulator<Scalar, N, M, U> sim(system, derive_seed(options.seed, options.first_run + r),
                                   kalman_proto.error_covariance());
    SteadyStateKalmanFilter<Scalar, N, M, U> kalman = kalman_proto;
    std::vector<OnlinePredictor<Scalar>> online;
    online.reserve(predictors.size());
    for (const auto& o : predictors) online.emplace_back(m, o);
    std::vector<double> regret(predictors.size(), 0.0), loss(predictors.size(), 0.0);
    typename LinearSystem<Scalar, N, M, U>::OutputVector y(m), yk(m);
    Eigen::Matrix<Scalar, Eigen::Dynamic, 1> yo(m);
    const Eigen::Index row = static_cast<Eigen::Index>(r);
    for (std::size_t k = 0; k < options.n_steps; ++k) {
      sim.step_into(y);
      kalman.predict(yk);
      for (std::size_t j = 0; j < online.size(); ++j) {
        if (online[j].predict(yo)) {
          // eq. (4) and eq. (16), scored from k = T_init.
          regret[j] += static_cast<double>((y - yo).squaredNorm() - (y - yk).squaredNorm());
          loss[j] += static_cast<double>((yk - yo).squaredNorm());
          const Eigen::Index col = static_cast<Eigen::Index>(k - out[j].t_init);
          out[j].regret(row, col) = regret[j];
          out[j].square_loss(row, col) = loss[j];
        }
        online[j].update(y);
      }
      kalman.update(y);
    }
  };

  unsigned threads = options.threads ? options.threads : std::max(1u, std::thread::hardware_concurrency());
  threads = static_cast<unsigned>(std::min<std::size_t>(threads, options.runs));
  if (threads <= 1) {
    for (std::size_t r = 0; r < options.runs; ++r) run_one(r);
    return out;
  }
  // Workers take runs from a shared counter; each run writes only its own row.
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&]() {
    for (std::size_t r; (r = next.fetch_add(1)) < options.runs;) {
      try {
        run_one(r);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next = options.runs;
      }
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(threads);
  for (unsigned i = 0; i < threads; ++i) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
  return out;
}

}  // namespace onlinekf
