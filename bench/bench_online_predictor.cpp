// Microbenchmarks of Algorithm 1 (OnlinePredictor): the per-step predict +
// update inside an epoch, the epoch re-fit, and the amortised cost of a
// whole run.  Build with -DONLINEKF_BUILD_BENCHMARKS=ON; add
// -DONLINEKF_BENCH_NATIVE=ON for -march=native.
#include <benchmark/benchmark.h>

#include <onlinekf/onlinekf.hpp>

#include <sys/resource.h>

#include <algorithm>
#include <string>
#include <vector>

namespace {

// A stable m-output system (the per-step cost does not depend on the data;
// a stable system keeps Auto on Sherman-Morrison).
onlinekf::LinearSystem<double> stable_system(Eigen::Index m) {
  const Eigen::Index n_state = std::max<Eigen::Index>(2 * m, 3);
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(n_state, n_state);
  for (Eigen::Index i = 0; i < n_state; ++i) {
    A(i, i) = 0.5 + 0.4 * double(i) / double(n_state);
    if (i + 1 < n_state) A(i, i + 1) = 0.3;
  }
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(m, n_state);
  for (Eigen::Index i = 0; i < m; ++i) C(i, i) = 1, C(i, n_state - 1) = 0.5;
  return onlinekf::LinearSystem<double>(A, C, Eigen::MatrixXd::Identity(n_state, n_state),
                                        Eigen::MatrixXd::Identity(m, m));
}

// n observations of stable_system(m).
std::vector<Eigen::VectorXd> stable_data(Eigen::Index m, std::size_t n, std::uint64_t seed) {
  onlinekf::Simulator<double> sim(stable_system(m), seed);
  std::vector<Eigen::VectorXd> ys(n);
  for (auto& y : ys) y = sim.step();
  return ys;
}

onlinekf::UpdateMethod method_of(int64_t i) {
  return i == 0 ? onlinekf::UpdateMethod::ShermanMorrison
                : i == 1 ? onlinekf::UpdateMethod::SquareRoot : onlinekf::UpdateMethod::Auto;
}

// Steady state inside an epoch at regressor dimension d = p m.  The
// predictor is re-created (timing paused) when its epoch is about to end, so
// no re-fit is ever timed.
void predict_update(benchmark::State& state, onlinekf::UpdateMethod method, Eigen::Index m, int64_t d) {
  const std::size_t p = static_cast<std::size_t>(d / m);
  onlinekf::OnlinePredictorOptions o;
  o.past_horizon = p;
  o.t_init = std::max<std::size_t>(4 * p * static_cast<std::size_t>(m), 256);
  o.method = method;
  const std::size_t epoch_end = 2 * *o.t_init;
  const auto ys = stable_data(m, epoch_end, 1);
  auto fresh = [&]() {
    onlinekf::OnlinePredictor<double> pred(m, o);
    for (std::size_t k = 0; k < *o.t_init; ++k) pred.update(ys[k]);
    return pred;
  };
  auto pred = fresh();
  Eigen::VectorXd out(m);
  std::size_t k = *o.t_init;
  for (auto _ : state) {
    if (k + 1 == epoch_end) {
      state.PauseTiming();
      pred = fresh();
      k = *o.t_init;
      state.ResumeTiming();
    }
    pred.predict(out);
    benchmark::DoNotOptimize(out.data());
    pred.update(ys[k]);
    ++k;
  }
  state.SetComplexityN(d);
  state.counters["d"] = double(d);
}

// Args (method, m, d).
void BM_PredictUpdate(benchmark::State& state) {
  predict_update(state, method_of(state.range(0)), state.range(1), state.range(2));
}

void predict_update_args(benchmark::internal::Benchmark* b) {
  for (int method : {0, 1})
    for (int m : {1, 4})
      for (int d : {6, 16, 28, 64, 256, 512})
        if (d % m == 0 && !(m == 4 && d == 6)) b->Args({method, m, d});
  // d = 13: p of the paper's last epoch at N = 1000; d = 27: the last
  // epochs of a default run to N = 1e6 (for BM_WholeRun).
  for (int d : {13, 27}) {
    b->Args({0, 1, d});
    b->Args({1, 1, d});
  }
  b->ArgNames({"method", "m", "d"});
}
BENCHMARK(BM_PredictUpdate)->Apply(predict_update_args)->Complexity(benchmark::oNSquared);

// BM_PredictUpdate at one vector level of the dynamic-size kernels (d > 16;
// onlinekf/simd.hpp): args (level: 0 sse2, 1 avx2, 2 avx512; method, m, d).
// A level this build or CPU lacks is reported as skipped.  With the headers
// alone only the level of the compile flags exists.  The level is set for
// the whole process: run these with --benchmark_enable_random_interleaving
// freely, each run sets its own.
void BM_PredictUpdateAtLevel(benchmark::State& state) {
  static const char* const kNames[] = {"sse2", "avx2", "avx512"};
  const std::string level = kNames[state.range(0)];
  const std::vector<std::string> have = onlinekf::simd_levels();
  if (std::find(have.begin(), have.end(), level) == have.end()) {
    state.SkipWithError(("SIMD level " + level + " not available").c_str());
    return;
  }
  onlinekf::set_simd_level(level);
  predict_update(state, method_of(state.range(1)), state.range(2), state.range(3));
  state.SetLabel(onlinekf::simd_level());
  onlinekf::set_simd_level("auto");
}

void predict_update_level_args(benchmark::internal::Benchmark* b) {
  for (int level : {0, 1, 2})
    for (int method : {0, 1})
      for (int d : {28, 64, 256}) b->Args({level, method, 1, d});
  b->ArgNames({"level", "method", "m", "d"});
}
BENCHMARK(BM_PredictUpdateAtLevel)->Apply(predict_update_level_args);

// The reference for BM_PredictUpdate's overhead: a plain, self-contained
// fixed-size Eigen Sherman-Morrison step (the recursion after eq. (11),
// m = 1, no input checks, no history, no epochs), on the same data and the
// same time steps as BM_PredictUpdate/method:0/m:1/d:D (the state is re-made,
// timing paused, at the same steps).  Per step: the prediction y~ = G z, then
// g = P z, the gain k = g / (1 + z^T g), P -= k g^T, G += (y - y~) k^T, and z
// becomes the regressor of the next step.  z = [y_{k-D}; ...; y_{k-1}] is a
// window of a doubled ring of 2 D entries (each y is written twice, at slot
// and slot + D), so no step copies the regressor.  Ratio of the two =
// the cost of the public API around the kernel.
template <int D>
class PlainShermanMorrison {
 public:
  PlainShermanMorrison() { reset(); }
  void reset() {
    P_.setIdentity();  // (lambda I)^{-1}, lambda = 1
    G_.setZero();
    ring_.setZero();
    pos_ = 0;
  }
  // G z: the prediction of the next observation.
  double predict() const { return G_.dot(z()); }
  void update(double y) {
    const auto zk = z();
    const double pred = G_.dot(zk);
    const Eigen::Matrix<double, D, 1> g = P_ * zk;
    const Eigen::Matrix<double, D, 1> k = g / (1.0 + zk.dot(g));
    P_.noalias() -= k * g.transpose();
    G_ += (y - pred) * k.transpose();
    ring_(pos_) = y;
    ring_(pos_ + D) = y;
    pos_ = pos_ + 1 == D ? 0 : pos_ + 1;
  }

