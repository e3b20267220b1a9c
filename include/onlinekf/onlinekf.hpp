// onlinekf: umbrella header.  Online learning of the Kalman filter with
// logarithmic regret (Tsiamis & Pappas, IEEE TAC 2023).
#pragma once

#include "onlinekf/version.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/serialization.hpp"
#include "onlinekf/linalg.hpp"
#include "onlinekf/random.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/riccati.hpp"
#include "onlinekf/kalman_filter.hpp"
#include "onlinekf/simulator.hpp"
#include "onlinekf/closed_loop.hpp"
#include "onlinekf/markov_parameters.hpp"
#include "onlinekf/recursive_least_squares.hpp"
#include "onlinekf/epoch_regression.hpp"
#include "onlinekf/online_predictor.hpp"
#include "onlinekf/multi_step_predictor.hpp"
#include "onlinekf/input_predictor.hpp"
#include "onlinekf/regret.hpp"
#include "onlinekf/monte_carlo.hpp"
