// onlinekf::precompiled: the model classes (the system, the Kalman filter
// and its Markov parameters, the simulators) for ONLINEKF_SCALAR (double
// here; models_float.cpp sets float).
#include "onlinekf/closed_loop.hpp"
#include "onlinekf/kalman_filter.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/markov_parameters.hpp"
#include "onlinekf/simulator.hpp"

#ifndef ONLINEKF_SCALAR
#define ONLINEKF_SCALAR double
#endif

namespace onlinekf {

namespace detail {
template Matrix<ONLINEKF_SCALAR> observability_matrix_dynamic<ONLINEKF_SCALAR>(const Matrix<ONLINEKF_SCALAR>&,
                                                                               const Matrix<ONLINEKF_SCALAR>&);
template SteadyStateGains<ONLINEKF_SCALAR> steady_state_gains_dynamic<ONLINEKF_SCALAR>(
    const Matrix<ONLINEKF_SCALAR>&, const Matrix<ONLINEKF_SCALAR>&, const Matrix<ONLINEKF_SCALAR>&,
    const Matrix<ONLINEKF_SCALAR>&);
}  // namespace detail

template class LinearSystem<ONLINEKF_SCALAR>;
template class SteadyStateKalmanFilter<ONLINEKF_SCALAR>;
template class Simulator<ONLINEKF_SCALAR>;
template class ClosedLoopSimulator<ONLINEKF_SCALAR>;
ONLINEKF_MARKOV_INSTANTIATIONS(template, ONLINEKF_SCALAR)

}  // namespace onlinekf
