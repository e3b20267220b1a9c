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
// (predictor.hpp).  The history stores one record [y_t; u_t] per step, so
// the regressor is held interleaved, [y_{t-p}; u_{t-p}; ...; y_{t-1};
// u_{t-1}] -- a fixed permutation of Z^c_t, under which the ridge problem
// is the same (lambda I is invariant); coefficients() returns it in the
// paper's order.
//
// Equation map:
//   eq. (7)   Z^c_t (interleaved): a window of the history --
//             EpochRegression::regressor();
//   eq. (10)  with Z^c_t in place of Z_t -- EpochRegression::refit() ->
//             RidgeFactorizer::add_rows() (detail/ridge_refit.hpp);
//   eq. (11)  y~_k = [G~_p G~_p^in] Z^c_k -- formed by the update with
//             (y_{k-1}, u_{k-1}) (ShermanMorrisonState / SquareRootState::
//             update, detail/rank_one.hpp); returned by predict().
#pragma once

#include <Eigen/Core>

#include <string>

#include "onlinekf/error.hpp"
#include "onlinekf/predictor.hpp"

namespace onlinekf {

template <typename Scalar_>
class InputPredictor;

/// InputPredictor predicts an m-vector from the past outputs and inputs.
template <typename Scalar_>
struct PredictorTraits<InputPredictor<Scalar_>> {
  using Scalar = Scalar_;                          ///< float or double
  static constexpr const char* kName = "InputPredictor";  ///< class name
  static constexpr bool kInputs = true;            ///< update(y, u)
  static constexpr bool kMatrixPrediction = false; ///< predict() -> m-vector
};

/// Section VI's predictor with inputs: at time k, the prediction of y_k from
/// y_0 ... y_{k-1} and u_0 ... u_{k-1}.  Usage per time step k: `predict()`,
/// then `update(y_k, u_k)` with the input u_k applied at time k.  The rest
/// of the interface is Predictor's.
template <typename Scalar_>
class InputPredictor : public Predictor<InputPredictor<Scalar_>> {
  using Base = Predictor<InputPredictor<Scalar_>>;
  friend Base;

 public:
  using typename Base::Matrix;

  /// Predictor of m >= 1 outputs driven by q >= 1 inputs.  Throws
  /// std::invalid_argument for m or q < 1 or invalid options.
  InputPredictor(Eigen::Index m, Eigen::Index q, const OnlinePredictorOptions& options = OnlinePredictorOptions{})
      : Base(layout_for(m, q), options) {}

  /// Number of inputs q.
  Eigen::Index q() const { return this->layout().inputs; }

  /// Current estimate [G~_p  G~_p^in] (m x p (m + q)) in the paper's order of
  /// Z^c: the p output lags, then the p input lags, each oldest first.
  /// Empty during warm-up.  Allocates.
  Matrix coefficients() const {
    const Eigen::Index p = static_cast<Eigen::Index>(this->past_horizon());
    Matrix G(this->m(), p * (this->m() + q()));
    G << output_coefficients(), input_coefficients();
    return G;
  }

  /// G~_p (m x m p): the coefficients of y_{k-p} ... y_{k-1}.  Allocates.
  Matrix output_coefficients() const { return block(0, this->m()); }

  /// G~_p^in (m x q p): the coefficients of u_{k-p} ... u_{k-1}, to compare
  /// with G_p^in = [C (A - K C)^{p-1} B, ..., C B].  Allocates.
  Matrix input_coefficients() const { return block(this->m(), q()); }

 private:
  static InputPredictor from_settings(const detail::RegressionLayout& l, const OnlinePredictorOptions& o) {
    return InputPredictor(l.outputs, l.inputs, o);
  }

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

#if defined(ONLINEKF_PRECOMPILED)
// Compiled once in onlinekf::precompiled (src/predictors.cpp).
extern template class Predictor<InputPredictor<double>>;
extern template class InputPredictor<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class Predictor<InputPredictor<float>>;
extern template class InputPredictor<float>;
#endif

}  // namespace onlinekf
