// onlinekf: Monte Carlo regret experiments (the paper's Sections V and VI),
// run on std::threads.  Each run simulates the system once and scores every
// predictor and the Kalman oracle on the same data.  Run r uses the seed
// derive_seed(seed, r), so results do not depend on the number of threads.
//
// Predictors: the one-step predictor (Algorithm 1), the f-step predictor, the
// predictor with inputs (Section VI) and the aggregate of one-step predictors
// over a grid of betas (aggregated_predictor.hpp).  The one-step predictors
// run as OnlinePredictorBanks over chunks of runs simulated in lockstep (each
// run still from its own seed), the others per run.  Inputs: none, open loop
// (white u_k ~ N(0, sigma^2 I)) or closed loop (u_k = -L x^_k + sigma xi_k, see
// closed_loop.hpp); with inputs the oracle is the input-driven filter
// x^_{k+1} = A x^_k + B u_k + K e_k.  The f-step regret is eq. (4) with Y in
// place of y: the prediction of y_{k+j} made at time k (from y_0 ... y_{k-1})
// against the oracle's C A^j x^_k, scored when y_{k+j} arrives, per step j
// and summed.
#pragma once

#include <Eigen/Dense>

#include <algorithm>
#include <atomic>
#include <deque>
#include <cstdint>
#include <exception>
#include <initializer_list>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <type_traits>
#include <variant>
#include <vector>

#include "onlinekf/aggregated_predictor.hpp"
#include "onlinekf/closed_loop.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/input_predictor.hpp"
#include "onlinekf/kalman_filter.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/multi_step_predictor.hpp"
#include "onlinekf/online_predictor.hpp"
#include "onlinekf/predictor_bank.hpp"
#include "onlinekf/random.hpp"
#include "onlinekf/regret.hpp"
#include "onlinekf/simulator.hpp"

