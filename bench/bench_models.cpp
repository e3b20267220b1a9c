// Microbenchmarks of the model side: one SteadyStateKalmanFilter predict +
// update, solve_dare for n = 3, 10, 50, and one Simulator step.
#include <benchmark/benchmark.h>

#include <onlinekf/onlinekf.hpp>

namespace {

// A stable, observable, noise-controllable system of size n with m outputs.
onlinekf::LinearSystem<double> system_of_size(Eigen::Index n, Eigen::Index m) {
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(n, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    A(i, i) = 0.9 - 0.5 * double(i) / double(n);
    if (i + 1 < n) A(i, i + 1) = 0.2;
  }
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(m, n);
  for (Eigen::Index i = 0; i < m; ++i) C(i, i) = 1.0;
  C.row(0).setConstant(0.3);
  return onlinekf::LinearSystem<double>(A, C, Eigen::MatrixXd::Identity(n, n), Eigen::MatrixXd::Identity(m, m));
}

void BM_KalmanStep(benchmark::State& state) {
  const auto sys = system_of_size(state.range(0), 1);
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  onlinekf::Simulator<double> sim(sys, 1);
  std::vector<Eigen::VectorXd> ys(4096);
  for (auto& y : ys) y = sim.step();
  Eigen::VectorXd out(1);
  std::size_t k = 0;
  for (auto _ : state) {
    kf.predict(out);
    benchmark::DoNotOptimize(out.data());
    kf.update(ys[k++ & 4095]);
  }
}
BENCHMARK(BM_KalmanStep)->Arg(3)->Arg(10);

void BM_SolveDare(benchmark::State& state) {
  const auto sys = system_of_size(state.range(0), 2);
  const Eigen::MatrixXd At = sys.A().transpose(), Ct = sys.C().transpose();
  for (auto _ : state) {
    auto P = onlinekf::solve_dare(At, Ct, sys.Q(), sys.R());
    benchmark::DoNotOptimize(P.data());
  }
}
BENCHMARK(BM_SolveDare)->Arg(3)->Arg(10)->Arg(50)->Unit(benchmark::kMicrosecond);

void BM_SimulatorStep(benchmark::State& state) {
  const auto sys = system_of_size(state.range(0), 1);
  onlinekf::Simulator<double> sim(sys, 1);
  Eigen::VectorXd y(1);
  for (auto _ : state) {
    sim.step_into(y);
    benchmark::DoNotOptimize(y.data());
  }
}
BENCHMARK(BM_SimulatorStep)->Arg(3)->Arg(10);

}  // namespace
