// Allocation-free hot paths: predict(out) + update of OnlinePredictor,
// MultiStepPredictor and InputPredictor inside an epoch (Sherman-Morrison,
// square-root and Auto, m = 1 and m = 2; the cases of
// predictor_conformance.hpp), SteadyStateKalmanFilter::predict(out) /
// update(y), Simulator::step_into(y) and RegretTracker::add; after
// reserve(), AggregatedPredictor's updates (epoch starts included).
//
// Built into its own executable with EIGEN_RUNTIME_NO_MALLOC, with the two
// detectors of allocation_counters.hpp (Eigen's heap allocations, any global
// operator new), read only outside the hot loops.
// A control test checks that both detectors do fire in this build.

#ifndef EIGEN_RUNTIME_NO_MALLOC
#error "test_nomalloc.cpp must be compiled with -DEIGEN_RUNTIME_NO_MALLOC"
#endif

#include "allocation_counters.hpp"

#include <catch2/catch.hpp>

#include <onlinekf/aggregated_predictor.hpp>
#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/regret.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <cstdint>
#include <vector>

#include "../predictor_conformance.hpp"
#include "../support.hpp"

namespace {

using onlinekf::OnlinePredictor;
using onlinekf::UpdateMethod;
using onlinekf_test::InputCase;
using onlinekf_test::MultiStepCase;
using onlinekf_test::OnlineCase;
using System = onlinekf::LinearSystem<double>;

struct Allocations {
  std::size_t eigen = 0;         // forbidden Eigen heap allocations
  std::size_t operator_new = 0;  // global operator new calls
};

// Runs f with Eigen's malloc disallowed and returns what was allocated.
// f must not use Catch macros (they allocate).
template <typename F>
Allocations count_allocations(F&& f) {
  const std::size_t e0 = onlinekf_nomalloc_test::eigen_forbidden_allocations;
  const std::size_t n0 = onlinekf_nomalloc_test::operator_new_calls;
  Eigen::internal::set_is_malloc_allowed(false);
  f();
  Eigen::internal::set_is_malloc_allowed(true);
  Allocations a;
  a.eigen = onlinekf_nomalloc_test::eigen_forbidden_allocations - e0;
  a.operator_new = onlinekf_nomalloc_test::operator_new_calls - n0;
  return a;
}

struct Window {
  std::size_t begin, end, epoch;  // hot loop over k = begin ... end - 1, all in `epoch`
};

// T_init = 20, beta = 2: epoch 1 is k = 20 ... 39 (the update of y_39
// re-fits), epoch 4 is k = 160 ... 319 (T_4 = 160, p_4 = ceil(2 ln 160) = 11).
// Each hot loop covers a whole epoch: from the first prediction after a
// re-fit to the last update before the next one (the update that re-fits is
// the only one allowed to allocate).  Starting right at T_i matters: a
// std::vector that grew geometrically from its T_init reservation would
// reallocate at the first in-epoch update.
const Window kWindows[] = {{20, 39, 1}, {160, 319, 4}};

// Runs predict(out) + update over the windows with malloc disallowed and
// checks: no allocation, still in the same epoch, and the predictions equal
// those of a twin predictor driven through the allocating predict().
template <typename Case>
void check_predictor_hot_loop(const System& sys, UpdateMethod method, std::uint64_t seed,
                              UpdateMethod expected_active_in_last_window, double auto_threshold = 0.0,
                              onlinekf::RefitSchedule refit = onlinekf::RefitSchedule::AtEpochStart) {
  using Scalar = typename Case::Scalar;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  const Eigen::Index m = sys.m();
  const std::size_t N = 320;
  const onlinekf_test::Stream s = onlinekf_test::make_stream<Case>(sys, seed, N);
  onlinekf::OnlinePredictorOptions o;
  o.t_init = 20;
  o.beta = 2.0;
  o.method = method;
  o.auto_condition_threshold = auto_threshold;
  o.refit = refit;
  auto pred = Case::make(m, o);
  auto out = Case::output_for(pred);
  Vector y(m), u(Case::inputs);
  // One preallocated output per step: assigning to it does not allocate.
  typename Case::Output zero = Case::output_for(pred);
  zero.setZero();
  std::vector<typename Case::Output> got(N, zero);
  std::size_t k = 0;
  for (const Window& w : kWindows) {
    INFO(Case::name << ", method " << onlinekf::to_string(method) << ", m = " << m << ", window starting at k = "
                    << w.begin);
    for (; k < w.begin; ++k) onlinekf_test::feed<Case>(pred, s, Eigen::Index(k));
    REQUIRE(pred.epoch() == w.epoch);
    bool all_ready = true;
    const Allocations a = count_allocations([&] {
      for (; k < w.end; ++k) {
        all_ready = pred.predict(out) && all_ready;
        got[k] = out;
        y = s.Y.col(Eigen::Index(k)).template cast<Scalar>();
        u = s.U.col(Eigen::Index(k)).template cast<Scalar>();
        Case::update(pred, y, u);
      }
    });
    CHECK(a.eigen == 0);
    CHECK(a.operator_new == 0);
    REQUIRE(all_ready);
    REQUIRE(pred.n_observed() == w.end);
    REQUIRE(pred.epoch() == w.epoch);  // the loop did not cross a re-fit
    REQUIRE(pred.recoveries() == 0);
  }
  REQUIRE(pred.active_method() == expected_active_in_last_window);

  // The twin, with the allocating API, gives the same predictions bit for bit.
  auto twin = Case::make(m, o);
  for (std::size_t j = 0; j < N - 1; ++j) {
    for (const Window& w : kWindows) {
      if (j >= w.begin && j < w.end) {
        INFO("k = " << j);
        REQUIRE(onlinekf_test::same_bits(*twin.predict(), got[j]));
      }
    }
    onlinekf_test::feed<Case>(twin, s, Eigen::Index(j));
  }
}

}  // namespace

