// onlinekf: seeded simulation of a LinearSystem (eq. 1):
//   y_k = C x_k + v_k,  x_{k+1} = A x_k + B u_k + w_k,  x_0 ~ N(0, Sigma_0).
// By default Sigma_0 = P, the steady-state filter covariance (Assumption 3),
// so the Kalman filter started at x^_0 = 0 is in steady state from k = 0.
#pragma once

#include <Eigen/Dense>

#include <cstdint>

#include "onlinekf/error.hpp"
#include "onlinekf/kalman_filter.hpp"
#include "onlinekf/detail/linalg.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/random.hpp"

namespace onlinekf {

/// Draws observations of a LinearSystem.  The same seed gives the same
/// sequence.  Per step the noise is drawn as v_k (m samples) then w_k (n).
template <typename Scalar_, int N = Eigen::Dynamic, int M = Eigen::Dynamic, int U = Eigen::Dynamic>
class Simulator {
 public:
  using Scalar = Scalar_;
  using System = LinearSystem<Scalar, N, M, U>;
  using StateMatrix = typename System::StateMatrix;
  using StateVector = typename System::StateVector;
  using OutputVector = typename System::OutputVector;
  using OutputCovariance = typename System::OutputCovariance;

  /// x_0 ~ N(0, P) with P the steady-state Kalman covariance (Assumption 3).
  /// Throws DareError if the filter DARE has no stabilizing solution.
  Simulator(const System& system, std::uint64_t seed);

  /// x_0 ~ N(0, Sigma0); Sigma0 must be n x n symmetric PSD and finite.
  template <typename DS>
  Simulator(const System& system, std::uint64_t seed, const Eigen::MatrixBase<DS>& Sigma0)
      : system_(system), rng_(seed) {
    init(detail::to_dynamic(Sigma0));
  }

  /// The simulated system.
  const System& system() const { return system_; }
  /// Current state x_k (the state behind the next observation).
  const StateVector& state() const { return x_; }
  /// Number of steps taken (k).
  std::size_t time() const { return k_; }

  /// Returns y_k and advances to x_{k+1} with u_k = 0.
  OutputVector step() {
    OutputVector y(system_.m());
    step_into(y);
    return y;
  }

  /// Returns y_k and advances to x_{k+1} = A x_k + B u_k + w_k.
  template <typename DU>
  OutputVector step(const Eigen::MatrixBase<DU>& u) {
    OutputVector y(system_.m());
    step_into(y, u);
    return y;
  }

  /// Allocation-free step: writes y_k into `y` (size m), advances with u_k = 0.
  void step_into(Eigen::Ref<OutputVector> y) {
    check_y(y);
    observe(y);
    propagate();
  }

  /// Allocation-free step with input u_k (size q).
  template <typename DU>
  void step_into(Eigen::Ref<OutputVector> y, const Eigen::MatrixBase<DU>& u) {
    check_y(y);
    if (u.size() != system_.q())
      detail::throw_invalid_argument("Simulator::step: u must have " + std::to_string(system_.q()) +
                                     " entries, got " + std::to_string(u.size()));
    if (!u.allFinite()) detail::throw_invalid_argument("Simulator::step: u has a NaN or infinite entry");
    observe(y);
    propagate();
    x_.noalias() += system_.B() * u;
  }

 private:
  // The constructors' checks and set-up, on a dynamic-size Sigma0 (defined
  // below the class, so that the precompiled library holds it for double).
  void init(const detail::Matrix<Scalar>& Sigma0);

  void check_y(const Eigen::Ref<OutputVector>& y) const {
    if (y.size() != system_.m())
      detail::throw_invalid_argument("Simulator::step: y must have " + std::to_string(system_.m()) +
                                     " entries, got " + std::to_string(y.size()));
  }
  // y_k = C x_k + v_k.
  void observe(Eigen::Ref<OutputVector> y) {
    rng_.fill(noise_y_);
    y.noalias() = system_.C() * x_;
    y.noalias() += Rh_ * noise_y_;
  }
  // x_{k+1} = A x_k + w_k, w_k = Q^{1/2} xi (the input term is added by the caller).
  void propagate() {
    rng_.fill(noise_x_);
    detail::affine_step(x_, next_, system_.A(), Qh_, noise_x_);
    ++k_;
  }

  System system_;
  NormalGenerator rng_;
  StateMatrix Qh_;
  OutputCovariance Rh_;
  StateVector x_;
  StateVector noise_x_;
  StateVector next_;
  OutputVector noise_y_;
  std::size_t k_ = 0;
};

template <typename Scalar_, int N, int M, int U>
Simulator<Scalar_, N, M, U>::Simulator(const System& system, std::uint64_t seed) : system_(system), rng_(seed) {
  init(detail::to_dynamic(SteadyStateKalmanFilter<Scalar, N, M, U>(system).error_covariance()));
}

template <typename Scalar_, int N, int M, int U>
void Simulator<Scalar_, N, M, U>::init(const detail::Matrix<Scalar>& Sigma0) {
  const char* who = "Simulator";
  detail::check_shape(who, "Sigma0", Sigma0, system_.n(), system_.n());
  detail::check_finite(who, "Sigma0", Sigma0);
  detail::check_symmetric_psd(who, "Sigma0", Sigma0);
  Qh_ = detail::psd_sqrt(system_.Q());
  detail::copy_elementwise(Rh_, detail::cholesky_lower_dynamic(detail::to_dynamic(system_.R())));
  x_ = StateVector::Zero(system_.n());
  noise_x_ = StateVector::Zero(system_.n());
  next_ = StateVector::Zero(system_.n());
  noise_y_ = OutputVector::Zero(system_.m());
  const StateMatrix S0h = detail::psd_sqrt(Sigma0);
  rng_.fill(noise_x_);
  x_.noalias() = S0h * noise_x_;
}

#if defined(ONLINEKF_PRECOMPILED)
extern template class Simulator<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class Simulator<float>;
#endif

}  // namespace onlinekf
