// onlinekf: the f-step-ahead predictor of Section VI ("f-steps ahead
// predictor"): Y~_k = G~_{k,f,p} Z_k predicts Y_k = [y_k; ...; y_{k+f}] from
// the past p outputs Z_k = [y_{k-p}; ...; y_{k-1}], with G~ the ridge
// regression of the future outputs Y_t on Z_t over the samples whose targets
// are complete at time k, t = p ... k - 1 - f (t + f <= k - 1).
//
// The same epochs, horizon schedule, re-fits and update forms as Algorithm 1
// (predictor.hpp): the target of sample t is simply the m (f + 1) entries
// after its regressor in the history.  With f = 0 this is OnlinePredictor,
// bit for bit.  The Kalman oracle of step j is C A^j x^_k
// (SteadyStateKalmanFilter::predict_ahead).
//
// Equation map:
//   eq. (7)   Z_t: a window of the history -- EpochRegression::regressor();
//   eq. (10)  with the stacked targets Y_t in place of y_t, over
//             t = p_i ... T_i - 1 - f -- EpochRegression::refit() ->
//             RidgeFactorizer::add_rows() (detail/ridge_refit.hpp);
//   eq. (11)  Y~_k = G~ Z_k -- formed by the update that consumes the sample
//             t = k - 1 - f, which regresses on Z_{k-1-f} but predicts from
//             Z_k (ShermanMorrisonState / SquareRootState::update with a
//             separate z_pred, detail/rank_one.hpp); returned by predict().
#pragma once

#include <Eigen/Core>

#include <cstddef>

#include "onlinekf/predictor.hpp"

namespace onlinekf {

template <typename Scalar_>
class MultiStepPredictor;

/// MultiStepPredictor predicts an m x (f + 1) matrix from the outputs alone.
template <typename Scalar_>
struct PredictorTraits<MultiStepPredictor<Scalar_>> {
  using Scalar = Scalar_;                             ///< float or double
  static constexpr const char* kName = "MultiStepPredictor";  ///< class name
  static constexpr bool kInputs = false;              ///< update(y)
  static constexpr bool kMatrixPrediction = true;     ///< predict() -> m x (f + 1)
};

/// Section VI's f-step-ahead predictor: at time k, predictions of
/// y_k, ..., y_{k+f} from y_0 ... y_{k-1}; predict() gives m x (f + 1),
/// column j predicting y_{k+j}.  The interface is Predictor's;
/// coefficients() is G~_{k,f,p} (m (f + 1) x m p_i, block row j predicting
/// y_{k+j}, columns oldest lag first).
template <typename Scalar_>
class MultiStepPredictor : public Predictor<MultiStepPredictor<Scalar_>> {
  using Base = Predictor<MultiStepPredictor<Scalar_>>;
  friend Base;

 public:
  /// Predictor of m >= 1 outputs, f = horizon >= 0 steps beyond the next.
  /// Throws std::invalid_argument for m = 0 or options that leave
  /// p_i + f >= T_i in some epoch (see OnlinePredictorOptions).
  MultiStepPredictor(Eigen::Index m, std::size_t horizon,
                     const OnlinePredictorOptions& options = OnlinePredictorOptions{})
      : Base(detail::RegressionLayout{m, 0, horizon}, options) {}

  /// The future horizon f (predictions of y_k ... y_{k+f}).
  std::size_t horizon() const { return this->layout().lead; }

 private:
  static MultiStepPredictor from_settings(const detail::RegressionLayout& l, const OnlinePredictorOptions& o) {
    return MultiStepPredictor(l.outputs, l.lead, o);
  }
};

#if defined(ONLINEKF_PRECOMPILED)
// Compiled once in onlinekf::precompiled (src/predictors.cpp).
extern template class Predictor<MultiStepPredictor<double>>;
extern template class MultiStepPredictor<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class Predictor<MultiStepPredictor<float>>;
extern template class MultiStepPredictor<float>;
#endif

}  // namespace onlinekf
