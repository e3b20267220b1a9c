// The contract every predictor keeps (onlinekf/predictor.hpp, the API that
// OnlinePredictor, MultiStepPredictor and InputPredictor share), run for each
// of them in float and double (the cases of predictor_conformance.hpp):
//   * warm-up: no prediction before T_init, predict(out) returns false and
//     leaves `out` untouched;
//   * predict(out) writes what predict() returns, bit for bit;
//   * a rejected call (wrong size, NaN/Inf, beyond max_observation(), an
//     `out` of the wrong shape) throws std::invalid_argument naming the
//     argument and leaves the object unchanged, down to its serialize() image;
//   * restore: serialize/deserialize and save/load give an object that
//     continues bit for bit; truncated, corrupted and foreign images are
//     rejected with StateFormatError;
//   * float and double run the same schedule and agree to float accuracy.
// Per-class behaviour is in test_online_predictor.cpp,
// test_multi_step_predictor.cpp and test_input_predictor.cpp.
#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/serialization.hpp>

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <type_traits>
#include <vector>

#include "predictor_conformance.hpp"
#include "support.hpp"

// Every member of every predictor compiles in both Scalar types.
template class onlinekf::OnlinePredictor<float>;
template class onlinekf::OnlinePredictor<double>;
template class onlinekf::MultiStepPredictor<float>;
template class onlinekf::MultiStepPredictor<double>;
template class onlinekf::InputPredictor<float>;
template class onlinekf::InputPredictor<double>;

namespace {

using onlinekf::StateFormatError;
using onlinekf::UpdateMethod;
using onlinekf_test::InputCase;
using onlinekf_test::MultiStepCase;
using onlinekf_test::OnlineCase;
using onlinekf_test::Stream;

// A file name in the temporary directory unique to this process and `tag`
// (ctest may run the test cases of this executable in parallel).
std::string temp_state_path(const std::string& tag) {
  std::random_device rd;
  return (std::filesystem::temp_directory_path() /
          ("onlinekf_test_predictor_" + tag + "_" + std::to_string(rd()) + ".state"))
      .string();
}

template <typename Scalar>
const char* scalar_name() {
  return std::is_same<Scalar, float>::value ? "float" : "double";
}

}  // namespace

// ===========================================================================
// Warm-up
// ===========================================================================

TEMPLATE_PRODUCT_TEST_CASE("predictor: no prediction during the warm-up, predict(out) leaves out untouched",
                           "[predictor][warmup]", (OnlineCase, MultiStepCase, InputCase), (double, float)) {
  using Case = TestType;
  using Scalar = typename Case::Scalar;
  const Stream s = onlinekf_test::make_stream<Case>(onlinekf_test::stable_siso_system(), 3, 30);
  auto pred = Case::make(1, onlinekf_test::predictor_options(UpdateMethod::ShermanMorrison, 20, 2.0));
  auto out = Case::output_for(pred);
  for (Eigen::Index k = 0; k < 20; ++k) {
    INFO("k = " << k);
    REQUIRE_FALSE(pred.ready());
    REQUIRE_FALSE(pred.predict().has_value());
    out.setConstant(Scalar(12345));
    REQUIRE_FALSE(pred.predict(out));
    REQUIRE((out.array() == Scalar(12345)).all());  // untouched
    REQUIRE(pred.coefficients().size() == 0);
    onlinekf_test::feed<Case>(pred, s, k);
  }
  REQUIRE(pred.n_observed() == 20);
  REQUIRE(pred.ready());
  const auto y = pred.predict();
  REQUIRE(y.has_value());
  REQUIRE(pred.predict(out));
  REQUIRE(out == *y);
}

// ===========================================================================
// predict(out) agrees with predict()
// ===========================================================================

TEMPLATE_PRODUCT_TEST_CASE("predictor: predict(out) writes the same values as predict()", "[predictor][api]",
                           (OnlineCase, MultiStepCase, InputCase), (double, float)) {
  using Case = TestType;
  const Stream s = onlinekf_test::make_stream<Case>(onlinekf_test::stable_mimo_system(), 61, 100);
  for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
    auto pred = Case::make(2, onlinekf_test::predictor_options(method, 20, 2.0));
    auto out = Case::output_for(pred);
    for (Eigen::Index k = 0; k < s.size(); ++k) {
      INFO("method " << onlinekf::to_string(method) << ", k = " << k);
      const auto y = pred.predict();
      REQUIRE(pred.predict(out) == y.has_value());
      if (y) REQUIRE(onlinekf_test::same_bits(out, *y));
      onlinekf_test::feed<Case>(pred, s, k);
    }
  }
}