namespace onlinekf {

/// How the inputs u_k of a Monte Carlo run are produced.
enum class InputMode {
  None,       ///< no inputs (u_k = 0)
  OpenLoop,   ///< white u_k ~ N(0, excitation^2 I_q)
  ClosedLoop  ///< u_k = -L x^_k + excitation xi_k (ClosedLoopSimulator)
};

/// The inputs of monte_carlo() runs.
struct MonteCarloInputs {
  /// Which inputs.
  InputMode mode = InputMode::None;
  /// Standard deviation of the white input (OpenLoop) or excitation (ClosedLoop).
  double excitation = 1.0;
  /// Feedback gain L (q x n) for ClosedLoop.
  Eigen::MatrixXd feedback{};
};

/// Settings of monte_carlo().
struct MonteCarloOptions {
  /// Time steps per run (N).
  std::size_t n_steps = 1000;
  /// Number of runs.
  std::size_t runs = 100;
  /// Base seed; run r is simulated with derive_seed(seed, first_run + r).
  std::uint64_t seed = 0;
  /// Index of the first run (to split one experiment into chunks).
  std::size_t first_run = 0;
  /// Worker threads; 0 means std::thread::hardware_concurrency().
  unsigned threads = 0;
  /// Inputs of the runs (none by default).
  MonteCarloInputs inputs{};
};

/// Which predictor a PredictorSpec runs.
enum class PredictorKind {
  OneStep,    ///< OnlinePredictor (Algorithm 1)
  MultiStep,  ///< MultiStepPredictor with the spec's horizon (Section VI)
  Input,      ///< InputPredictor (Section VI); needs inputs
  Aggregated  ///< AggregatedPredictor over the spec's betas
};

/// One predictor of a monte_carlo() experiment.
struct PredictorSpec {
  /// The predictor class.
  PredictorKind kind = PredictorKind::OneStep;
  /// Its options.
  OnlinePredictorOptions options{};
  /// Future horizon f of a MultiStep predictor (ignored otherwise).
  std::size_t horizon = 0;
  /// The members' betas of an Aggregated predictor, which takes every other
  /// setting from `options` (its beta is ignored, its past_horizon must be
  /// unset); ignored by the other kinds.
  std::vector<double> betas = AggregationOptions{}.betas;
};

/// Per-predictor output of monte_carlo(): one row per run, one column per
/// scored step k = t_init ... n_steps - 1.
struct MonteCarloSeries {
  /// Row-major runs x steps matrix of doubles.
  using Table = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  /// First scored step (the predictor's T_init).
  std::size_t t_init = 0;
  /// Cumulative regret R_k (eq. 4) from k = t_init; for a MultiStep
  /// predictor the sum over the steps j of regret_by_step.
  Table regret;
  /// Cumulative square loss L_k (eq. 16) from k = t_init (summed over j).
  Table square_loss;
  /// MultiStep only: f + 1 tables, the cumulative regret of the step-j
  /// predictions, column k - t_init holding the sum over the targets
  /// y_{t_init + j} ... y_k.  Empty for the other kinds.
  std::vector<Table> regret_by_step;
};

/// The seed of run r: a SplitMix64 hash of (seed, r), so neighbouring runs
/// get unrelated mt19937_64 streams.
inline std::uint64_t derive_seed(std::uint64_t seed, std::uint64_t run) {
  std::uint64_t z = seed + 0x9E3779B97F4A7C15ull * (run + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

namespace detail {

// Runs per bank of a monte_carlo() chunk (whole lane blocks), and steps per
// segment of the chunk's lockstep simulation (bounds its buffers).
inline constexpr std::size_t kMonteCarloChunk = 64;
inline constexpr std::size_t kMonteCarloSegment = 256;

// One predictor of one run: the predictor (one of the four classes) and the
// ring of its last f + 1 predictions (f = 0 for the one-step and input
// and aggregated predictors: every predictor is scored as an f-step predictor).
template <typename Scalar>
struct MonteCarloSlot {
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Variant = std::variant<OnlinePredictor<Scalar>, MultiStepPredictor<Scalar>, InputPredictor<Scalar>,
                               AggregatedPredictor<Scalar>>;
  Variant predictor;
  std::size_t f = 0;
  Matrix ring;                 // (f + 1) blocks of m x (f + 1), by time k mod (f + 1)
  std::vector<double> regret;  // cumulative regret per step j
  double loss = 0;

  MonteCarloSlot(const PredictorSpec& spec, Eigen::Index m, Eigen::Index q)
      : predictor(make(spec, m, q)), f(spec.kind == PredictorKind::MultiStep ? spec.horizon : 0) {
    const Eigen::Index w = static_cast<Eigen::Index>(f + 1);
    ring.setZero(m, w * w);
    regret.assign(f + 1, 0.0);
  }
  std::size_t t_init() const {
    return std::visit([](const auto& p) { return p.t_init(); }, predictor);
  }
  // The prediction made at time k into its block of the ring; false in the warm-up.
  bool predict(std::size_t k) {
    const Eigen::Index w = static_cast<Eigen::Index>(f + 1);
    auto block = ring.middleCols(static_cast<Eigen::Index>(k % (f + 1)) * w, w);
    return std::visit(
        [&](auto& p) {
          if constexpr (PredictorTraits<std::decay_t<decltype(p)>>::kMatrixPrediction)
            return p.predict(block);
          else
            return p.predict(block.col(0));
        },
        predictor);
  }
  // The prediction of y_{made + i} made at time `made`.
  auto prediction(std::size_t made, std::size_t i) const {
    return ring.col(static_cast<Eigen::Index>((made % (f + 1)) * (f + 1) + i));
  }
  template <typename DY, typename DU>
  void update(const Eigen::MatrixBase<DY>& y, const Eigen::MatrixBase<DU>& u) {
    std::visit(
        [&](auto& p) {
          if constexpr (PredictorTraits<std::decay_t<decltype(p)>>::kInputs)
            p.update(y, u);
          else
            p.update(y);
        },
        predictor);
  }

 private:
  static Variant make(const PredictorSpec& spec, Eigen::Index m, Eigen::Index q) {
    switch (spec.kind) {
      case PredictorKind::MultiStep: return Variant(std::in_place_index<1>, m, spec.horizon, spec.options);
      case PredictorKind::Input: return Variant(std::in_place_index<2>, m, q, spec.options);
      case PredictorKind::Aggregated:
        return Variant(std::in_place_index<3>, m, AggregationOptions{spec.betas, spec.options});
      case PredictorKind::OneStep: break;
    }
    return Variant(std::in_place_index<0>, m, spec.options);
  }
};

}  // namespace detail

/// Runs options.runs independent simulations of `system` for options.n_steps
/// steps and scores each predictor against the Kalman filter.  Throws
/// std::invalid_argument for an empty predictor list, zero runs or steps,
/// invalid predictor options (for an Aggregated predictor: empty betas, a
/// beta that is not positive and finite, a past_horizon), inputs the system
/// cannot take (no B, a feedback of the wrong shape or not stabilising), an
/// Input predictor without inputs or a MultiStep predictor with them;
/// DareError if the Kalman filter does not exist.
template <typename Scalar, int N, int M, int U>
std::vector<MonteCarloSeries> monte_carlo(const LinearSystem<Scalar, N, M, U>& system,
                                          const std::vector<PredictorSpec>& predictors,
                                          const MonteCarloOptions& options) {
  if (predictors.empty()) detail::throw_invalid_argument("monte_carlo: predictors must not be empty");
  if (options.runs == 0) detail::throw_invalid_argument("monte_carlo: runs must be >= 1");
  if (options.n_steps == 0) detail::throw_invalid_argument("monte_carlo: n_steps must be >= 1");
  const Eigen::Index m = system.m(), q = system.q();
  const MonteCarloInputs& inputs = options.inputs;
  const bool with_inputs = inputs.mode != InputMode::None;
  if (with_inputs) {
    if (q < 1) detail::throw_invalid_argument("monte_carlo: inputs were asked for but the system has no B");
    if (!(inputs.excitation >= 0.0) || !std::isfinite(inputs.excitation))
      detail::throw_invalid_argument("monte_carlo: inputs.excitation must be >= 0 and finite");
  }
  // Validates the options and the model before any thread starts.
  const SteadyStateKalmanFilter<Scalar, N, M, U> kalman_proto(system);
  using Feedback = typename ClosedLoopSimulator<Scalar, N, M, U>::FeedbackMatrix;
  Feedback L;
  if (inputs.mode == InputMode::ClosedLoop) {
    try {
      ClosedLoopSimulator<Scalar, N, M, U> probe(system, inputs.feedback.template cast<Scalar>(), 0,
                                                 ClosedLoopOptions{inputs.excitation});
    } catch (const std::invalid_argument& e) {
      detail::throw_invalid_argument(std::string("monte_carlo: inputs.feedback: ") + e.what());
    }
    L = inputs.feedback.template cast<Scalar>();
  } else if (inputs.feedback.size() != 0) {
    detail::throw_invalid_argument("monte_carlo: inputs.feedback is only used with InputMode::ClosedLoop");
  }
  std::vector<MonteCarloSeries> out(predictors.size());
  std::size_t f_max = 0;
  for (std::size_t j = 0; j < predictors.size(); ++j) {
    const PredictorSpec& spec = predictors[j];
    const std::string where = "monte_carlo: predictors[" + std::to_string(j) + "]";
    if (spec.kind == PredictorKind::Input && !with_inputs)
      detail::throw_invalid_argument(where + ": an input predictor needs inputs (PredictorKind::Input with "
                                             "InputMode::None)");
    if (spec.kind == PredictorKind::MultiStep && with_inputs)
      detail::throw_invalid_argument(where + ": a multi_step predictor (PredictorKind::MultiStep) is scored without "
                                             "inputs: its oracle C A^j x^_k assumes none");
    std::optional<detail::MonteCarloSlot<Scalar>> probe;
    try {
      probe.emplace(spec, m, q);
    } catch (const std::invalid_argument& e) {
      detail::throw_invalid_argument(where + ": " + e.what());
    }
    const std::size_t t0 = std::min(probe->t_init(), options.n_steps);
    out[j].t_init = probe->t_init();
    out[j].regret.setZero(static_cast<Eigen::Index>(options.runs), static_cast<Eigen::Index>(options.n_steps - t0));
    out[j].square_loss.setZero(out[j].regret.rows(), out[j].regret.cols());
    if (spec.kind == PredictorKind::MultiStep) {
      out[j].regret_by_step.assign(spec.horizon + 1, out[j].regret);
      f_max = std::max(f_max, spec.horizon);
    }
  }

  // The one-step predictors run as banks (predictor_bank.hpp): a chunk of
  // runs is simulated in lockstep, a segment of steps at a time, and each
  // one-step predictor of the chunk is one OnlinePredictorBank over the
  // chunk's runs (stream c = run r0 + c).  The other kinds run per run, as
  // scalar predictors, in the simulation loop.  Every run still has its own
  // Simulator, seed and Kalman filter, so the data and the oracle are those
  // of a run simulated alone, and a bank stream's predictions are those of
  // an OnlinePredictor (predictor_bank.hpp): the results depend neither on
  // the threads nor on the chunks (nor on first_run's split of the runs).
  std::vector<std::size_t> banked, scalar;
  for (std::size_t j = 0; j < predictors.size(); ++j)
    (predictors[j].kind == PredictorKind::OneStep && predictors[j].options.refit == RefitSchedule::AtEpochStart
         ? banked
         : scalar)
        .push_back(j);
  unsigned threads = options.threads ? options.threads : std::max(1u, std::thread::hardware_concurrency());
  // Chunks of whole lane blocks, at most kMonteCarloChunk runs, and enough of
  // them to keep every thread busy.
  constexpr std::size_t kLanes = static_cast<std::size_t>(OnlinePredictorBank<Scalar>::kLanes);
  const std::size_t per_thread = (options.runs + threads - 1) / threads;
  const std::size_t chunk = std::clamp<std::size_t>((per_thread + kLanes - 1) / kLanes * kLanes, kLanes,
                                                    detail::kMonteCarloChunk);
  const std::size_t n_chunks = (options.runs + chunk - 1) / chunk;
  const std::size_t segment = std::min<std::size_t>(options.n_steps, detail::kMonteCarloSegment);

  auto run_chunk = [&](std::size_t ci) {
    using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
    const std::size_t r0 = ci * chunk, C = std::min(chunk, options.runs - r0);
    const Eigen::Index W = static_cast<Eigen::Index>(f_max + 1);
    // One run's simulation, Kalman oracle and scalar predictors.
    struct Run {
      std::optional<Simulator<Scalar, N, M, U>> sim;
      std::optional<ClosedLoopSimulator<Scalar, N, M, U>> loop;
      NormalGenerator input_rng;
      SteadyStateKalmanFilter<Scalar, N, M, U> kalman;
      std::vector<detail::MonteCarloSlot<Scalar>> online;
      typename LinearSystem<Scalar, N, M, U>::OutputVector y;
      typename LinearSystem<Scalar, N, M, U>::InputVector u;
      Matrix kring;  // the oracle's C A^j x^_k of the last f_max + 1 times
      Run(std::uint64_t seed, const SteadyStateKalmanFilter<Scalar, N, M, U>& proto)
          : input_rng(seed ^ 0xA0761D6478BD642Full), kalman(proto) {}
    };
    std::deque<Run> runs;
    for (std::size_t c = 0; c < C; ++c) {
      const std::uint64_t seed = derive_seed(options.seed, options.first_run + r0 + c);
      Run& run = runs.emplace_back(seed, kalman_proto);
      if (inputs.mode == InputMode::ClosedLoop)
        run.loop.emplace(system, L, seed, ClosedLoopOptions{inputs.excitation});
      else
        run.sim.emplace(system, seed, kalman_proto.error_covariance());
      run.online.reserve(scalar.size());
      for (std::size_t j : scalar) run.online.emplace_back(predictors[j], m, q);
      run.y.resize(m);
      run.u = LinearSystem<Scalar, N, M, U>::InputVector::Zero(q);
      run.kring = Matrix::Zero(m, W * W);
    }
    std::vector<OnlinePredictorBank<Scalar>> banks;
    banks.reserve(banked.size());
    for (std::size_t j : banked) banks.emplace_back(static_cast<Eigen::Index>(C), m, predictors[j].options);
    // Cumulative regret and loss of every banked predictor and run.
    std::vector<double> bank_regret(banked.size() * C, 0.0), bank_loss(banked.size() * C, 0.0);
    const Eigen::Index rows = static_cast<Eigen::Index>(segment) * m, cols = static_cast<Eigen::Index>(C);
    Matrix Yseg(rows, cols), Oseg(rows, cols), Pseg(rows, cols);  // outputs, oracle, predictions
    for (std::size_t k0 = 0; k0 < options.n_steps; k0 += segment) {
      const std::size_t K = std::min(segment, options.n_steps - k0);
      for (std::size_t c = 0; c < C; ++c) {
        Run& run = runs[c];
        const Eigen::Index row = static_cast<Eigen::Index>(r0 + c);
        auto& y = run.y;
        auto& u = run.u;
        for (std::size_t k = k0; k < k0 + K; ++k) {
          if (run.loop) {
            run.loop->step_into(y, u);
          } else if (with_inputs) {
            run.input_rng.fill(u);
            u *= static_cast<Scalar>(inputs.excitation);
            run.sim->step_into(y, u);
          } else {
            run.sim->step_into(y);
          }
          // The oracle's forecasts C A^j x^_k, j = 0 ... f_max, of this time k.
          const Eigen::Index at = static_cast<Eigen::Index>(k % (f_max + 1)) * W;
          run.kalman.predict_ahead(run.kring.middleCols(at, W));
          const Eigen::Index seg_row = static_cast<Eigen::Index>(k - k0) * m;
          Yseg.col(static_cast<Eigen::Index>(c)).segment(seg_row, m) = y;
          Oseg.col(static_cast<Eigen::Index>(c)).segment(seg_row, m) = run.kring.col(at);
          for (std::size_t jj = 0; jj < run.online.size(); ++jj) {
            auto& s = run.online[jj];
            MonteCarloSeries& res = out[scalar[jj]];
            const std::size_t t0 = res.t_init;
            if (s.predict(k)) {
              // eq. (4) and eq. (16), scored from k = T_init: every prediction
              // of y_k, made at time k - i for step i (i = 0 only, for the
              // input predictors).
              const std::size_t w = s.f + 1;
              double total = 0, loss_k = 0;
              for (std::size_t i = 0; i < w && i <= k; ++i) {
                const std::size_t made = k - i;
                if (made < t0) continue;
                const auto oracle = run.kring.col(static_cast<Eigen::Index>((made % (f_max + 1)) * (f_max + 1) + i));
                const RegretStep step = regret_step(y, s.prediction(made, i), oracle);
                s.regret[i] += step.regret;
                loss_k += step.square_loss;
              }
              for (std::size_t i = 0; i < w; ++i) total += s.regret[i];
              s.loss += loss_k;
              const Eigen::Index col = static_cast<Eigen::Index>(k - t0);
              if (!res.regret_by_step.empty())
                for (std::size_t i = 0; i < w; ++i) res.regret_by_step[i](row, col) = s.regret[i];
              res.regret(row, col) = total;
              res.square_loss(row, col) = s.loss;
            }
            s.update(y, u);
          }
          if (with_inputs)
            run.kalman.update(y, u);
          else
            run.kalman.update(y);
        }
      }
      // The banked one-step predictors over this segment, then eq. (4) and
      // eq. (16) per run, with the scalar path's operations.
      const Eigen::Index seg_rows = static_cast<Eigen::Index>(K) * m;
      for (std::size_t b = 0; b < banks.size(); ++b) {
        banks[b].predict_sequence(Yseg.topRows(seg_rows), Pseg.topRows(seg_rows), 1);
        MonteCarloSeries& res = out[banked[b]];
        const std::size_t t0 = res.t_init;
        for (std::size_t c = 0; c < C; ++c) {
          const Eigen::Index row = static_cast<Eigen::Index>(r0 + c), cc = static_cast<Eigen::Index>(c);
          double& regret = bank_regret[b * C + c];
          double& loss = bank_loss[b * C + c];
          for (std::size_t k = std::max(k0, t0); k < k0 + K; ++k) {
            const Eigen::Index seg_row = static_cast<Eigen::Index>(k - k0) * m;
            const RegretStep step = regret_step(Yseg.col(cc).segment(seg_row, m), Pseg.col(cc).segment(seg_row, m),
                                                Oseg.col(cc).segment(seg_row, m));
            regret += step.regret;
            double loss_k = 0, total = 0;
            loss_k += step.square_loss;
            total += regret;
            loss += loss_k;
            const Eigen::Index col = static_cast<Eigen::Index>(k - t0);
            res.regret(row, col) = total;
            res.square_loss(row, col) = loss;
          }
        }
      }
    }
  };

  threads = static_cast<unsigned>(std::min<std::size_t>(threads, n_chunks));
  if (threads <= 1) {
    for (std::size_t c = 0; c < n_chunks; ++c) run_chunk(c);
    return out;
  }
  // Workers take chunks from a shared counter; each run writes only its own row.
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&]() {
    for (std::size_t c; (c = next.fetch_add(1)) < n_chunks;) {
      try {
        run_chunk(c);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next = n_chunks;
      }
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(threads);
  for (unsigned i = 0; i < threads; ++i) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
  return out;
}

/// monte_carlo() with one-step predictors (Algorithm 1) only.
template <typename Scalar, int N, int M, int U>
std::vector<MonteCarloSeries> monte_carlo(const LinearSystem<Scalar, N, M, U>& system,
                                          const std::vector<OnlinePredictorOptions>& predictors,
                                          const MonteCarloOptions& options) {
  std::vector<PredictorSpec> specs;
  specs.reserve(predictors.size());
  for (const auto& o : predictors) specs.push_back(PredictorSpec{PredictorKind::OneStep, o, 0});
  return monte_carlo(system, specs, options);
}

/// monte_carlo() with a braced list of one-step predictor options (so that
/// `monte_carlo(system, {options...}, mc)`, including an empty list, keeps
/// meaning one-step predictors).
template <typename Scalar, int N, int M, int U>
std::vector<MonteCarloSeries> monte_carlo(const LinearSystem<Scalar, N, M, U>& system,
                                          std::initializer_list<OnlinePredictorOptions> predictors,
                                          const MonteCarloOptions& options) {
  return monte_carlo(system, std::vector<OnlinePredictorOptions>(predictors), options);
}

#if defined(ONLINEKF_PRECOMPILED)
// Compiled once in onlinekf::precompiled (src/monte_carlo.cpp): the
// dynamic-size double system, which the Python bindings and
// bench/paper_regret_table use.
extern template std::vector<MonteCarloSeries> monte_carlo<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>(
    const LinearSystem<double>&, const std::vector<PredictorSpec>&, const MonteCarloOptions&);
#endif

}  // namespace onlinekf
