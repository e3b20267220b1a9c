// onlinekf::precompiled: the model classes for double (the system, the
// Kalman filter and its Markov parameters, the simulators).
#include "onlinekf/closed_loop.hpp"
#include "onlinekf/kalman_filter.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/markov_parameters.hpp"
#include "onlinekf/simulator.hpp"

namespace onlinekf {

namespace detail {
template Matrix<double> observability_matrix_dynamic<double>(const Matrix<double>&, const Matrix<double>&);
template SteadyStateGains<double> steady_state_gains_dynamic<double>(const Matrix<double>&, const Matrix<double>&,
                                                                     const Matrix<double>&, const Matrix<double>&);
}  // namespace detail

template class LinearSystem<double>;
template class SteadyStateKalmanFilter<double>;
template class Simulator<double>;
template class ClosedLoopSimulator<double>;
template Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic> markov_parameters(
    const SteadyStateKalmanFilter<double>&, std::size_t);
template Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic> input_markov_parameters(
    const SteadyStateKalmanFilter<double>&, std::size_t);

}  // namespace onlinekf
