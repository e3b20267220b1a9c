// onlinekf: umbrella header.  Online learning of the Kalman filter with
// logarithmic regret (Tsiamis & Pappas, IEEE TAC 2023).
//
// One concept per header; the machinery the predictors share (epoch
// schedule, ridge re-fit, rank-one kernels, the state-file container) lives
// in onlinekf/detail/ and is not part of the public API.
#pragma once

#include "onlinekf/version.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/options.hpp"
#include "onlinekf/serialization.hpp"
#include "onlinekf/random.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/example_systems.hpp"
#include "onlinekf/riccati.hpp"
#include "onlinekf/kalman_filter.hpp"
#include "onlinekf/simulator.hpp"
#include "onlinekf/closed_loop.hpp"
#include "onlinekf/markov_parameters.hpp"
#include "onlinekf/online_predictor.hpp"
#include "onlinekf/multi_step_predictor.hpp"
#include "onlinekf/input_predictor.hpp"
#include "onlinekf/aggregated_predictor.hpp"
#include "onlinekf/regret.hpp"
#include "onlinekf/monte_carlo.hpp"
#include "onlinekf/simd.hpp"
