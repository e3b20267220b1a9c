// OnlinePredictorBank: every stream behaves exactly like a scalar
// OnlinePredictor fed the same outputs (the independent reference: the
// scalar predictor, a second implementation of Algorithm 1), whatever the
// number of streams, their order and the thread count; bad input names the
// stream and changes nothing; the state survives serialize/deserialize;
// every vector instruction set the build and the CPU offer gives the same bits.
#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/predictor_bank.hpp>
#include <onlinekf/simd.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "support.hpp"

namespace {

using onlinekf::OnlinePredictor;
using onlinekf::OnlinePredictorBank;
using onlinekf::OnlinePredictorOptions;
using onlinekf::UpdateMethod;
using Matrix = Eigen::MatrixXd;

// Outputs of `streams` runs of `sys` (seeds 100 + s): element s is m x N.
template <typename System>
std::vector<Matrix> outputs(const System& sys, Eigen::Index streams, std::size_t N) {
  std::vector<Matrix> Y;
  for (Eigen::Index s = 0; s < streams; ++s) Y.push_back(onlinekf_test::simulate_outputs(sys, 100 + std::uint64_t(s), N));
  return Y;
}

// A scalar predictor's run: predictions (m x N, NaN in the warm-up) and the
// method, condition estimate and epoch at each step.
struct ScalarRun {
  Matrix pred;
  std::vector<UpdateMethod> method;
  std::vector<double> cond;
};

ScalarRun run_scalar(const Matrix& Y, const OnlinePredictorOptions& o) {
  OnlinePredictor<double> p(Y.rows(), o);
  ScalarRun r{Matrix::Constant(Y.rows(), Y.cols(), std::numeric_limits<double>::quiet_NaN()), {}, {}};
  Eigen::VectorXd out(Y.rows());
  for (Eigen::Index k = 0; k < Y.cols(); ++k) {
    if (p.predict(out)) r.pred.col(k) = out;
    r.method.push_back(p.active_method());
    r.cond.push_back(p.condition_estimate());
    p.update(Y.col(k));
  }
  return r;
}

// The bank's run over the streams `order` (indices into Y), one step at a
// time; element j of the result is stream order[j]'s m x N predictions.
struct BankRun {
  std::vector<Matrix> pred;
  std::vector<std::vector<UpdateMethod>> method;
  std::vector<std::vector<double>> cond;
};

BankRun run_bank(const std::vector<Matrix>& Y, const std::vector<Eigen::Index>& order, const OnlinePredictorOptions& o) {
  const Eigen::Index S = static_cast<Eigen::Index>(order.size()), m = Y[0].rows(), N = Y[0].cols();
  OnlinePredictorBank<double> bank(S, m, o);
  BankRun r;
  r.pred.assign(order.size(), Matrix::Constant(m, N, std::numeric_limits<double>::quiet_NaN()));
  r.method.resize(order.size());
  r.cond.resize(order.size());
  Matrix out(m, S), Yk(m, S);
  for (Eigen::Index k = 0; k < N; ++k) {
    const bool ready = bank.predict(out);
    for (Eigen::Index j = 0; j < S; ++j) {
      if (ready) r.pred[static_cast<std::size_t>(j)].col(k) = out.col(j);
      r.method[static_cast<std::size_t>(j)].push_back(bank.active_method(j));
      r.cond[static_cast<std::size_t>(j)].push_back(bank.condition_estimate(j));
      Yk.col(j) = Y[static_cast<std::size_t>(order[static_cast<std::size_t>(j)])].col(k);
    }
    bank.update(Yk);
  }
  return r;
}

std::vector<Eigen::Index> iota(Eigen::Index n) {
  std::vector<Eigen::Index> v(static_cast<std::size_t>(n));
  std::iota(v.begin(), v.end(), Eigen::Index(0));
  return v;
}

// Largest |a - b| / max(1, |b|) over the entries that are not NaN in b
// (both NaN in the warm-up, or the test fails).
double max_rel_diff(const Matrix& a, const Matrix& b) {
  double worst = 0;
  for (Eigen::Index i = 0; i < a.size(); ++i) {
    if (std::isnan(b(i))) {
      if (!std::isnan(a(i))) return std::numeric_limits<double>::infinity();
      continue;
    }
    worst = std::max(worst, std::abs(a(i) - b(i)) / std::max(1.0, std::abs(b(i))));
  }
  return worst;
}

OnlinePredictorOptions opts(UpdateMethod method, std::optional<std::size_t> past_horizon = std::nullopt) {
  OnlinePredictorOptions o;
  o.beta = 2.0;
  o.method = method;
  o.past_horizon = past_horizon;
  return o;
}

}  // namespace