TEST_CASE("nomalloc: the allocation detectors fire in this build", "[nomalloc]") {
  // Control: without it a broken detector would make every other test pass.
  const Allocations eigen_alloc = count_allocations([] {
    Eigen::VectorXd v(64);  // a dynamic Eigen vector: one aligned_malloc
    v.setZero();
  });
  REQUIRE(eigen_alloc.eigen == 1);
  REQUIRE(eigen_alloc.operator_new == 0);  // Eigen uses malloc, not operator new

  std::vector<int> w;
  const Allocations vector_growth = count_allocations([&] { w.push_back(1); });
  REQUIRE(vector_growth.operator_new == 1);
  REQUIRE(vector_growth.eigen == 0);

  const Allocations nothing = count_allocations([] {});
  REQUIRE(nothing.eigen == 0);
  REQUIRE(nothing.operator_new == 0);
  REQUIRE(Eigen::internal::is_malloc_allowed());
}

TEMPLATE_TEST_CASE("nomalloc: predict(out) + update allocate nothing inside an epoch", "[nomalloc]",
                   OnlineCase<double>, MultiStepCase<double>, InputCase<double>) {
  using Case = TestType;
  const auto siso = onlinekf_test::stable_siso_system();
  const auto mimo = onlinekf_test::stable_mimo_system();
  SECTION("ShermanMorrison, m = 1") {
    check_predictor_hot_loop<Case>(siso, UpdateMethod::ShermanMorrison, 101, UpdateMethod::ShermanMorrison);
  }
  SECTION("SquareRoot, m = 1") {
    check_predictor_hot_loop<Case>(siso, UpdateMethod::SquareRoot, 102, UpdateMethod::SquareRoot);
  }
  SECTION("Auto on a stable system (Sherman-Morrison form), m = 1") {
    check_predictor_hot_loop<Case>(siso, UpdateMethod::Auto, 103, UpdateMethod::ShermanMorrison);
  }
  SECTION("Auto on the paper system (square-root form by epoch 4), m = 1") {
    // cond(V_bar) passes 1e6 by T_4 = 160 on this system (|y_k| grows like
    // k^{3/2}), so with that threshold Auto is on the square-root form there.
    check_predictor_hot_loop<Case>(onlinekf::paper_system<double>(), UpdateMethod::Auto, 104, UpdateMethod::SquareRoot,
                                   1e6);
  }
  SECTION("ShermanMorrison, m = 2") {
    check_predictor_hot_loop<Case>(mimo, UpdateMethod::ShermanMorrison, 105, UpdateMethod::ShermanMorrison);
  }
  SECTION("SquareRoot, m = 2") {
    check_predictor_hot_loop<Case>(mimo, UpdateMethod::SquareRoot, 106, UpdateMethod::SquareRoot);
  }
  SECTION("Auto, m = 2") {
    check_predictor_hot_loop<Case>(mimo, UpdateMethod::Auto, 107, UpdateMethod::ShermanMorrison);
  }
  // RefitSchedule::Spread: inside the epoch T = 160 the next epoch's fit
  // runs every stage (rows, both condition estimates, the choice, for
  // Sherman-Morrison the conversion to P and its rank-one replay) and the
  // history's next buffer is filled, all without allocating.
  const auto spread = onlinekf::RefitSchedule::Spread;
  SECTION("Spread, Auto (Sherman-Morrison form), m = 1") {
    check_predictor_hot_loop<Case>(siso, UpdateMethod::Auto, 108, UpdateMethod::ShermanMorrison, 0.0, spread);
  }
  SECTION("Spread, Auto (square-root form), m = 1") {
    check_predictor_hot_loop<Case>(onlinekf::paper_system<double>(), UpdateMethod::Auto, 109, UpdateMethod::SquareRoot,
                                   1e6, spread);
  }
  SECTION("Spread, ShermanMorrison, m = 2") {
    check_predictor_hot_loop<Case>(mimo, UpdateMethod::ShermanMorrison, 110, UpdateMethod::ShermanMorrison, 0.0,
                                   spread);
  }
  SECTION("Spread, SquareRoot, m = 2") {
    check_predictor_hot_loop<Case>(mimo, UpdateMethod::SquareRoot, 111, UpdateMethod::SquareRoot, 0.0, spread);
  }
}