// ===========================================================================
// Rejected input changes nothing (strong exception guarantee)
// ===========================================================================

TEMPLATE_PRODUCT_TEST_CASE("predictor: a rejected update() or predict(out) leaves the state bit-identical",
                           "[predictor][exceptions]", (OnlineCase, MultiStepCase, InputCase), (double, float)) {
  using Case = TestType;
  using Scalar = typename Case::Scalar;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  for (const auto& sys : {onlinekf_test::stable_siso_system(), onlinekf_test::stable_mimo_system()}) {
    const Eigen::Index m = sys.m();
    const Stream s = onlinekf_test::make_stream<Case>(sys, 51, 170);
    for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot, UpdateMethod::Auto}) {
      auto pred = Case::make(m, onlinekf_test::predictor_options(method, 20, 2.0));
      auto twin = Case::make(m, onlinekf_test::predictor_options(method, 20, 2.0));  // never sees bad input
      // 0, 5: warm-up; 19, 39, 79: k + 1 == T_i (the update would start an
      // epoch); 25, 100: inside an epoch.
      const std::vector<Eigen::Index> probes = {0, 5, 19, 25, 39, 79, 100};
      std::size_t next = 0;
      for (Eigen::Index k = 0; k < s.size(); ++k) {
        const Vector y = s.Y.col(k).template cast<Scalar>(), u = s.U.col(k).template cast<Scalar>();
        if (next < probes.size() && probes[next] == k) {
          INFO("m = " << m << ", method " << onlinekf::to_string(method) << ", k = " << k);
          const auto before = onlinekf_test::snapshot(pred);
          for (const Vector& bad : onlinekf_test::rejected_vectors<Scalar>(y)) {
            REQUIRE_THROWS_AS(Case::update(pred, bad, u), std::invalid_argument);
            onlinekf_test::require_same(before, onlinekf_test::snapshot(pred));
          }
          if (Case::inputs > 0) {
            for (const Vector& bad : onlinekf_test::rejected_vectors<Scalar>(u)) {
              REQUIRE_THROWS_AS(Case::update(pred, y, bad), std::invalid_argument);
              onlinekf_test::require_same(before, onlinekf_test::snapshot(pred));
            }
          }
          // predict(out) with a wrong-shaped out throws too (also in warm-up).
          for (auto& wrong : Case::wrong_outputs(pred)) REQUIRE_THROWS_AS(pred.predict(wrong), std::invalid_argument);
          onlinekf_test::require_same(before, onlinekf_test::snapshot(pred));
          ++next;
        }
        Case::update(pred, y, u);
        Case::update(twin, y, u);
        // After the rejected inputs the run is exactly the undisturbed one.
        onlinekf_test::require_same(onlinekf_test::snapshot(twin), onlinekf_test::snapshot(pred));
      }
      REQUIRE(next == probes.size());
    }
  }
}

TEMPLATE_PRODUCT_TEST_CASE("predictor: error messages name the function and the argument", "[predictor][exceptions]",
                           (OnlineCase, MultiStepCase, InputCase), (double, float)) {
  using Case = TestType;
  using Scalar = typename Case::Scalar;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  using Catch::Matchers::Contains;
  const std::string who = Case::name;
  const Stream s = onlinekf_test::make_stream<Case>(onlinekf_test::stable_mimo_system(), 7, 40);
  auto pred = Case::make(2, onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0));
  // k = 0 (warm-up) and k = 30 (inside epoch 1).
  for (Eigen::Index k = 0; k <= 30; ++k) {
    if (k == 0 || k == 30) {
      INFO("k = " << k);
      const Vector y = s.Y.col(k).template cast<Scalar>(), u = s.U.col(k).template cast<Scalar>();
      const std::string image = pred.serialize();
      for (const Vector& bad : onlinekf_test::rejected_vectors<Scalar>(y))
        CHECK_THAT(onlinekf_test::invalid_argument_message([&] { Case::update(pred, bad, u); }),
                   Contains(who + "::update: y "));
      if (Case::inputs > 0) {
        for (const Vector& bad : onlinekf_test::rejected_vectors<Scalar>(u))
          CHECK_THAT(onlinekf_test::invalid_argument_message([&] { Case::update(pred, y, bad); }),
                     Contains(who + "::update: u "));
      }
      for (auto& wrong : Case::wrong_outputs(pred))
        CHECK_THAT(onlinekf_test::invalid_argument_message([&] { pred.predict(wrong); }),
                   Contains(who + "::predict: out "));
      REQUIRE(pred.serialize() == image);
    }
    onlinekf_test::feed<Case>(pred, s, k);
  }
  // m < 1 is refused by every constructor, naming m.
  CHECK_THAT(onlinekf_test::invalid_argument_message([] { Case::make(0); }), Contains(who + ": m must"));
}

