// onlinekf: the vector instruction set of OnlinePredictorBank's kernels and
// of the scalar predictors' dynamic-size rank-one kernels (regressor
// dimension d = p m above detail::kMaxFixedDimension = 16: the
// Sherman-Morrison and square-root steps of OnlinePredictor,
// MultiStepPredictor, InputPredictor and AggregatedPredictor's members).
//
// Levels, narrowest first: "generic" (portable C++, no x86 vector unit
// assumed), "sse2", "avx2", "avx512".  Every level computes the same
// floating-point operations in the same order (per stream for the bank; no
// multiply-add contraction at any level; the scalar kernels' dot products
// are fixed-order partial sums, detail/rank_one.hpp), so the predictions
// are bit for bit the same at every level; only the speed differs.
//
// With onlinekf::precompiled (and so the Python extension) these kernels
// for double are compiled once per x86 level in the library and chosen at
// run time: by default the widest level the CPU (and the OS) supports; the
// environment variable ONLINEKF_SIMD=sse2|avx2|avx512 (read at the first
// use) or set_simd_level() force another one, for the banks and the scalar
// predictors alike (a scalar predictor looks the level up at every
// dynamic-size step; an invalid ONLINEKF_SIMD, which simd_level() and the
// bank's constructor report, leaves its kernels at the default level, since
// an update never throws for it).  Fixed-size kernels (d <= 16), float, the
// epoch re-fits and everything else run as compiled.  With the headers
// alone there is no dispatch: the kernels are compiled with the translation
// unit's own flags, simd_level() reports the level those flags allow (e.g.
// "avx2" with -march=haswell) and it is the only one available.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "onlinekf/error.hpp"

namespace onlinekf {

namespace detail {
/// The level the current translation unit's compile flags allow.
constexpr const char* compiled_simd_level() {
#if defined(__AVX512F__)
  return "avx512";
#elif defined(__AVX2__)
  return "avx2";
#elif defined(__SSE2__) || defined(_M_X64) || (defined(_M_IX86_FP) && _M_IX86_FP >= 2)
  return "sse2";
#else
  return "generic";
#endif
}
}  // namespace detail

#if defined(ONLINEKF_PRECOMPILED)
// Defined in onlinekf::precompiled (src/simd_dispatch.cpp).

/// The level OnlinePredictorBank<double> and the scalar predictors'
/// dynamic-size kernels for double run at now.  Throws
/// std::invalid_argument if ONLINEKF_SIMD names an unknown level or one the
/// CPU lacks (and set_simd_level() has not been called).
std::string simd_level();
/// The levels this build can run on this CPU, narrowest first (the last one
/// is the default).
std::vector<std::string> simd_levels();
/// Runs the kernels at `level` from now on, for every bank and every scalar
/// predictor (process-wide; the results do not depend on it).  "auto"
/// selects the widest level.  Throws std::invalid_argument, the level
/// unchanged, for a level that is unknown or not in simd_levels().
void set_simd_level(std::string_view level);

#else

/// The level OnlinePredictorBank and the scalar predictors' dynamic-size
/// kernels run at: with the headers alone, the level the translation
/// unit's compile flags allow.
inline std::string simd_level() { return detail::compiled_simd_level(); }
/// The levels available: with the headers alone, simd_level() only.
inline std::vector<std::string> simd_levels() { return {detail::compiled_simd_level()}; }
/// With the headers alone: accepts simd_level() and "auto" (no effect);
/// std::invalid_argument for any other level.
inline void set_simd_level(std::string_view level) {
  if (level != "auto" && level != detail::compiled_simd_level())
    detail::throw_invalid_argument("set_simd_level: level '" + std::string(level) +
                                   "' is not available (header-only build compiled for '" +
                                   detail::compiled_simd_level() + "'; link onlinekf::precompiled for run-time dispatch)");
}

#endif

}  // namespace onlinekf
