// onlinekf: Algorithm 1 of Tsiamis & Pappas (2023), the online predictor that
// learns to predict y_k from y_0 ... y_{k-1} without knowing A, C, Q, R or n.
//
// Schedule (Section III):
//   * warm-up k = 0 ... T_init - 1: observe only, predict() is empty;
//   * epoch i >= 1 covers k = T_i ... 2 T_i - 1 with T_i = 2^{i-1} T_init and
//     past horizon p_i = max(1, ceil(beta * ln T_i)) -- natural logarithm,
//     rounded up -- or a constant past_horizon when one is given;
//   * at the start of epoch i: a batch ridge fit over t = p_i ... T_i - 1 of
//     the stored history (eq. 10), V_bar = lambda I + sum Z_t Z_t^T;
//   * inside the epoch: y~_k = G~_{k-1} Z_k (eq. 11), then a rank-one update
//     with (Z_k, y_k), allocation-free, O(d^2) with d = m p_i.
//
// The machinery (epochs, re-fits, the two update forms and Auto's choice
// between them, with its numerical choices) is shared with the Section VI
// predictors and lives in epoch_regression.hpp.
#pragma once

#include <Eigen/Dense>

#include <optional>
#include <string>
#include <string_view>

#include "onlinekf/detail/epoch_regression.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/serialization.hpp"

namespace onlinekf {

/// Algorithm 1: online prediction of the next observation by ridge
/// regression on the past p outputs, with doubling epochs.
///
/// Usage per time step k: `predict()` (empty during warm-up), then
/// `update(y_k)`.  The allocation-free pair is `predict(out)` + `update(y)`.
template <typename Scalar_>
class OnlinePredictor : public detail::EpochRegression<Scalar_> {
  using Base = detail::EpochRegression<Scalar_>;

 public:
  using typename Base::Matrix;
  using typename Base::Scalar;
  using typename Base::Vector;

  /// Predictor for m >= 1 outputs.  Throws std::invalid_argument for m = 0,
  /// beta or lambda not positive and finite, or T_init / past_horizon that
  /// leave p_i >= T_i.
  explicit OnlinePredictor(Eigen::Index m, const OnlinePredictorOptions& options = OnlinePredictorOptions{})
      : Base("OnlinePredictor", detail::RegressionLayout{m, 0, 0}, options) {}

  /// Current estimate G~_{k-1} (m x m p_i, oldest lag first; empty during
  /// warm-up).  Allocates.
  Matrix coefficients() const { return this->raw_coefficients(); }

  /// Prediction y~_k of the next observation from y_0 ... y_{k-1} (eq. 11),
  /// or empty during the warm-up k < T_init.
  std::optional<Vector> predict() const {
    if (!this->ready()) return std::nullopt;
    return std::optional<Vector>(std::in_place, this->prediction());
  }

  /// Allocation-free prediction into `out` (size m).  Returns false, leaving
  /// `out` untouched, during the warm-up.
  bool predict(Eigen::Ref<Vector> out) const {
    if (out.size() != this->m())
      detail::throw_invalid_argument("OnlinePredictor::predict: out must have " + std::to_string(this->m()) +
                                     " entries, got " + std::to_string(out.size()));
    if (!this->ready()) return false;
    out = this->prediction();
    return true;
  }

  /// Consumes y_k.  Throws std::invalid_argument if y does not have m finite
  /// entries or one exceeds max_observation(), std::domain_error if the
  /// re-fit overflows; in every case nothing changes (time does not advance,
  /// the statistics are untouched).
  template <typename DY>
  void update(const Eigen::MatrixBase<DY>& y) {
    Base::check_entries("OnlinePredictor::update", "y", y, this->m());
    this->reserve_record();
    this->append(y);
    this->advance();
  }

  /// The exact state as a versioned binary image (serialization.hpp):
  /// deserialize() of it continues bit for bit like this predictor.
  std::string serialize() const {
    StateWriter w("OnlinePredictor", Base::kStateVersion);
    this->write_state(w);
    return w.bytes();
  }

  /// The predictor saved by serialize().  Throws StateFormatError (a
  /// std::invalid_argument) for a corrupted, truncated or foreign image.
  static OnlinePredictor deserialize(std::string_view bytes) {
    const StateReader r(bytes, "OnlinePredictor", Base::kStateVersion);
    return Base::template restore<OnlinePredictor>(r, [](const typename Base::StoredSettings& s) {
      return OnlinePredictor(s.layout.outputs, s.options);
    });
  }

  /// Writes serialize() to the file `path` (std::runtime_error if it cannot).
  void save(const std::string& path) const { save_state_file(path, serialize()); }

  /// The predictor saved to `path` by save(); StateFormatError for a bad file.
  static OnlinePredictor load(const std::string& path) { return deserialize(load_state_file(path)); }
};

}  // namespace onlinekf
