// Helpers shared by the C++ tests: the small test systems that are not the
// paper's (those come from onlinekf/example_systems.hpp), simulated output
// sequences, bit-for-bit comparison, and the message of an expected
// std::invalid_argument.  Each test file is its own executable and includes
// what it uses; everything here is a template or inline, so a file pays only
// for what it calls.
#pragma once

#include <catch2/catch.hpp>

#include <onlinekf/example_systems.hpp>
#include <onlinekf/linear_system.hpp>
#include <onlinekf/options.hpp>
#include <onlinekf/random.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <random>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace onlinekf_test {

/// A stable single-output system: A = [0.5 0.2; 0 -0.3] (rho(A) = 0.5),
/// C = [1 0], Q = I, R = 1.
template <typename Scalar = double>
onlinekf::LinearSystem<Scalar> stable_siso_system() {
  Eigen::Matrix<Scalar, 2, 2> A;
  A << Scalar(0.5), Scalar(0.2), 0, Scalar(-0.3);
  const Eigen::Matrix<Scalar, 1, 2> C(1, 0);
  // Dynamic 1 x 1 R: assigning a fixed 1 x 1 matrix to the system's dynamic R
  // trips a GCC 12 -O3 -Warray-bounds false positive inside Eigen.
  using Dynamic = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  const Dynamic R = Dynamic::Identity(1, 1);
  return onlinekf::LinearSystem<Scalar>(A, C, Eigen::Matrix<Scalar, 2, 2>::Identity(), R);
}

/// A stable system with two outputs: A as stable_siso_system(),
/// C = [1 0; 0.5 1], Q = I, R = diag(1, 0.5).
template <typename Scalar = double>
onlinekf::LinearSystem<Scalar> stable_mimo_system() {
  Eigen::Matrix<Scalar, 2, 2> A, C, R;
  A << Scalar(0.5), Scalar(0.2), 0, Scalar(-0.3);
  C << 1, 0, Scalar(0.5), 1;
  R << 1, 0, 0, Scalar(0.5);
  return onlinekf::LinearSystem<Scalar>(A, C, Eigen::Matrix<Scalar, 2, 2>::Identity(), R);
}

/// A stable two-output system (n = 3, m = 2) with correlated noises:
///   A = [0.8 0.2 0; -0.1 0.7 0.3; 0 0.1 0.5],  C = [1 0 0; 0 1 1],
///   Q = [1 0.2 0; 0.2 0.5 0.1; 0 0.1 0.3],     R = [1 0.3; 0.3 0.5].
/// The scipy literals of test_kalman_filter.cpp and test_markov_parameters.cpp
/// are computed for it.
template <typename Scalar = double>
onlinekf::LinearSystem<Scalar> correlated_two_output_system() {
  Eigen::Matrix<Scalar, 3, 3> A, Q;
  A << Scalar(0.8), Scalar(0.2), 0, Scalar(-0.1), Scalar(0.7), Scalar(0.3), 0, Scalar(0.1), Scalar(0.5);
  Q << 1, Scalar(0.2), 0, Scalar(0.2), Scalar(0.5), Scalar(0.1), 0, Scalar(0.1), Scalar(0.3);
  Eigen::Matrix<Scalar, 2, 3> C;
  C << 1, 0, 0, 0, 1, 1;
  Eigen::Matrix<Scalar, 2, 2> R;
  R << 1, Scalar(0.3), Scalar(0.3), Scalar(0.5);
  return onlinekf::LinearSystem<Scalar>(A, C, Q, R);
}

/// onlinekf::paper_system() with compile-time sizes N, M, U (Eigen::Dynamic
/// or fixed; a fixed U gives B = 0).
template <typename Scalar, int N, int M, int U>
onlinekf::LinearSystem<Scalar, N, M, U> paper_system_sized() {
  const onlinekf::LinearSystem<Scalar> p = onlinekf::paper_system<Scalar>();
  return onlinekf::LinearSystem<Scalar, N, M, U>(p.A(), p.C(), p.Q(), p.R());
}

/// scipy's solution of the filter DARE of a test system: the error
/// covariance P, the gain K = A P C^T R_bar^{-1}, R_bar = C P C^T + R and
/// rho(A - K C).
struct ScipyFilter {
  Eigen::MatrixXd P, K, Rbar;
  double rho;
};