TEMPLATE_TEST_CASE("nomalloc: after reserve(N), Spread allocates nothing in N updates, epoch starts included",
                   "[nomalloc]", OnlineCase<double>, MultiStepCase<double>, InputCase<double>) {
  // T_init = 20, beta = 2: epochs start at 20, 40, ..., 2560 < N = 3000, so
  // the run crosses the warm-up's fit and eight spread epoch starts (the
  // forms change on the paper's system with threshold 1e6).  Without
  // reserve() the epoch starts allocate: the next fit's storage and the
  // history's next buffer (the control below).
  using Case = TestType;
  const std::size_t N = 3000;
  for (const double threshold : {0.0, 1e6}) {
    const System sys = threshold > 0.0 ? onlinekf::paper_system<double>() : onlinekf_test::stable_mimo_system();
    const Eigen::Index m = sys.m();
    const onlinekf_test::Stream s = onlinekf_test::make_stream<Case>(sys, 112, N);
    onlinekf::OnlinePredictorOptions o;
    o.t_init = 20;
    o.beta = 2.0;
    o.auto_condition_threshold = threshold;
    o.refit = onlinekf::RefitSchedule::Spread;
    for (const bool reserved : {true, false}) {
      INFO(Case::name << ", threshold " << threshold << (reserved ? ", reserved" : ", not reserved"));
      auto pred = Case::make(m, o);
      if (reserved) {
        pred.reserve(N / 2);  // extended below: the fits it prepared are kept
        pred.reserve(N);
      }
      auto out = Case::output_for(pred);
      Eigen::VectorXd y(m), u(Case::inputs);
      const Allocations a = count_allocations([&] {
        for (std::size_t k = 0; k < N; ++k) {
          pred.predict(out);
          y = s.Y.col(Eigen::Index(k));
          u = s.U.col(Eigen::Index(k));
          Case::update(pred, y, u);
        }
      });
      REQUIRE(pred.epoch() == 8);
      if (reserved) {
        CHECK(a.eigen == 0);
        CHECK(a.operator_new == 0);
      } else {
        CHECK(a.eigen + a.operator_new > 0);
      }
    }
  }
}

