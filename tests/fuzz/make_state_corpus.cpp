// Writes the seed corpus of fuzz_state_reader (tests/fuzz/corpus_state/):
// a few small, valid state files that together use every record type.
//
//   g++ -std=c++17 -Iinclude -isystem /usr/include/eigen3 tests/fuzz/make_state_corpus.cpp -o make_state_corpus
//   ./make_state_corpus tests/fuzz/corpus_state
#include <onlinekf/aggregated_predictor.hpp>
#include <onlinekf/input_predictor.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/serialization.hpp>

#include <Eigen/Core>

#include <cstdint>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s OUTPUT_DIRECTORY\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  using onlinekf::StateWriter;

  {  // Shaped like an OnlinePredictor's state (m = 1, p = 4).
    StateWriter w("OnlinePredictor", 1);
    w.put("m", std::uint64_t(1)).put("t_init", std::uint64_t(20)).put("k", std::uint64_t(37));
    w.put("beta", 2.0).put("lambda", 1.0).put("method", "auto").put("square_root", false);
    Eigen::MatrixXd G(1, 4);
    G << 0.9, -0.3, 0.05, 0.01;
    w.put_array("G", G);
    w.put_array("P", (Eigen::MatrixXd::Identity(4, 4) * 0.25).eval());
    w.put_array("history", Eigen::VectorXd::LinSpaced(8, -1.0, 1.0));
    onlinekf::save_state_file(dir + "/online_predictor.state", w.bytes());
  }
  {  // Shaped like a Kalman filter's state, in float.
    StateWriter w("KalmanFilter", 1);
    w.put("n", std::uint64_t(3)).put("steady_state", true).put("offset", -5.0);
    w.put("eps", double(std::numeric_limits<float>::epsilon()));
    Eigen::VectorXf x(3);
    x << 1.0f, -0.0f, 2.5f;
    w.put_array("x", x);
    w.put_array("Sigma", Eigen::MatrixXf::Identity(3, 3));
    onlinekf::save_state_file(dir + "/kalman_filter.state", w.bytes());
  }
  {  // Every type once, with special values and empty arrays.
    StateWriter w("OnlinePredictor", 2);
    w.put("u", std::numeric_limits<std::uint64_t>::max());
    w.put("nan", std::numeric_limits<double>::quiet_NaN());
    w.put("inf", -std::numeric_limits<double>::infinity());
    w.put("b", true);
    w.put("s", std::string("a\0b", 3));
    w.put_array("e", Eigen::MatrixXd(0, 3));
    w.put_array("ef", Eigen::MatrixXf(2, 0));
    Eigen::Matrix<std::uint64_t, Eigen::Dynamic, Eigen::Dynamic> counts(2, 1);
    counts << 0, 42;
    w.put_array("counts", counts);
    onlinekf::save_state_file(dir + "/all_types.state", w.bytes());
  }
  {  // Real predictor and filter states: warm-up, Sherman-Morrison and
     // square-root epochs, the f-step and input predictors, a filter.
    Eigen::MatrixXd A(2, 2), B(2, 1), C(1, 2);
    A << 0.9, 0.3, 0, 0.7;
    B << 0, 1;
    C << 1, 0;
    const onlinekf::LinearSystem<double> sys(A, B, C, Eigen::MatrixXd::Identity(2, 2), Eigen::MatrixXd::Identity(1, 1));
    onlinekf::OnlinePredictorOptions sr;
    sr.method = onlinekf::UpdateMethod::SquareRoot;
    onlinekf::OnlinePredictor<double> warm(1), sm(1), root(1, sr);
    onlinekf::MultiStepPredictor<double> multi(1, 2);
    onlinekf::InputPredictor<double> input(1, 1);
    onlinekf::SteadyStateKalmanFilter<double> kf(sys);
    for (int k = 0; k < 20; ++k) {
      const Eigen::VectorXd y = Eigen::VectorXd::Constant(1, std::sin(0.7 * k) + 0.1 * k);
      const Eigen::VectorXd u = Eigen::VectorXd::Constant(1, std::cos(1.3 * k));
      if (k < 3) warm.update(y);
      sm.update(y);
      root.update(y);
      multi.update(y);
      input.update(y, u);
      kf.update(y, u);
    }
    onlinekf::save_state_file(dir + "/predictor_warmup.state", warm.serialize());
    onlinekf::save_state_file(dir + "/predictor_sherman_morrison.state", sm.serialize());
    onlinekf::save_state_file(dir + "/predictor_square_root.state", root.serialize());
    onlinekf::save_state_file(dir + "/multi_step_predictor.state", multi.serialize());
    onlinekf::save_state_file(dir + "/input_predictor.state", input.serialize());
    onlinekf::save_state_file(dir + "/steady_state_kalman_filter.state", kf.serialize());
  }
  {  // An aggregate of three betas sharing one history; with max_past_horizon
     // = 3 the members' histories are released at different epoch starts
     // (t_init 8: beta = 4 and 1 at the first, beta = 0.5, the owner, at 64).
    onlinekf::AggregationOptions o;
    o.betas = {0.5, 1.0, 4.0};
    o.member.t_init = 8;
    o.member.max_past_horizon = 3;
    onlinekf::AggregatedPredictor<double> agg(1, o);
    for (int k = 0; k < 70; ++k) agg.update(Eigen::VectorXd::Constant(1, std::sin(0.7 * k) + 0.1 * k));
    onlinekf::save_state_file(dir + "/aggregated_predictor.state", agg.serialize());
  }
  {  // No record at all.
    StateWriter w("OnlinePredictor", 0);
    onlinekf::save_state_file(dir + "/empty.state", w.bytes());
  }
  return 0;
}