TEST_CASE("bank: square-root streams equal the scalar predictor bit for bit, in any order and bank size") {
  // 11 streams: a full block of 8 and a partial one.  The paper's system
  // (m = 1, outputs growing like k^1.5) with the beta ln T schedule (d up to
  // 12 at N = 700) and a constant p = 4; a two-output system (m = 2, d up to 24).
  const auto paper = outputs(onlinekf::paper_system(), 11, 700);
  const auto mimo = outputs(onlinekf_test::stable_mimo_system(), 11, 700);
  for (const auto* Y : {&paper, &mimo})
    for (const auto& o : {opts(UpdateMethod::SquareRoot), opts(UpdateMethod::SquareRoot, 4)}) {
      const BankRun bank = run_bank(*Y, iota(11), o);
      for (std::size_t s = 0; s < 11; ++s) {
        const ScalarRun ref = run_scalar((*Y)[s], o);
        CHECK(onlinekf_test::same_bits(bank.pred[s], ref.pred));
      }
      // Reversed order, and a bank of one stream: stream 3 does not change.
      std::vector<Eigen::Index> rev = iota(11);
      std::reverse(rev.begin(), rev.end());
      const BankRun reversed = run_bank(*Y, rev, o);
      const BankRun single = run_bank(*Y, {3}, o);
      CHECK(onlinekf_test::same_bits(reversed.pred[7], bank.pred[3]));
      CHECK(onlinekf_test::same_bits(single.pred[0], bank.pred[3]));
    }
}

TEST_CASE("bank: Sherman-Morrison streams equal the scalar predictor, bit for bit at d <= 16") {
  // A lane starts each epoch with the scalar predictor's own initialisation
  // (its Eigen expressions, per lane) and steps with the operations of its
  // fixed-size kernel (d <= 16: one output, beta = 2, d <= 13 here): bit for
  // bit.  At d > 16 (two outputs, d up to 26) the scalar dynamic-size kernel
  // sums its dot products in Eigen's order: rounding-level differences,
  // amplified at most like cond(V_bar) (~1e2 here, stable systems).
  const auto siso = outputs(onlinekf_test::stable_siso_system(), 9, 700);
  const auto mimo = outputs(onlinekf_test::stable_mimo_system(), 9, 700);
  for (const auto* Y : {&siso, &mimo})
    for (const auto& o : {opts(UpdateMethod::ShermanMorrison), opts(UpdateMethod::ShermanMorrison, 4)}) {
      const BankRun bank = run_bank(*Y, iota(9), o);
      double worst = 0;
      for (std::size_t s = 0; s < 9; ++s) {
        const ScalarRun ref = run_scalar((*Y)[s], o);
        worst = std::max(worst, max_rel_diff(bank.pred[s], ref.pred));
        if (Y == &siso || o.past_horizon) CHECK(onlinekf_test::same_bits(bank.pred[s], ref.pred));
      }
      CHECK(worst <= 1e-12);
      // A mismatch of the algorithm (e.g. one step behind, another p) is far
      // above that: the predictions of consecutive steps differ by O(1).
      const BankRun single = run_bank(*Y, {5}, o);
      CHECK(onlinekf_test::same_bits(single.pred[0], bank.pred[5]));
    }
}

