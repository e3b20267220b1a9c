// The helpers of the batch ridge re-fit (include/onlinekf/detail/ridge_refit.hpp):
// gram_condition_estimate() against the condition number from an SVD of
// matrices with a prescribed spectrum.
#include <catch2/catch.hpp>

#include <onlinekf/random.hpp>
#include <onlinekf/detail/ridge_refit.hpp>

#include <Eigen/Dense>

#include <cmath>

#include "../reference.hpp"

TEST_CASE("ridge_refit: gram_condition_estimate is a tight lower bound of cond_2(R^T R)", "[ridge_refit]") {
  onlinekf::NormalGenerator gen(5);
  for (Eigen::Index d : {1, 4, 20, 60}) {
    for (double log_cond : {0.5, 3.0, 8.0, 14.0}) {
      // R = U diag(sigma) W^T made triangular by QR: singular values
      // geometrically spaced from 1 to 10^(log_cond / 2).
      Eigen::MatrixXd X(d, d), Y(d, d);
      gen.fill(X);
      gen.fill(Y);
      Eigen::VectorXd sigma(d);
      for (Eigen::Index i = 0; i < d; ++i)
        sigma(i) = d == 1 ? 1.0 : std::pow(10.0, 0.5 * log_cond * double(i) / double(d - 1));
      const Eigen::MatrixXd R = onlinekf_test::triangular_factor_with_singular_values(X, Y, sigma);
      const Eigen::VectorXd sv = onlinekf_test::jacobi_singular_values(R);
      const double exact = std::pow(sv(0) / sv(d - 1), 2);
      const double est = onlinekf::detail::gram_condition_estimate(R);
      INFO("d = " << d << ", cond = " << exact << ", estimate = " << est);
      // Rayleigh quotients: never above the true value (up to rounding) and,
      // with geometric spacing, within 10% after the early stop.
      REQUIRE(est <= exact * (1.0 + 1e-6));
      REQUIRE(est >= 0.9 * exact);
    }
  }
}
