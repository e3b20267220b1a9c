// onlinekf: the steady-state Kalman filter in predictor form (eq. 3):
//   x^_{k+1} = A x^_k + B u_k + K e_k,   x^_0 = 0
//   y^_k     = C x^_k,                   e_k = y_k - y^_k
// with K = A P C^T (C P C^T + R)^{-1} (Proposition 1) and P the stabilizing
// solution of the filter DARE (eq. 6), obtained from solve_dare by duality.
#pragma once

#include <Eigen/Dense>

#include <cstddef>
#include <cstdint>
#include <type_traits>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

#include "onlinekf/detail/linalg.hpp"
#include "onlinekf/detail/types.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/linear_system.hpp"
#include "onlinekf/riccati.hpp"
#include "onlinekf/serialization.hpp"

namespace onlinekf {

namespace detail {

/// What the steady-state filter of (A, C, Q, R) needs, on dynamic sizes.
template <typename Scalar>
struct SteadyStateGains {
  Matrix<Scalar> P;     ///< filter DARE solution (eq. 6)
  Matrix<Scalar> K;     ///< gain A P C^T R_bar^{-1} (Proposition 1)
  Matrix<Scalar> Rbar;  ///< C P C^T + R (eq. 23)
  Matrix<Scalar> F;     ///< A - K C
  Scalar rho{};         ///< rho(A - K C)
};

/// The filter's DARE and gain for every SteadyStateKalmanFilter<Scalar, ...>
/// (one instantiation per Scalar, whatever the compile-time sizes).
template <typename Scalar>
SteadyStateGains<Scalar> steady_state_gains_dynamic(const Matrix<Scalar>& A, const Matrix<Scalar>& C,
                                                    const Matrix<Scalar>& Q, const Matrix<Scalar>& R) {
  // P = A P A^T - A P C^T (C P C^T + R)^{-1} C P A^T + Q: the dual of the
  // control DARE with (A^T, C^T).
  // The dual problem's failures are reworded in the filter's terms:
  // (A^T, C^T) not stabilizable is (A, C) not detectable, and (A^T, Q) not
  // detectable is (A, Q^{1/2}) not stabilizable.
  DareSolution<Scalar> dare;
  try {
    dare = solve_dare_dynamic<Scalar>(transposed(A), transposed(C), Q, R, DareOptions{});
  } catch (const DareError& e) {
    const std::string what = e.what();
    const auto from = what.find("lambda = "), to = what.find(" is ", from);
    const std::string mode = from == std::string::npos ? std::string() : what.substr(from, to - from);
    const char* who = "SteadyStateKalmanFilter: ";
    if (e.reason() == DareFailure::NotStabilizable)
      throw_dare_error(e.reason(), who + std::string("(A, C) is not detectable: the mode ") + mode +
                                       " is unobservable");
    if (e.reason() == DareFailure::NotDetectable)
      throw_dare_error(e.reason(), who + std::string("(A, Q^{1/2}) is not stabilizable: the mode ") + mode +
                                       " is not excited by the noise");
    throw_dare_error(e.reason(), who + what);
  }
  SteadyStateGains<Scalar> g;
  g.P = std::move(dare.X);
  // The DARE's final check has already formed, for the dual problem,
  // S = R + C P C^T = R_bar (eq. 23) and L = R_bar^{-1} C P A^T = K^T by a
  // Cholesky solve: K = A P C^T R_bar^{-1} without an inverse.
  g.Rbar = std::move(dare.S);
  g.K = transposed(dare.L);
  g.F = A - multiply(g.K, C);
  g.rho = spectral_radius_dynamic(g.F);
  return g;
}

#if defined(ONLINEKF_PRECOMPILED)
extern template SteadyStateGains<double> steady_state_gains_dynamic<double>(const Matrix<double>&,
                                                                            const Matrix<double>&,
                                                                            const Matrix<double>&,
                                                                            const Matrix<double>&);
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template SteadyStateGains<float> steady_state_gains_dynamic<float>(const Matrix<float>&, const Matrix<float>&,
                                                                          const Matrix<float>&, const Matrix<float>&);
#endif

}  // namespace detail

/// The Kalman filter oracle of the paper: knows the model, runs in steady state.
template <typename Scalar_, int N = Eigen::Dynamic, int M = Eigen::Dynamic, int U = Eigen::Dynamic>
class SteadyStateKalmanFilter {
 public:
  using Scalar = Scalar_;
  using System = LinearSystem<Scalar, N, M, U>;
  using StateMatrix = typename System::StateMatrix;
  using GainMatrix = Eigen::Matrix<Scalar, N, M>;
  using OutputCovariance = typename System::OutputCovariance;
  using StateVector = typename System::StateVector;
  using OutputVector = typename System::OutputVector;
  using InputVector = typename System::InputVector;