TEST_CASE("bank: Auto chooses per stream as the scalar predictor does, including mixed blocks") {
  // A threshold between the streams' condition numbers, so that some streams
  // of a block use Sherman-Morrison and others the square-root form.
  const auto Y = outputs(onlinekf::paper_system(), 10, 400);
  OnlinePredictorOptions o = opts(UpdateMethod::Auto);
  std::vector<double> conds;
  for (const auto& y : Y) conds.push_back(run_scalar(y, o).cond.back());
  std::sort(conds.begin(), conds.end());
  o.auto_condition_threshold = conds[5] * 1.5;
  const BankRun bank = run_bank(Y, iota(10), o);
  std::size_t sm = 0, sr = 0;
  for (std::size_t s = 0; s < 10; ++s) {
    const ScalarRun ref = run_scalar(Y[s], o);
    CHECK(bank.method[s] == ref.method);
    CHECK(bank.cond[s] == ref.cond);  // the same estimate of the same factor
    (ref.method.back() == UpdateMethod::SquareRoot ? sr : sm) += 1;
    // Square-root epochs are bit for bit; Sherman-Morrison ones to rounding
    // (cond(V_bar) ~ 1e7 on this marginally stable system: tolerance
    // 100 cond eps relative to the prediction).
    double worst = 0;
    for (Eigen::Index k = 0; k < ref.pred.cols(); ++k) {
      if (std::isnan(ref.pred(0, k))) continue;
      const double tol = 100 * std::max(1.0, ref.cond[static_cast<std::size_t>(k)]) * 2.2e-16;
      const double diff = std::abs(bank.pred[s](0, k) - ref.pred(0, k)) / std::max(1.0, std::abs(ref.pred(0, k)));
      if (ref.method[static_cast<std::size_t>(k)] == UpdateMethod::SquareRoot)
        CHECK(bank.pred[s](0, k) == ref.pred(0, k));
      else
        worst = std::max(worst, diff / tol);
    }
    CHECK(worst <= 1.0);
  }
  CHECK(sm > 0);  // the test covers a mixed bank
  CHECK(sr > 0);
}

TEST_CASE("bank: predict_sequence equals step-by-step updates, for any thread count") {
  const auto Y = outputs(onlinekf_test::stable_mimo_system(), 19, 300);
  const OnlinePredictorOptions o = opts(UpdateMethod::Auto);
  const BankRun steps = run_bank(Y, iota(19), o);
  Matrix all(2 * 300, 19);
  for (Eigen::Index s = 0; s < 19; ++s)
    all.col(s) = Eigen::Map<const Eigen::VectorXd>(Y[static_cast<std::size_t>(s)].data(), 600);
  for (unsigned threads : {1u, 2u, 3u}) {
    OnlinePredictorBank<double> bank(19, 2, o);
    Matrix out(600, 19);
    // In two pieces, the first ending mid-epoch.
    bank.predict_sequence(all.topRows(2 * 137), out.topRows(2 * 137), threads);
    bank.predict_sequence(all.bottomRows(600 - 2 * 137), out.bottomRows(600 - 2 * 137), threads);
    CHECK(bank.n_observed() == 300);
    for (Eigen::Index s = 0; s < 19; ++s) {
      const Matrix got = Eigen::Map<const Matrix>(out.col(s).data(), 2, 300);
      CHECK(onlinekf_test::same_bits(got, steps.pred[static_cast<std::size_t>(s)]));
    }
  }
}

TEST_CASE("bank: bad input names the argument and the stream and changes nothing") {
  const auto Y = outputs(onlinekf_test::stable_mimo_system(), 5, 120);
  OnlinePredictorBank<double> bank(5, 2, opts(UpdateMethod::Auto));
  Matrix Yk(2, 5);
  for (Eigen::Index k = 0; k < 100; ++k) {
    for (Eigen::Index s = 0; s < 5; ++s) Yk.col(s) = Y[static_cast<std::size_t>(s)].col(k);
    bank.update(Yk);
  }
  const std::string before = bank.serialize();
  Matrix bad = Yk;
  bad(1, 3) = std::numeric_limits<double>::quiet_NaN();
  std::string msg = onlinekf_test::invalid_argument_message([&] { bank.update(bad); });
  CHECK(msg.find("stream 3") != std::string::npos);
  CHECK(msg.find("NaN") != std::string::npos);
  bad(1, 3) = 1e300;
  msg = onlinekf_test::invalid_argument_message([&] { bank.update(bad); });
  CHECK(msg.find("stream 3") != std::string::npos);
  msg = onlinekf_test::invalid_argument_message([&] { bank.update(Matrix(2, 4)); });
  CHECK(msg.find("Y must be m x S = 2x5") != std::string::npos);
  Matrix seq = Matrix::Zero(2 * 3, 5), out(6, 5);
  seq(3, 4) = std::numeric_limits<double>::infinity();  // step 1, stream 4
  msg = onlinekf_test::invalid_argument_message([&] { bank.predict_sequence(seq, out, 2); });
  CHECK(msg.find("step 1") != std::string::npos);
  CHECK(msg.find("stream 4") != std::string::npos);
  CHECK(bank.serialize() == before);
  CHECK(bank.n_observed() == 100);
  msg = onlinekf_test::invalid_argument_message([] { OnlinePredictorBank<double>(0, 1); });
  CHECK(msg.find("streams must be >= 1") != std::string::npos);
  msg = onlinekf_test::invalid_argument_message([] { OnlinePredictorBank<double>(3, 0); });
  CHECK(msg.find("m must be >= 1") != std::string::npos);
  OnlinePredictorOptions o;
  o.lambda = -1;
  msg = onlinekf_test::invalid_argument_message([&] { OnlinePredictorBank<double>(3, 1, o); });
  CHECK(msg.find("lambda") != std::string::npos);
  msg = onlinekf_test::invalid_argument_message([&] { (void)bank.active_method(5); });
  CHECK(msg.find("stream 5") != std::string::npos);
}