TEST_CASE("nomalloc: Simulator::step_into and SteadyStateKalmanFilter predict(out) / update(y)", "[nomalloc]") {
  for (const System& sys : {onlinekf_test::stable_siso_system(), onlinekf_test::stable_mimo_system(),
                            onlinekf::paper_system<double>()}) {
    const Eigen::Index m = sys.m();
    INFO("m = " << m << ", n = " << sys.n());
    onlinekf::Simulator<double> sim(sys, 201);
    onlinekf::SteadyStateKalmanFilter<double> kf(sys);
    onlinekf::RegretTracker<double> tracker(m);  // record = false: nothing stored
    Eigen::VectorXd y(m), yhat(m);
    const std::size_t N = 2000;
    const Allocations a = count_allocations([&] {
      for (std::size_t k = 0; k < N; ++k) {
        sim.step_into(y);
        kf.predict(yhat);
        tracker.add(y, yhat, yhat);
        kf.update(y);
      }
    });
    CHECK(a.eigen == 0);
    CHECK(a.operator_new == 0);
    REQUIRE(sim.time() == N);
    REQUIRE(kf.n_observed() == N);
    REQUIRE(tracker.steps() == N);

    // The same run through the allocating API ends in the same state.
    onlinekf::Simulator<double> sim2(sys, 201);
    onlinekf::SteadyStateKalmanFilter<double> kf2(sys);
    for (std::size_t k = 0; k < N; ++k) kf2.update(sim2.step());
    REQUIRE(onlinekf_test::same_bits(kf.state(), kf2.state()));
    REQUIRE(onlinekf_test::same_bits(sim.state(), sim2.state()));
  }
}

TEST_CASE("nomalloc: inputs -- Simulator::step_into(y, u) and SteadyStateKalmanFilter::update(y, u)",
          "[nomalloc]") {
  // stable_siso_system() driven through B = [1; 0.5].
  const System plant = onlinekf_test::stable_siso_system();
  const System sys(plant.A(), Eigen::Vector2d(1.0, 0.5), plant.C(), plant.Q(), plant.R());
  onlinekf::Simulator<double> sim(sys, 301);
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  Eigen::VectorXd y(1), yhat(1), u(1);
  const Allocations a = count_allocations([&] {
    for (std::size_t k = 0; k < 1000; ++k) {
      u(0) = (k % 7 == 0) ? 1.0 : -0.25;
      sim.step_into(y, u);
      kf.predict(yhat);
      kf.update(y, u);
    }
  });
  CHECK(a.eigen == 0);
  CHECK(a.operator_new == 0);
  REQUIRE(kf.n_observed() == 1000);
}

TEST_CASE("nomalloc: fixed-size Simulator / SteadyStateKalmanFilter <double, 3, 1, 1>", "[nomalloc]") {
  const onlinekf::LinearSystem<double, 3, 1, 1> sys = onlinekf_test::paper_system_sized<double, 3, 1, 1>();
  onlinekf::Simulator<double, 3, 1, 1> sim(sys, 401);
  onlinekf::SteadyStateKalmanFilter<double, 3, 1, 1> kf(sys);
  Eigen::Matrix<double, 1, 1> y, yhat, u;
  const Allocations a = count_allocations([&] {
    for (std::size_t k = 0; k < 1000; ++k) {
      u(0) = 0.1;
      sim.step_into(y, u);
      kf.predict(yhat);
      kf.update(y, u);
    }
  });
  CHECK(a.eigen == 0);
  CHECK(a.operator_new == 0);
  REQUIRE(kf.n_observed() == 1000);
}

TEST_CASE("nomalloc: the whole online loop (simulate, filter, learn, score) inside epochs", "[nomalloc]") {
  // One user-level step: y_k from the simulator, both predictions, the
  // regret, both updates -- all with preallocated buffers.
  const System sys = onlinekf::paper_system<double>();
  onlinekf::Simulator<double> sim(sys, 501);
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  onlinekf::OnlinePredictorOptions o;
  o.t_init = 20;
  OnlinePredictor<double> pred(1, o);
  onlinekf::RegretTrackerOptions ro;
  ro.start = 20;
  onlinekf::RegretTracker<double> tracker(1, ro);
  Eigen::VectorXd y(1), yhat(1), ytilde(1);
  for (const Window& w : kWindows) {
    while (pred.n_observed() < w.begin) {
      sim.step_into(y);
      kf.predict(yhat);
      if (!pred.predict(ytilde)) ytilde = yhat;
      tracker.add(y, ytilde, yhat);
      kf.update(y);
      pred.update(y);
    }
    const Allocations a = count_allocations([&] {
      for (std::size_t k = w.begin; k < w.end; ++k) {
        sim.step_into(y);
        kf.predict(yhat);
        pred.predict(ytilde);
        tracker.add(y, ytilde, yhat);
        kf.update(y);
        pred.update(y);
      }
    });
    INFO("window starting at k = " << w.begin);
    CHECK(a.eigen == 0);
    CHECK(a.operator_new == 0);
    REQUIRE(pred.epoch() == w.epoch);
    REQUIRE(pred.n_observed() == w.end);
  }
  REQUIRE(std::isfinite(tracker.regret()));
}

