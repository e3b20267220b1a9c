// onlinekf::precompiled: the three predictors and the aggregate for
// ONLINEKF_SCALAR (double here; predictors_float.cpp sets float), their
// shared base and the engine under it (epochs and re-fits, the ridge factor,
// both rank-one forms).  An explicit instantiation of a class does not
// instantiate its base classes, so each level is listed.
#include "onlinekf/aggregated_predictor.hpp"
#include "onlinekf/detail/epoch_regression.hpp"
#include "onlinekf/detail/rank_one.hpp"
#include "onlinekf/detail/ridge_refit.hpp"
#include "onlinekf/input_predictor.hpp"
#include "onlinekf/multi_step_predictor.hpp"
#include "onlinekf/online_predictor.hpp"
#include "onlinekf/predictor.hpp"

#ifndef ONLINEKF_SCALAR
#define ONLINEKF_SCALAR double
#endif

namespace onlinekf {

namespace detail {
template class ShermanMorrisonState<ONLINEKF_SCALAR>;
template class SquareRootState<ONLINEKF_SCALAR>;
template class RidgeFactorizer<ONLINEKF_SCALAR>;
template class EpochRegression<ONLINEKF_SCALAR>;
}  // namespace detail

template class Predictor<OnlinePredictor<ONLINEKF_SCALAR>>;
template class Predictor<MultiStepPredictor<ONLINEKF_SCALAR>>;
template class Predictor<InputPredictor<ONLINEKF_SCALAR>>;
template class OnlinePredictor<ONLINEKF_SCALAR>;
template class MultiStepPredictor<ONLINEKF_SCALAR>;
template class InputPredictor<ONLINEKF_SCALAR>;
template class AggregatedPredictor<ONLINEKF_SCALAR>;

}  // namespace onlinekf
