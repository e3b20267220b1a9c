// Per-stream cost of one predict + update step: OnlinePredictorBank of S
// streams vs S scalar OnlinePredictors, at regressor dimensions d = 6, 13, 28
// (m = 1, constant past horizon p = d) for S = 1, 8, 64, 1024.
//
// Each iteration runs N = 1024 steps from a fresh predictor (T_init = 64:
// the re-fits at k = 64, 128, 256, 512 are included, amortised, as in a
// Monte Carlo run); items_per_second counts stream-steps
// (ns per stream-step = 1e9 / items_per_second).  Methods: Sherman-Morrison (a re-fit every epoch) and the square-root
// form (Auto with a constant p: one re-fit, then square-root updates).
//
// BM_bank_steady times the rank-one steps alone: 512 predict + update steps
// of the epoch that starts at k = 1024 (no re-fit in them), from a copy of a
// bank run up to k = 1025.
//
// The bank runs at every vector level onlinekf::simd_levels() offers
// (argument simd: its index there, the name in the label): with
// onlinekf::precompiled, sse2 / avx2 / avx512 as the CPU has them; with the
// headers alone, the one level of this file's compile flags.  The levels of
// one configuration are registered next to each other.
//
//   build/<dir>/bench/bench_bank --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

#include <onlinekf/online_predictor.hpp>
#include <onlinekf/predictor_bank.hpp>
#include <onlinekf/random.hpp>
#include <onlinekf/simd.hpp>

#include <Eigen/Core>

#include <string>
#include <map>
#include <tuple>
#include <vector>

namespace {

constexpr Eigen::Index kSteps = 1024;
constexpr Eigen::Index kWarm = 1025, kSteady = 512;  // BM_bank_steady

onlinekf::OnlinePredictorOptions bench_options(int d, int method) {
  onlinekf::OnlinePredictorOptions o;
  o.t_init = 64;
  o.past_horizon = static_cast<std::size_t>(d);
  o.method = method == 0 ? onlinekf::UpdateMethod::ShermanMorrison : onlinekf::UpdateMethod::Auto;
  return o;
}

// kSteps x S standard normal outputs (an AR-free stream: the cost does not
// depend on the data).
Eigen::MatrixXd data(Eigen::Index S) {
  Eigen::MatrixXd Y(kSteps, S);
  onlinekf::NormalGenerator(1).fill(Y);
  return Y;
}

void BM_bank(benchmark::State& state) {
  const int d = static_cast<int>(state.range(0));
  const Eigen::Index S = state.range(1);
  const auto o = bench_options(d, static_cast<int>(state.range(2)));
  const std::string level = onlinekf::simd_levels().at(static_cast<std::size_t>(state.range(3)));
  onlinekf::set_simd_level(level);
  state.SetLabel(level);
  const Eigen::MatrixXd Y = data(S);
  Eigen::MatrixXd out(1, S);
  for (auto _ : state) {
    state.PauseTiming();
    onlinekf::OnlinePredictorBank<double> bank(S, 1, o);
    state.ResumeTiming();
    for (Eigen::Index k = 0; k < kSteps; ++k) {
      bank.predict(out);
      bank.update(Y.row(k));
    }
    benchmark::DoNotOptimize(out.data());
  }
  // items_per_second: stream-steps per second (ns per stream-step = 1e9 / it).
  state.SetItemsProcessed(state.iterations() * kSteps * S);
  onlinekf::set_simd_level("auto");
}

// A bank of S streams run up to k = 1025 (the re-fit at k = 1024 done),
// and the data of its next steps; one per configuration (the state does
// not depend on the level).
struct Warm {
  Eigen::MatrixXd Y;
  onlinekf::OnlinePredictorBank<double> bank;
};
const Warm& warm_bank(int d, Eigen::Index S, int method) {
  static std::map<std::tuple<int, Eigen::Index, int>, Warm> cache;
  const auto key = std::make_tuple(d, S, method);
  auto it = cache.find(key);
  if (it != cache.end()) return it->second;
  Eigen::MatrixXd Y(kWarm + kSteady, S);
  onlinekf::NormalGenerator(2).fill(Y);
  onlinekf::OnlinePredictorBank<double> bank(S, 1, bench_options(d, method));
  for (Eigen::Index k = 0; k < kWarm; ++k) bank.update(Y.row(k));
  return cache.emplace(key, Warm{Y.bottomRows(kSteady), std::move(bank)}).first->second;
}

void BM_bank_steady(benchmark::State& state) {
  const int d = static_cast<int>(state.range(0));
  const Eigen::Index S = state.range(1);
  const std::string level = onlinekf::simd_levels().at(static_cast<std::size_t>(state.range(3)));
  const Warm& warm = warm_bank(d, S, static_cast<int>(state.range(2)));
  onlinekf::set_simd_level(level);
  state.SetLabel(level);
  Eigen::MatrixXd out(1, S);
  for (auto _ : state) {
    state.PauseTiming();
    onlinekf::OnlinePredictorBank<double> bank = warm.bank;
    state.ResumeTiming();
    for (Eigen::Index k = 0; k < kSteady; ++k) {
      bank.predict(out);
      bank.update(warm.Y.row(k));
    }
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * kSteady * S);
  onlinekf::set_simd_level("auto");
}

void BM_scalar(benchmark::State& state) {
  const int d = static_cast<int>(state.range(0));
  const Eigen::Index S = state.range(1);
  const auto o = bench_options(d, static_cast<int>(state.range(2)));
  const Eigen::MatrixXd Y = data(S);
  Eigen::VectorXd out(1);
  for (auto _ : state) {
    state.PauseTiming();
    std::vector<onlinekf::OnlinePredictor<double>> preds(static_cast<std::size_t>(S), onlinekf::OnlinePredictor<double>(1, o));
    state.ResumeTiming();
    for (Eigen::Index k = 0; k < kSteps; ++k)
      for (Eigen::Index s = 0; s < S; ++s) {
        preds[static_cast<std::size_t>(s)].predict(out);
        preds[static_cast<std::size_t>(s)].update(Y.row(k).segment(s, 1));
      }
    benchmark::DoNotOptimize(out.data());
  }
  // items_per_second: stream-steps per second (ns per stream-step = 1e9 / it).
  state.SetItemsProcessed(state.iterations() * kSteps * S);
}

void scalar_args(benchmark::internal::Benchmark* b) {
  for (int method : {0, 1})
    for (int d : {6, 13, 28})
      for (int S : {1, 8, 64, 1024}) b->Args({d, S, method});
  b->ArgNames({"d", "S", "sr"})->Unit(benchmark::kMillisecond);
}

void bank_args(benchmark::internal::Benchmark* b) {
  const int levels = static_cast<int>(onlinekf::simd_levels().size());
  for (int method : {0, 1})
    for (int d : {6, 13, 28})
      for (int S : {1, 8, 64, 1024})
        for (int level = 0; level < levels; ++level) b->Args({d, S, method, level});
  b->ArgNames({"d", "S", "sr", "simd"})->Unit(benchmark::kMillisecond);
}

}  // namespace

BENCHMARK(BM_bank)->Apply(bank_args);
BENCHMARK(BM_bank_steady)->Apply(bank_args);
BENCHMARK(BM_scalar)->Apply(scalar_args);
