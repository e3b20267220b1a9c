// onlinekf::precompiled: run-time choice of the vector instruction set
// (onlinekf/simd.hpp) of OnlinePredictorBank<double>'s kernels and of the
// scalar predictors' dynamic-size rank-one kernels for double (d >
// kMaxFixedDimension, detail/rank_one.hpp); one level for both.
//
// The kernels are the templates of detail/bank_kernels.hpp and the
// dynamic_kernel()s of detail/rank_one.hpp, inlined (`flatten`) into one set
// of wrapper functions per level, each compiled for its level with
// __attribute__((target(...))).  The wrappers have internal linkage, and
// whatever the compiler does not inline stays an ordinary out-of-line
// function compiled for the baseline, so no code for a wider level can be
// picked by the linker for another translation unit (no ODR clash between
// levels).  The AVX2 and AVX-512 wrappers do not use FMA: this file is
// compiled with -ffp-contract=off (src/CMakeLists.txt), and a contracted
// a * b + c would differ in the last bit from the separate multiply and add
// of the other levels (and, for the bank, of the scalar predictor:
// bank_kernels.hpp, same operations, same order).  The rank-one kernels are
// plain loops of elementwise work and fixed-order partial sums
// (dot_lanes()), so they too give the same bits at every level.  The file
// is also compiled with -fno-trapping-math -fno-math-errno
// (value-preserving: they let GCC turn the square-root step's per-lane
// selects into blends and call no libm sqrt).
//
// The level is chosen once, at the first use: ONLINEKF_SIMD if set, else
// the widest level __builtin_cpu_supports reports (which also checks that
// the OS saves the wide registers); set_simd_level() changes it.  The bank
// looks its table up per call, the scalar predictors per step of a
// dynamic-size kernel (a few loads, next to the O(d^2) step).
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "onlinekf/detail/bank_kernels.hpp"
#include "onlinekf/detail/rank_one.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/simd.hpp"

#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
#define ONLINEKF_SIMD_X86_DISPATCH 1
#endif

namespace onlinekf {
namespace detail {
namespace {

using Lanes = BankLaneState<double>;
using Scratch = BankScratch<double>;
using Broken = std::array<bool, kBankLanes<double>>;
using SM = ShermanMorrisonState<double>;
using SR = SquareRootState<double>;

// One set of wrappers (and their two tables) per level, in namespace `tag`.
#define ONLINEKF_SIMD_LEVEL(tag, ATTR)                                                                           \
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
  ATTR bool sm_dynamic(SM& s, const double* z, const double* y, const double* zn, const double* zp) {             \
    return SM::dynamic_kernel(s, z, y, zn, zp);                                                                  \
  }                                                                                                              \
  ATTR bool sr_dynamic(SR& s, const double* z, const double* y, const double* zp) {                               \
    return SR::dynamic_kernel(s, z, y, zp);                                                                      \
  }                                                                                                              \
  constexpr RankOneKernelTable<double> rank_one{&sm_dynamic, &sr_dynamic};                                       \
  }

struct Level {
  const char* name;
  const BankKernelTable<double>* table;
  const RankOneKernelTable<double>* rank_one;
  bool supported;
};

// The levels of this build (at most three; a fixed array, so that the first
// use allocates nothing, whichever kernel it is in).
struct Levels {
  std::array<Level, 3> at{};
  int n = 0;
  void add(const Level& l) { at[static_cast<std::size_t>(n++)] = l; }
  const Level& operator[](int i) const { return at[static_cast<std::size_t>(i)]; }
  const Level* begin() const { return at.data(); }
  const Level* end() const { return at.data() + n; }
};

#if defined(ONLINEKF_SIMD_X86_DISPATCH)
ONLINEKF_SIMD_LEVEL(baseline, __attribute__((flatten)))
ONLINEKF_SIMD_LEVEL(avx2, __attribute__((target("avx2"), flatten)))
#if defined(__clang__)
ONLINEKF_SIMD_LEVEL(avx512, __attribute__((target("avx512f"), min_vector_width(512), flatten)))
#else
ONLINEKF_SIMD_LEVEL(avx512, __attribute__((target("avx512f,prefer-vector-width=512"), flatten)))
#endif

// Rank of a level name (for "wider than the baseline").
int rank_of(std::string_view name) {
  return name == "avx512" ? 3 : name == "avx2" ? 2 : name == "sse2" ? 1 : 0;
}

// The baseline (this file's own flags: "sse2" on x86-64 unless the library
// was built with wider ones), then the wider levels the CPU supports.
Levels make_levels() {
  __builtin_cpu_init();
  Levels v;
  const char* base = compiled_simd_level();
  v.add({base, &baseline::table, &baseline::rank_one, true});
  if (rank_of(base) < 2) v.add({"avx2", &avx2::table, &avx2::rank_one, __builtin_cpu_supports("avx2") != 0});
  if (rank_of(base) < 3)
    v.add({"avx512", &avx512::table, &avx512::rank_one, __builtin_cpu_supports("avx512f") != 0});
  return v;
}
#else
// Not x86 with GCC / Clang: the portable kernels only.
Levels make_levels() {
  Levels v;
  v.add({compiled_simd_level(), &kPortableBankKernels<double>, &kPortableRankOneKernels<double>, true});
  return v;
}
#endif

#undef ONLINEKF_SIMD_LEVEL

const Levels& levels() {
  static const Levels v = make_levels();
  return v;
}

// Index of the widest supported level.
int widest() {
  const auto& v = levels();
  int best = 0;
  for (int i = 0; i < v.n; ++i)
    if (v[i].supported) best = i;
  return best;
}

// Index of `name` ("auto": the widest) or -1 with `why` set.
int find_level(std::string_view name, std::string& why) {
  if (name == "auto") return widest();
  const auto& v = levels();
  for (int i = 0; i < v.n; ++i)
    if (name == v[i].name) {
      if (v[i].supported) return i;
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

// current() for the kernels that must not throw (a scalar predictor's
// update): with an invalid ONLINEKF_SIMD, which simd_level() and the bank
// report, the widest level (the results are the same bits at every level).
int current_nothrow() noexcept {
  const int i = g_level.load(std::memory_order_acquire);
  if (i >= 0) return i;
  static const int first = [] {
    try {
      return current();
    } catch (...) {
      return widest();
    }
  }();
  const int now = g_level.load(std::memory_order_acquire);  // a valid choice made meanwhile wins
  return now >= 0 ? now : first;
}

}  // namespace

template <>
const BankKernelTable<double>& bank_kernels<double>() {
  return *levels()[current()].table;
}

template <>
const RankOneKernelTable<double>& rank_one_kernels<double>() noexcept {
  return *levels()[current_nothrow()].rank_one;
}

}  // namespace detail

std::string simd_level() { return detail::levels()[detail::current()].name; }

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
