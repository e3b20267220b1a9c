// onlinekf::precompiled: the three predictors for double, their shared base
// and the engine under it (epochs and re-fits, the ridge factor, both
// rank-one forms).  An explicit instantiation of a class does not
// instantiate its base classes, so each level is listed.
#include "onlinekf/aggregated_predictor.hpp"
#include "onlinekf/detail/epoch_regression.hpp"
#include "onlinekf/detail/rank_one.hpp"
#include "onlinekf/detail/ridge_refit.hpp"
#include "onlinekf/input_predictor.hpp"
#include "onlinekf/multi_step_predictor.hpp"
#include "onlinekf/online_predictor.hpp"
#include "onlinekf/predictor.hpp"

namespace onlinekf {

namespace detail {
template class ShermanMorrisonState<double>;
template class SquareRootState<double>;
template class RidgeFactorizer<double>;
template class EpochRegression<double>;
}  // namespace detail

template class Predictor<OnlinePredictor<double>>;
template class Predictor<MultiStepPredictor<double>>;
template class Predictor<InputPredictor<double>>;
template class OnlinePredictor<double>;
template class MultiStepPredictor<double>;
template class InputPredictor<double>;
template class AggregatedPredictor<double>;

}  // namespace onlinekf
