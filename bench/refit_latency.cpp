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
// Instructions per step (deterministic, unlike the wall clock): where the
// kernel lets a process count its own instructions (perf_event_open,
// PERF_COUNT_HW_INSTRUCTIONS in user space; not in most VMs), one more run
// per schedule, untimed, gives the median and the largest count of a
// step (columns "instr median" and "instr max"; "n/a" otherwise).  Under
// callgrind, with REFIT_LATENCY_STEPS=from:to in the environment, the
// collection is switched on for steps k = from ... to - 1 only, with a
// dump after each (the first run of each schedule; those steps are not
// timed), so that each dump's total is one step's instruction count:
//   REFIT_LATENCY_STEPS=30700:30730 valgrind --tool=callgrind --collect-atstart=no
//       --combine-dumps=yes --dump-line=no ./refit_latency 40961 1 1      (one command)
//   grep '^totals:' callgrind.out.<pid>     (3 schedules x 30 steps, in order)
// (--cache-sim=yes adds the instruction-cache misses of each step.)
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

#if defined(__linux__)
#include <linux/perf_event.h>
#include <sys/syscall.h>
#include <unistd.h>
#endif
#if defined(__has_include)
#if __has_include(<valgrind/callgrind.h>)
#include <valgrind/callgrind.h>
#define REFIT_LATENCY_CALLGRIND 1
#endif
#endif

namespace {

// The process's own instruction count in user space (perf_event_open), or
// unavailable (not Linux, no hardware counters, not permitted).
class InstructionCounter {
 public:
  InstructionCounter() {
#if defined(__linux__)
    perf_event_attr a{};
    a.size = sizeof a;
    a.type = PERF_TYPE_HARDWARE;
    a.config = PERF_COUNT_HW_INSTRUCTIONS;
    a.exclude_kernel = 1;
    a.exclude_hv = 1;
    fd_ = static_cast<int>(syscall(SYS_perf_event_open, &a, 0, -1, -1, 0));
#endif
  }
  ~InstructionCounter() {
#if defined(__linux__)
    if (fd_ >= 0) close(fd_);
#endif
  }
  InstructionCounter(const InstructionCounter&) = delete;
  InstructionCounter& operator=(const InstructionCounter&) = delete;
  bool available() const { return fd_ >= 0; }
  long long read() const {
    long long v = 0;
#if defined(__linux__)
    if (fd_ < 0 || ::read(fd_, &v, sizeof v) != static_cast<ssize_t>(sizeof v)) v = 0;
#endif
    return v;
  }

 private:
  int fd_ = -1;
};

// REFIT_LATENCY_STEPS=from:to (see the header comment); empty range otherwise.
std::pair<long, long> callgrind_steps() {
  const char* e = std::getenv("REFIT_LATENCY_STEPS");
  long from = 0, to = 0;
  if (e == nullptr || std::sscanf(e, "%ld:%ld", &from, &to) != 2) return {0, 0};
  return {from, to};
}

struct Stats {
  double median, p999, max, total;
  long long instr_median = -1, instr_max = -1;  // instructions per step, -1: not counted
  std::vector<std::pair<double, long>> worst;  // the slowest steps (ns, k), slowest first
  std::string methods;                         // the update form of each epoch (S or R)
};

// One run: per-step wall times (ns) and the run's CPU time (s).
// `methods`: the update form of each epoch, S (Sherman-Morrison) or R (square root).
// `reserve`: pred.reserve(N) before the loop, as a real-time loop would.
// `counter`: instead of timing, each step's instruction count (in ns's place).
// `dump`: under callgrind, a dump of each step k in [dump.first, dump.second).
std::vector<double> run(const Eigen::MatrixXd& Y, onlinekf::RefitSchedule schedule, bool reserve,
                        Eigen::MatrixXd& predictions, double& cpu_seconds, std::string& methods,
                        const InstructionCounter* counter = nullptr, std::pair<long, long> dump = {0, 0}) {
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
    bool ok = false;
    if (counter != nullptr) {
      const long long c_0 = counter->read();
      ok = pred.predict(out);
      pred.update(Y.col(k));
      const long long c_1 = counter->read();
      ns[static_cast<std::size_t>(k)] = static_cast<double>(c_1 - c_0);
    } else if (k >= dump.first && k < dump.second) {
#if defined(REFIT_LATENCY_CALLGRIND)
      CALLGRIND_TOGGLE_COLLECT;
      ok = pred.predict(out);
      pred.update(Y.col(k));
      CALLGRIND_TOGGLE_COLLECT;
      CALLGRIND_DUMP_STATS;
#endif
    } else {
      const auto t0 = Clock::now();
      ok = pred.predict(out);
      pred.update(Y.col(k));
      const auto t1 = Clock::now();
      ns[static_cast<std::size_t>(k)] = std::chrono::duration<double, std::nano>(t1 - t0).count();
    }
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
    const std::vector<double> ns =
        run(Y, schedule, reserve, predictions, c, s_methods, nullptr, r == 0 ? callgrind_steps() : std::pair<long, long>{});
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
  // Instructions per step: one more, untimed run.
  const InstructionCounter counter;
  if (counter.available()) {
    double c = 0;
    std::vector<double> n = run(Y, schedule, reserve, predictions, c, s_methods, &counter);
    std::sort(n.begin(), n.end());
    s.instr_median = static_cast<long long>(n[n.size() / 2]);
    s.instr_max = static_cast<long long>(n.back());
  }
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
              "step time = min over %d runs of predict(out) + update(y) (wall clock), total = CPU time of a run;\n"
              "instructions per step from perf_event_open (n/a: not available)\n\n",
              static_cast<long>(N), repeats);
  std::printf("| m | schedule | median (ns) | p99.9 (ns) | max (ns) | max/median | p99.9/median | total CPU (s) | total / epoch_start "
              "| instr median | instr max |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|\n");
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
    for (const auto& [name, s] : rows) {
      std::printf("| %ld | %s | %.0f | %.0f | %.0f | %.1f | %.1f | %.2f | %.2f |", static_cast<long>(m), name, s.median,
                  s.p999, s.max, s.max / s.median, s.p999 / s.median, s.total, s.total / a.total);
      if (s.instr_median >= 0)
        std::printf(" %lld | %lld |\n", s.instr_median, s.instr_max);
      else
        std::printf(" n/a | n/a |\n");
    }
    for (const auto& [name, s] : rows) {
      std::fprintf(stderr, "m = %ld, %s: slowest steps (k: ns):", static_cast<long>(m), name);
      for (const auto& [t, k] : s.worst) std::fprintf(stderr, " %ld: %.0f", k, t);
      std::fprintf(stderr, "; forms by epoch: %s", s.methods.c_str());
      std::fprintf(stderr, "\n");
    }
    double worst = 0;
    for (Eigen::Index k = 0; k < N; ++k)
      worst = std::max(worst, (Pa.col(k) - Pb.col(k)).norm() / std::max(1e-300, Pa.col(k).norm()));
    std::printf("|   | max relative difference of the predictions: %.2e | | | | | | | | | |\n", worst);
    // reserve() changes no result: the same bits with and without it.
    if (Pb != Pc) {
      std::fprintf(stderr, "reserve(N) changed a prediction\n");
      return 1;
    }
  }
  return 0;
}