TEMPLATE_PRODUCT_TEST_CASE("predictor: entries up to max_observation() are accepted, larger ones rejected",
                           "[predictor][exceptions]", (OnlineCase, MultiStepCase, InputCase), (double, float)) {
  using Case = TestType;
  using Scalar = typename Case::Scalar;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  const Scalar big = Case::Predictor::max_observation();
  // sqrt(numeric max) * 1e-6: 1.34e148 in double, 1.8e13 in float.
  REQUIRE(double(big) == Approx(std::sqrt(double(std::numeric_limits<Scalar>::max())) * 1e-6).epsilon(1e-6));
  auto pred = Case::make(1, onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0));
  const Vector u = Vector::Zero(Case::inputs);
  for (int k = 0; k < 30; ++k) Case::update(pred, Vector::Constant(1, Scalar(0.5) * Scalar(k % 5) - 1), u);
  const auto before = onlinekf_test::snapshot(pred);
  Vector y = Vector::Constant(1, std::nextafter(big, std::numeric_limits<Scalar>::infinity()));
  REQUIRE_THROWS_AS(Case::update(pred, y, u), std::invalid_argument);
  onlinekf_test::require_same(before, onlinekf_test::snapshot(pred));
  y(0) = -big;
  REQUIRE_NOTHROW(Case::update(pred, y, u));
  REQUIRE(pred.n_observed() == 31);
  REQUIRE(pred.predict()->allFinite());
  REQUIRE(pred.coefficients().allFinite());
}

// ===========================================================================
// Restore
// ===========================================================================

TEMPLATE_PRODUCT_TEST_CASE("predictor: restored by deserialize() it continues bit for bit", "[predictor][persistence]",
                           (OnlineCase, MultiStepCase, InputCase), (double, float)) {
  using Case = TestType;
  SECTION("paper system, every update method, warm-up / epoch start / mid-epoch / epoch end") {
    // In float, cond(V_bar) on this marginally stable system soon exceeds
    // 1 / eps_f and the Sherman-Morrison form recovers (re-fits) at almost
    // every step, which is slow: the float runs stop at k = 1100.
    const std::size_t N = std::is_same<typename Case::Scalar, float>::value ? 1100 : 2500;
    const Stream s = onlinekf_test::make_stream<Case>(onlinekf::paper_system<double>(), 21, N);
    for (UpdateMethod method : {UpdateMethod::Auto, UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
      for (Eigen::Index split : {Eigen::Index(3), Eigen::Index(32), Eigen::Index(777), Eigen::Index(1023)}) {
        onlinekf::OnlinePredictorOptions o;
        o.method = method;
        INFO("method " << onlinekf::to_string(method) << ", split " << split);
        onlinekf_test::check_restore_continues<Case>(Case::make(1, o), s, split);
      }
    }
  }
  SECTION("two-output system, default options") {
    const Stream s = onlinekf_test::make_stream<Case>(onlinekf_test::correlated_two_output_system(), 2, 900);
    for (Eigen::Index split : {Eigen::Index(200), Eigen::Index(301), Eigen::Index(450)}) {
      INFO("split " << split);
      onlinekf_test::check_restore_continues<Case>(Case::make(2), s, split);
    }
  }
}

TEMPLATE_PRODUCT_TEST_CASE("predictor: restored right before, at and right after every re-fit it continues bit for bit",
                           "[predictor][persistence]", (OnlineCase, MultiStepCase, InputCase), (double, float)) {
  using Case = TestType;
  // The re-fit times are read from the predictor (default T_init), not assumed.
  const Stream s = onlinekf_test::make_stream<Case>(onlinekf_test::stable_siso_system(), 23, 400);
  for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot, UpdateMethod::Auto}) {
    onlinekf::OnlinePredictorOptions o;
    o.method = method;
    INFO("method " << onlinekf::to_string(method));
    onlinekf_test::check_restore_around_refits<Case>(s, 1, o);
  }
}

