// Tests of detail/epoch_regression.hpp and detail/epoch_schedule.hpp beyond
// the predictors' shared contract: the max_past_horizon cap, the end of the
// re-fits once p is final, the released history (bounded state image), the
// version-1 state files, and the spread re-fit.  References: an exact ridge
// solve by column-pivoting QR (Eigen, a different algorithm from the
// library's), the re-fitting Sherman-Morrison predictor, and closed forms of
// the schedule.
#include <catch2/catch.hpp>

#include <onlinekf/detail/ridge_refit.hpp>
#include <onlinekf/input_predictor.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/random.hpp>

#include <Eigen/Dense>

#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "../reference.hpp"
#include "../support.hpp"

namespace {

using onlinekf::OnlinePredictorOptions;
using onlinekf::RefitSchedule;
using onlinekf::UpdateMethod;
using Online = onlinekf::OnlinePredictor<double>;

// predictor_options(method, t_init, beta = 2) with the spread re-fit: the
// settings of the spread re-fit's test cases.
OnlinePredictorOptions spread_options(UpdateMethod method, std::size_t t_init) {
  OnlinePredictorOptions o = onlinekf_test::predictor_options(method, t_init, 2.0);
  o.refit = RefitSchedule::Spread;
  return o;
}

// The one-step prediction of y_k by the ridge fit (eq. 10) of y_t on
// Z_t = [y_{t-p}; ...; y_{t-1}] over t = p ... k - 1, solved by
// column-pivoting QR of the stacked [sqrt(lambda) I; Z^T] against [0; Y^T].
Eigen::VectorXd exact_prediction(const Eigen::MatrixXd& Y, std::size_t k, std::size_t p, double lambda) {
  const Eigen::Index m = Y.rows(), d = static_cast<Eigen::Index>(p) * m;
  const Eigen::Index n = static_cast<Eigen::Index>(k - p);
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(d + n, d), B = Eigen::MatrixXd::Zero(d + n, m);
  A.topRows(d).diagonal().setConstant(std::sqrt(lambda));
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Index t = static_cast<Eigen::Index>(p) + i;
    for (Eigen::Index j = 0; j < static_cast<Eigen::Index>(p); ++j)
      A.block(d + i, j * m, 1, m) = Y.col(t - static_cast<Eigen::Index>(p) + j).transpose();
    B.row(d + i) = Y.col(t).transpose();
  }
  const Eigen::MatrixXd Gt = A.colPivHouseholderQr().solve(B);  // d x m
  Eigen::VectorXd z(d);
  for (Eigen::Index j = 0; j < static_cast<Eigen::Index>(p); ++j)
    z.segment(j * m, m) = Y.col(static_cast<Eigen::Index>(k) - static_cast<Eigen::Index>(p) + j);
  return Gt.transpose() * z;
}

double relative_gap(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return (a - b).norm() / std::max(1e-300, b.norm());
}

// Copies every record of `image` into a new image of payload version
// `version`, leaving out `drop` and replacing the u64 records in `u64`:
// what a writer of that version wrote, or a tampered file.
std::string rewrite(const std::string& image, const char* kind, std::uint32_t version,
                    const std::set<std::string>& drop, const std::map<std::string, std::uint64_t>& u64 = {}) {
  using onlinekf::StateType;
  const onlinekf::StateReader r(image, kind, 2);
  onlinekf::StateWriter w(kind, version);
  for (const std::string& name : r.names()) {
    if (drop.count(name)) continue;
    switch (r.type(name)) {
      case StateType::U64: w.put(name, u64.count(name) ? u64.at(name) : r.get_u64(name)); break;
      case StateType::F64: w.put(name, r.get_f64(name)); break;
      case StateType::Bool: w.put(name, r.get_bool(name)); break;
      case StateType::String: w.put(name, r.get_string(name)); break;
      case StateType::F64Array: w.put_array(name, r.get_array<double>(name)); break;
      default: FAIL("unexpected record type in " << name);
    }
  }
  return w.bytes();
}

const std::set<std::string> kVersion2Records = {"has_max_past_horizon", "max_past_horizon", "refit", "history_begin",
                                                "steady", "spread_active"};

}  // namespace

