// Shared helpers of the Catch2 tests: the paper's Section V system and a
// matcher for std::invalid_argument messages.  One definition for every test
// file (the test executable is also built as a unity build).
#pragma once

#include <catch2/catch.hpp>

#include <onlinekf/linear_system.hpp>

#include <stdexcept>
#include <string>

namespace onlinekf_test {

/// A of the paper's Section V system.
inline Eigen::MatrixXd paper_A() {
  Eigen::MatrixXd A(3, 3);
  A << 1, 1, 0, 0, 1, 1, 0, 0, 0.9;
  return A;
}

/// C of the paper's Section V system.
inline Eigen::MatrixXd paper_C() {
  Eigen::MatrixXd C(1, 3);
  C << 1, 0, 0;
  return C;
}

/// Q = I of the paper's Section V system.
inline Eigen::MatrixXd paper_Q() { return Eigen::MatrixXd::Identity(3, 3); }

/// R = 1 of the paper's Section V system.
inline Eigen::MatrixXd paper_R() { return Eigen::MatrixXd::Identity(1, 1); }

/// A stable two-output system (n = 3, m = 2) with correlated noises.
inline Eigen::MatrixXd two_output_A() {
  Eigen::MatrixXd A(3, 3);
  A << 0.8, 0.2, 0, -0.1, 0.7, 0.3, 0, 0.1, 0.5;
  return A;
}
/// C of two_output_A's system.
inline Eigen::MatrixXd two_output_C() {
  Eigen::MatrixXd C(2, 3);
  C << 1, 0, 0, 0, 1, 1;
  return C;
}
/// Q of two_output_A's system.
inline Eigen::MatrixXd two_output_Q() {
  Eigen::MatrixXd Q(3, 3);
  Q << 1, 0.2, 0, 0.2, 0.5, 0.1, 0, 0.1, 0.3;
  return Q;
}
/// R of two_output_A's system.
inline Eigen::MatrixXd two_output_R() {
  Eigen::MatrixXd R(2, 2);
  R << 1, 0.3, 0.3, 0.5;
  return R;
}

/// The Section V system: A above, C = [1 0 0], Q = I, R = 1.
inline onlinekf::LinearSystem<double> paper_system() {
  return onlinekf::LinearSystem<double>(paper_A(), paper_C(), Eigen::MatrixXd::Identity(3, 3),
                                        Eigen::MatrixXd::Identity(1, 1));
}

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
