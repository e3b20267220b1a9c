// refit_latency: per-step latency of predict(out) + update(y) over a long
// run, for RefitSchedule::AtEpochStart (the whole re-fit inside the update
// that starts an epoch) and RefitSchedule::Spread (the next epoch's fit built
// a few rows per step during the current one).
//
// Paper's settings (Section V): T_init = 20, lambda = 1, beta = 2, Auto; the
// paper's system for m = 1, and for m = 4 four independent copies of it (the
// predictor sees one 4-output system).  Reports, per schedule: median,
// p99.9 and max step time, max/median, p99.9/median, total time, and
// total(Spread) / total(AtEpochStart); also the largest relative difference
// between the two schedules' predictions.  Spread runs twice: as built,
// and after reserve(N) (the history allocated and faulted in before the
// loop, as a real-time loop would), which must give the same predictions.  On stderr: the five slowest steps
// of each schedule (k and ns) and the update form of each epoch (S:
// Sherman-Morrison, R: square root), to see where the worst steps fall.
//
// Build and run (plain program, no google benchmark):
//   g++ -std=c++17 -O2 -DNDEBUG -I include -I <eigen3> bench/refit_latency.cpp -o refit_latency
//   ./refit_latency [N = 1000000] [repeats = 3] [m ...]
#include <onlinekf/example_systems.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Core>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <utility>
#include <vector>