TEST_CASE("max_past_horizon caps the beta ln T schedule and ends the re-fits", "[epoch_regression]") {
  OnlinePredictorOptions o = onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0);
  o.max_past_horizon = 10;
  Online pred(1, o);
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 3, 1300);
  for (Eigen::Index k = 0; k < Y.cols(); ++k) {
    pred.update(Y.col(k));
    if (!pred.ready()) continue;
    // p_i = min(max(1, ceil(2 ln T_i)), 10): 6, 8, 9, 10, 10, ... for T_i = 20, 40, 80, 160, ...
    const double T = static_cast<double>(pred.epoch_length());
    const std::size_t expected = std::min<std::size_t>(10, static_cast<std::size_t>(std::ceil(2.0 * std::log(T))));
    REQUIRE(pred.past_horizon() == expected);
    // Released from the first epoch with p = 10 (T = 160) on, never before.
    REQUIRE(pred.history_released() == (pred.epoch_length() >= 160));
    if (pred.history_released()) REQUIRE(pred.active_method() == UpdateMethod::SquareRoot);
  }
  REQUIRE(pred.epoch() == 7);  // T_7 = 1280 <= 1300 < 2560
}

TEST_CASE("max_past_horizon is validated", "[epoch_regression]") {
  OnlinePredictorOptions o;
  o.max_past_horizon = 0;
  REQUIRE_THROWS_WITH(Online(1, o), Catch::Contains("max_past_horizon must be >= 1"));
  o.max_past_horizon = 3;
  o.past_horizon = 2;
  REQUIRE_THROWS_WITH(Online(1, o), Catch::Contains("not both"));
  o.past_horizon.reset();
  o.max_past_horizon = 1;  // p = 1 from the first epoch on: valid
  REQUIRE(Online(1, o).horizon_for(1000) == 1);
}

TEST_CASE("released history: predictions equal the exact ridge fit and the re-fitting predictor",
          "[epoch_regression]") {
  struct Case {
    const char* name;
    bool constant;
    Eigen::MatrixXd Y;
  };
  const std::vector<Case> cases = {
      {"past_horizon = 4, m = 1", true, onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 5, 2600)},
      {"max_past_horizon = 7, m = 2", false,
       onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 6, 2600)}};
  for (const Case& c : cases) {
    SECTION(c.name) {
      OnlinePredictorOptions o = onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0);
      if (c.constant)
        o.past_horizon = 4;
      else
        o.max_past_horizon = 7;
      OnlinePredictorOptions sm_options = o;
      sm_options.method = UpdateMethod::ShermanMorrison;  // re-fits every epoch, keeps the history
      Online pred(c.Y.rows(), o), refitting(c.Y.rows(), sm_options);
      const std::set<std::size_t> checks = {20, 100, 159, 160, 161, 639, 640, 641, 1500, 2559, 2560, 2599};
      double worst_exact = 0, worst_refit = 0;
      for (Eigen::Index k = 0; k < c.Y.cols(); ++k) {
        const std::size_t n = static_cast<std::size_t>(k);
        if (pred.ready()) {
          const Eigen::VectorXd a = *pred.predict(), b = *refitting.predict();
          worst_refit = std::max(worst_refit, relative_gap(a, b));
          if (checks.count(n)) worst_exact = std::max(worst_exact, relative_gap(a, exact_prediction(c.Y, n, pred.past_horizon(), 1.0)));
        }
        pred.update(c.Y.col(k));
        refitting.update(c.Y.col(k));
      }
      REQUIRE(pred.history_released());
      REQUIRE_FALSE(refitting.history_released());
      // The nearest wrong answer, a fit that lost or repeated a sample, is
      // off by ~1/k ~ 1e-4 relative here.
      CHECK(worst_exact < 1e-9);
      CHECK(worst_refit < 1e-9);
      // Bounded window: at most window capacity records are stored.
      const std::size_t p = pred.past_horizon();
      REQUIRE(pred.history().size() <= (2 * (p + 1) + 64) * static_cast<std::size_t>(c.Y.rows()));
      REQUIRE(pred.history_begin() + pred.history().size() / static_cast<std::size_t>(c.Y.rows()) == pred.n_observed());
    }
  }
}

