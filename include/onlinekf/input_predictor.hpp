// onlinekf: prediction with exogenous inputs (Section VI, "Prediction with
// inputs"): y~_k = [G~_p  G~_p^in] Z^c_k with
//   Z^c_k = [y_{k-p}; ...; y_{k-1}; u_{k-p}; ...; u_{k-1}],
// the ridge regression of y_t on Z^c_t over t = p ... k - 1, which learns
//   y_k = [G_p  G_p^in] Z^c_k + e_k + C (A - K C)^p x^_{k-p},
//   G_p^in = [C (A - K C)^{p-1} B, ..., C B]   (input_markov_parameters()).
// The inputs may be open loop or closed loop (u_k a function of the past
// outputs plus excitation, e.g. ClosedLoopSimulator): only u_0 ... u_{k-1}
// enter the prediction of y_k.
//
// The same epochs, horizon schedule, re-fits and update forms as Algorithm 1
// (epoch_regression.hpp).  The history stores one record [y_t; u_t] per
// step, so the regressor is held interleaved; coefficients() returns it in
// the paper's order.
#pragma once

#include <Eigen/Dense>

#include <optional>
#include <string>
#include <string_view>

#include "onlinekf/detail/epoch_regression.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/serialization.hpp"

namespace onlinekf {

/// Section VI's predictor with inputs: at time k, the prediction of y_k from
/// y_0 ... y_{k-1} and u_0 ... u_{k-1}.
///
/// Usage per time step k: `predict()` (empty during warm-up), then
/// `update(y_k, u_k)` with the input u_k applied at time k.
template <typename Scalar_>
class InputPredictor : public detail::EpochRegression<Scalar_> {
  using Base = detail::EpochRegression<Scalar_>;

 public:
  using typename Base::Matrix;
  using typename Base::Scalar;
  using typename Base::Vector;

  /// Predictor of m >= 1 outputs driven by q >= 1 inputs.  Throws
  /// std::invalid_argument for m or q < 1 or invalid options.
  InputPredictor(Eigen::Index m, Eigen::Index q, const OnlinePredictorOptions& options = OnlinePredictorOptions{})
      : Base("InputPredictor", layout_for(m, q), options) {}

  /// Number of inputs q.
  Eigen::Index q() const { return this->layout().inputs; }

  /// Current estimate [G~_p  G~_p^in] (m x p (m + q)) in the paper's order of
  /// Z^c: the p output lags, then the p input lags, each oldest first.
  /// Empty during warm-up.  Allocates.
  Matrix coefficients() const {
    const Eigen::Index m = this->m();
    const Eigen::Index p = static_cast<Eigen::Index>(this->past_horizon());
    Matrix G(m, p * (m + q()));
    G << output_coefficients(), input_coefficients();
    return G;
  }

  /// G~_p (m x m p): the coefficients of y_{k-p} ... y_{k-1}.  Allocates.
  Matrix output_coefficients() const { return block(0, this->m()); }

  /// G~_p^in (m x q p): the coefficients of u_{k-p} ... u_{k-1}, to compare
  /// with G_p^in = [C (A - K C)^{p-1} B, ..., C B].  Allocates.
  Matrix input_coefficients() const { return block(this->m(), q()); }

  /// Prediction y~_k from y_0 ... y_{k-1} and u_0 ... u_{k-1}, or empty
  /// during the warm-up k < T_init.
  std::optional<Vector> predict() const {
    if (!this->ready()) return std::nullopt;
    return std::optional<Vector>(std::in_place, this->prediction());
  }

  /// Allocation-free prediction into `out` (size m).  Returns false, leaving
  /// `out` untouched, during the warm-up.
  bool predict(Eigen::Ref<Vector> out) const {
    if (out.size() != this->m())
      detail::throw_invalid_argument("InputPredictor::predict: out must have " + std::to_string(this->m()) +
                                     " entries, got " + std::to_string(out.size()));
    if (!this->ready()) return false;
    out = this->prediction();
    return true;
  }

  /// Consumes y_k and the input u_k.  Throws std::invalid_argument if y does
  /// not have m (or u q) finite entries or one exceeds max_observation(),
  /// std::domain_error if the re-fit overflows; in every case nothing
  /// changes.
  template <typename DY, typename DU>
  void update(const Eigen::MatrixBase<DY>& y, const Eigen::MatrixBase<DU>& u) {
    Base::check_entries("InputPredictor::update", "y", y, this->m());
    Base::check_entries("InputPredictor::update", "u", u, q());
    this->reserve_record();
    this->append(y);
    this->append(u);
    this->advance();
  }

  /// The exact state as a versioned binary image (serialization.hpp):
  /// deserialize() of it continues bit for bit like this predictor.
  std::string serialize() const {
    StateWriter w("InputPredictor", Base::kStateVersion);
    this->write_state(w);
    return w.bytes();
  }

  /// The predictor saved by serialize().  Throws StateFormatError (a
  /// std::invalid_argument) for a corrupted, truncated or foreign image.
  static InputPredictor deserialize(std::string_view bytes) {
    const StateReader r(bytes, "InputPredictor", Base::kStateVersion);
    return Base::template restore<InputPredictor>(r, [](const typename Base::StoredSettings& s) {
      return InputPredictor(s.layout.outputs, s.layout.inputs, s.options);
    });
  }

  /// Writes serialize() to the file `path` (std::runtime_error if it cannot).
  void save(const std::string& path) const { save_state_file(path, serialize()); }

  /// The predictor saved to `path` by save(); StateFormatError for a bad file.
  static InputPredictor load(const std::string& path) { return deserialize(load_state_file(path)); }

 private:
  static detail::RegressionLayout layout_for(Eigen::Index m, Eigen::Index q) {
    if (q < 1) detail::throw_invalid_argument("InputPredictor: q must be >= 1, got " + std::to_string(q));
    return detail::RegressionLayout{m, q, 0};
  }

  // Columns [offset, offset + width) of every record of the interleaved
  // coefficients, lag by lag.
  Matrix block(Eigen::Index offset, Eigen::Index width) const {
    const Matrix raw = this->raw_coefficients();
    const Eigen::Index p = static_cast<Eigen::Index>(this->past_horizon());
    const Eigen::Index r = this->m() + q();
    Matrix out(this->m(), p * width);
    for (Eigen::Index j = 0; j < p; ++j) out.middleCols(j * width, width) = raw.middleCols(j * r + offset, width);
    return out;
  }
};

}  // namespace onlinekf