TEST_CASE("bank: serialize / deserialize mid-epoch continues bit for bit") {
  const auto Y = outputs(onlinekf::paper_system(), 9, 300);
  for (const auto method : {UpdateMethod::Auto, UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
    OnlinePredictorBank<double> a(9, 1, opts(method));
    Matrix Yk(1, 9), pa(1, 9), pb(1, 9);
    std::optional<OnlinePredictorBank<double>> b;
    for (Eigen::Index k = 0; k < 300; ++k) {
      if (k == 150) {  // inside the epoch 97 ... 193 (T_init = 6 for beta = 2)
        b.emplace(OnlinePredictorBank<double>::deserialize(a.serialize()));
        CHECK(b->epoch() == a.epoch());
        CHECK(b->past_horizon() == a.past_horizon());
      }
      for (Eigen::Index s = 0; s < 9; ++s) Yk(0, s) = Y[static_cast<std::size_t>(s)](0, k);
      if (b) {
        REQUIRE(a.predict(pa) == b->predict(pb));
        CHECK(onlinekf_test::same_bits(pa, pb));
        b->update(Yk);
      }
      a.update(Yk);
    }
    // A damaged image is refused.
    std::string bytes = a.serialize();
    bytes[bytes.size() / 2] ^= 1;
    CHECK_THROWS_AS(OnlinePredictorBank<double>::deserialize(bytes), onlinekf::StateFormatError);
    CHECK_THROWS_AS(OnlinePredictor<double>::deserialize(a.serialize()), onlinekf::StateFormatError);
  }
}

namespace {

// The x86 feature flags of the first CPU in /proc/cpuinfo (Linux), an
// independent source for which levels this machine has; empty elsewhere.
std::vector<std::string> cpuinfo_flags() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("flags", 0) == 0) {
      std::istringstream words(line.substr(line.find(':') + 1));
      std::vector<std::string> v;
      for (std::string w; words >> w;) v.push_back(w);
      return v;
    }
  return {};
}

bool has(const std::vector<std::string>& v, const std::string& x) { return std::find(v.begin(), v.end(), x) != v.end(); }

// Restores the default level at the end of a test case.
struct LevelGuard {
  ~LevelGuard() { onlinekf::set_simd_level("auto"); }
};

}  // namespace

TEST_CASE("simd: the levels offered are those of the build and the CPU") {
  const std::vector<std::string> levels = onlinekf::simd_levels();
  REQUIRE(!levels.empty());
  const char* env = std::getenv("ONLINEKF_SIMD");
  if (!env || !*env) CHECK(onlinekf::simd_level() == levels.back());  // the default: the widest
#if defined(ONLINEKF_PRECOMPILED) && (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__) && \
    defined(__linux__) && !defined(__AVX2__)
  // Run-time dispatch: the SSE2 baseline, and each wider level exactly when
  // the kernel reports the CPU flag.
  const std::vector<std::string> flags = cpuinfo_flags();
  REQUIRE(!flags.empty());
  CHECK(levels.front() == "sse2");
  CHECK(has(levels, "avx2") == has(flags, "avx2"));
  CHECK(has(levels, "avx512") == has(flags, "avx512f"));
#elif !defined(ONLINEKF_PRECOMPILED)
  // The headers alone: the level of this file's compile flags only.
  CHECK(levels == std::vector<std::string>{onlinekf::detail::compiled_simd_level()});
#endif
  LevelGuard guard;
  for (const std::string& l : levels) {
    onlinekf::set_simd_level(l);
    CHECK(onlinekf::simd_level() == l);
  }
  // An unknown level, or one the CPU lacks: std::invalid_argument naming
  // it, the level unchanged.
  onlinekf::set_simd_level(levels.front());
  for (const std::string bad : {"avx1024", "AVX2", "", "sse2 "}) {
    const std::string msg = onlinekf_test::invalid_argument_message([&] { onlinekf::set_simd_level(bad); });
    CHECK(msg.find("'" + bad + "'") != std::string::npos);
    CHECK(onlinekf::simd_level() == levels.front());
  }
  for (const std::string l : {"sse2", "avx2", "avx512"})
    if (!has(levels, l)) {
      const std::string msg = onlinekf_test::invalid_argument_message([&] { onlinekf::set_simd_level(l); });
      CHECK(msg.find(l) != std::string::npos);
      CHECK(onlinekf::simd_level() == levels.front());
    }
  onlinekf::set_simd_level("auto");
  CHECK(onlinekf::simd_level() == levels.back());
}