namespace {

struct Stats {
  double median, p999, max, total;
  std::vector<std::pair<double, long>> worst;  // the slowest steps (ns, k), slowest first
  std::string methods;                         // the update form of each epoch (S or R)
};

// One run: per-step wall times (ns) and the run's CPU time (s).
// `methods`: the update form of each epoch, S (Sherman-Morrison) or R (square root).
// `reserve`: pred.reserve(N) before the loop, as a real-time loop would.
std::vector<double> run(const Eigen::MatrixXd& Y, onlinekf::RefitSchedule schedule, bool reserve,
                        Eigen::MatrixXd& predictions, double& cpu_seconds, std::string& methods) {
  onlinekf::OnlinePredictorOptions o;
  o.beta = 2.0;
  o.lambda = 1.0;
  o.t_init = 20;
  o.refit = schedule;
  onlinekf::OnlinePredictor<double> pred(Y.rows(), o);
  const Eigen::Index N = Y.cols();
  if (reserve) pred.reserve(static_cast<std::size_t>(N));
  std::vector<double> ns(static_cast<std::size_t>(N));
  Eigen::VectorXd out(Y.rows());
  using Clock = std::chrono::steady_clock;
  std::size_t epoch = 0;
  methods.clear();
  const std::clock_t c0 = std::clock();
  for (Eigen::Index k = 0; k < N; ++k) {
    const auto t0 = Clock::now();
    const bool ok = pred.predict(out);
    pred.update(Y.col(k));
    const auto t1 = Clock::now();
    ns[static_cast<std::size_t>(k)] = std::chrono::duration<double, std::nano>(t1 - t0).count();
    if (ok) predictions.col(k) = out;
    if (pred.epoch() != epoch) {
      epoch = pred.epoch();
      methods.push_back(pred.active_method() == onlinekf::UpdateMethod::ShermanMorrison ? 'S' : 'R');
    }
  }
  cpu_seconds = double(std::clock() - c0) / CLOCKS_PER_SEC;
  return ns;
}

// Per-step time = the minimum over `repeats` identical runs (removes the
// scheduler's preemptions on a shared machine: the work of a step is the
// same in every run); total = the smallest CPU time of a run.
Stats measure(const Eigen::MatrixXd& Y, onlinekf::RefitSchedule schedule, bool reserve, Eigen::MatrixXd& predictions,
              int repeats) {
  std::vector<double> best;
  std::string s_methods;
  double cpu = 1e300;
  for (int r = 0; r < repeats; ++r) {
    double c = 0;
    const std::vector<double> ns = run(Y, schedule, reserve, predictions, c, s_methods);
    cpu = std::min(cpu, c);
    if (best.empty())
      best = ns;
    else
      for (std::size_t k = 0; k < ns.size(); ++k) best[k] = std::min(best[k], ns[k]);
  }
  Stats s{};
  s.total = cpu;
  std::vector<double> sorted = best;
  std::sort(sorted.begin(), sorted.end());
  s.median = sorted[sorted.size() / 2];
  s.p999 = sorted[static_cast<std::size_t>(0.999 * double(sorted.size() - 1))];
  s.max = sorted.back();
  std::vector<std::pair<double, long>> by_time(best.size());
  for (std::size_t k = 0; k < best.size(); ++k) by_time[k] = {best[k], static_cast<long>(k)};
  const std::size_t shown = std::min<std::size_t>(5, by_time.size());
  std::partial_sort(by_time.begin(), by_time.begin() + static_cast<std::ptrdiff_t>(shown), by_time.end(),
                    [](const auto& x, const auto& y) { return x.first > y.first; });
  s.worst.assign(by_time.begin(), by_time.begin() + static_cast<std::ptrdiff_t>(shown));
  s.methods = s_methods;
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  const Eigen::Index N = argc > 1 ? std::atol(argv[1]) : 1000000;
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 3;
  std::vector<Eigen::Index> ms;
  for (int i = 3; i < argc; ++i) ms.push_back(std::atol(argv[i]));
  if (ms.empty()) ms = {1, 4};
  std::printf("N = %ld, paper's system (m = 4: four independent copies), T_init = 20, lambda = 1, beta = 2, Auto;\n"
              "step time = min over %d runs of predict(out) + update(y) (wall clock), total = CPU time of a run\n\n",
              static_cast<long>(N), repeats);
  std::printf("| m | schedule | median (ns) | p99.9 (ns) | max (ns) | max/median | p99.9/median | total CPU (s) | total / epoch_start |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|\n");
  for (Eigen::Index m : ms) {
    Eigen::MatrixXd Y(m, N);
    for (Eigen::Index i = 0; i < m; ++i) {
      onlinekf::Simulator<double> sim(onlinekf::paper_system<double>(), 100 + static_cast<std::uint64_t>(i));
      Eigen::VectorXd y(1);
      for (Eigen::Index k = 0; k < N; ++k) {
        sim.step_into(y);
        Y(i, k) = y(0);
      }
    }
    Eigen::MatrixXd Pa = Eigen::MatrixXd::Zero(m, N), Pb = Eigen::MatrixXd::Zero(m, N), Pc = Pb;
    const Stats a = measure(Y, onlinekf::RefitSchedule::AtEpochStart, false, Pa, repeats);
    const Stats b = measure(Y, onlinekf::RefitSchedule::Spread, false, Pb, repeats);
    const Stats c = measure(Y, onlinekf::RefitSchedule::Spread, true, Pc, repeats);
    const std::pair<const char*, Stats> rows[] = {{"epoch_start", a}, {"spread", b}, {"spread + reserve(N)", c}};
    for (const auto& [name, s] : rows)
      std::printf("| %ld | %s | %.0f | %.0f | %.0f | %.1f | %.1f | %.2f | %.2f |\n", static_cast<long>(m), name,
                  s.median, s.p999, s.max, s.max / s.median, s.p999 / s.median, s.total, s.total / a.total);
    for (const auto& [name, s] : rows) {
      std::fprintf(stderr, "m = %ld, %s: slowest steps (k: ns):", static_cast<long>(m), name);
      for (const auto& [t, k] : s.worst) std::fprintf(stderr, " %ld: %.0f", k, t);
      std::fprintf(stderr, "; forms by epoch: %s", s.methods.c_str());
      std::fprintf(stderr, "\n");
    }
    double worst = 0;
    for (Eigen::Index k = 0; k < N; ++k)
      worst = std::max(worst, (Pa.col(k) - Pb.col(k)).norm() / std::max(1e-300, Pa.col(k).norm()));
    std::printf("|   | max relative difference of the predictions: %.2e | | | | | | | |\n", worst);
    // reserve() changes no result: the same bits with and without it.
    if (Pb != Pc) {
      std::fprintf(stderr, "reserve(N) changed a prediction\n");
      return 1;
    }
  }
  return 0;
}