 private:
  Eigen::Map<const Eigen::Matrix<double, D, 1>> z() const {
    return Eigen::Map<const Eigen::Matrix<double, D, 1>>(ring_.data() + pos_);
  }
  Eigen::Matrix<double, D, D> P_;
  Eigen::Matrix<double, 1, D> G_;
  Eigen::Matrix<double, 2 * D, 1> ring_;
  int pos_ = 0;
};

template <int D>
void BM_PlainShermanMorrison(benchmark::State& state) {
  // BM_PredictUpdate's T_init, epoch end and data for method 0, m = 1, d = D.
  const std::size_t t_init = std::max<std::size_t>(4 * D, 256);
  const std::size_t epoch_end = 2 * t_init;
  const auto ys = stable_data(1, epoch_end, 1);
  PlainShermanMorrison<D> sm;
  auto fresh = [&]() {
    sm.reset();
    for (std::size_t k = 0; k < t_init; ++k) sm.update(ys[k](0));
  };
  fresh();
  Eigen::VectorXd out(1);
  std::size_t k = t_init;
  for (auto _ : state) {
    if (k + 1 == epoch_end) {
      state.PauseTiming();
      fresh();
      k = t_init;
      state.ResumeTiming();
    }
    out(0) = sm.predict();
    benchmark::DoNotOptimize(out.data());
    sm.update(ys[k](0));
    ++k;
  }
  state.counters["d"] = double(D);
}
BENCHMARK_TEMPLATE(BM_PlainShermanMorrison, 6)->Name("BM_PlainShermanMorrison/d:6");
BENCHMARK_TEMPLATE(BM_PlainShermanMorrison, 13)->Name("BM_PlainShermanMorrison/d:13");

// The epoch re-fit (chunked Householder QR + condition estimate + state
// set-up) at T observations, d = 16, m = 1: timed as the one update() that
// crosses the epoch boundary.
void BM_EpochRefit(benchmark::State& state) {
  const std::size_t T = static_cast<std::size_t>(state.range(0));
  onlinekf::OnlinePredictorOptions o;
  o.past_horizon = 16;
  o.t_init = T;
  const auto ys = stable_data(1, T, 2);
  for (auto _ : state) {
    state.PauseTiming();
    onlinekf::OnlinePredictor<double> pred(1, o);
    for (std::size_t k = 0; k + 1 < T; ++k) pred.update(ys[k]);
    state.ResumeTiming();
    pred.update(ys[T - 1]);  // the re-fit
    benchmark::DoNotOptimize(pred.epoch());
  }
  state.SetComplexityN(state.range(0));
}
BENCHMARK(BM_EpochRefit)->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMicrosecond)->Complexity(benchmark::oN);

