// onlinekf: Algorithm 1 of Tsiamis & Pappas (2023), the online predictor that
// learns to predict y_k from y_0 ... y_{k-1} without knowing A, C, Q, R or n.
//
// Schedule (Section III; detail/epoch_schedule.hpp):
//   * warm-up k = 0 ... T_init - 1: observe only, predict() is empty;
//   * epoch i >= 1 covers k = T_i ... 2 T_i - 1 with T_i = 2^{i-1} T_init and
//     past horizon p_i = max(1, ceil(beta * ln T_i)) -- natural logarithm,
//     rounded up -- or a constant past_horizon when one is given.
//
// Equation map (what computes each equation of the paper):
//   eq. (7)   Z_k = [y_{k-p}; ...; y_{k-1}], oldest first: a window of the
//             stored history, never copied -- EpochRegression::regressor();
//   eq. (10)  G~ = (sum y_t Z_t^T) V_bar^{-1}, V_bar = lambda I + sum Z_t Z_t^T,
//             t = p_i ... T_i - 1, at the start of epoch i --
//             EpochRegression::refit() -> RidgeFactorizer::add_rows(), a
//             Householder QR of the stacked data (detail/ridge_refit.hpp);
//             V_bar is never formed and nothing is inverted;
//   eq. (11)  y~_k = G~_{k-1} Z_k -- formed by the update with y_{k-1}, in
//             the same pass over the state (ShermanMorrisonState::update or
//             SquareRootState::update, detail/rank_one.hpp), and returned by
//             predict() (Predictor, predictor.hpp);
//   the rank-one recursion after eq. (11) -- the same update functions,
//             called by EpochRegression::advance() from update().
// Numerical choices (update form, Auto's threshold, the magnitude bound):
// detail/epoch_regression.hpp and detail/rank_one.hpp.
#pragma once

#include <Eigen/Core>

#include "onlinekf/predictor.hpp"

namespace onlinekf {

template <typename Scalar_>
class OnlinePredictor;

/// OnlinePredictor predicts an m-vector from the outputs alone.
template <typename Scalar_>
struct PredictorTraits<OnlinePredictor<Scalar_>> {
  using Scalar = Scalar_;                          ///< float or double
  static constexpr const char* kName = "OnlinePredictor";  ///< class name
  static constexpr bool kInputs = false;           ///< update(y)
  static constexpr bool kMatrixPrediction = false; ///< predict() -> m-vector
};

/// Algorithm 1: online prediction of the next observation by ridge
/// regression on the past p outputs, with doubling epochs.  The interface
/// (predict, update, coefficients, persistence) is Predictor's.
template <typename Scalar_>
class OnlinePredictor : public Predictor<OnlinePredictor<Scalar_>> {
  using Base = Predictor<OnlinePredictor<Scalar_>>;
  friend Base;

 public:
  /// Predictor for m >= 1 outputs.  Throws std::invalid_argument for m = 0,
  /// beta or lambda not positive and finite, or T_init / past_horizon that
  /// leave p_i >= T_i.
  explicit OnlinePredictor(Eigen::Index m, const OnlinePredictorOptions& options = OnlinePredictorOptions{})
      : Base(detail::RegressionLayout{m, 0, 0}, options) {}

 private:
  static OnlinePredictor from_settings(const detail::RegressionLayout& l, const OnlinePredictorOptions& o) {
    return OnlinePredictor(l.outputs, o);
  }
};

#if defined(ONLINEKF_PRECOMPILED)
// Compiled once in onlinekf::precompiled (src/predictors.cpp).
extern template class Predictor<OnlinePredictor<double>>;
extern template class OnlinePredictor<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class Predictor<OnlinePredictor<float>>;
extern template class OnlinePredictor<float>;
#endif

}  // namespace onlinekf
