// How the predictor conformance suite (test_predictor.cpp), the no-malloc
// tests and the property tests drive OnlinePredictor, MultiStepPredictor and
// InputPredictor through one set of templated tests.
//
// A *case* describes one predictor class in one Scalar type: how to build it,
// what predict(out) fills, how one observation is fed, and which other class
// must refuse its state images.  The tests are written once against this
// interface:
//
//   Case::Predictor               the class under test
//   Case::Scalar                  float or double
//   Case::With<S>                 the same case in another Scalar type
//   Case::Other                   a predictor class that must refuse its images
//   Case::Output                  the type predict(out) fills
//   Case::name                    the class name that starts its messages
//   Case::inputs                  q, the number of inputs (0: none)
//   Case::lead                    f, the steps predicted beyond the next (0:
//                                 one-step; predict() has f + 1 columns)
//   Case::make(m, options)        a predictor of m outputs
//   Case::output_for(pred)        an `out` of the right shape
//   Case::wrong_outputs(pred)     `out`s of wrong shapes
//   Case::update(pred, y, u)      feeds y_k (and u_k when inputs > 0)
//
// Data are generated in double (Stream) and cast to the case's Scalar.
#pragma once

#include <catch2/catch.hpp>

#include <onlinekf/input_predictor.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/options.hpp>

#include <Eigen/Core>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

#include "support.hpp"

namespace onlinekf_test {

/// Algorithm 1, OnlinePredictor<Scalar>.
template <typename Scalar_>
struct OnlineCase {
  using Scalar = Scalar_;
  using Predictor = onlinekf::OnlinePredictor<Scalar>;
  template <typename S>
  using With = OnlineCase<S>;
  using Other = onlinekf::MultiStepPredictor<Scalar>;
  using Output = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  static constexpr const char* name = "OnlinePredictor";
  static constexpr Eigen::Index inputs = 0;
  static constexpr std::size_t lead = 0;

  static Predictor make(Eigen::Index m, const onlinekf::OnlinePredictorOptions& o = {}) { return Predictor(m, o); }
  static Output output_for(const Predictor& p) { return Output(p.m()); }
  static std::vector<Output> wrong_outputs(const Predictor& p) { return {Output(p.m() + 1), Output(0)}; }
  template <typename DY, typename DU>
  static void update(Predictor& p, const Eigen::MatrixBase<DY>& y, const Eigen::MatrixBase<DU>& /*u*/) {
    p.update(y);
  }
};

/// Section VI's f-step predictor, MultiStepPredictor<Scalar> with f = 3.
template <typename Scalar_>
struct MultiStepCase {
  using Scalar = Scalar_;
  using Predictor = onlinekf::MultiStepPredictor<Scalar>;
  template <typename S>
  using With = MultiStepCase<S>;
  using Other = onlinekf::OnlinePredictor<Scalar>;
  using Output = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  static constexpr const char* name = "MultiStepPredictor";
  static constexpr Eigen::Index inputs = 0;
  static constexpr std::size_t lead = 3;

  static Predictor make(Eigen::Index m, const onlinekf::OnlinePredictorOptions& o = {}) {
    return Predictor(m, lead, o);
  }
  static Output output_for(const Predictor& p) { return Output(p.m(), Eigen::Index(lead + 1)); }
  static std::vector<Output> wrong_outputs(const Predictor& p) {
    const Eigen::Index m = p.m(), cols = Eigen::Index(lead + 1);
    return {Output(m + 1, cols), Output(m, cols - 1), Output(cols, m), Output(0, 0)};
  }
  template <typename DY, typename DU>
  static void update(Predictor& p, const Eigen::MatrixBase<DY>& y, const Eigen::MatrixBase<DU>& /*u*/) {
    p.update(y);
  }
};

/// Section VI's predictor with inputs, InputPredictor<Scalar> with q = 2.
template <typename Scalar_>
struct InputCase {
  using Scalar = Scalar_;
  using Predictor = onlinekf::InputPredictor<Scalar>;
  template <typename S>
  using With = InputCase<S>;
  using Other = onlinekf::OnlinePredictor<Scalar>;
  using Output = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  static constexpr const char* name = "InputPredictor";
  static constexpr Eigen::Index inputs = 2;
  static constexpr std::size_t lead = 0;