// Amortised cost per step of a whole run with the default options (beta = 2,
// Auto), epoch re-fits included: args (N); reported per step as "ns_per_step"
// (compare with BM_PredictUpdate at d = 27 = m p of the last epochs at
// N = 1e6).  The observations come from one flat array (8 N bytes), so the
// peak resident set size reported ("peak_rss_MB", getrusage) is the data
// plus the predictor: its O(N m) history and O(d^2) state.
void BM_WholeRun(benchmark::State& state) {
  const std::size_t N = static_cast<std::size_t>(state.range(0));
  std::vector<double> ys(N);
  {
    const auto sys = stable_system(1);
    onlinekf::Simulator<double> sim(sys, 3);
    Eigen::VectorXd y(1);
    for (auto& v : ys) {
      sim.step_into(y);
      v = y(0);
    }
  }
  Eigen::VectorXd out(1);
  for (auto _ : state) {
    onlinekf::OnlinePredictor<double> pred(1);
    for (std::size_t k = 0; k < N; ++k) {
      pred.predict(out);
      benchmark::DoNotOptimize(out.data());
      pred.update(Eigen::Map<const Eigen::Matrix<double, 1, 1>>(&ys[k]));
    }
    state.counters["final_d"] = double(pred.dimension());
  }
  state.counters["ns_per_step"] = benchmark::Counter(
      double(state.iterations()) * double(N) * 1e-9, benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  state.counters["peak_rss_MB"] = double(usage.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB on Linux
}
BENCHMARK(BM_WholeRun)->Arg(1000000)->Unit(benchmark::kMillisecond)->Iterations(3)->UseRealTime();
// Peak memory at N = 1e7, m = 1 (run it alone: --benchmark_filter=BM_WholeRun/10000000).
BENCHMARK(BM_WholeRun)->Arg(10000000)->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();

}  // namespace