/// ScipyFilter of onlinekf::paper_system(), from
///   python3 -c "import numpy as np, scipy.linalg as sl; np.set_printoptions(precision=17); A=np.array([[1,1,0],[0,1,1],[0,0,0.9]]); C=np.array([[1.,0,0]]); Q=np.eye(3); R=np.eye(1); P=sl.solve_discrete_are(A.T,C.T,Q,R); Rb=C@P@C.T+R; K=A@P@C.T@np.linalg.inv(Rb); print(repr(P), repr(K), repr(Rb), repr(max(abs(np.linalg.eigvals(A-K@C)))))"
inline ScipyFilter paper_scipy() {
  ScipyFilter s{Eigen::MatrixXd(3, 3), Eigen::MatrixXd(3, 1), Eigen::MatrixXd(1, 1), 0.47836965159422074};
  s.P << 9.562414408610648, 9.360029651241188, 2.330193378131572,  //
      9.360029651241188, 14.179281827925, 4.433425040327061,       //
      2.330193378131572, 4.433425040327061, 3.071604063416267;
  s.K << 1.7914885108489929, 1.1067756459018219, 0.19855063048925303;
  s.Rbar << 10.562414408610648;
  return s;
}

/// ScipyFilter of correlated_two_output_system(), from
///   python3 -c "import numpy as np, scipy.linalg as sl; np.set_printoptions(precision=17); A=np.array([[0.8,0.2,0],[-0.1,0.7,0.3],[0,0.1,0.5]]); C=np.array([[1.,0,0],[0,1,1]]); Q=np.array([[1,0.2,0],[0.2,0.5,0.1],[0,0.1,0.3]]); R=np.array([[1,0.3],[0.3,0.5]]); P=sl.solve_discrete_are(A.T,C.T,Q,R); Rb=C@P@C.T+R; K=A@P@C.T@np.linalg.inv(Rb); print(repr(P), repr(K), repr(Rb), repr(max(abs(np.linalg.eigvals(A-K@C)))))"
inline ScipyFilter two_output_scipy() {
  ScipyFilter s{Eigen::MatrixXd(3, 3), Eigen::MatrixXd(3, 2), Eigen::MatrixXd(2, 2), 0.3668767751271897};
  s.P << 1.4307001640432306, 0.2692676353681102, 0.01861847841877782,  //
      0.2692676353681102, 0.6163152814393319, 0.11885119326004691,     //
      0.01861847841877782, 0.11885119326004691, 0.347456312158236;
  s.K << 0.47946102208419306, 0.05611235323000255,  //
      -0.07415832542073718, 0.39337470340076347,    //
      -0.03130014565725993, 0.1910527724602699;
  s.Rbar << 2.4307001640432304, 0.587886113786888, 0.587886113786888, 1.7014739801176617;
  return s;
}

/// correlated_two_output_system() driven by one input through B = [0; 0.5; 1]
/// (C B = [0; 1.5]).
template <typename Scalar = double>
onlinekf::LinearSystem<Scalar> correlated_input_system() {
  const onlinekf::LinearSystem<Scalar> plant = correlated_two_output_system<Scalar>();
  const Eigen::Matrix<Scalar, 3, 1> B(0, Scalar(0.5), 1);
  return onlinekf::LinearSystem<Scalar>(plant.A(), B, plant.C(), plant.Q(), plant.R());
}

/// y_0 ... y_{N-1} of `sys` simulated from `seed` (Simulator's default x_0),
/// as the columns of an m x N matrix.
template <typename System>
Eigen::MatrixXd simulate_outputs(const System& sys, std::uint64_t seed, std::size_t N) {
  onlinekf::Simulator<double> sim(sys, seed);
  Eigen::MatrixXd Y(sys.m(), static_cast<Eigen::Index>(N));
  Eigen::VectorXd y(sys.m());
  for (Eigen::Index k = 0; k < Y.cols(); ++k) {
    sim.step_into(y);
    Y.col(k) = y;
  }
  return Y;
}