TEST_CASE("released history with f-step targets and inputs matches the re-fitting predictor", "[epoch_regression]") {
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 8, 1400);
  const Eigen::MatrixXd U = onlinekf_test::normal_inputs(1, 1400, 9);
  OnlinePredictorOptions o = onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0);
  o.past_horizon = 3;
  OnlinePredictorOptions sm = o;
  sm.method = UpdateMethod::ShermanMorrison;
  onlinekf::MultiStepPredictor<double> ms(1, 2, o), ms_ref(1, 2, sm);
  onlinekf::InputPredictor<double> in(1, 1, o), in_ref(1, 1, sm);
  double worst = 0;
  for (Eigen::Index k = 0; k < Y.cols(); ++k) {
    if (ms.ready()) {
      const Eigen::MatrixXd a = *ms.predict(), b = *ms_ref.predict();
      worst = std::max(worst, (a - b).norm() / b.norm());
      worst = std::max(worst, relative_gap(*in.predict(), *in_ref.predict()));
    }
    ms.update(Y.col(k));
    ms_ref.update(Y.col(k));
    in.update(Y.col(k), U.col(k));
    in_ref.update(Y.col(k), U.col(k));
  }
  REQUIRE(ms.history_released());
  REQUIRE(in.history_released());
  REQUIRE(ms.history().size() <= 2 * (3 + 2 + 1) + 64);
  REQUIRE(in.history().size() <= (2 * (3 + 1) + 64) * 2);
  CHECK(worst < 1e-9);
}

TEST_CASE("released history: the serialize() image stops growing and restores bit for bit", "[epoch_regression]") {
  OnlinePredictorOptions o = onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0);
  o.past_horizon = 4;
  OnlinePredictorOptions sm = o;
  sm.method = UpdateMethod::ShermanMorrison;
  Online pred(1, o), keeping(1, sm);
  const std::size_t N = 1 << 15;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 10, N);
  std::size_t smallest = SIZE_MAX, largest = 0, keeping_at_1k = 0;
  std::string mid;
  for (std::size_t k = 0; k < N; ++k) {
    pred.update(Y.col(static_cast<Eigen::Index>(k)));
    keeping.update(Y.col(static_cast<Eigen::Index>(k)));
    if (k >= 1000) {
      const std::size_t size = pred.serialize().size();
      smallest = std::min(smallest, size);
      largest = std::max(largest, size);
    }
    if (k == 1000) keeping_at_1k = keeping.serialize().size();
    if (k == N / 2) mid = pred.serialize();
  }
  // The image varies only with the window fill (at most its capacity,
  // (2 (p + 1) + 64) records of 8 bytes); the full history grows by 8 bytes a step.
  REQUIRE(largest - smallest <= (2 * (4 + 1) + 64) * 8);
  REQUIRE(keeping.serialize().size() >= keeping_at_1k + 8 * (N - 1001));
  REQUIRE(largest < keeping_at_1k);
  // Restored mid-run, it continues bit for bit.
  Online restored = Online::deserialize(mid);
  Online again = Online::deserialize(mid);
  for (std::size_t k = N / 2 + 1; k < N; ++k) again.update(Y.col(static_cast<Eigen::Index>(k)));
  REQUIRE(again.serialize() == pred.serialize());
  REQUIRE(restored.history_released());
}

