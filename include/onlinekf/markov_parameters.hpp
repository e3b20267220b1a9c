// onlinekf: the Markov parameters of the innovation form (eq. 8):
//   G_p = [C (A - K C)^{p-1} K, ..., C (A - K C) K, C K]   (m x m p),
// ordered oldest first to match Z_{k,p} = [y_{k-p}; ...; y_{k-1}] (eq. 7), so
// that y_k = G_p Z_{k,p} + C (A - K C)^p x^_{k-p} + e_k (eq. 9); and the
// input Markov parameters of Section VI,
//   G_p^in = [C (A - K C)^{p-1} B, ..., C (A - K C) B, C B]   (m x q p).
#pragma once

#include <Eigen/Dense>

#include <cstddef>

#include "onlinekf/error.hpp"
#include "onlinekf/kalman_filter.hpp"

namespace onlinekf {

namespace detail {
/// [C F^{p-1} X, ..., C F X, C X] (m x cols(X) p), oldest lag first: G_p of
/// eq. (8) for X = K, G_p^in of Section VI for X = B (F = A - K C); p >= 1.
template <typename DC, typename DF, typename DX>
Eigen::Matrix<typename DC::Scalar, DC::RowsAtCompileTime, Eigen::Dynamic> lagged_markov_blocks(
    const Eigen::MatrixBase<DC>& C, const Eigen::MatrixBase<DF>& F, const Eigen::MatrixBase<DX>& Xmat, std::size_t p) {
  const Eigen::Index pp = static_cast<Eigen::Index>(p), w = Xmat.cols();
  Eigen::Matrix<typename DC::Scalar, DC::RowsAtCompileTime, Eigen::Dynamic> G(C.rows(), w * pp);
  // Block j (0-based, from the right) is C F^j X; the newest lag is last.
  typename DX::PlainObject FjX = Xmat;
  for (Eigen::Index j = 0; j < pp; ++j) {
    G.middleCols((pp - 1 - j) * w, w).noalias() = C * FjX;
    FjX = F * FjX;
  }
  return G;
}
}  // namespace detail

/// G_p of eq. (8) for a steady-state Kalman filter; p >= 1.
template <typename Scalar, int N, int M, int U>
Eigen::Matrix<Scalar, M, Eigen::Dynamic> markov_parameters(const SteadyStateKalmanFilter<Scalar, N, M, U>& filter,
                                                           std::size_t p) {
  if (p < 1) detail::throw_invalid_argument("markov_parameters: p must be >= 1, got 0");
  return detail::lagged_markov_blocks(filter.system().C(), filter.closed_loop_matrix(), filter.gain(), p);
}

/// G_p^in of Section VI ("Prediction with inputs") for a steady-state Kalman
/// filter of a system with inputs; p >= 1, oldest lag first.
template <typename Scalar, int N, int M, int U>
Eigen::Matrix<Scalar, M, Eigen::Dynamic> input_markov_parameters(
    const SteadyStateKalmanFilter<Scalar, N, M, U>& filter, std::size_t p) {
  if (p < 1) detail::throw_invalid_argument("input_markov_parameters: p must be >= 1, got 0");
  if (filter.system().B().cols() < 1)
    detail::throw_invalid_argument("input_markov_parameters: the system has no inputs (q = 0)");
  return detail::lagged_markov_blocks(filter.system().C(), filter.closed_loop_matrix(), filter.system().B(), p);
}

/// The instantiations of onlinekf::precompiled for the scalar S (src/models.cpp).
/// KEYWORD is `extern template` (declarations, below) or `template`.
#define ONLINEKF_MARKOV_INSTANTIATIONS(KEYWORD, S)                                                               \
  KEYWORD Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic> markov_parameters(const SteadyStateKalmanFilter<S>&,       \
                                                                             std::size_t);                            \
  KEYWORD Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic> input_markov_parameters(const SteadyStateKalmanFilter<S>&, \
                                                                                   std::size_t);

#if defined(ONLINEKF_PRECOMPILED)
ONLINEKF_MARKOV_INSTANTIATIONS(extern template, double)
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
ONLINEKF_MARKOV_INSTANTIATIONS(extern template, float)
#endif

}  // namespace onlinekf
