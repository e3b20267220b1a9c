// onlinekf::precompiled: monte_carlo() for the dynamic-size double system
// (the specification overload; the other two forward to it).
#include "onlinekf/monte_carlo.hpp"

namespace onlinekf {

template std::vector<MonteCarloSeries> monte_carlo<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic>(
    const LinearSystem<double>&, const std::vector<PredictorSpec>&, const MonteCarloOptions&);

}  // namespace onlinekf