TEST_CASE("version-1 state files still load", "[epoch_regression]") {
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 12, 1500);
  SECTION("beta ln T schedule: continues bit for bit") {
    Online pred(1, onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0));
    for (Eigen::Index k = 0; k < 500; ++k) pred.update(Y.col(k));
    const std::string v1 = rewrite(pred.serialize(), "OnlinePredictor", 1, kVersion2Records);
    REQUIRE(onlinekf::StateReader(v1, "OnlinePredictor", 2).payload_version() == 1);
    Online restored = Online::deserialize(v1);
    for (Eigen::Index k = 500; k < Y.cols(); ++k) {
      REQUIRE(onlinekf_test::same_bits(*restored.predict(), *pred.predict()));
      pred.update(Y.col(k));
      restored.update(Y.col(k));
    }
  }
  SECTION("constant past_horizon with Auto in Sherman-Morrison form (what version 1 wrote)") {
    // Version 1 kept the whole history and re-fitted every epoch; an explicit
    // ShermanMorrison predictor still does, so its image relabelled as Auto
    // is the version-1 image of an Auto predictor that chose that form.
    OnlinePredictorOptions o = onlinekf_test::predictor_options(UpdateMethod::ShermanMorrison, 20, 2.0);
    o.past_horizon = 4;
    Online sm(1, o);
    for (Eigen::Index k = 0; k < 500; ++k) sm.update(Y.col(k));
    const std::string v1 = rewrite(sm.serialize(), "OnlinePredictor", 1, kVersion2Records, {{"method", 0}});
    Online restored = Online::deserialize(v1);
    REQUIRE(restored.options().method == UpdateMethod::Auto);
    REQUIRE_FALSE(restored.history_released());
    double worst = 0;
    for (Eigen::Index k = 500; k < Y.cols(); ++k) {
      worst = std::max(worst, relative_gap(*restored.predict(), *sm.predict()));
      sm.update(Y.col(k));
      restored.update(Y.col(k));
    }
    // The next epoch start (T = 640) was its last re-fit.
    REQUIRE(restored.history_released());
    REQUIRE(restored.active_method() == UpdateMethod::SquareRoot);
    CHECK(worst < 1e-9);
  }
}

TEST_CASE("state files with an inconsistent released history are rejected", "[epoch_regression]") {
  OnlinePredictorOptions o = onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0);
  o.past_horizon = 4;
  Online pred(1, o);
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf_test::stable_siso_system(), 13, 300);
  for (Eigen::Index k = 0; k < Y.cols(); ++k) pred.update(Y.col(k));
  const std::string image = pred.serialize();
  const std::uint64_t begin = pred.history_begin();
  // Start moved without moving the data: the history has the wrong length.
  REQUIRE_THROWS_AS(Online::deserialize(rewrite(image, "OnlinePredictor", 2, {}, {{"history_begin", begin + 1}})),
                    onlinekf::StateFormatError);
  // Too few records for the next regressor.
  REQUIRE_THROWS_AS(Online::deserialize(rewrite(image, "OnlinePredictor", 2, {}, {{"history_begin", 297}})),
                    onlinekf::StateFormatError);
  // A released history in the Sherman-Morrison form's place is unreachable.
  REQUIRE_THROWS_AS(Online::deserialize(rewrite(image, "OnlinePredictor", 2, {}, {{"method", 1}})),
                    onlinekf::StateFormatError);
  REQUIRE_NOTHROW(Online::deserialize(rewrite(image, "OnlinePredictor", 2, {})));
}

TEST_CASE("spread re-fit: predictions equal the re-fit at the epoch start", "[epoch_regression][spread]") {
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 14, 5200);
  const Eigen::MatrixXd U = onlinekf_test::normal_inputs(1, 5200, 15);
  for (UpdateMethod method : {UpdateMethod::Auto, UpdateMethod::SquareRoot, UpdateMethod::ShermanMorrison}) {
    for (bool capped : {false, true}) {
      OnlinePredictorOptions o = onlinekf_test::predictor_options(method, 20, 2.0);
      if (capped) o.max_past_horizon = 9;  // final from T = 160: its last re-fit is spread too
      OnlinePredictorOptions s = o;
      s.refit = RefitSchedule::Spread;
      Online a(2, o), b(2, s);
      onlinekf::MultiStepPredictor<double> ma(2, 2, o), mb(2, 2, s);
      onlinekf::InputPredictor<double> ia(2, 1, o), ib(2, 1, s);
      double worst = 0;
      for (Eigen::Index k = 0; k < Y.cols(); ++k) {
        if (a.ready()) {
          worst = std::max(worst, relative_gap(*b.predict(), *a.predict()));
          const Eigen::MatrixXd pa = *ma.predict(), pb = *mb.predict();
          worst = std::max(worst, (pb - pa).norm() / pa.norm());
          worst = std::max(worst, relative_gap(*ib.predict(), *ia.predict()));
          REQUIRE(b.active_method() == a.active_method());
          REQUIRE(b.past_horizon() == a.past_horizon());
        }
        a.update(Y.col(k));
        b.update(Y.col(k));
        ma.update(Y.col(k));
        mb.update(Y.col(k));
        ia.update(Y.col(k), U.col(k));
        ib.update(Y.col(k), U.col(k));
      }
      INFO(onlinekf::to_string(method) << (capped ? ", capped" : ""));
      REQUIRE(b.epoch() == 9);  // T_9 = 5120 <= 5200
      REQUIRE(b.history_released() == (capped && method != UpdateMethod::ShermanMorrison));
      CHECK(worst < 1e-9);
    }
  }
}

