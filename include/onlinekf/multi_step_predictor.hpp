// onlinekf: the f-step-ahead predictor of Section VI ("f-steps ahead
// predictor"): Y~_k = G~_{k,f,p} Z_k predicts Y_k = [y_k; ...; y_{k+f}] from
// the past p outputs Z_k = [y_{k-p}; ...; y_{k-1}], with G~ the ridge
// regression of the future outputs Y_t on Z_t over the samples whose targets
// are complete at time k, t = p ... k - 1 - f (t + f <= k - 1).
//
// The same epochs, horizon schedule, re-fits and update forms as Algorithm 1
// (epoch_regression.hpp): the target of sample t is simply the m (f + 1)
// entries after its regressor in the history.  With f = 0 this is
// OnlinePredictor, bit for bit.  The Kalman oracle of step j is C A^j x^_k
// (SteadyStateKalmanFilter::predict_ahead).
#pragma once

#include <Eigen/Dense>

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>

#include "onlinekf/detail/epoch_regression.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/serialization.hpp"

namespace onlinekf {

/// Section VI's f-step-ahead predictor: at time k, predictions of
/// y_k, ..., y_{k+f} from y_0 ... y_{k-1}.
///
/// Usage per time step k: `predict()` (empty during warm-up), then
/// `update(y_k)`.  The allocation-free pair is `predict(out)` + `update(y)`.
template <typename Scalar_>
class MultiStepPredictor : public detail::EpochRegression<Scalar_> {
  using Base = detail::EpochRegression<Scalar_>;

 public:
  using typename Base::Matrix;
  using typename Base::Scalar;
  using typename Base::Vector;

  /// Predictor of m >= 1 outputs, f = horizon >= 0 steps beyond the next.
  /// Throws std::invalid_argument for m = 0 or options that leave
  /// p_i + f >= T_i in some epoch (see OnlinePredictorOptions).
  MultiStepPredictor(Eigen::Index m, std::size_t horizon,
                     const OnlinePredictorOptions& options = OnlinePredictorOptions{})
      : Base("MultiStepPredictor", detail::RegressionLayout{m, 0, horizon}, options) {}

  /// The future horizon f (predictions of y_k ... y_{k+f}).
  std::size_t horizon() const { return this->layout().lead; }

  /// Current estimate G~_{k,f,p} (m (f + 1) x m p_i): block row j predicts
  /// y_{k+j}, columns oldest lag first.  Empty during warm-up.  Allocates.
  Matrix coefficients() const { return this->raw_coefficients(); }

  /// Predictions of y_k ... y_{k+f} (m x (f + 1), column j predicts y_{k+j}),
  /// or empty during the warm-up k < T_init.
  std::optional<Matrix> predict() const {
    if (!this->ready()) return std::nullopt;
    return std::optional<Matrix>(std::in_place, Eigen::Map<const Matrix>(this->prediction().data(), this->m(),
                                                                         static_cast<Eigen::Index>(horizon() + 1)));
  }

  /// Allocation-free prediction into `out` (m x (f + 1)).  Returns false,
  /// leaving `out` untouched, during the warm-up.
  bool predict(Eigen::Ref<Matrix> out) const {
    const Eigen::Index cols = static_cast<Eigen::Index>(horizon() + 1);
    if (out.rows() != this->m() || out.cols() != cols)
      detail::throw_invalid_argument("MultiStepPredictor::predict: out must be " +
                                     detail::shape_string(this->m(), cols) + ", got " +
                                     detail::shape_string(out.rows(), out.cols()));
    if (!this->ready()) return false;
    out = Eigen::Map<const Matrix>(this->prediction().data(), this->m(), cols);
    return true;
  }

  /// Consumes y_k.  Throws std::invalid_argument if y does not have m finite
  /// entries or one exceeds max_observation(), std::domain_error if the
  /// re-fit overflows; in every case nothing changes.
  template <typename DY>
  void update(const Eigen::MatrixBase<DY>& y) {
    Base::check_entries("MultiStepPredictor::update", "y", y, this->m());
    this->reserve_record();
    this->append(y);
    this->advance();
  }

  /// The exact state as a versioned binary image (serialization.hpp):
  /// deserialize() of it continues bit for bit like this predictor.
  std::string serialize() const {
    StateWriter w("MultiStepPredictor", Base::kStateVersion);
    this->write_state(w);
    return w.bytes();
  }

  /// The predictor saved by serialize().  Throws StateFormatError (a
  /// std::invalid_argument) for a corrupted, truncated or foreign image.
  static MultiStepPredictor deserialize(std::string_view bytes) {
    const StateReader r(bytes, "MultiStepPredictor", Base::kStateVersion);
    return Base::template restore<MultiStepPredictor>(r, [](const typename Base::StoredSettings& s) {
      return MultiStepPredictor(s.layout.outputs, s.layout.lead, s.options);
    });
  }

  /// Writes serialize() to the file `path` (std::runtime_error if it cannot).
  void save(const std::string& path) const { save_state_file(path, serialize()); }

  /// The predictor saved to `path` by save(); StateFormatError for a bad file.
  static MultiStepPredictor load(const std::string& path) { return deserialize(load_state_file(path)); }
};

}  // namespace onlinekf
