// State persistence of the predictors and the Kalman filter: a restored
// object continues bit for bit like the uninterrupted one (the reference is
// the original object itself, run on); corrupted, truncated, foreign or
// inconsistent state files are rejected with StateFormatError.
#include <catch2/catch.hpp>

#include <onlinekf/onlinekf.hpp>

#include <cstdio>
#include <string>
#include <vector>

#include "support.hpp"

namespace {

using onlinekf::StateFormatError;
using onlinekf::UpdateMethod;

Eigen::MatrixXd pers_data(const onlinekf::LinearSystem<double>& sys, Eigen::Index n, std::uint64_t seed) {
  onlinekf::Simulator<double> sim(sys, seed);
  Eigen::MatrixXd Y(n, sys.m());
  Eigen::VectorXd y(sys.m());
  for (Eigen::Index k = 0; k < n; ++k) {
    sim.step_into(y);
    Y.row(k) = y.transpose();
  }
  return Y;
}

// Runs `a` on rows [0, split), copies it through serialize/deserialize into
// b, then runs both on [split, N) and requires identical predictions.
template <typename P, typename Predict, typename Update>
void pers_check_continuation(P& a, const Eigen::MatrixXd& Y, Eigen::Index split, Predict predict, Update update) {
  for (Eigen::Index k = 0; k < split; ++k) update(a, k);
  const std::string image = a.serialize();
  P b = P::deserialize(image);
  REQUIRE(b.n_observed() == a.n_observed());
  REQUIRE(b.epoch() == a.epoch());
  REQUIRE(b.serialize() == image);  // the restored state is the saved one, byte for byte
  std::size_t compared = 0;
  for (Eigen::Index k = split; k < Y.rows(); ++k) {
    const auto pa = predict(a), pb = predict(b);
    REQUIRE(bool(pa) == bool(pb));
    if (pa) {
      REQUIRE(*pa == *pb);  // bit for bit
      ++compared;
    }
    update(a, k);
    update(b, k);
  }
  REQUIRE(b.active_method() == a.active_method());
  REQUIRE(b.recoveries() == a.recoveries());
  REQUIRE(compared > 0);
}

}  // namespace

TEST_CASE("OnlinePredictor restored mid-epoch continues bit for bit", "[persistence]") {
  const auto sys = onlinekf_test::paper_system();
  const Eigen::MatrixXd Y = pers_data(sys, 2500, 21);
  auto predict = [](const auto& p) { return p.predict(); };
  auto update = [&](auto& p, Eigen::Index k) { p.update(Y.row(k).transpose()); };
  for (UpdateMethod method : {UpdateMethod::Auto, UpdateMethod::ShermanMorrison, UpdateMethod::SquareRoot}) {
    // Warm-up, first step of an epoch (k = T_i), mid-epoch, last step of an epoch.
    for (Eigen::Index split : {Eigen::Index(3), Eigen::Index(32), Eigen::Index(777), Eigen::Index(1023)}) {
      onlinekf::OnlinePredictorOptions o;
      o.method = method;
      onlinekf::OnlinePredictor<double> a(1, o);
      INFO("method " << onlinekf::to_string(method) << ", split " << split);
      pers_check_continuation(a, Y, split, predict, update);
    }
  }
}

TEST_CASE("MultiStepPredictor, InputPredictor and float predictors round-trip", "[persistence]") {
  const onlinekf::LinearSystem<double> sys(onlinekf_test::two_output_A(), onlinekf_test::two_output_C(),
                                           onlinekf_test::two_output_Q(), onlinekf_test::two_output_R());
  const Eigen::MatrixXd Y = pers_data(sys, 900, 2);
  SECTION("MultiStepPredictor") {
    onlinekf::MultiStepPredictor<double> a(2, 3);
    pers_check_continuation(
        a, Y, 301, [](const auto& p) { return p.predict(); },
        [&](auto& p, Eigen::Index k) { p.update(Y.row(k).transpose()); });
  }
  SECTION("InputPredictor") {
    Eigen::MatrixXd U(Y.rows(), 2);
    onlinekf::NormalGenerator rng(5);
    rng.fill(U);
    onlinekf::InputPredictor<double> a(2, 2);
    pers_check_continuation(
        a, Y, 450, [](const auto& p) { return p.predict(); },
        [&](auto& p, Eigen::Index k) { p.update(Y.row(k).transpose(), U.row(k).transpose()); });
  }
  SECTION("float") {
    const Eigen::MatrixXf Yf = Y.cast<float>();
    onlinekf::OnlinePredictor<float> a(2);
    pers_check_continuation(
        a, Y, 200, [](const auto& p) { return p.predict(); },
        [&](auto& p, Eigen::Index k) { p.update(Yf.row(k).transpose()); });
    // A float file is not a double predictor's.
    const std::string image = a.serialize();
    CHECK_THROWS_WITH(onlinekf::OnlinePredictor<double>::deserialize(image), Catch::Contains("float32"));
  }
}