TEST_CASE("spread re-fit: a state saved mid-epoch continues bit for bit", "[epoch_regression][spread]") {
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 16, 2600);
  OnlinePredictorOptions o = spread_options(UpdateMethod::Auto, 20);
  Online pred(1, o);
  for (Eigen::Index k = 0; k < 700; ++k) pred.update(Y.col(k));  // epoch T = 640: backlog half done
  Online restored = Online::deserialize(pred.serialize());
  REQUIRE(restored.options().refit == RefitSchedule::Spread);
  for (Eigen::Index k = 700; k < Y.cols(); ++k) {
    pred.update(Y.col(k));
    restored.update(Y.col(k));
  }
  REQUIRE(restored.serialize() == pred.serialize());
  // The saved spread factor is checked: a wrong cursor is rejected.
  REQUIRE_THROWS_AS(Online::deserialize(rewrite(pred.serialize(), "OnlinePredictor", 2, {}, {{"spread_cursor", 5000}})),
                    onlinekf::StateFormatError);
}

namespace {

// The spread stage recorded in a state image (0 = init, 1 = rows ... 7 =
// ready; -1: no spread fit in progress; a file without the record: rows).
int spread_stage(const std::string& image, const char* kind) {
  const onlinekf::StateReader r(image, kind, 2);
  if (!r.get_bool("spread_active")) return -1;
  return r.has("spread_stage") ? static_cast<int>(r.get_u64("spread_stage")) : 1;
}

// Saves `pred` after every update of k = begin ... end - 1, restores each
// image into a fresh predictor and runs it to the end of Y next to the
// uninterrupted one: every prediction and the final image must be the same
// bits.  Returns the set of spread stages the images were saved in.
template <typename Predictor, typename Feed>
std::set<int> check_restore_every_step(Predictor& pred, const char* kind, std::size_t N, std::size_t begin,
                                       std::size_t end, Feed feed) {
  std::vector<std::string> images;
  std::vector<Eigen::MatrixXd> predictions(N);
  for (std::size_t k = 0; k < N; ++k) {
    if (pred.ready()) predictions[k] = Eigen::MatrixXd(*pred.predict());
    feed(pred, k);
    if (k >= begin && k < end) images.push_back(pred.serialize());
  }
  const std::string final_image = pred.serialize();
  std::set<int> stages;
  for (std::size_t i = 0; i < images.size(); ++i) {
    stages.insert(spread_stage(images[i], kind));
    Predictor restored = Predictor::deserialize(images[i]);
    INFO("saved after the update of k = " << begin + i);
    REQUIRE(restored.serialize() == images[i]);
    for (std::size_t k = begin + i + 1; k < N; ++k) {
      // (In the warm-up neither predicts: predictions[k] is empty.)
      if (restored.ready() != (predictions[k].size() != 0)) FAIL("readiness at k = " << k << " differs");
      if (restored.ready() && !onlinekf_test::same_bits(Eigen::MatrixXd(*restored.predict()), predictions[k]))
        FAIL("prediction of k = " << k << " differs");
      feed(restored, k);
    }
    if (restored.serialize() != final_image) FAIL("final state differs");
  }
  return stages;
}

}  // namespace

