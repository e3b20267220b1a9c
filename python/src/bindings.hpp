// onlinekf Python bindings: the pieces of the _core module.
#pragma once

#include <pybind11/pybind11.h>

#include <onlinekf/linear_system.hpp>

namespace onlinekf_py {

/// LinearSystem, solve_dare, SteadyStateKalmanFilter, markov_parameters,
/// input_markov_parameters, regret.
void bind_models(pybind11::module_& m);
/// OnlinePredictor and the Monte Carlo runner.
void bind_predictors(pybind11::module_& m);
/// MultiStepPredictor and InputPredictor (Section VI).
void bind_extensions(pybind11::module_& m);
/// The paper's Section V system.
onlinekf::LinearSystem<double> paper_system();

}  // namespace onlinekf_py