TEMPLATE_TEST_CASE("predictor: a state image of one Scalar type is refused by the other", "[predictor][persistence]",
                   OnlineCase<float>, MultiStepCase<float>, InputCase<float>) {
  using Case = TestType;
  using DoubleCase = typename Case::template With<double>;
  const Stream s = onlinekf_test::make_stream<Case>(onlinekf_test::correlated_two_output_system(), 2, 900);
  auto f = Case::make(2);
  auto d = DoubleCase::make(2);
  for (Eigen::Index k = 0; k < s.size(); ++k) {
    onlinekf_test::feed<Case>(f, s, k);
    onlinekf_test::feed<DoubleCase>(d, s, k);
  }
  CHECK_THROWS_WITH(DoubleCase::Predictor::deserialize(f.serialize()), Catch::Contains("float32"));
  CHECK_THROWS_WITH(Case::Predictor::deserialize(d.serialize()), Catch::Contains("float64"));
}

TEMPLATE_PRODUCT_TEST_CASE("predictor: save() and load() go through a file", "[predictor][persistence]",
                           (OnlineCase, MultiStepCase, InputCase), (double, float)) {
  using Case = TestType;
  using Predictor = typename Case::Predictor;
  const Stream s = onlinekf_test::make_stream<Case>(onlinekf::paper_system<double>(), 8, 150);
  auto a = Case::make(1);
  for (Eigen::Index k = 0; k < 100; ++k) onlinekf_test::feed<Case>(a, s, k);
  const std::string path = temp_state_path(std::string(Case::name) + "_" + scalar_name<typename Case::Scalar>());
  a.save(path);
  auto b = Predictor::load(path);
  std::remove(path.c_str());
  CHECK(*b.predict() == *a.predict());
  CHECK(b.serialize() == a.serialize());
  for (Eigen::Index k = 100; k < s.size(); ++k) {
    onlinekf_test::feed<Case>(a, s, k);
    onlinekf_test::feed<Case>(b, s, k);
    REQUIRE(*b.predict() == *a.predict());
  }
  CHECK_THROWS(Predictor::load("/nonexistent-dir/state.bin"));
}

TEMPLATE_PRODUCT_TEST_CASE("predictor: corrupted, truncated and foreign state images are rejected",
                           "[predictor][persistence]", (OnlineCase, MultiStepCase, InputCase), (double, float)) {
  using Case = TestType;
  using Predictor = typename Case::Predictor;
  const Stream s = onlinekf_test::make_stream<Case>(onlinekf::paper_system<double>(), 3, 200);
  auto a = Case::make(1);
  for (Eigen::Index k = 0; k < s.size(); ++k) onlinekf_test::feed<Case>(a, s, k);
  const std::string image = a.serialize();
  // Every prefix is a truncated file.
  for (std::size_t n = 0; n < image.size(); ++n)
    REQUIRE_THROWS_AS(Predictor::deserialize(image.substr(0, n)), StateFormatError);
  // Every single-byte change is caught (by the checksum at the latest).
  for (std::size_t i = 0; i < image.size(); i += 3) {
    std::string bad = image;
    bad[i] = static_cast<char>(bad[i] ^ 0x5A);
    REQUIRE_THROWS_AS(Predictor::deserialize(bad), StateFormatError);
  }
  // Another class's reader names the class the file is from.
  CHECK_THROWS_WITH(Case::Other::deserialize(image), Catch::Contains(Case::name));
  // A StateFormatError is a std::invalid_argument (Python: ValueError).
  CHECK_THROWS_AS(Predictor::deserialize("garbage"), std::invalid_argument);
}

