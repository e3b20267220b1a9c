// memory_bound: the serialize() image size and the peak RSS of one
// OnlinePredictor over a long run, with the beta ln T schedule uncapped
// (whole history kept: O(N m)) or capped by max_past_horizon (history
// released once p is final: O(d^2 + p m)).
//
// Paper's system, T_init = 20, lambda = 1, beta = 2, Auto.  One configuration
// per process, so that the peak RSS (VmHWM, Linux) is its own.
//
// Build and run (plain program):
//   g++ -std=c++17 -O2 -DNDEBUG -I include -I <eigen3> bench/memory_bound.cpp -o memory_bound
//   ./memory_bound [P = 0: uncapped] [N = 10000000]
#include <onlinekf/example_systems.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/simulator.hpp>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

namespace {

long peak_rss_kib() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::atol(line.c_str() + 6);
  return -1;
}

}  // namespace

int main(int argc, char** argv) {
  const long P = argc > 1 ? std::atol(argv[1]) : 0;
  const long N = argc > 2 ? std::atol(argv[2]) : 10000000;
  onlinekf::OnlinePredictorOptions o;
  o.beta = 2.0;
  o.lambda = 1.0;
  o.t_init = 20;
  if (P > 0) o.max_past_horizon = static_cast<std::size_t>(P);
  onlinekf::OnlinePredictor<double> pred(1, o);
  onlinekf::Simulator<double> sim(onlinekf::paper_system<double>(), 1);
  Eigen::VectorXd y(1);
  std::printf("| max_past_horizon | N | p | image (bytes) | peak RSS (MiB) |\n|---|---|---|---|---|\n");
  for (long k = 0, next = 10000; k < N; ++k) {
    sim.step_into(y);
    pred.update(y);
    if (k + 1 == next || k + 1 == N) {
      std::printf("| %s | %ld | %zu | %zu | %.1f |\n", P > 0 ? std::to_string(P).c_str() : "none", k + 1,
                  pred.past_horizon(), pred.serialize().size(), double(peak_rss_kib()) / 1024.0);
      std::fflush(stdout);
      next *= 10;
    }
  }
  return 0;
}