TEST_CASE("spread re-fit: a state saved after any update across an epoch start continues bit for bit",
          "[epoch_regression][spread]") {
  // T = 320 ... 639 builds the fit of T' = 640 (p' = ceil(2 ln 640) = 13):
  // its backlog is absorbed near k = 480, then the condition estimates, the
  // choice, the conversion to P and its replay run until the epoch start;
  // saving after every update of k = 440 ... 659 covers every stage and the
  // start of the next epoch's fit (its storage initialised a page per
  // update, then its rows).
  const std::size_t N = 700, begin = 440, end = 660;
  SECTION("stable two-output system, Auto (Sherman-Morrison chosen)") {
    const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 21, N);
    OnlinePredictorOptions o = spread_options(UpdateMethod::Auto, 20);
    Online pred(2, o);
    const std::set<int> stages = check_restore_every_step(
        pred, "OnlinePredictor", N, begin, end, [&](Online& p, std::size_t k) { p.update(Y.col(Eigen::Index(k))); });
    REQUIRE(pred.active_method() == UpdateMethod::ShermanMorrison);
    for (int stage = 0; stage <= 7; ++stage) {
      INFO("stage " << stage);
      CHECK(stages.count(stage) == 1);
    }
  }
  SECTION("paper's system, Auto with threshold 1e6 (square-root form chosen)") {
    const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 22, N);
    OnlinePredictorOptions o = spread_options(UpdateMethod::Auto, 20);
    o.auto_condition_threshold = 1e6;
    Online pred(1, o);
    const std::set<int> stages = check_restore_every_step(
        pred, "OnlinePredictor", N, begin, end, [&](Online& p, std::size_t k) { p.update(Y.col(Eigen::Index(k))); });
    REQUIRE(pred.active_method() == UpdateMethod::SquareRoot);
    for (int stage : {0, 1, 2, 3, 4, 7}) {
      INFO("stage " << stage);
      CHECK(stages.count(stage) == 1);
    }
    CHECK(stages.count(5) == 0);  // no conversion to P when the square-root form is chosen
  }
  SECTION("f-step predictor (f = 2), explicit Sherman-Morrison") {
    const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 23, N);
    OnlinePredictorOptions o = spread_options(UpdateMethod::ShermanMorrison, 20);
    onlinekf::MultiStepPredictor<double> pred(2, 2, o);
    const std::set<int> stages =
        check_restore_every_step(pred, "MultiStepPredictor", N, begin, end,
                                 [&](onlinekf::MultiStepPredictor<double>& p, std::size_t k) { p.update(Y.col(Eigen::Index(k))); });
    for (int stage : {0, 1, 3, 4, 5, 6, 7}) {
      INFO("stage " << stage);
      CHECK(stages.count(stage) == 1);
    }
    CHECK(stages.count(2) == 0);  // no first-half estimate without Auto
  }
}

TEST_CASE("spread re-fit: the update that absorbs the last backlog rows leaves the stages to the next update",
          "[epoch_regression][spread]") {
  // T = 320 ... 639 builds the fit of T' = 640: its backlog (the stored rows
  // t = p' ... 319) goes in three rows an update, so the update that catches
  // up adds two or three rows.  That update must not also start Auto's
  // first-half estimate (the stage after the rows): it would be the largest
  // step of the epoch.  The next update, with its one new row, starts it.
  const std::size_t N = 560;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 21, N);
  OnlinePredictorOptions o = spread_options(UpdateMethod::Auto, 20);
  Online pred(2, o);
  std::size_t prev_cursor = 0, caught_up_at = 0;
  int caught_up_rows = 0;
  std::vector<int> stage(N, -1);
  for (std::size_t k = 0; k < N; ++k) {
    pred.update(Y.col(Eigen::Index(k)));
    if (k < 400) continue;
    const std::string image = pred.serialize();
    stage[k] = spread_stage(image, "OnlinePredictor");
    const onlinekf::StateReader r(image, "OnlinePredictor", 2);
    const std::size_t cursor = r.get_bool("spread_active") ? r.get_u64("spread_cursor") : 0;
    // Caught up: every complete sample t <= k is in (cursor = k + 1).
    if (caught_up_at == 0 && k > 400 && cursor == k + 1) {
      caught_up_at = k;
      caught_up_rows = static_cast<int>(cursor - prev_cursor);
    }
    prev_cursor = cursor;
  }
  INFO("caught up in the update of k = " << caught_up_at << " with " << caught_up_rows << " rows");
  REQUIRE(caught_up_at > 400);
  REQUIRE(caught_up_at + 1 < N);
  REQUIRE(caught_up_rows >= 2);
  CHECK(stage[caught_up_at] == 1);      // still the rows
  CHECK(stage[caught_up_at + 1] == 2);  // then Auto's first-half estimate
}

