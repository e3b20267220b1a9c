// onlinekf::precompiled: run-time choice of the instruction set of
// OnlinePredictorBank<double>'s kernels (onlinekf/simd.hpp).
//
// The kernels are the templates of detail/bank_kernels.hpp, inlined
// (`flatten`) into one set of wrapper functions per level, each compiled
// for its level with __attribute__((target(...))).  The wrappers have
// internal linkage, and whatever the compiler does not inline stays an
// ordinary out-of-line function compiled for the baseline, so no code for a
// wider level can be picked by the linker for another translation unit (no
// ODR clash between levels).  The AVX2 and AVX-512 wrappers do not use FMA:
// this file is compiled with -ffp-contract=off (src/CMakeLists.txt), and a
// contracted a * b + c would differ in the last bit from the scalar
// predictor's separate multiply and add (bank_kernels.hpp: same operations,
// same order).  It is also compiled with -fno-trapping-math -fno-math-errno
// (value-preserving: they let GCC turn the square-root step's per-lane
// selects into blends and call no libm sqrt).
//
// The level is chosen once, at the first use: ONLINEKF_SIMD if set, else
// the widest level __builtin_cpu_supports reports (which also checks that
// the OS saves the wide registers); set_simd_level() changes it.
#include <atomic>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "onlinekf/detail/bank_kernels.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/simd.hpp"

#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
#define ONLINEKF_BANK_X86_DISPATCH 1
#endif

namespace onlinekf {
namespace detail {
namespace {

using Lanes = BankLaneState<double>;
using Scratch = BankScratch<double>;
using Broken = std::array<bool, kBankLanes<double>>;

// One set of wrappers (and their table) per level, in namespace `tag`.
#define ONLINEKF_BANK_LEVEL(tag, ATTR)                                                                           \
  namespace tag {                                                                                                \
  ATTR bool sm_broken(const Lanes& s, const double* z, int real, Broken& broken) {                               \
    return bank_sm_broken<double>(s, z, real, broken);                                                           \
  }                                                                                                              \
  ATTR void sm_step(Lanes& s, Scratch& w, const double* z, const double* y, const double* zn, const double* zp) { \
    bank_sm_step<double>(s, w, z, y, zn, zp);                                                                    \
  }                                                                                                              \
  ATTR void sr_step(Lanes& s, Scratch& w, const double* z, const double* y, const double* zp) {                  \
    bank_sr_step<double>(s, w, z, y, zp);                                                                        \
  }                                                                                                              \
  ATTR void householder(double* A, Eigen::Index rows, Eigen::Index cols, Eigen::Index lda) {                     \
    bank_householder<double>(A, rows, cols, lda);                                                                \
  }                                                                                                              \
  constexpr BankKernelTable<double> table{&sm_broken, &sm_step, &sr_step, &householder};                          \
  }

struct Level {
  const char* name;
  const BankKernelTable<double>* table;
  bool supported;
};

#if defined(ONLINEKF_BANK_X86_DISPATCH)
ONLINEKF_BANK_LEVEL(baseline, __attribute__((flatten)))
ONLINEKF_BANK_LEVEL(avx2, __attribute__((target("avx2"), flatten)))
#if defined(__clang__)
ONLINEKF_BANK_LEVEL(avx512, __attribute__((target("avx512f"), min_vector_width(512), flatten)))
#else
ONLINEKF_BANK_LEVEL(avx512, __attribute__((target("avx512f,prefer-vector-width=512"), flatten)))
#endif

// Rank of a level name (for "wider than the baseline").
int rank_of(std::string_view name) {
  return name == "avx512" ? 3 : name == "avx2" ? 2 : name == "sse2" ? 1 : 0;
}

// The baseline (this file's own flags: "sse2" on x86-64 unless the library
// was built with wider ones), then the wider levels the CPU supports.
std::vector<Level> make_levels() {
  __builtin_cpu_init();
  std::vector<Level> v;
  const char* base = compiled_simd_level();
  v.push_back({base, &baseline::table, true});
  if (rank_of(base) < 2) v.push_back({"avx2", &avx2::table, __builtin_cpu_supports("avx2") != 0});
  if (rank_of(base) < 3) v.push_back({"avx512", &avx512::table, __builtin_cpu_supports("avx512f") != 0});
  return v;
}
#else
// Not x86 with GCC / Clang: the portable kernels only.
std::vector<Level> make_levels() { return {Level{compiled_simd_level(), &kPortableBankKernels<double>, true}}; }
#endif

#undef ONLINEKF_BANK_LEVEL

const std::vector<Level>& levels() {
  static const std::vector<Level> v = make_levels();
  return v;
}

// Index of the widest supported level.
int widest() {
  const auto& v = levels();
  int best = 0;
  for (int i = 0; i < static_cast<int>(v.size()); ++i)
    if (v[static_cast<std::size_t>(i)].supported) best = i;
  return best;
}

// Index of `name` ("auto": the widest) or -1 with `why` set.
int find_level(std::string_view name, std::string& why) {
  if (name == "auto") return widest();
  const auto& v = levels();
  for (int i = 0; i < static_cast<int>(v.size()); ++i)
    if (name == v[static_cast<std::size_t>(i)].name) {
      if (v[static_cast<std::size_t>(i)].supported) return i;
      why = "this CPU does not support it";
      return -1;
    }
  why = "this build has no such level";
  return -1;
}

std::string available() {
  std::string s;
  for (const Level& l : levels())
    if (l.supported) s += std::string(s.empty() ? "" : ", ") + l.name;
  return s + ", auto";
}

std::atomic<int> g_level{-1};  // index into levels(); -1: not chosen yet

int current() {
  int i = g_level.load(std::memory_order_acquire);
  if (i >= 0) return i;
  const char* env = std::getenv("ONLINEKF_SIMD");
  if (env && *env) {
    std::string why;
    i = find_level(env, why);
    if (i < 0)
      throw_invalid_argument(std::string("ONLINEKF_SIMD='") + env + "': " + why + " (available: " + available() + ")");
  } else {
    i = widest();
  }
  int expected = -1;  // a concurrent set_simd_level() wins
  return g_level.compare_exchange_strong(expected, i, std::memory_order_acq_rel) ? i : expected;
}

}  // namespace

template <>
const BankKernelTable<double>& bank_kernels<double>() {
  return *levels()[static_cast<std::size_t>(current())].table;
}

}  // namespace detail

std::string simd_level() { return detail::levels()[static_cast<std::size_t>(detail::current())].name; }

std::vector<std::string> simd_levels() {
  std::vector<std::string> out;
  for (const detail::Level& l : detail::levels())
    if (l.supported) out.emplace_back(l.name);
  return out;
}

void set_simd_level(std::string_view level) {
  std::string why;
  const int i = detail::find_level(level, why);
  if (i < 0)
    detail::throw_invalid_argument("set_simd_level: level '" + std::string(level) + "': " + why +
                                   " (available: " + detail::available() + ")");
  detail::g_level.store(i, std::memory_order_release);
}

}  // namespace onlinekf
