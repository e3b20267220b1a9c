// Downstream smoke test: only the umbrella header of onlinekf is included.
#include <onlinekf/onlinekf.hpp>

#include <iostream>

int main() {
  // The paper's Section V system.
  const onlinekf::LinearSystem<double> sys = onlinekf::paper_system<double>();
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const double rho = kf.closed_loop_spectral_radius();
  if (!(rho < 1)) {
    std::cerr << "consumer: closed-loop spectral radius " << rho << " is not < 1\n";
    return 1;
  }

  onlinekf::OnlinePredictor<double> pred(1, onlinekf::OnlinePredictorOptions{});
  if (pred.predict().has_value()) {
    std::cerr << "consumer: OnlinePredictor::predict() is not empty before any update\n";
    return 1;
  }

  std::cout << "consumer: OK (closed-loop spectral radius " << rho << ")\n";
  return 0;
}