  /// Solves the filter DARE for `system`.  Throws DareError when (A, C) is not
  /// detectable, (A, Q^{1/2}) not stabilizable, or no stabilizing P exists.
  explicit SteadyStateKalmanFilter(const System& system) : system_(system) {
    const auto g = detail::steady_state_gains_dynamic<Scalar>(
        detail::to_dynamic(system.A()), detail::to_dynamic(system.C()), detail::to_dynamic(system.Q()),
        detail::to_dynamic(system.R()));
    detail::copy_elementwise(P_, g.P);
    detail::copy_elementwise(Rbar_, g.Rbar);
    detail::copy_elementwise(K_, g.K);
    detail::copy_elementwise(closed_loop_, g.F);
    rho_closed_ = g.rho;
    xhat_ = StateVector::Zero(system.n());
    tmp_ = StateVector::Zero(system.n());
    ahead_ = StateVector::Zero(system.n());
    tmp_ahead_ = StateVector::Zero(system.n());
    yhat_ = OutputVector::Zero(system.m());
  }

  /// The model the filter was built for.
  const System& system() const { return system_; }
  /// Steady-state prediction error covariance P (eq. 6).
  const StateMatrix& error_covariance() const { return P_; }
  /// Kalman gain K = A P C^T (C P C^T + R)^{-1} (Proposition 1).
  const GainMatrix& gain() const { return K_; }
  /// Innovation covariance R_bar = C P C^T + R (eq. 23).
  const OutputCovariance& innovation_covariance() const { return Rbar_; }
  /// Closed-loop matrix A - K C.
  const StateMatrix& closed_loop_matrix() const { return closed_loop_; }
  /// rho(A - K C) < 1 (Proposition 1).
  Scalar closed_loop_spectral_radius() const { return rho_closed_; }

  /// Current state prediction x^_k.
  const StateVector& state() const { return xhat_; }
  /// Number of observations consumed so far (k).
  std::size_t n_observed() const { return k_; }

  /// Prediction y^_k = C x^_k of the next observation (eq. 3).
  OutputVector predict() const { return system_.C() * xhat_; }

  /// Allocation-free prediction: writes y^_k = C x^_k into `out` (size m).
  void predict(Eigen::Ref<OutputVector> out) const {
    check_out(out);
    out.noalias() = system_.C() * xhat_;
  }

  /// The f-step oracle of Section VI: C A^j x^_k for j = 0 ... f, as the
  /// columns of an m x (f + 1) matrix (the forecast of y_k ... y_{k+f} from
  /// y_0 ... y_{k-1}, with no future inputs).  Allocates.
  Eigen::Matrix<Scalar, M, Eigen::Dynamic> predict_ahead(std::size_t horizon) const {
    Eigen::Matrix<Scalar, M, Eigen::Dynamic> out(system_.m(), static_cast<Eigen::Index>(horizon) + 1);
    StateVector x = xhat_;
    for (Eigen::Index j = 0; j < out.cols(); ++j) {
      out.col(j).noalias() = system_.C() * x;
      if (j + 1 < out.cols()) x = system_.A() * x;
    }
    return out;
  }

  /// Allocation-free f-step oracle: column j of `out` (m x (f + 1), any
  /// f >= 0) becomes C A^j x^_k.  Not const: it propagates A^j x^_k in the
  /// filter's own scratch vectors (so two threads must not call it on one
  /// filter at once; the allocating overload is const).
  void predict_ahead(Eigen::Ref<Eigen::Matrix<Scalar, M, Eigen::Dynamic>> out) {
    if (out.rows() != system_.m() || out.cols() < 1)
      detail::throw_invalid_argument("SteadyStateKalmanFilter::predict_ahead: out must have " +
                                     std::to_string(system_.m()) + " rows and at least one column, got " +
                                     detail::shape_string(out.rows(), out.cols()));
    ahead_ = xhat_;
    for (Eigen::Index j = 0; j < out.cols(); ++j) {
      out.col(j).noalias() = system_.C() * ahead_;
      if (j + 1 < out.cols()) {
        tmp_ahead_.noalias() = system_.A() * ahead_;
        ahead_.swap(tmp_ahead_);
      }
    }
  }

  /// Consumes y_k: x^_{k+1} = A x^_k + K (y_k - C x^_k) (eq. 3).  Throws
  /// std::invalid_argument (and changes nothing) if y has the wrong size or a
  /// non-finite entry.
  template <typename DY>
  void update(const Eigen::MatrixBase<DY>& y) {
    check_y(y);
    // With inputs and none given, u_k = 0.
    innovation(y);
    advance(yhat_);
  }

  /// Consumes y_k and the input u_k: x^_{k+1} = A x^_k + B u_k + K e_k
  /// (Section VI, prediction with inputs).
  template <typename DY, typename DU>
  void update(const Eigen::MatrixBase<DY>& y, const Eigen::MatrixBase<DU>& u) {
    check_y(y);
    if (u.size() != system_.q())
      detail::throw_invalid_argument("SteadyStateKalmanFilter::update: u must have " + std::to_string(system_.q()) +
                                     " entries, got " + std::to_string(u.size()));
    if (!u.allFinite())
      detail::throw_invalid_argument("SteadyStateKalmanFilter::update: u has a NaN or infinite entry");
    innovation(y);
    advance(yhat_);
    xhat_.noalias() += system_.B() * u;
  }

