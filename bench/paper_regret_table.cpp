// The paper's Section V experiment (Fig. 1) as a table: mean +- standard
// deviation of the regret R_t (eq. 4) over Monte Carlo runs, for the
// beta ln T horizons beta = 1, 2, 3 and the constant horizon p = 4, on
//   A = [[1,1,0],[0,1,1],[0,0,0.9]], C = [1,0,0], Q = I, R = 1 (onlinekf::paper_system()),
// T_init = 20, lambda = 1, errors of the warm-up not counted.
//
// Usage: paper_regret_table [--runs 1000] [--n-steps 1000] [--seed 0]
#include <onlinekf/onlinekf.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace {

struct Config {
  const char* name;
  onlinekf::OnlinePredictorOptions options;
};

std::size_t parse_count(const char* flag, const char* text) {
  char* end = nullptr;
  const long long v = std::strtoll(text, &end, 10);
  if (end == text || *end != '\0' || v < 1) {
    std::fprintf(stderr, "paper_regret_table: %s takes a positive integer, got '%s'\n", flag, text);
    std::exit(2);
  }
  return static_cast<std::size_t>(v);
}

}  // namespace

int main(int argc, char** argv) {
  std::size_t runs = 1000, n_steps = 1000, seed = 0;
  for (int i = 1; i < argc; ++i) {
    const bool has_value = i + 1 < argc;
    if (!std::strcmp(argv[i], "--runs") && has_value) {
      runs = parse_count("--runs", argv[++i]);
    } else if (!std::strcmp(argv[i], "--n-steps") && has_value) {
      n_steps = parse_count("--n-steps", argv[++i]);
    } else if (!std::strcmp(argv[i], "--seed") && has_value) {
      seed = parse_count("--seed", argv[++i]);
    } else {
      std::fprintf(stderr, "usage: paper_regret_table [--runs N] [--n-steps N] [--seed S]\n");
      return 2;
    }
  }

  const onlinekf::LinearSystem<double> sys = onlinekf::paper_system<double>();

  std::vector<Config> configs;
  for (double beta : {1.0, 2.0, 3.0}) {
    onlinekf::OnlinePredictorOptions o;
    o.beta = beta;
    o.t_init = 20;
    configs.push_back({beta == 1.0 ? "beta=1" : beta == 2.0 ? "beta=2" : "beta=3", o});
  }
  {
    onlinekf::OnlinePredictorOptions o;
    o.past_horizon = 4;
    o.t_init = 20;
    configs.push_back({"p=4", o});
  }

  // Checkpoints: 50, 100, 200, 500, 1000, ... up to n_steps.
  std::vector<std::size_t> checkpoints;
  for (std::size_t decade = 10; decade <= n_steps; decade *= 10)
    for (std::size_t f : {5u, 10u, 20u})
      if (decade * f / 10 <= n_steps && decade * f / 10 >= 50) checkpoints.push_back(decade * f / 10);
  if (checkpoints.empty() || checkpoints.back() != n_steps) checkpoints.push_back(n_steps);

  const std::size_t nc = checkpoints.size(), np = configs.size();
  std::vector<double> sum(np * nc, 0.0), sum2(np * nc, 0.0);
  for (std::size_t r = 0; r < runs; ++r) {
    // Every predictor sees the same simulated data in a run.
    onlinekf::Simulator<double> sim(sys, seed + r);
    onlinekf::SteadyStateKalmanFilter<double> kf(sys);
    std::vector<onlinekf::OnlinePredictor<double>> preds;
    std::vector<onlinekf::RegretTracker<double>> trackers;
    for (const auto& c : configs) {
      preds.emplace_back(1, c.options);
      trackers.emplace_back(1, onlinekf::RegretTrackerOptions{*c.options.t_init, false});
    }
    Eigen::VectorXd y(1), yk(1), yo(1);
    std::size_t ci = 0;
    for (std::size_t k = 0; k < n_steps; ++k) {
      sim.step_into(y);
      kf.predict(yk);
      for (std::size_t j = 0; j < np; ++j) {
        if (!preds[j].predict(yo)) yo = yk;  // warm-up: not scored
        trackers[j].add(y, yo, yk);
        preds[j].update(y);
      }
      kf.update(y);
      if (ci < nc && k + 1 == checkpoints[ci]) {
        for (std::size_t j = 0; j < np; ++j) {
          const double R = trackers[j].regret();
          sum[j * nc + ci] += R;
          sum2[j * nc + ci] += R * R;
        }
        ++ci;
      }
    }
  }

  std::printf("Regret R_t of Algorithm 1 vs the Kalman filter, paper Section V system\n");
  std::printf("%zu runs x %zu steps, T_init = 20, lambda = 1; mean +- std over runs\n\n", runs, n_steps);
  std::printf("%8s", "t");
  for (const auto& c : configs) std::printf(" %20s", c.name);
  std::printf("\n");
  for (std::size_t i = 0; i < nc; ++i) {
    std::printf("%8zu", checkpoints[i]);
    for (std::size_t j = 0; j < np; ++j) {
      const double n = static_cast<double>(runs);
      const double mean = sum[j * nc + i] / n;
      const double var = runs > 1 ? std::max(0.0, (sum2[j * nc + i] - n * mean * mean) / (n - 1)) : 0.0;
      char cell[64];
      std::snprintf(cell, sizeof cell, "%.1f +- %.1f", mean, std::sqrt(var));
      std::printf(" %20s", cell);
    }
    std::printf("\n");
  }
  return 0;
}
