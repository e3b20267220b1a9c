// onlinekf: closed-loop simulation for Section VI's prediction with inputs.
// The input is an output feedback through the steady-state Kalman filter
// plus a white exploratory excitation,
//   u_k = -L x^_k + sigma xi_k,   xi_k ~ N(0, I_q),
// with x^_k the filter's prediction of x_k from y_0 ... y_{k-1} and
// u_0 ... u_{k-1}, so u_k depends only on the past (as the predictor with
// inputs assumes).  L must stabilise A - B L; the excitation keeps the input
// coefficients G_p^in identifiable (without it u_k is a linear function of
// the past outputs).
#pragma once

#include <Eigen/Dense>

#include <cmath>
#include <cstdint>
#include <string>

#include "onlinekf/error.hpp"
#include "onlinekf/kalman_filter.hpp"
#include "onlinekf/detail/linalg.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/random.hpp"
#include "onlinekf/simulator.hpp"

namespace onlinekf {

/// Settings of ClosedLoopSimulator.
struct ClosedLoopOptions {
  /// Standard deviation sigma >= 0 of the white excitation added to -L x^_k.
  double excitation = 1.0;
};

/// Simulates a LinearSystem under u_k = -L x^_k + sigma xi_k (see the
/// header comment).  The plant noise is the Simulator's for the same seed;
/// the excitation comes from its own seeded stream.
template <typename Scalar_, int N = Eigen::Dynamic, int M = Eigen::Dynamic, int U = Eigen::Dynamic>
class ClosedLoopSimulator {
 public:
  /// The floating-point type.
  using Scalar = Scalar_;
  /// The simulated system type.
  using System = LinearSystem<Scalar, N, M, U>;
  /// The feedback gain type (q x n).
  using FeedbackMatrix = Eigen::Matrix<Scalar, U, N>;
  /// Output vector type (m).
  using OutputVector = typename System::OutputVector;
  /// Input vector type (q).
  using InputVector = typename System::InputVector;

  /// Throws std::invalid_argument if the system has no inputs, L is not
  /// q x n or not finite, L does not stabilise A - B L (rho >= 1), or the
  /// excitation is negative or not finite; DareError if the Kalman filter
  /// does not exist.
  template <typename DL>
  ClosedLoopSimulator(const System& system, const Eigen::MatrixBase<DL>& L, std::uint64_t seed,
                      const ClosedLoopOptions& options = ClosedLoopOptions{})
      : plant_(system, seed), filter_(system), excitation_rng_(seed ^ 0xD1B54A32D192ED03ull) {
    init(detail::to_dynamic(L), options);
  }

  /// The plant simulator.
  const Simulator<Scalar, N, M, U>& plant() const { return plant_; }
  /// The Kalman filter behind the feedback (its state is x^_k).
  const SteadyStateKalmanFilter<Scalar, N, M, U>& filter() const { return filter_; }
  /// The feedback gain L.
  const FeedbackMatrix& feedback() const { return L_; }
  /// rho(A - B L) < 1.
  Scalar closed_loop_spectral_radius() const { return rho_; }

  /// One step: u_k = -L x^_k + sigma xi_k into `u` (size q), then y_k into
  /// `y` (size m); the plant advances with u_k and the filter consumes
  /// (y_k, u_k).
  void step_into(Eigen::Ref<OutputVector> y, Eigen::Ref<InputVector> u) {
    const System& sys = plant_.system();
    if (y.size() != sys.m() || u.size() != sys.q())
      detail::throw_invalid_argument("ClosedLoopSimulator::step: y must have " + std::to_string(sys.m()) +
                                     " and u " + std::to_string(sys.q()) + " entries, got " +
                                     std::to_string(y.size()) + " and " + std::to_string(u.size()));
    excitation_rng_.fill(xi_);
    u.noalias() = -L_ * filter_.state();
    u += sigma_ * xi_;
    plant_.step_into(y, u);
    filter_.update(y, u);
  }

 private:
  // The constructor's checks and set-up on a dynamic-size L (defined below
  // the class, so that the precompiled library holds it for double).
  void init(const detail::Matrix<Scalar>& L, const ClosedLoopOptions& options);

  Simulator<Scalar, N, M, U> plant_;
  SteadyStateKalmanFilter<Scalar, N, M, U> filter_;
  NormalGenerator excitation_rng_;
  FeedbackMatrix L_;
  Scalar rho_{};
  Scalar sigma_{};
  InputVector xi_;
};

template <typename Scalar_, int N, int M, int U>
void ClosedLoopSimulator<Scalar_, N, M, U>::init(const detail::Matrix<Scalar>& L, const ClosedLoopOptions& options) {
  const System& system = plant_.system();
  const char* who = "ClosedLoopSimulator";
  if (system.q() < 1) detail::throw_invalid_argument(std::string(who) + ": the system has no inputs (B is n x 0)");
  detail::check_shape(who, "L", L, system.q(), system.n());
  detail::check_finite(who, "L", L);
  if (!(options.excitation >= 0.0) || !std::isfinite(options.excitation))
    detail::throw_invalid_argument(std::string(who) + ": excitation must be >= 0 and finite, got " +
                                   std::to_string(options.excitation));
  detail::copy_elementwise(L_, L);
  rho_ = detail::spectral_radius_dynamic<Scalar>(detail::to_dynamic(system.A()) -
                                                 detail::multiply(detail::to_dynamic(system.B()), L));
  if (!(rho_ < Scalar(1)))
    detail::throw_invalid_argument(std::string(who) + ": L does not stabilise the loop: rho(A - B L) = " +
                                   std::to_string(double(rho_)) + " >= 1");
  sigma_ = static_cast<Scalar>(options.excitation);
  xi_ = InputVector::Zero(system.q());
}

#if defined(ONLINEKF_PRECOMPILED)
extern template class ClosedLoopSimulator<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class ClosedLoopSimulator<float>;
#endif

}  // namespace onlinekf