TEST_CASE("spread re-fit: the first epoch's fit is built during the warm-up, and a state saved there continues bit "
          "for bit",
          "[epoch_regression][spread]") {
  // T_init = 80, beta = 2: p_1 = ceil(2 ln 80) = 9, samples t = 9 ... 79.
  // Saving after every update of k = 0 ... 99 covers the warm-up's stages
  // (storage, rows from the first complete sample on, Auto's two estimates,
  // the conversion, the replay) and the first epoch start.
  const std::size_t N = 160;
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::stable_two_output_system<double>(), 25, N);
  OnlinePredictorOptions o = spread_options(UpdateMethod::Auto, 80);
  Online pred(2, o);
  const std::set<int> stages = check_restore_every_step(
      pred, "OnlinePredictor", N, 0, 100, [&](Online& p, std::size_t k) { p.update(Y.col(Eigen::Index(k))); });
  // A fit in progress from the first update (stage 0 = init ... 7 = ready),
  // and every stage of the Sherman-Morrison path in the warm-up.
  CHECK(stages.count(-1) == 0);
  for (int stage = 0; stage <= 7; ++stage) {
    INFO("stage " << stage);
    CHECK(stages.count(stage) == 1);
  }
  REQUIRE(pred.active_method() == UpdateMethod::ShermanMorrison);
}

TEST_CASE("reserve(): the same results, and a clear error for an impossible size", "[epoch_regression][spread]") {
  const std::size_t N = 1400;  // epochs start at 20, 40, ..., 1280
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 26, N);
  for (RefitSchedule schedule : {RefitSchedule::AtEpochStart, RefitSchedule::Spread}) {
    for (std::size_t at : {std::size_t(0), std::size_t(333)}) {
      OnlinePredictorOptions o = onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0);
      o.refit = schedule;
      o.auto_condition_threshold = 1e8;  // the form changes within the run
      Online a(1, o), b(1, o);
      for (std::size_t k = 0; k < N; ++k) {
        if (k == at) {
          b.reserve(500);   // then extended: the fits already prepared are kept
          b.reserve(1000);  // covers the epochs up to 640 ... 1279
        }
        if (a.ready()) REQUIRE(onlinekf_test::same_bits(*a.predict(), *b.predict()));
        a.update(Y.col(Eigen::Index(k)));
        b.update(Y.col(Eigen::Index(k)));
        if (k % 97 == 0) REQUIRE(a.serialize() == b.serialize());
      }
      REQUIRE(a.serialize() == b.serialize());
      REQUIRE(a.epoch() == 7);
      // Beyond the largest history: rejected, nothing changed.
      const std::string before = b.serialize();
      REQUIRE_THROWS_WITH(b.reserve(std::numeric_limits<std::size_t>::max() / 2),
                          Catch::Matchers::StartsWith("OnlinePredictor::reserve: steps = ") &&
                              Catch::Matchers::Contains("is too large"));
      REQUIRE_THROWS_AS(b.reserve(std::numeric_limits<std::size_t>::max()), std::invalid_argument);
      REQUIRE(b.serialize() == before);
    }
  }
}