  /// Restarts from x^_0 = 0.
  void reset() {
    xhat_.setZero();
    k_ = 0;
  }

  /// Payload version of the filter's state files (serialization.hpp).
  static constexpr std::uint32_t kStateVersion = 1;

  /// The model and the exact filter state (x^_k, k) as a versioned binary
  /// image; deserialize() re-solves the DARE for the model (deterministic)
  /// and continues bit for bit.
  std::string serialize() const {
    StateWriter w("SteadyStateKalmanFilter", kStateVersion);
    w.put("scalar", std::is_same_v<Scalar, float> ? "float32" : "float64");
    w.put_array("A", system_.A()).put_array("B", system_.B()).put_array("C", system_.C());
    w.put_array("Q", system_.Q()).put_array("R", system_.R());
    w.put_array("xhat", xhat_).put("k", static_cast<std::uint64_t>(k_));
    return w.bytes();
  }

  /// The filter saved by serialize().  Throws StateFormatError (a
  /// std::invalid_argument) for a corrupted, truncated or foreign image or
  /// a model that is not valid; DareError if its DARE has no solution.
  static SteadyStateKalmanFilter deserialize(std::string_view bytes) {
    const StateReader r(bytes, "SteadyStateKalmanFilter", kStateVersion);
    const std::string scalar = r.get_string("scalar");
    const char* expected = std::is_same_v<Scalar, float> ? "float32" : "float64";
    if (scalar != expected)
      detail::throw_state_format_error("state file: scalar type '" + scalar + "', expected '" + expected + "'");
    using Dyn = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
    const Dyn A = r.get_array<Scalar>("A"), B = r.get_array<Scalar>("B"), C = r.get_array<Scalar>("C");
    const Dyn Q = r.get_array<Scalar>("Q"), R = r.get_array<Scalar>("R");
    std::optional<System> sys;
    try {
      sys.emplace(A, B, C, Q, R);
    } catch (const std::invalid_argument& e) {
      detail::throw_state_format_error(std::string("state file: invalid model: ") + e.what());
    }
    SteadyStateKalmanFilter f(*sys);
    const Dyn x = r.get_array<Scalar>("xhat", sys->n(), 1);
    if (!x.allFinite()) detail::throw_state_format_error("state file: record 'xhat' has a non-finite entry");
    f.xhat_ = x;
    f.k_ = static_cast<std::size_t>(r.get_u64("k"));
    return f;
  }

  /// Writes serialize() to the file `path` (std::runtime_error if it cannot).
  void save(const std::string& path) const { save_state_file(path, serialize()); }

  /// The filter saved to `path` by save(); StateFormatError for a bad file.
  static SteadyStateKalmanFilter load(const std::string& path) { return deserialize(load_state_file(path)); }

 private:
  template <typename DY>
  void check_y(const Eigen::MatrixBase<DY>& y) const {
    if (y.size() != system_.m())
      detail::throw_invalid_argument("SteadyStateKalmanFilter::update: y must have " + std::to_string(system_.m()) +
                                     " entries, got " + std::to_string(y.size()));
    if (!y.allFinite())
      detail::throw_invalid_argument("SteadyStateKalmanFilter::update: y has a NaN or infinite entry");
  }
  template <typename DO>
  void check_out(const DO& out) const {
    if (out.size() != system_.m())
      detail::throw_invalid_argument("SteadyStateKalmanFilter::predict: out must have " +
                                     std::to_string(system_.m()) + " entries, got " + std::to_string(out.size()));
  }
  // e_k = y_k - C x^_k (eq. 3) into yhat_: y is copied entry by entry, then
  // C x^_k is subtracted, the order in which Eigen evaluates `y - C * x`.
  // (m is small; Eigen's vectorised copy of a caller's short float vector
  // makes GCC 12 report a -Warray-bounds false positive at -O3 in the
  // caller's translation unit.)
  template <typename DY>
  void innovation(const Eigen::MatrixBase<DY>& y) {
    for (Eigen::Index i = 0; i < yhat_.size(); ++i) yhat_(i) = y(i);
    yhat_.noalias() -= system_.C() * xhat_;
  }

  // x^ <- A x^ + K e, without a temporary.
  void advance(const OutputVector& e) {
    detail::affine_step(xhat_, tmp_, system_.A(), K_, e);
    ++k_;
  }

  System system_;
  StateMatrix P_;
  OutputCovariance Rbar_;
  GainMatrix K_;
  StateMatrix closed_loop_;
  Scalar rho_closed_{};
  StateVector xhat_;
  StateVector tmp_;
  StateVector ahead_, tmp_ahead_;  // scratch of predict_ahead(out)
  OutputVector yhat_;  // scratch: the innovation e_k
  std::size_t k_ = 0;
};

#if defined(ONLINEKF_PRECOMPILED)
extern template class SteadyStateKalmanFilter<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class SteadyStateKalmanFilter<float>;
#endif

}  // namespace onlinekf
