// onlinekf: reproducible Gaussian random numbers.
//
// std::normal_distribution is implementation-defined, so the same seed would
// give different sequences with libstdc++ and libc++.  We draw from
// std::mt19937_64 (whose output is fixed by the standard) and transform with
// the Marsaglia polar method written out here, so a seed gives the same
// sequence on every platform.
#pragma once

#include <Eigen/Core>

#include <cmath>
#include <cstdint>
#include <random>
#include <type_traits>

namespace onlinekf {

/// Standard normal N(0, 1) samples from a seeded std::mt19937_64, identical
/// on every platform for the same seed.
class NormalGenerator {
 public:
  /// Seeds the engine.
  explicit NormalGenerator(std::uint64_t seed = 0) : engine_(seed) {}

  /// One N(0, 1) sample (Marsaglia polar method; the second value of each pair
  /// is kept for the next call).
  double operator()() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u, v, s;
    do {
      u = 2.0 * uniform() - 1.0;
      v = 2.0 * uniform() - 1.0;
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double f = std::sqrt(-2.0 * std::log(s) / s);
    spare_ = v * f;
    has_spare_ = true;
    return u * f;
  }

  /// Fills an Eigen vector (or matrix) with independent N(0, 1) samples.
  template <typename Derived>
  void fill(Derived&& x) {
    using S = typename std::decay_t<Derived>::Scalar;
    for (Eigen::Index i = 0; i < x.size(); ++i) x.coeffRef(i) = static_cast<S>((*this)());
  }

 private:
  // Uniform on [0, 1) from the top 53 bits.
  double uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }

  std::mt19937_64 engine_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

}  // namespace onlinekf