/// q x N standard normal inputs u_0 ... u_{N-1} (columns) from `seed`: the
/// draws of NormalGenerator(seed).fill() on an N x q matrix, transposed.
inline Eigen::MatrixXd normal_inputs(Eigen::Index q, Eigen::Index N, std::uint64_t seed) {
  Eigen::MatrixXd U(N, q);
  onlinekf::NormalGenerator(seed).fill(U);
  return U.transpose();
}

/// |a_ij - b_ij| <= tol * max(1, |b_ij|) for every entry (and equal shapes).
template <typename DA, typename DB>
bool close_entries(const Eigen::MatrixBase<DA>& a, const Eigen::MatrixBase<DB>& b, double tol) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) return false;
  for (Eigen::Index i = 0; i < a.rows(); ++i)
    for (Eigen::Index j = 0; j < a.cols(); ++j) {
      const double ai = static_cast<double>(a(i, j));
      const double bi = static_cast<double>(b(i, j));
      if (!(std::abs(ai - bi) <= tol * std::max(1.0, std::abs(bi)))) return false;
    }
  return true;
}

/// Fixed point of X = F X F^T + W by plain iteration (F stable).  Converges
/// linearly with rate rho(F)^2; stops when the update is at rounding level.
template <typename DF, typename DW>
Eigen::MatrixXd lyapunov_iterate(const Eigen::MatrixBase<DF>& F, const Eigen::MatrixBase<DW>& W) {
  Eigen::MatrixXd X = W;
  for (int it = 0; it < 100000; ++it) {
    Eigen::MatrixXd Xn = F * X * F.transpose() + W;
    const double change = (Xn - X).norm();
    X = Xn;
    if (change <= 1e-14 * X.norm()) return X;
  }
  FAIL("lyapunov_iterate did not converge");
  return X;
}

/// Predictor options with T_init, beta and the update method set (lambda = 1).
inline onlinekf::OnlinePredictorOptions predictor_options(onlinekf::UpdateMethod method, std::size_t t_init = 20,
                                                          double beta = 2.0) {
  onlinekf::OnlinePredictorOptions o;
  o.beta = beta;
  o.lambda = 1.0;
  o.t_init = t_init;
  o.method = method;
  return o;
}

/// a and b have the same shape and the same bits (NaN payloads and signed
/// zeros included).
template <typename DA, typename DB>
bool same_bits(const Eigen::MatrixBase<DA>& a, const Eigen::MatrixBase<DB>& b) {
  static_assert(std::is_same<typename DA::Scalar, typename DB::Scalar>::value, "same_bits: same Scalar types");
  using Plain = typename DA::PlainObject;
  const Plain pa = a, pb = b;
  return pa.rows() == pb.rows() && pa.cols() == pb.cols() &&
         (pa.size() == 0 ||
          std::memcmp(pa.data(), pb.data(), sizeof(typename DA::Scalar) * static_cast<std::size_t>(pa.size())) == 0);
}

/// Reference for NormalGenerator's documented algorithm: Marsaglia's polar
/// method on uniforms made from the top 53 bits of std::mt19937_64, the second
/// value of each pair kept for the next call.
class ReferencePolar {
 public:
  explicit ReferencePolar(std::uint64_t seed) : eng_(seed) {}
  double operator()() {
    if (have_) {
      have_ = false;
      return spare_;
    }
    for (;;) {
      const double u = 2.0 * (static_cast<double>(eng_() >> 11) / 9007199254740992.0) - 1.0;  // 2^53
      const double v = 2.0 * (static_cast<double>(eng_() >> 11) / 9007199254740992.0) - 1.0;
      const double s = u * u + v * v;
      if (s >= 1.0 || s == 0.0) continue;
      const double f = std::sqrt(-2.0 * std::log(s) / s);
      spare_ = v * f;
      have_ = true;
      return u * f;
    }
  }

 private:
  std::mt19937_64 eng_;
  double spare_ = 0;
  bool have_ = false;
};

/// The message of the std::invalid_argument that f throws; the test fails
/// if f throws anything else or nothing.
template <typename F>
std::string invalid_argument_message(F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  } catch (const std::exception& e) {
    FAIL("expected std::invalid_argument, got another exception: " << e.what());
  } catch (...) {
    FAIL("expected std::invalid_argument, got a non-std exception");
  }
  FAIL("expected std::invalid_argument, nothing was thrown");
  return {};
}

}  // namespace onlinekf_test
