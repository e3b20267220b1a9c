// memory_bound: the serialize() image size and the peak RSS of one
// OnlinePredictor over a long run, with the beta ln T schedule uncapped
// (whole history kept: O(N m)) or capped by max_past_horizon (history
// released once p is final: O(d^2 + p m)); with a third argument
// `aggregate`, of an AggregatedPredictor of betas 0.5, 1, 2, 4 instead,
// whose four members store one history between them.
//
// Paper's system, T_init = 20, lambda = 1, beta = 2, Auto.  One configuration
// per process, so that the peak RSS (VmHWM, Linux) is its own.
//
// Build and run (plain program):
//   g++ -std=c++17 -O2 -DNDEBUG -I include -I <eigen3> bench/memory_bound.cpp -o memory_bound
//   ./memory_bound [P = 0: uncapped] [N = 10000000] [aggregate]
#include <onlinekf/aggregated_predictor.hpp>
#include <onlinekf/example_systems.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/simulator.hpp>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <string_view>

namespace {

long peak_rss_kib() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::atol(line.c_str() + 6);
  return -1;
}

}  // namespace

// Runs `pred` on the paper's system for N steps, printing a row at N = 10^4, 10^5, ...
template <typename Pred, typename Horizon>
void run(Pred& pred, long P, long N, Horizon horizon) {
  onlinekf::Simulator<double> sim(onlinekf::paper_system<double>(), 1);
  Eigen::VectorXd y(1);
  std::printf("| max_past_horizon | N | p | image (bytes) | peak RSS (MiB) |\n|---|---|---|---|---|\n");
  for (long k = 0, next = 10000; k < N; ++k) {
    sim.step_into(y);
    pred.update(y);
    if (k + 1 == next || k + 1 == N) {
      const double rss_mib = double(peak_rss_kib()) / 1024.0;  // before this row's serialize() (a copy of the state)
      std::printf("| %s | %ld | %zu | %zu | %.1f |\n", P > 0 ? std::to_string(P).c_str() : "none", k + 1,
                  horizon(pred), pred.serialize().size(), rss_mib);
      std::fflush(stdout);
      next *= 10;
    }
  }
}

int main(int argc, char** argv) {
  const long P = argc > 1 ? std::atol(argv[1]) : 0;
  const long N = argc > 2 ? std::atol(argv[2]) : 10000000;
  const bool aggregate = argc > 3 && std::string_view(argv[3]) == "aggregate";
  onlinekf::OnlinePredictorOptions o;
  o.beta = 2.0;
  o.lambda = 1.0;
  o.t_init = 20;
  if (P > 0) o.max_past_horizon = static_cast<std::size_t>(P);
  if (aggregate) {
    onlinekf::AggregationOptions a;
    a.member = o;  // betas 0.5, 1, 2, 4; p shown: the largest member's
    onlinekf::AggregatedPredictor<double> agg(1, a);
    run(agg, P, N, [](const auto& g) { return g.member(g.size() - 1).past_horizon(); });
  } else {
    onlinekf::OnlinePredictor<double> pred(1, o);
    run(pred, P, N, [](const auto& p) { return p.past_horizon(); });
  }
  return 0;
}