  static Predictor make(Eigen::Index m, const onlinekf::OnlinePredictorOptions& o = {}) {
    return Predictor(m, inputs, o);
  }
  static Output output_for(const Predictor& p) { return Output(p.m()); }
  static std::vector<Output> wrong_outputs(const Predictor& p) { return {Output(p.m() + 1), Output(0)}; }
  template <typename DY, typename DU>
  static void update(Predictor& p, const Eigen::MatrixBase<DY>& y, const Eigen::MatrixBase<DU>& u) {
    p.update(y, u);
  }
};

/// Observations y_k (columns of Y, m x N) and inputs u_k (columns of U,
/// q x N; no rows for a case without inputs), in double.
struct Stream {
  Eigen::MatrixXd Y, U;
  Eigen::Index size() const { return Y.cols(); }
};

/// N outputs of `sys` from `seed` and, for a case with inputs, N standard
/// normal inputs from `input_seed` (they enter the regression only; the
/// outputs do not depend on them).
template <typename Case, typename System>
Stream make_stream(const System& sys, std::uint64_t seed, std::size_t N, std::uint64_t input_seed = 5) {
  return Stream{simulate_outputs(sys, seed, N), normal_inputs(Case::inputs, static_cast<Eigen::Index>(N), input_seed)};
}

/// Feeds observation k of s to p, in the case's Scalar type.
template <typename Case>
void feed(typename Case::Predictor& p, const Stream& s, Eigen::Index k) {
  using Scalar = typename Case::Scalar;
  Case::update(p, s.Y.col(k).template cast<Scalar>(), s.U.col(k).template cast<Scalar>());
}

/// Everything observable about a predictor, for bit-for-bit comparisons
/// (float values are widened to double, which is exact).
struct PredictorSnapshot {
  std::size_t n_observed = 0, epoch = 0, past_horizon = 0, recoveries = 0;
  bool has_prediction = false;
  Eigen::MatrixXd prediction, coefficients;
  std::vector<double> history;
  std::string image;  // serialize()
};

template <typename Predictor>
PredictorSnapshot snapshot(const Predictor& p) {
  PredictorSnapshot s;
  s.n_observed = p.n_observed();
  s.epoch = p.epoch();
  s.past_horizon = p.past_horizon();
  s.recoveries = p.recoveries();
  const auto y = p.predict();
  s.has_prediction = y.has_value();
  if (y) s.prediction = y->template cast<double>();
  s.coefficients = p.coefficients().template cast<double>();
  s.history.assign(p.history().begin(), p.history().end());
  s.image = p.serialize();
  return s;
}

/// REQUIREs that two snapshots are identical, bit for bit.
inline void require_same(const PredictorSnapshot& a, const PredictorSnapshot& b) {
  REQUIRE(a.n_observed == b.n_observed);
  REQUIRE(a.epoch == b.epoch);
  REQUIRE(a.past_horizon == b.past_horizon);
  REQUIRE(a.recoveries == b.recoveries);
  REQUIRE(a.has_prediction == b.has_prediction);
  REQUIRE(same_bits(a.prediction, b.prediction));
  REQUIRE(same_bits(a.coefficients, b.coefficients));
  REQUIRE(a.history.size() == b.history.size());
  REQUIRE((a.history.empty() ||
           std::memcmp(a.history.data(), b.history.data(), sizeof(double) * a.history.size()) == 0));
  REQUIRE(a.image == b.image);
}

/// Entries update() must reject: NaN, +-Inf, and finite values beyond
/// max_observation() = sqrt(numeric max) * 1e-6 (1.34e148 in double,
/// 1.8e13 in float).
template <typename Scalar>
std::vector<Scalar> rejected_entries() {
  const Scalar nan = std::numeric_limits<Scalar>::quiet_NaN();
  const Scalar inf = std::numeric_limits<Scalar>::infinity();
  if constexpr (std::is_same<Scalar, double>::value) {
    return {nan, inf, -inf, 1e300, -1.5e148};
  } else {
    return {nan, inf, -inf, std::numeric_limits<Scalar>::max(), Scalar(-1e14)};
  }
}

/// Vectors update() must reject in place of the valid v: wrong sizes (one
/// more entry, none), then v with its last entry replaced by each of
/// rejected_entries().
template <typename Scalar>
std::vector<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> rejected_vectors(
    const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& v) {
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  std::vector<Vector> bad{Vector::Zero(v.size() + 1), Vector(0)};
  for (const Scalar x : rejected_entries<Scalar>()) {
    Vector w = v;
    w(w.size() - 1) = x;
    bad.push_back(w);
  }
  return bad;
}

/// The re-fit times of a predictor built like `proto` on the stream s: the
/// numbers of observations n at which epoch() increased (the epoch starts
/// T_i = 2^{i-1} T_init), read from a fresh copy of the predictor as it
/// consumes s, not from a formula (so a test that restores around them
/// follows the predictor's actual T_init and schedule).
template <typename Case>
std::vector<Eigen::Index> refit_times(const typename Case::Predictor& proto, const Stream& s) {
  typename Case::Predictor p = Case::Predictor::deserialize(proto.serialize());
  std::vector<Eigen::Index> out;
  for (Eigen::Index k = 0; k < s.size(); ++k) {
    const std::size_t before = p.epoch();
    feed<Case>(p, s, k);
    if (p.epoch() != before) out.push_back(k + 1);
  }
  return out;
}

/// Runs `a` on observations [0, split), restores a copy b through
/// serialize() / deserialize(), then runs both on [split, N) and REQUIREs
/// bit-identical predictions, states and images at every step.
template <typename Case>
void check_restore_continues(typename Case::Predictor a, const Stream& s, Eigen::Index split) {
  using Predictor = typename Case::Predictor;
  for (Eigen::Index k = 0; k < split; ++k) feed<Case>(a, s, k);
  const std::string image = a.serialize();
  Predictor b = Predictor::deserialize(image);
  REQUIRE(b.serialize() == image);  // the restored state is the saved one, byte for byte
  std::size_t compared = 0;
  for (Eigen::Index k = split; k < s.size(); ++k) {
    const auto pa = a.predict(), pb = b.predict();
    REQUIRE(bool(pa) == bool(pb));
    if (pa) {
      REQUIRE(same_bits(pa->template cast<double>().eval(), pb->template cast<double>().eval()));
      ++compared;
    }
    feed<Case>(a, s, k);
    feed<Case>(b, s, k);
  }
  require_same(snapshot(a), snapshot(b));
  REQUIRE(compared > 0);
}

/// Restores right before, at and right after every re-fit (splits n - 1, n,
/// n + 1 for each re-fit time n of refit_times()) and checks the
/// continuation, for a predictor made by Case::make(m, options).  REQUIREs
/// at least `min_refits` re-fits in the stream (so that the boundaries
/// tested are the ones of several epochs, the first and later ones).
template <typename Case>
void check_restore_around_refits(const Stream& s, Eigen::Index m, const onlinekf::OnlinePredictorOptions& options,
                                 std::size_t min_refits = 3) {
  const typename Case::Predictor proto = Case::make(m, options);
  const std::vector<Eigen::Index> refits = refit_times<Case>(proto, s);
  REQUIRE(refits.size() >= min_refits);
  REQUIRE(refits.front() == static_cast<Eigen::Index>(proto.t_init()));
  for (const Eigen::Index n : refits) {
    for (const Eigen::Index split : {n - 1, n, n + 1}) {
      if (split < 0 || split >= s.size()) continue;
      INFO(Case::name << ", method " << onlinekf::to_string(options.method) << ", T_init " << proto.t_init()
                      << ", re-fit at n = " << n << ", restored at n = " << split);
      check_restore_continues<Case>(proto, s, split);
    }
  }
}

}  // namespace onlinekf_test
