// Allocation-free hot path of OnlinePredictorBank: predict(out) + update(Y)
// inside an epoch, for Sherman-Morrison, the square-root form and Auto with
// a mixed bank (some streams in each form), with a full and a partial block.
//
// Built into its own executable with EIGEN_RUNTIME_NO_MALLOC, with the two
// detectors of allocation_counters.hpp (a counting eigen_assert for Eigen's heap
// allocations, counting replacements of the global operator new); a control
// test checks that the detector fires.  Only the update that starts an
// epoch (the batch re-fit) may allocate.

#ifndef EIGEN_RUNTIME_NO_MALLOC
#error "test_nomalloc_bank.cpp must be compiled with -DEIGEN_RUNTIME_NO_MALLOC"
#endif

#include "allocation_counters.hpp"

#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/predictor_bank.hpp>

#include <Eigen/Dense>

#include <cstdint>
#include <vector>

#include "../support.hpp"

namespace {

using onlinekf::OnlinePredictorBank;
using onlinekf::UpdateMethod;

// Heap allocations (Eigen's or operator new) while f runs.
template <typename F>
std::size_t count_allocations(F&& f) {
  const std::size_t e0 = onlinekf_nomalloc_test::eigen_forbidden_allocations;
  const std::size_t n0 = onlinekf_nomalloc_test::operator_new_calls;
  Eigen::internal::set_is_malloc_allowed(false);
  f();
  Eigen::internal::set_is_malloc_allowed(true);
  return (onlinekf_nomalloc_test::eigen_forbidden_allocations - e0) + (onlinekf_nomalloc_test::operator_new_calls - n0);
}

}  // namespace

TEST_CASE("nomalloc bank: the detectors fire (control)") {
  CHECK(count_allocations([] { std::vector<double> v(100); (void)v; }) > 0);
}

TEST_CASE("nomalloc bank: predict(out) + update(Y) inside an epoch allocate nothing") {
  // T_init = 20, beta = 2: epoch 4 is k = 160 ... 319 (p_4 = 11).
  const auto sys = onlinekf::paper_system();
  for (const Eigen::Index S : {Eigen::Index(8), Eigen::Index(11)})
    for (const auto method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot, UpdateMethod::Auto}) {
      INFO("S = " << S << ", method " << onlinekf::to_string(method));
      onlinekf::OnlinePredictorOptions o = onlinekf_test::predictor_options(method, 20, 2.0);
      if (method == UpdateMethod::Auto) o.auto_condition_threshold = 3e6;  // a mixed bank on this system
      OnlinePredictorBank<double> bank(S, 1, o);
      std::vector<Eigen::MatrixXd> Y;
      for (Eigen::Index s = 0; s < S; ++s) Y.push_back(onlinekf_test::simulate_outputs(sys, 7 + std::uint64_t(s), 320));
      Eigen::MatrixXd Yk(1, S), out(1, S);
      auto feed = [&](Eigen::Index k) {
        for (Eigen::Index s = 0; s < S; ++s) Yk(0, s) = Y[static_cast<std::size_t>(s)](0, k);
      };
      for (Eigen::Index k = 0; k < 160; ++k) feed(k), bank.update(Yk);
      REQUIRE(bank.epoch() == 4);
      bool ready = true;
      const std::size_t n = count_allocations([&] {
        for (Eigen::Index k = 160; k < 319; ++k) {
          ready = bank.predict(out) && ready;
          feed(k);
          bank.update(Yk);
        }
      });
      CHECK(ready);
      CHECK(n == 0);
      CHECK(bank.epoch() == 4);
    }
}