TEST_CASE("nomalloc: after reserve(N), AggregatedPredictor allocates nothing beyond its members' batch re-fits",
          "[nomalloc]") {
  // The default betas 0.5, 1, 2, 4 with t_init unset (T_init = 2, 2, 6, 17:
  // the members start epochs at different steps, so many updates re-fit some
  // members in two phases while the others are inside an epoch) and with
  // t_init = 20 (shared epoch starts), on the paper's system.  Spread: no
  // allocation at all in N = 3000 updates, epoch starts included.
  // AtEpochStart: a batch re-fit allocates its factor and state, so the
  // updates that re-fit allocate exactly what the K members fed separately
  // (after the same reserve()) do, and the others nothing; the rollback
  // machinery adds nothing.  Without reserve() the control allocates.
  const std::size_t N = 3000;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 113, N);
  for (const bool shared : {false, true}) {
    for (const auto refit : {onlinekf::RefitSchedule::AtEpochStart, onlinekf::RefitSchedule::Spread}) {
      const bool spread = refit == onlinekf::RefitSchedule::Spread;
      for (const bool reserved : {true, false}) {
        INFO((spread ? "Spread" : "AtEpochStart") << (shared ? ", t_init = 20" : ", t_init unset")
                                                  << (reserved ? ", reserved" : ", not reserved"));
        onlinekf::AggregationOptions o;
        if (shared) o.member.t_init = 20;
        o.member.refit = refit;
        onlinekf::AggregatedPredictor<double> agg(1, o);
        std::vector<OnlinePredictor<double>> members;
        for (const double b : o.betas) {
          onlinekf::OnlinePredictorOptions mo = o.member;
          mo.beta = b;
          members.emplace_back(1, mo);
        }
        if (reserved) {
          agg.reserve(N);
          for (auto& p : members) p.reserve(N);
        }
        Eigen::VectorXd y(1), out(1);
        std::vector<unsigned char> refits(N, 0);
        Allocations in_epoch, at_refit, separate;
        for (std::size_t k = 0; k < N; ++k) {
          // Whether some member re-fits in this update (its epoch starts and
          // its history is not released).
          bool refit_now = false;
          for (std::size_t j = 0; j < agg.size(); ++j) {
            const auto& p = agg.member(j);
            const std::size_t next = p.ready() ? 2 * p.epoch_length() : p.t_init();
            refit_now = refit_now || (k + 1 == next && !p.history_released());
          }
          refits[k] = refit_now;
          y = Y.col(Eigen::Index(k));
          const Allocations a = count_allocations([&] {
            agg.predict(out);
            agg.update(y);
          });
          const Allocations b = count_allocations([&] {
            for (auto& p : members) p.update(y);
          });
          Allocations& into = refit_now ? at_refit : in_epoch;
          into.eigen += a.eigen;
          into.operator_new += a.operator_new;
          separate.eigen += b.eigen;
          separate.operator_new += b.operator_new;
        }
        REQUIRE(agg.n_observed() == N);
        REQUIRE(agg.member(3).epoch() >= 7);
        std::size_t n_refits = 0;
        for (unsigned char r : refits) n_refits += r;
        REQUIRE(n_refits >= (shared ? 8u : 20u));
        if (reserved) {
          CHECK(in_epoch.eigen == 0);
          CHECK(in_epoch.operator_new == 0);
          if (spread) {
            CHECK(at_refit.eigen == 0);
            CHECK(at_refit.operator_new == 0);
          } else {
            CHECK(at_refit.eigen > 0);
          }
          CHECK(at_refit.eigen == separate.eigen);
          CHECK(at_refit.operator_new == separate.operator_new);
        } else {
          CHECK(at_refit.eigen + at_refit.operator_new > 0);
        }
        for (std::size_t j = 0; j < agg.size(); ++j) REQUIRE(agg.member(j).serialize() == members[j].serialize());
      }
    }
  }
}