TEST_CASE("spread re-fit: on the paper's system the forms and predictions agree with AtEpochStart",
          "[epoch_regression][spread]") {
  // Auto's choice under Spread is made on the factor up to L ~ 100 samples
  // before the epoch start (see SpreadFit); with the default threshold and
  // with thresholds that make the switch to the square-root form fall in
  // other epochs, it must still pick the form AtEpochStart picks, and the
  // predictions agree far inside the README's accuracy of the update forms
  // against an exact solve (<= 1e-3 sqrt(R_bar)).
  const std::size_t N = 21000;  // epochs to T_11 = 20480
  const Eigen::MatrixXd Y = onlinekf_test::simulate_outputs(onlinekf::paper_system<double>(), 24, N);
  for (double threshold : {0.0, 1e8, 1e10, 1e12}) {
    OnlinePredictorOptions o = onlinekf_test::predictor_options(UpdateMethod::Auto, 20, 2.0);
    o.auto_condition_threshold = threshold;
    OnlinePredictorOptions s = o;
    s.refit = RefitSchedule::Spread;
    Online a(1, o), b(1, s);
    double worst = 0;
    std::string forms;
    for (Eigen::Index k = 0; k < Y.cols(); ++k) {
      if (a.ready()) {
        worst = std::max(worst, relative_gap(*b.predict(), *a.predict()));
        INFO("threshold " << threshold << ", k = " << k);
        REQUIRE(b.active_method() == a.active_method());
      }
      const std::size_t epoch = a.epoch();
      a.update(Y.col(k));
      b.update(Y.col(k));
      if (a.epoch() != epoch) forms += a.active_method() == UpdateMethod::ShermanMorrison ? 'S' : 'R';
    }
    INFO("threshold " << threshold << ": forms by epoch " << forms);
    CHECK(forms.find('S') != std::string::npos);
    CHECK(forms.find('R') != std::string::npos);  // the switch happens in this run
    CHECK(worst < 1e-6);
  }
}

// The condition estimate of the spread re-fit runs step by step on the
// factor's first d columns of a row-major [R | S] (the snapshot), the batch
// re-fit's on the top-left corner of a column-major matrix; the estimator
// works on the rows or the columns of the upper triangle accordingly.  Both
// layouts, with a leading dimension larger than d, against the condition
// number from a Jacobi SVD of R.
TEST_CASE("spread re-fit: the stepwise condition estimate on row- and column-major factors matches an SVD",
          "[epoch_regression][spread]") {
  onlinekf::NormalGenerator gen(11);
  for (Eigen::Index d : {1, 3, 27, 108}) {
    for (double log_cond : {1.0, 6.0, 13.0}) {
      // R = triangular factor of U diag(sigma) W^T, singular values
      // geometrically spaced from 1 to 10^(log_cond / 2).
      Eigen::MatrixXd X(d, d), Z(d, d);
      gen.fill(X);
      gen.fill(Z);
      Eigen::VectorXd sigma(d);
      for (Eigen::Index i = 0; i < d; ++i)
        sigma(i) = d == 1 ? 2.0 : std::pow(10.0, 0.5 * log_cond * double(i) / double(d - 1));
      const Eigen::MatrixXd R = onlinekf_test::triangular_factor_with_singular_values(X, Z, sigma);
      const Eigen::VectorXd sv = onlinekf_test::jacobi_singular_values(R);
      const double exact = std::pow(sv(0) / sv(d - 1), 2);
      // The layouts of the two re-fits, with garbage outside R's upper
      // triangle (S to the right, rows below, the strict lower triangle),
      // which the estimate must not read.
      onlinekf::detail::RowMatrix<double> rows(d, d + 2);
      gen.fill(rows);
      Eigen::MatrixXd cols(d + 3, d + 1);
      gen.fill(cols);
      for (Eigen::Index i = 0; i < d; ++i)
        for (Eigen::Index j = i; j < d; ++j) rows(i, j) = cols(i, j) = R(i, j);
      onlinekf::detail::GramConditionEstimator<double> a, b;
      a.reset(d);
      b.reset(d);
      int steps = 0;
      while (!a.done()) a.step(rows.leftCols(d)), ++steps;
      while (!b.done()) b.step(cols.topLeftCorner(d, d));
      INFO("d = " << d << ", cond = " << exact << ", row-major " << a.value() << ", column-major " << b.value());
      CHECK(steps <= 2 * onlinekf::detail::GramConditionEstimator<double>::kMaxSteps);
      // Rayleigh quotients: never above the true value (up to rounding),
      // and within 10% after the early stop (geometric spacing).
      for (const double est : {a.value(), b.value()}) {
        CHECK(est <= exact * (1.0 + 1e-6));
        CHECK(est >= 0.9 * exact);
      }
    }
  }
}