TEST_CASE("simd: every level gives the same bits, equal to the scalar predictors") {
  // The same banks at every level the build and the CPU offer: a mixed Auto
  // bank (Sherman-Morrison and square-root lanes in one block; the re-fit's
  // Householder pass and the breakdown test run too), square-root streams at
  // d up to 24 and Sherman-Morrison at d <= 13, each compared bit for bit
  // with the first level's run and, where the scalar predictor's operations
  // are the same (bank_kernels.hpp), with the scalar predictor; and
  // predict_sequence on two threads.
  const std::vector<std::string> levels = onlinekf::simd_levels();
  for (const std::string l : {"sse2", "avx2", "avx512"})
    if (!has(levels, l)) WARN("SIMD level '" << l << "' is not available on this CPU / build: not tested");
  const auto paper = outputs(onlinekf::paper_system(), 10, 400);
  const auto mimo = outputs(onlinekf_test::stable_mimo_system(), 11, 500);
  const auto siso = outputs(onlinekf_test::stable_siso_system(), 9, 500);
  OnlinePredictorOptions mixed = opts(UpdateMethod::Auto);
  std::vector<double> conds;
  for (const auto& y : paper) conds.push_back(run_scalar(y, mixed).cond.back());
  std::sort(conds.begin(), conds.end());
  mixed.auto_condition_threshold = conds[5] * 1.5;
  struct Case {
    const std::vector<Matrix>* Y;
    OnlinePredictorOptions o;
    bool scalar_bits;  // the scalar predictor's bits are expected
  };
  const std::vector<Case> cases = {{&paper, mixed, false},
                                   {&mimo, opts(UpdateMethod::SquareRoot), true},
                                   {&siso, opts(UpdateMethod::ShermanMorrison), true}};
  std::vector<std::vector<Matrix>> scalar;
  for (const Case& c : cases) {
    scalar.emplace_back();
    for (const Matrix& y : *c.Y) scalar.back().push_back(run_scalar(y, c.o).pred);
  }
  LevelGuard guard;
  std::vector<BankRun> first;
  std::vector<Matrix> first_seq;
  for (const std::string& level : levels) {
    INFO("level " << level);
    onlinekf::set_simd_level(level);
    REQUIRE(onlinekf::simd_level() == level);
    for (std::size_t c = 0; c < cases.size(); ++c) {
      INFO("case " << c);
      const std::vector<Matrix>& Y = *cases[c].Y;
      const Eigen::Index S = static_cast<Eigen::Index>(Y.size()), m = Y[0].rows(), N = Y[0].cols();
      const BankRun run = run_bank(Y, iota(S), cases[c].o);
      OnlinePredictorBank<double> bank(S, m, cases[c].o);
      Matrix all(m * N, S), seq(m * N, S);
      for (Eigen::Index s = 0; s < S; ++s)
        all.col(s) = Eigen::Map<const Eigen::VectorXd>(Y[static_cast<std::size_t>(s)].data(), m * N);
      bank.predict_sequence(all, seq, 2);
      for (std::size_t s = 0; s < Y.size(); ++s) {
        CHECK(onlinekf_test::same_bits(Eigen::Map<const Matrix>(seq.col(static_cast<Eigen::Index>(s)).data(), m, N), run.pred[s]));
        if (cases[c].scalar_bits) CHECK(onlinekf_test::same_bits(run.pred[s], scalar[c][s]));
      }
      if (first.size() < cases.size()) {
        first.push_back(run);
        first_seq.push_back(seq);
        continue;
      }
      for (std::size_t s = 0; s < Y.size(); ++s) {
        CHECK(onlinekf_test::same_bits(run.pred[s], first[c].pred[s]));
        CHECK(run.method[s] == first[c].method[s]);
        CHECK(run.cond[s] == first[c].cond[s]);
      }
      CHECK(onlinekf_test::same_bits(seq, first_seq[c]));
    }
  }
}