TEST_CASE("save() and load() go through a file", "[persistence]") {
  const auto sys = onlinekf_test::paper_system();
  const Eigen::MatrixXd Y = pers_data(sys, 100, 8);
  onlinekf::OnlinePredictor<double> a(1);
  for (Eigen::Index k = 0; k < Y.rows(); ++k) a.update(Y.row(k).transpose());
  const std::string path = "onlinekf_test_persistence_state.bin";
  a.save(path);
  const auto b = onlinekf::OnlinePredictor<double>::load(path);
  CHECK(*b.predict() == *a.predict());
  std::remove(path.c_str());
  CHECK_THROWS(onlinekf::OnlinePredictor<double>::load("/nonexistent-dir/state.bin"));
}

TEST_CASE("Corrupted and truncated state files are rejected", "[persistence]") {
  const auto sys = onlinekf_test::paper_system();
  const Eigen::MatrixXd Y = pers_data(sys, 200, 3);
  onlinekf::OnlinePredictor<double> a(1);
  for (Eigen::Index k = 0; k < Y.rows(); ++k) a.update(Y.row(k).transpose());
  const std::string image = a.serialize();
  // Every prefix is a truncated file.
  for (std::size_t n = 0; n < image.size(); ++n)
    REQUIRE_THROWS_AS(onlinekf::OnlinePredictor<double>::deserialize(image.substr(0, n)), StateFormatError);
  // Every single-byte change is caught (by the checksum at the latest).
  for (std::size_t i = 0; i < image.size(); i += 3) {
    std::string bad = image;
    bad[i] = static_cast<char>(bad[i] ^ 0x5A);
    REQUIRE_THROWS_AS(onlinekf::OnlinePredictor<double>::deserialize(bad), StateFormatError);
  }
  // Another class's file.
  CHECK_THROWS_WITH(onlinekf::MultiStepPredictor<double>::deserialize(image), Catch::Contains("OnlinePredictor"));
  // A StateFormatError is a std::invalid_argument (Python: ValueError).
  CHECK_THROWS_AS(onlinekf::OnlinePredictor<double>::deserialize("garbage"), std::invalid_argument);
}

TEST_CASE("State files with a valid checksum but an impossible state are rejected", "[persistence]") {
  // Files written field by field with StateWriter, as a hostile or buggy
  // writer would: everything valid but one field.
  const auto sys = onlinekf_test::paper_system();
  const Eigen::MatrixXd Y = pers_data(sys, 40, 3);
  onlinekf::OnlinePredictor<double> a(1);
  for (Eigen::Index k = 0; k < Y.rows(); ++k) a.update(Y.row(k).transpose());
  REQUIRE(a.epoch() == 3);  // T_init = 8: epochs at 8, 16, 32
  REQUIRE(a.active_method() == UpdateMethod::ShermanMorrison);
  const onlinekf::StateReader good(a.serialize(), "OnlinePredictor", 1);
  // Copies every record of `good`, with `edit` given the chance to replace one.
  auto rewrite = [&](const std::string& field, auto value) {
    onlinekf::StateWriter w("OnlinePredictor", 1);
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

TEST_CASE("SteadyStateKalmanFilter round-trips and rejects bad files", "[persistence]") {
  Eigen::MatrixXd B(3, 1);
  B << 0, 0, 1;
  const onlinekf::LinearSystem<double> sys(onlinekf_test::paper_A(), B, onlinekf_test::paper_C(),
                                           onlinekf_test::paper_Q(), onlinekf_test::paper_R());
  const Eigen::MatrixXd Y = pers_data(sys, 60, 4);
  onlinekf::SteadyStateKalmanFilter<double> a(sys);
  for (Eigen::Index k = 0; k < 30; ++k) a.update(Y.row(k).transpose(), Eigen::VectorXd::Constant(1, 0.1 * double(k)));
  auto b = onlinekf::SteadyStateKalmanFilter<double>::deserialize(a.serialize());
  REQUIRE(b.n_observed() == 30);
  REQUIRE(b.gain() == a.gain());
  for (Eigen::Index k = 30; k < Y.rows(); ++k) {
    REQUIRE(b.predict() == a.predict());
    a.update(Y.row(k).transpose());
    b.update(Y.row(k).transpose());
  }
  const std::string image = a.serialize();
  for (std::size_t n = 0; n < image.size(); n += 5)
    REQUIRE_THROWS_AS(onlinekf::SteadyStateKalmanFilter<double>::deserialize(image.substr(0, n)), StateFormatError);
  CHECK_THROWS_AS(onlinekf::OnlinePredictor<double>::deserialize(image), StateFormatError);
}
