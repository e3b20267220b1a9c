// onlinekf: the systems of the paper's experiments, defined once for the
// Python package, the CLI, the benchmarks and the tests.
//
//   * paper_system(): Section V, a chain of two integrators driving a stable
//     mode, observed through its first state -- rho(A) = 1, so the outputs
//     grow without bound (like k^1.5) and Assumption 1's marginal stability
//     is exercised:
//       A = [1 1 0; 0 1 1; 0 0 0.9],  C = [1 0 0],  Q = I_3,  R = 1;
//   * paper_system_with_input(): the same plant driven through B = [0; 0; 1]
//     (Section VI, "Prediction with inputs");
//   * stable_two_output_system(): a stable system with two outputs
//     (rho(A) < 1), for the f-step experiments and the stationary tests:
//       A = [0.8 0.3 0; -0.2 0.7 0.1; 0 0.1 0.5],  C = [1 0 0; 0 1 1],
//       Q = 0.5 I_3,  R = 0.3 I_2.
#pragma once

#include <Eigen/Core>

#include "onlinekf/linear_system.hpp"

namespace onlinekf {

/// The Section V system of Tsiamis & Pappas (see the header comment).
template <typename Scalar = double>
LinearSystem<Scalar> paper_system() {
  Eigen::Matrix<Scalar, 3, 3> A;
  A << 1, 1, 0, 0, 1, 1, 0, 0, Scalar(0.9);
  const Eigen::Matrix<Scalar, 1, 3> C(1, 0, 0);
  return LinearSystem<Scalar>(A, C, Eigen::Matrix<Scalar, 3, 3>::Identity(), Eigen::Matrix<Scalar, 1, 1>::Identity());
}

/// The Section V system driven through B = [0; 0; 1] (Section VI).
template <typename Scalar = double>
LinearSystem<Scalar> paper_system_with_input() {
  const LinearSystem<Scalar> plant = paper_system<Scalar>();
  const Eigen::Matrix<Scalar, 3, 1> B(0, 0, 1);
  return LinearSystem<Scalar>(plant.A(), B, plant.C(), plant.Q(), plant.R());
}

/// A stable system with two outputs (see the header comment).
template <typename Scalar = double>
LinearSystem<Scalar> stable_two_output_system() {
  Eigen::Matrix<Scalar, 3, 3> A;
  A << Scalar(0.8), Scalar(0.3), 0, Scalar(-0.2), Scalar(0.7), Scalar(0.1), 0, Scalar(0.1), Scalar(0.5);
  Eigen::Matrix<Scalar, 2, 3> C;
  C << 1, 0, 0, 0, 1, 1;
  return LinearSystem<Scalar>(A, C, Scalar(0.5) * Eigen::Matrix<Scalar, 3, 3>::Identity(),
                              Scalar(0.3) * Eigen::Matrix<Scalar, 2, 2>::Identity());
}

}  // namespace onlinekf
