// onlinekf (internal): the dynamic Eigen types shared by the predictors'
// machinery, and the restrict qualifier of its raw-pointer kernels.
// IWYU pragma: private, include "onlinekf/online_predictor.hpp"
#pragma once

#include <Eigen/Core>

// Non-aliasing pointers in the rank-one kernels (lets the compiler vectorise
// their row loops without run-time overlap checks).
#if defined(__GNUC__) || defined(__clang__) || defined(_MSC_VER)
#define ONLINEKF_RESTRICT __restrict
#else
#define ONLINEKF_RESTRICT
#endif

namespace onlinekf {
namespace detail {

/// Row-major dynamic matrix (rows of [R | S] are swept by the Givens update).
template <typename Scalar>
using RowMatrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
/// Column-major dynamic matrix.
template <typename Scalar>
using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
/// Dynamic column vector.
template <typename Scalar>
using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

}  // namespace detail
}  // namespace onlinekf