TEST_CASE("predictor: state images with a valid checksum but an impossible state are rejected",
          "[predictor][persistence]") {
  // Files written field by field with StateWriter, as a hostile or buggy
  // writer would: everything valid but one field.
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 3, 40);
  onlinekf::OnlinePredictor<double> a(1);
  for (Eigen::Index k = 0; k < Y.cols(); ++k) a.update(Y.col(k));
  REQUIRE(a.epoch() == 3);  // default T_init = 6: epochs start at 6, 12, 24
  REQUIRE(a.active_method() == UpdateMethod::ShermanMorrison);
  const onlinekf::StateReader good(a.serialize(), "OnlinePredictor", 2);
  // Copies every record of `good`, replacing the one named `field` by `value`.
  auto rewrite = [&](const std::string& field, auto value) {
    onlinekf::StateWriter w("OnlinePredictor", 2);
    for (const std::string& name : good.names()) {
      if (name == field) {
        using V = decltype(value);
        if constexpr (std::is_same_v<V, Eigen::MatrixXd>)
          w.put_array(name, value);
        else
          w.put(name, value);
        continue;
      }
      switch (good.type(name)) {
        case onlinekf::StateType::U64: w.put(name, good.get_u64(name)); break;
        case onlinekf::StateType::F64: w.put(name, good.get_f64(name)); break;
        case onlinekf::StateType::Bool: w.put(name, good.get_bool(name)); break;
        case onlinekf::StateType::String: w.put(name, good.get_string(name)); break;
        case onlinekf::StateType::F64Array: w.put_array(name, good.get_array<double>(name)); break;
        default: FAIL("unexpected record type in " << name);
      }
    }
    return w.bytes();
  };
  // Sanity: an unedited rewrite restores.
  REQUIRE_NOTHROW(onlinekf::OnlinePredictor<double>::deserialize(rewrite("", 0.0)));
  auto rejected = [&](const std::string& image, const char* needle) {
    try {
      (void)onlinekf::OnlinePredictor<double>::deserialize(image);
    } catch (const StateFormatError& e) {
      CHECK_THAT(e.what(), Catch::Contains(needle));
      return;
    }
    FAIL("accepted an impossible state (" << needle << ")");
  };
  rejected(rewrite("k", std::uint64_t(64)), "epoch");        // k beyond the epoch
  rejected(rewrite("p", std::uint64_t(2)), "epoch");         // p not the schedule's
  rejected(rewrite("epoch", std::uint64_t(70)), "epoch");    // absurd epoch
  rejected(rewrite("T", std::uint64_t(16)), "epoch");        // T not 2^{i-1} T_init
  rejected(rewrite("active", std::uint64_t(7)), "active");   // not a method
  rejected(rewrite("method", std::uint64_t(9)), "method");   // not a method
  rejected(rewrite("beta", -1.0), "beta");                   // settings are validated
  rejected(rewrite("m", std::uint64_t(0)), "m must be");
  rejected(rewrite("history", Eigen::MatrixXd(Eigen::MatrixXd::Zero(39, 1))), "history");  // k entries needed
  Eigen::MatrixXd P = good.get_array<double>("sm_P");
  P(0, 0) = std::nan("");
  rejected(rewrite("sm_P", P), "non-finite");
  rejected(rewrite("sm_P", Eigen::MatrixXd(Eigen::MatrixXd::Identity(5, 5))), "shape");
  rejected(rewrite("scalar", std::string("float16")), "scalar");
}

// ===========================================================================
// float and double
// ===========================================================================

TEMPLATE_TEST_CASE("predictor: float and double run the same schedule and agree to float accuracy",
                   "[predictor][float]", OnlineCase<double>, MultiStepCase<double>, InputCase<double>) {
  using DoubleCase = TestType;
  using FloatCase = typename DoubleCase::template With<float>;
  {
    const onlinekf::OnlinePredictorOptions o;  // beta = 2, default T_init
    const auto f = FloatCase::make(1, o);
    const auto d = DoubleCase::make(1, o);
    REQUIRE(f.t_init() == d.t_init());
    for (std::size_t T = d.t_init(); T < (std::size_t(1) << 30); T *= 2) REQUIRE(f.horizon_for(T) == d.horizon_for(T));
  }
  // The same data through both, on a stable system (cond(V_bar) below ~1e3):
  // the predictions differ by float rounding, at most 1.4e-6 relative when
  // measured (float eps = 1.2e-7); the bound leaves a factor 70.
  const Stream s = onlinekf_test::make_stream<DoubleCase>(onlinekf_test::stable_mimo_system(), 17, 400);
  for (UpdateMethod method : {UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot, UpdateMethod::Auto}) {
    const auto o = onlinekf_test::predictor_options(method, 20, 2.0);
    auto f = FloatCase::make(2, o);
    auto d = DoubleCase::make(2, o);
    double worst = 0;
    for (Eigen::Index k = 0; k < s.size(); ++k) {
      INFO("method " << onlinekf::to_string(method) << ", k = " << k);
      REQUIRE(f.epoch() == d.epoch());
      REQUIRE(f.past_horizon() == d.past_horizon());
      const auto pf = f.predict();
      const auto pd = d.predict();
      REQUIRE(pf.has_value() == pd.has_value());
      if (pd) {
        REQUIRE(pf->allFinite());
        const Eigen::MatrixXd diff = pf->template cast<double>() - *pd;
        worst = std::max(worst, diff.cwiseAbs().maxCoeff() / (1.0 + pd->cwiseAbs().maxCoeff()));
      }
      onlinekf_test::feed<FloatCase>(f, s, k);
      onlinekf_test::feed<DoubleCase>(d, s, k);
    }
    INFO("method " << onlinekf::to_string(method) << ": worst relative difference " << worst);
    CHECK(worst < 1e-4);
  }
}
