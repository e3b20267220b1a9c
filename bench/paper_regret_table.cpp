// The paper's Section V experiment (Fig. 1) as a table: mean +- standard
// deviation of the regret R_t (eq. 4) over Monte Carlo runs, for the
// beta ln T horizons beta = 1, 2, 3 and the constant horizon p = 4, on
//   A = [[1,1,0],[0,1,1],[0,0,0.9]], C = [1,0,0], Q = I, R = 1 (onlinekf::paper_system()),
// T_init = 20, lambda = 1, errors of the warm-up not counted.
//
// The runs are onlinekf::monte_carlo()'s (run r seeded with derive_seed(seed,
// r)), and the table is printed exactly as the Python
//   onlinekf.monte_carlo(onlinekf.paper_system(), n_steps, runs,
//                        {"beta=1": {"beta": 1.0, "t_init": 20}, ..., "p=4": {"past_horizon": 4, "t_init": 20}},
//                        seed=seed).format_table()
// prints it (the same checkpoints 50, 100, 200, 500, ... and n_steps, cells
// "mean ± std" with one decimal, right-aligned two spaces apart), after two
// comment lines starting with '#'.  The test paper_regret_table_matches_python
// (tests/CMakeLists.txt) compares a small run with that table.
//
// Usage: paper_regret_table [--runs 1000] [--n-steps 1000] [--seed 0] [--threads 0]
#include <onlinekf/example_systems.hpp>
#include <onlinekf/monte_carlo.hpp>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <limits>
#include <string>
#include <vector>

namespace {

// A decimal integer in [minimum, maximum] (the whole text), or exit 2.
std::uint64_t parse_integer(const char* flag, const char* text, std::uint64_t minimum, std::uint64_t maximum) {
  char* end = nullptr;
  errno = 0;
  const unsigned long long v = std::strtoull(text, &end, 10);
  if (end == text || *end != '\0' || text[0] == '-' || text[0] == '+' || errno == ERANGE || v < minimum ||
      v > maximum) {
    std::fprintf(stderr, "paper_regret_table: %s takes an integer in [%llu, %llu], got '%s'\n", flag,
                 static_cast<unsigned long long>(minimum), static_cast<unsigned long long>(maximum), text);
    std::exit(2);
  }
  return static_cast<std::uint64_t>(v);
}

// The checkpoints of Python's default_checkpoints(n_steps): 50, 100, 200,
// 500, 1000, 2000, ... (5, 10, 20 times each power of ten) up to n_steps,
// then n_steps.
std::vector<std::size_t> default_checkpoints(std::size_t n_steps) {
  std::vector<std::size_t> points;
  for (std::size_t decade = 10; decade / 10 <= n_steps; decade *= 10) {
    for (const std::size_t t : {decade / 2, decade, 2 * decade})
      if (t >= 50 && t <= n_steps) points.push_back(t);
    if (decade > std::numeric_limits<std::size_t>::max() / 10) break;
  }
  std::sort(points.begin(), points.end());
  points.erase(std::unique(points.begin(), points.end()), points.end());
  if (points.empty() || points.back() != n_steps) points.push_back(n_steps);
  return points;
}

// Display width of a UTF-8 string (code points, as Python's len()).
std::size_t width_of(const std::string& s) {
  std::size_t n = 0;
  for (const char c : s)
    if ((static_cast<unsigned char>(c) & 0xC0u) != 0x80u) ++n;
  return n;
}

std::string format_one_decimal(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.1f", x);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  std::uint64_t runs = 1000, n_steps = 1000, seed = 0, threads = 0;
  const std::uint64_t max_u64 = std::numeric_limits<std::uint64_t>::max();
  for (int i = 1; i < argc; ++i) {
    const bool has_value = i + 1 < argc;
    if (!std::strcmp(argv[i], "--runs") && has_value) {
      runs = parse_integer("--runs", argv[++i], 1, std::uint64_t(1) << 32);
    } else if (!std::strcmp(argv[i], "--n-steps") && has_value) {
      n_steps = parse_integer("--n-steps", argv[++i], 1, std::uint64_t(1) << 32);
    } else if (!std::strcmp(argv[i], "--seed") && has_value) {
      seed = parse_integer("--seed", argv[++i], 0, max_u64);
    } else if (!std::strcmp(argv[i], "--threads") && has_value) {
      threads = parse_integer("--threads", argv[++i], 0, 1024);
    } else {
      std::fprintf(stderr, "usage: paper_regret_table [--runs N] [--n-steps N] [--seed S] [--threads T]\n");
      return 2;
    }
  }

  const std::vector<std::string> names{"beta=1", "beta=2", "beta=3", "p=4"};
  std::vector<onlinekf::PredictorSpec> specs;
  for (const double beta : {1.0, 2.0, 3.0}) {
    onlinekf::PredictorSpec s;
    s.options.beta = beta;
    s.options.t_init = 20;
    specs.push_back(s);
  }
  {
    onlinekf::PredictorSpec s;
    s.options.past_horizon = 4;
    s.options.t_init = 20;
    specs.push_back(s);
  }
  onlinekf::MonteCarloOptions mc;
  mc.runs = static_cast<std::size_t>(runs);
  mc.n_steps = static_cast<std::size_t>(n_steps);
  mc.seed = seed;
  mc.threads = static_cast<unsigned>(threads);
  std::vector<onlinekf::MonteCarloSeries> series;
  try {
    series = onlinekf::monte_carlo(onlinekf::paper_system<double>(), specs, mc);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "paper_regret_table: %s\n", e.what());
    return 1;
  }

  // Cells as Python's MonteCarloResult.table(): the mean and the sample
  // standard deviation (ddof = 1; 0 for one run) of R_t over the runs, t the
  // number of observations; (0, 0) at t == t_init; none before.
  std::vector<std::vector<std::string>> lines{{"t"}};
  for (const auto& n : names) lines[0].push_back(n);
  for (const std::size_t t : default_checkpoints(mc.n_steps)) {
    std::vector<std::string> line{std::to_string(t)};
    for (const auto& s : series) {
      if (t < s.t_init) {
        line.push_back("-");
        continue;
      }
      double mean = 0, var = 0;
      if (t > s.t_init) {
        const auto column = s.regret.col(static_cast<Eigen::Index>(t - 1 - s.t_init));
        mean = column.mean();
        if (column.size() > 1) var = (column.array() - mean).square().sum() / double(column.size() - 1);
      }
      line.push_back(format_one_decimal(mean) + " \u00b1 " + format_one_decimal(std::sqrt(var)));
    }
    lines.push_back(line);
  }
  std::vector<std::size_t> widths(lines[0].size(), 0);
  for (const auto& line : lines)
    for (std::size_t c = 0; c < line.size(); ++c) widths[c] = std::max(widths[c], width_of(line[c]));

  std::printf("# Regret R_t of Algorithm 1 vs the Kalman filter, paper Section V system\n");
  std::printf("# %llu runs x %llu steps, seed %llu, T_init = 20, lambda = 1; mean \u00b1 std over runs\n",
              static_cast<unsigned long long>(runs), static_cast<unsigned long long>(n_steps),
              static_cast<unsigned long long>(seed));
  for (const auto& line : lines) {
    std::string out;
    for (std::size_t c = 0; c < line.size(); ++c) {
      if (c > 0) out += "  ";
      out += std::string(widths[c] - width_of(line[c]), ' ') + line[c];
    }
    std::printf("%s\n", out.c_str());
  }
  return 0;
}
