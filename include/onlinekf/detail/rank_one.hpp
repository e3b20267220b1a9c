// onlinekf (internal): the two rank-one forms of the ridge estimate inside
// an epoch (Algorithm 1, eq. 11 and the recursion after it).
//
// The regression of y_t on Z_t over t = p ... k with ridge lambda (eq. 10),
//   G~_k = (sum y_t Z_t^T) (lambda I + sum Z_t Z_t^T)^{-1},
// is kept in one of two forms between epoch re-fits:
//
// * ShermanMorrisonState: P = V_bar^{-1} and G~, updated by the paper's
//   recursion (Section III, after eq. 11) in symmetric rank-one form:
//     g = P z,  a = 1 / (1 + z^T g),  P <- P - a g g^T,  G~ <- G~ + a (y - G~ z) g^T.
//   Cheapest, but P inherits the conditioning of V_bar: its relative error
//   grows like cond(V_bar) * eps.
//
// * SquareRootState: the upper-trapezoidal factor [R | S] of the augmented
//   data [sqrt(lambda) I, 0; Z^T, Y^T] = Q [R, S; 0, *], so R^T R = V_bar and
//   G~^T = R^{-1} S.  A new row [z^T | y^T] is rotated in with d Givens
//   rotations (QR-RLS); V_bar is never formed, and the prediction
//   y~ = S^T R^{-T} z is one forward substitution, done in the same pass as
//   the update.  Its error grows like cond(R) * eps = sqrt(cond(V_bar)) * eps.
//
// Both forms carry, from one update to the next, what the next step needs
// (P z_{k+1}, the prediction for z_{k+1}): the update at time k already knows
// z_{k+1} = [y_{k-p+1}; ...; y_k], so the product is formed inside the pass
// that writes the state, and predict() costs O(m).  Regressor dimensions
// d <= kMaxFixedDimension run kernels compiled for that size; larger d run
// the dynamic-size kernels, which onlinekf::precompiled compiles once per
// vector level for double and picks at run time (onlinekf/simd.hpp; they
// give the same bits at every level).
//
// The batch re-fit at each epoch start (RidgeFactorizer, ridge_refit.hpp) is
// a chunked Householder QR of the stacked data, in O(d^2) memory; it never
// forms V_bar or an explicit inverse of it.
// IWYU pragma: private, include "onlinekf/online_predictor.hpp"
#pragma once

#include <Eigen/Core>

#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <type_traits>
#include <utility>

#include "onlinekf/detail/state_file.hpp"
#include "onlinekf/detail/types.hpp"

namespace onlinekf {
namespace detail {

/// Largest regressor dimension d with compile-time-sized kernels.  The past
/// horizon changes per epoch, so the kernel is picked once per epoch, at the
/// re-fit, from a table of fixed-size instantiations d = 1 ... 16; larger d
/// runs the dynamic-size kernels.  (Fixed sizes let the compiler unroll and
/// keep the d = 6 step near 20 ns; dynamic-size Eigen costs 70-140 ns there.)
inline constexpr int kMaxFixedDimension = 16;

/// Table of pointers to Kernel::template run<D> for D = 1 ... kMaxFixedDimension.
template <typename Fn, template <int> class Kernel, int... Ds>
constexpr auto make_kernel_table(std::integer_sequence<int, Ds...>) {
  return std::array<Fn, sizeof...(Ds)>{{&Kernel<Ds + 1>::run...}};
}

/// The fixed-size kernel for dimension d if d <= kMaxFixedDimension, else
/// `dynamic` (the state's dynamic-size step, see dynamic_step()).
template <typename Fn, template <int> class Kernel>
Fn select_kernel(Eigen::Index d, Fn dynamic) {
  static constexpr auto table =
      make_kernel_table<Fn, Kernel>(std::make_integer_sequence<int, kMaxFixedDimension>{});
  if (d >= 1 && d <= kMaxFixedDimension) return table[static_cast<std::size_t>(d - 1)];
  return dynamic;
}

template <typename Scalar>
class ShermanMorrisonState;
template <typename Scalar>
class SquareRootState;

/// The dynamic-size (d > kMaxFixedDimension) step kernels of the two forms,
/// as one vector level runs them (onlinekf/simd.hpp).
template <typename Scalar>
struct RankOneKernelTable {
  /// ShermanMorrisonState::dynamic_kernel
  bool (*sm_step)(ShermanMorrisonState<Scalar>&, const Scalar*, const Scalar*, const Scalar*, const Scalar*);
  /// SquareRootState::dynamic_kernel
  bool (*sr_step)(SquareRootState<Scalar>&, const Scalar*, const Scalar*, const Scalar*);
};

/// Whether the dynamic-size kernels for Scalar are chosen at run time among
/// copies compiled per vector level: for double in onlinekf::precompiled
/// (src/simd_dispatch.cpp, through rank_one_kernels<double>()).  Otherwise
/// (the headers alone, float) the states call the kernel compiled with the
/// translation unit's own flags directly.
template <typename Scalar>
inline constexpr bool kDispatchedRankOne =
#if defined(ONLINEKF_PRECOMPILED)
    std::is_same_v<Scalar, double>;
#else
    false;
#endif

/// The dynamic-size kernels of the current simd_level(); defined below (the
/// portable ones) and, for double in onlinekf::precompiled, in
/// src/simd_dispatch.cpp.  Never throws: with an invalid ONLINEKF_SIMD
/// (which simd_level() and the bank's constructor report) the kernels of
/// the default level run -- every level gives the same bits.
template <typename Scalar>
const RankOneKernelTable<Scalar>& rank_one_kernels() noexcept;

/// x^T y for a run-time length n in a fixed order: over the first
/// n - n mod kDotLanes entries, kDotLanes partial sums (entry i goes to sum
/// i mod kDotLanes) combined pairwise, then the remaining entries added in
/// turn.  The sums are separate sequential chains, so the result is the
/// same bits whatever the vector width the compiler maps the lanes to
/// (without -ffast-math it does not reorder them; eight lanes are two AVX2,
/// four SSE2 or one AVX-512 register).  Eigen's own dot products are not:
/// their packet reductions depend on the packet width.  (The remainder is
/// not folded into the lanes: a lane picked at run time would keep the
/// sums in memory instead of registers.)
inline constexpr int kDotLanes = 8;

/// The kDotLanes partial sums of x^T y combined pairwise (see kDotLanes).
template <typename Scalar>
inline Scalar combine_lanes(const Scalar* acc) {
  return ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
}

/// x^T y (n entries) in the order of kDotLanes.
template <typename Scalar>
inline Scalar dot_lanes(const Scalar* ONLINEKF_RESTRICT x, const Scalar* ONLINEKF_RESTRICT y, Eigen::Index n) {
  static_assert(kDotLanes == 8, "combine_lanes() adds eight sums");
  Scalar acc[kDotLanes] = {};
  Eigen::Index i = 0;
  for (; i + kDotLanes <= n; i += kDotLanes)
    for (int l = 0; l < kDotLanes; ++l) acc[l] += x[i + l] * y[i + l];
  Scalar sum = combine_lanes(acc);
  for (; i < n; ++i) sum += x[i] * y[i];
  return sum;
}

/// x^T y for a compile-time length D, with four partial sums so that the
/// multiply-adds do not form one serial dependency chain.
/// (The four sums are the lanes of one fixed-size array, so that they run as
/// SIMD packets: the same operations in the same order, lane by lane.)
/// Always inlined: the kernels' common path must contain no call (see
/// ShermanMorrisonState::Step), and GCC left it out of line there.
template <int D, typename Scalar>
EIGEN_ALWAYS_INLINE Scalar dot(const Scalar* x, const Scalar* y) {
  static_assert(D >= 1, "dot<D> needs a compile-time length");
  constexpr int kBody = D - D % 4;
  using Lanes = Eigen::Array<Scalar, 4, 1>;
  Lanes acc = Lanes::Zero();
  for (int i = 0; i < kBody; i += 4) acc += Eigen::Map<const Lanes>(x + i) * Eigen::Map<const Lanes>(y + i);
  if constexpr (D % 4 != 0) {
    using Tail = Eigen::Array<Scalar, D % 4, 1>;
    acc.template head<D % 4>() += Eigen::Map<const Tail>(x + kBody) * Eigen::Map<const Tail>(y + kBody);
  }
  return (acc[0] + acc[1]) + (acc[2] + acc[3]);
}

/// Solves R X = B in place for an upper-triangular R given as the leading
/// d x d block of a row-major array with leading dimension ld (X overwrites
/// B, d x n, column-major with leading dimension d): back substitution in
/// plain loops.  Used once per epoch (O(d^2 n)); plain loops keep the
/// compile time of the predictors low (Eigen's triangular_solve_matrix and
/// GEMM kernels cost seconds per translation unit).
template <typename Scalar>
void back_substitute(const Scalar* R, Eigen::Index ld, Eigen::Index d, Scalar* B, Eigen::Index n) {
  for (Eigen::Index c = 0; c < n; ++c) {
    Scalar* x = B + c * d;
    for (Eigen::Index i = d - 1; i >= 0; --i) {
      Scalar acc = x[i];
      for (Eigen::Index l = i + 1; l < d; ++l) acc -= R[i * ld + l] * x[l];
      x[i] = acc / R[i * ld + i];
    }
  }
}

/// [R | S] as one row-major d x (d + m) matrix: the upper triangle of R
/// (its strict lower part zero) beside S, the factor form that both states'
/// assign() take from a batch re-fit's R and S.
template <typename DR, typename DS>
RowMatrix<typename DR::Scalar> stacked_factor(const Eigen::MatrixBase<DR>& R, const Eigen::MatrixBase<DS>& S) {
  RowMatrix<typename DR::Scalar> RS(R.rows(), R.rows() + S.cols());
  RS << R.template triangularView<Eigen::Upper>().toDenseMatrix(), S;
  return RS;
}

/// Sherman-Morrison form: P = V_bar^{-1} (d x d), G~^T (d x m), and the
/// products the next step needs, g = P z_{k+1} and the prediction G~ z_{k+1}.
///
/// One step (Section III, after eq. 11), with z = z_k, y = y_k and
/// g = P_{k-1} z_k carried over from the previous step:
///   a = 1 / (1 + z^T g),  e = y - G~ z,  P <- P - a g g^T,  G~ <- G~ + a e g^T,
/// then g <- P_k z_{k+1}.  The dynamic-size kernel keeps only the upper
/// triangle of P and forms P_k z_{k+1} inside the same pass over P that
/// applies the rank-one update, so each step reads and writes P once (half
/// the memory traffic of a symv followed by a syr).  The fixed-size kernels
/// (d <= kMaxFixedDimension) update the full, L1-resident matrix.
template <typename Scalar>
class ShermanMorrisonState {
 public:
  /// Initialises from a ridge factor: P = R^{-1} R^{-T} (two triangular
  /// solves against the identity, never an inverse of V_bar), G~^T = R^{-1} S.
  /// `z_next` (d entries) is the regressor of the next update; `z_pred`
  /// (d entries; null: z_next) the regressor to predict from: the f-step
  /// predictor (Section VI) updates with Z_{k-f} but predicts from Z_k.
  template <typename DR, typename DS>
  void assign(const Eigen::MatrixBase<DR>& R, const Eigen::MatrixBase<DS>& S, const Scalar* z_next,
              const Scalar* z_pred = nullptr) {
    assign_factor(stacked_factor(R, S), S.cols(), z_next, z_pred ? z_pred : z_next);
  }

  /// As above from the row-major factor [R | S] (d x (d + m)) of the
  /// re-fit: P = R^{-1} R^{-T} (R^{-1} by triangular solves against the
  /// identity; V_bar is never formed or inverted), G~^T = R^{-1} S.
  void assign_factor(const RowMatrix<Scalar>& RS, Eigen::Index m, const Scalar* z_next, const Scalar* z_pred);

  /// Sizes the state for dimension d and m targets (allocates) and zeroes
  /// it: the storage of an assignment by columns (below), made once so that
  /// the columns themselves allocate nothing.
  void reserve(Eigen::Index d, Eigen::Index m) {
    resize(d, m);
    P_.setZero();
    Gt_.setZero();
    clear_vectors();
  }
  /// Sizes the state like reserve() but leaves it uninitialised (allocates,
  /// touches no page): the spread re-fit zeroes P and G~^T a page per update
  /// (P_storage(), Gt_storage()), then clear_vectors().
  void resize(Eigen::Index d, Eigen::Index m) {
    P_.resize(d, d);
    Gt_.resize(d, m);
    g_.resize(d);
    h_.resize(d);
    gn_.resize(d);
    pred_.resize(m);
    set_shape(d, m);
  }
  /// The d x d entries of P (column-major), for that initialisation.
  Scalar* P_storage() { return P_.data(); }
  /// The d x m entries of G~^T (column-major), for that initialisation.
  Scalar* Gt_storage() { return Gt_.data(); }
  /// Zeroes the vectors (g, the scratch vectors, the prediction).
  void clear_vectors() {
    g_.setZero();
    h_.setZero();
    gn_.setZero();
    pred_.setZero();
  }
  /// Zeroes P, G~^T, g and the prediction (no allocation): the start of an
  /// assignment by columns.
  void clear() {
    P_.setZero();
    Gt_.setZero();
    g_.setZero();
    pred_.setZero();
  }
  /// The assignment of assign_factor() spread over calls, for the spread
  /// re-fit: columns j0 ... j1 - 1 of P = R^{-1} R^{-T} from the factor
  /// [R | S] (d x (d + m), as given to reserve()), each by a forward
  /// substitution R^T v = e_j and a back substitution R x = v (O(d^2) per
  /// column, no inverse of V_bar).  Entries i <= j of x go to column j and,
  /// mirrored, to row j, so that P is exactly symmetric once every column is
  /// done.  No allocation (gn is the scratch vector).
  void assign_columns(const RowMatrix<Scalar>& RS, Eigen::Index j0, Eigen::Index j1);
  /// Completes an assignment by columns: G~^T = R^{-1} S, g = P z_next and
  /// the prediction for z_pred (d entries each).  No allocation.
  void finish_assign(const RowMatrix<Scalar>& RS, const Scalar* z_next, const Scalar* z_pred);

  /// The prediction G~ z_pred for the regressor given to the last
  /// assign() or update().
  const Vector<Scalar>& prediction() const { return pred_; }

  /// One rank-one update with z = z_k (d), y = y_k (m), then prepares for
  /// z_next = z_{k+1} (d) and predicts from it.  Returns false and changes
  /// nothing when P has broken down: 1 + z^T P z is not finite (overflow),
  /// or z^T P z is negative beyond its rounding error 10 d eps |z| |P z| --
  /// impossible in exact arithmetic, since P is positive definite.
  bool update(const Scalar* z, const Scalar* y, const Scalar* z_next) { return step_(*this, z, y, z_next, z_next); }

  /// As above, but predicts from `z_pred` (d entries) instead of z_next.
  bool update(const Scalar* z, const Scalar* y, const Scalar* z_next, const Scalar* z_pred) {
    return step_(*this, z, y, z_next, z_pred);
  }

  /// update() through the kernel compiled for dimension D (Eigen::Dynamic:
  /// the dynamic-size one), whatever d is; for tests.  D must be d or Dynamic.
  template <int D>
  static bool run_kernel(ShermanMorrisonState& s, const Scalar* z, const Scalar* y, const Scalar* z_next) {
    eigen_assert(D == Eigen::Dynamic || D == s.d_);
    return Step<D>::run(s, z, y, z_next, z_next);
  }

  /// The dynamic-size step (any d) with the prediction from `z_pred`,
  /// compiled with the including translation unit's flags: the kernel that
  /// src/simd_dispatch.cpp compiles once per vector level.
  static bool dynamic_kernel(ShermanMorrisonState& s, const Scalar* z, const Scalar* y, const Scalar* z_next,
                             const Scalar* z_pred) {
    return Step<Eigen::Dynamic>::run(s, z, y, z_next, z_pred);
  }

  /// G~ (m x d); allocates, not for the hot path.
  Matrix<Scalar> coefficients() const;

  /// Writes the exact state (P, G~^T, g = P z_next, the prediction) as the
  /// records <prefix>P, <prefix>Gt, <prefix>g and <prefix>pred.
  void write(StateWriter& w, const std::string& prefix = "sm_") const {
    w.put_array(prefix + "P", P_).put_array(prefix + "Gt", Gt_).put_array(prefix + "g", g_);
    w.put_array(prefix + "pred", pred_);
  }
  /// Reads a state of dimension d with m targets written by write() with
  /// the same prefix; throws StateFormatError (and changes nothing) for
  /// other shapes or non-finite entries.
  void read(const StateReader& r, Eigen::Index d, Eigen::Index m, const std::string& prefix = "sm_");

  /// P = V_bar^{-1} (symmetrised from its upper triangle); allocates.
  Matrix<Scalar> inverse_gram() const {
    Matrix<Scalar> P = P_.template selfadjointView<Eigen::Upper>();
    return P;
  }

 private:
  using StepFn = bool (*)(ShermanMorrisonState&, const Scalar*, const Scalar*, const Scalar*, const Scalar*);

  // Breakdown test of update(); zg = z^T g, z and g of d entries.  The
  // norms are sequential sums (the bank's order, bank_sm_broken; no packet
  // reduction, so the same bits at every vector level).  Out of line: the
  // kernels inline only its common case (and keep their registers).
  EIGEN_DONT_INLINE static bool broken(Scalar zg, const Scalar* z, const Scalar* g, Eigen::Index d) {
    if (!std::isfinite(Scalar(1) + zg)) return true;
    if (!(zg < Scalar(0))) return false;
    Scalar zz = 0, gg = 0;
    for (Eigen::Index i = 0; i < d; ++i) zz += z[i] * z[i], gg += g[i] * g[i];
    return -zg > Scalar(10) * Scalar(d) * std::numeric_limits<Scalar>::epsilon() * std::sqrt(zz) * std::sqrt(gg);
  }

  // Step<D> for a compile-time d = D: plain loops, which the compiler
  // unrolls and vectorises for the size (Eigen's fixed-size expressions do
  // the same but cost seconds of compile time per size).  The full,
  // L1-resident matrix is updated column by column (see apply_fixed()).
  //
  // The fixed-size step is split so that its common path contains no call:
  // run() forms zg = z^T g and, unless the breakdown test can hold, jumps
  // to apply_fixed() (a tail call); only the rare case goes through
  // run_tested(), which calls broken() first.  With the call to broken()
  // inside the kernel, GCC kept the pointers in callee-saved registers and
  // every step paid six pushes and pops (callgrind, d = 6).
  template <int D>
  struct Step {
    static bool run(ShermanMorrisonState& s, const Scalar* z, const Scalar* y, const Scalar* zn, const Scalar* zp) {
      if constexpr (D == Eigen::Dynamic) {
        return run_dynamic(s, z, y, zn, zp);
      } else {
        const Scalar zg = dot<D>(z, s.g_.data());
        // The breakdown test's common case (zg >= 0 and 1 + zg finite: not
        // broken); the rest, with its two norms, only when it can hold.
        if (EIGEN_PREDICT_FALSE(!(zg >= Scalar(0) && std::isfinite(Scalar(1) + zg))))
          return run_tested(s, z, y, zn, zp, zg);
        return apply_fixed(s, z, y, zn, zp, zg);
      }
    }
    EIGEN_DONT_INLINE static bool run_tested(ShermanMorrisonState& s, const Scalar* z, const Scalar* y,
                                             const Scalar* zn, const Scalar* zp, Scalar zg) {
      if (broken(zg, z, s.g_.data(), D)) return false;
      return apply_fixed(s, z, y, zn, zp, zg);
    }
    // Whether apply_fixed() forms gn = P_k z_next in a second pass over the
    // stored columns rather than from the registers of the first.  The
    // first pass keeps the new columns in registers until gn is summed,
    // and where GCC unrolls the column loop completely it schedules every
    // column before the sums: at d = 5 ... 9 that spills the columns (24
    // stack accesses at d = 6).  Reading them back from P instead (loads
    // that fold into the multiplies) counted 295 -> 279 instructions per
    // step at d = 6, 467 -> 418 at d = 8, 586 -> 577 at d = 9; for d <= 4
    // (no spills) and d >= 10 (the loop stays rolled) the one pass counted
    // fewer, 594 against 624 at d = 10 (callgrind, m = 1, GCC 12 -O3
    // SSE2).  The same products and sums in the same order: the same bits
    // either way.
    static constexpr bool kSecondPass = D >= 5 && D <= 9;
    // One step after the breakdown test, zg = z^T g.  No call, so no
    // callee-saved registers.
    EIGEN_DONT_INLINE static bool apply_fixed(ShermanMorrisonState& s, const Scalar* z, const Scalar* y,
                                              const Scalar* zn, const Scalar* zp, Scalar zg) {
      const Eigen::Index m = s.m_;
      const Scalar* ONLINEKF_RESTRICT g = s.g_.data();
      Scalar* ONLINEKF_RESTRICT P = s.P_.data();
      using Fixed = Eigen::Matrix<Scalar, D, 1>;
      using Col = Eigen::Map<Fixed>;
      const Scalar a = Scalar(1) / (Scalar(1) + zg);
      // h = a g and gn = P_k z_next are locals (registers): through the
      // heap vectors every column would store gn and load it back (a
      // store-to-load chain of D steps), since the maps lose the restrict.
      // g_j and z_next,j are read per column from memory (one load and a
      // broadcast each), not from local copies: the copies took six more
      // registers for the whole loop.
      const Fixed hv = a * Eigen::Map<const Fixed>(g);
      Fixed gnv = Fixed::Zero();
      // P <- P - h g^T and gn = P_k z_next, column by column (fixed-size
      // vector operations: explicit SIMD packets, cheap to compile).
      if constexpr (kSecondPass) {
        for (int j = 0; j < D; ++j) Col(P + j * D) -= g[j] * hv;
        // The columns are read back from memory: `Pr` is P through an
        // empty asm statement, so the compiler cannot replace the loads
        // by the values just stored (which would bring the registers, and
        // the spills, back).  Without GCC-style asm it is P itself.
        const Scalar* Pr = P;
#if defined(__GNUC__)
        __asm__("" : "+r"(Pr));
#endif
        for (int j = 0; j < D; ++j) gnv += zn[j] * Eigen::Map<const Fixed>(Pr + j * D);
      } else {
        // Each new column is formed once in registers, stored, and
        // multiplied into gn from the registers.
        for (int j = 0; j < D; ++j) {
          Col Pj(P + j * D);
          const Fixed v = Pj - g[j] * hv;
          Pj = v;
          gnv += zn[j] * v;
        }
      }
      // G~ <- G~ + a e g^T (= e z^T V_bar_k^{-1}, since V_bar_k^{-1} z = a g),
      // then the prediction for z_next.
      Scalar* ONLINEKF_RESTRICT Gt = s.Gt_.data();
      Scalar* ONLINEKF_RESTRICT pred = s.pred_.data();
      for (Eigen::Index r = 0; r < m; ++r) {
        Scalar* ONLINEKF_RESTRICT Gr = Gt + r * D;
        const Scalar e = y[r] - dot<D>(Gr, z);
        Col(Gr) += e * hv;
        pred[r] = dot<D>(Gr, zp);
      }
      // g <- P_k z_next, written over g itself: g was last read above (hv,
      // the breakdown test), so no second buffer and swap are needed
      // (gn_ is the dynamic-size kernel's scratch).
      Col(s.g_.data()) = gnv;
      return true;
    }
    // Dynamic d: the upper triangle only, one fused pass per column j:
    // P(0:j, j) -= h(0:j) g_j, then that column's contributions to
    // gn = P_k z_next: gn_i += z_next,j P_ij (i < j), and the column's own
    // term P(0:j, j)^T z_next(0:j) in dot_lanes()'s order, kept in g_j (read
    // for the last time by this column) and added to gn_j after the last
    // column: so no column waits for the previous column's sum.  Plain
    // loops of elementwise work and the fixed-order sums of dot_lanes(), so
    // that the compiler vectorises them for the target (the per-level
    // copies of src/simd_dispatch.cpp) and every width gives the same bits.
    static bool run_dynamic(ShermanMorrisonState& s, const Scalar* z, const Scalar* y, const Scalar* zn,
                            const Scalar* zp) {
      const Eigen::Index d = s.d_, m = s.m_;
      Scalar* ONLINEKF_RESTRICT g = s.g_.data();  // P_{k-1} z, then the columns' own terms
      Scalar* ONLINEKF_RESTRICT h = s.h_.data();
      Scalar* ONLINEKF_RESTRICT gn = s.gn_.data();
      Scalar* ONLINEKF_RESTRICT P = s.P_.data();
      const Scalar zg = dot_lanes(z, g, d);
      if (!(zg >= Scalar(0) && std::isfinite(Scalar(1) + zg)) && broken(zg, z, g, d)) return false;
      const Scalar a = Scalar(1) / (Scalar(1) + zg);
      for (Eigen::Index i = 0; i < d; ++i) h[i] = a * g[i], gn[i] = Scalar(0);
      for (Eigen::Index j = 0; j < d; ++j) {
        Scalar* ONLINEKF_RESTRICT Pj = P + j * d;
        const Scalar gj = g[j], znj = zn[j];
        Scalar acc[kDotLanes] = {};
        Eigen::Index i = 0;
        for (; i + kDotLanes <= j; i += kDotLanes)
          for (int l = 0; l < kDotLanes; ++l) {
            const Scalar v = Pj[i + l] - gj * h[i + l];
            Pj[i + l] = v;
            gn[i + l] += znj * v;
            acc[l] += v * zn[i + l];
          }
        Scalar sum = combine_lanes(acc);
        for (; i < j; ++i) {
          const Scalar v = Pj[i] - gj * h[i];
          Pj[i] = v;
          gn[i] += znj * v;
          sum += v * zn[i];
        }
        const Scalar v = Pj[j] - gj * h[j];  // the diagonal
        Pj[j] = v;
        g[j] = sum + v * znj;
      }
      for (Eigen::Index j = 0; j < d; ++j) gn[j] += g[j];
      for (Eigen::Index r = 0; r < m; ++r) {
        Scalar* ONLINEKF_RESTRICT Gr = s.Gt_.data() + r * d;
        const Scalar e = y[r] - dot_lanes(Gr, z, d);
        for (Eigen::Index i = 0; i < d; ++i) Gr[i] += e * h[i];
        s.pred_(r) = dot_lanes(Gr, zp, d);
      }
      s.g_.swap(s.gn_);
      return true;
    }
  };

  // The step for d > kMaxFixedDimension: with run-time dispatch
  // (kDispatchedRankOne) a call through the table of the current
  // simd_level(), looked up per step (so set_simd_level() applies at once);
  // otherwise Step<Dynamic> itself.
  static bool dispatched_step(ShermanMorrisonState& s, const Scalar* z, const Scalar* y, const Scalar* zn,
                              const Scalar* zp) {
    return rank_one_kernels<Scalar>().sm_step(s, z, y, zn, zp);
  }
  static StepFn dynamic_step() {
    if constexpr (kDispatchedRankOne<Scalar>)
      return &dispatched_step;
    else
      return &Step<Eigen::Dynamic>::run;
  }

  // The dimension, the number of targets and the step kernel for them.
  void set_shape(Eigen::Index d, Eigen::Index m) {
    d_ = d;
    m_ = m;
    step_ = select_kernel<StepFn, Step>(d_, dynamic_step());
  }

  Matrix<Scalar> P_, Gt_;
  Vector<Scalar> g_, h_, gn_, pred_;
  Eigen::Index d_ = 0, m_ = 0;
  StepFn step_ = nullptr;
};

template <typename Scalar>
void ShermanMorrisonState<Scalar>::assign_factor(const RowMatrix<Scalar>& RS, Eigen::Index m, const Scalar* z_next,
                                                 const Scalar* z_pred) {
  set_shape(RS.rows(), m);
  const auto R = RS.leftCols(d_).template triangularView<Eigen::Upper>();
  Matrix<Scalar> Rinv = Matrix<Scalar>::Identity(d_, d_);
  R.solveInPlace(Rinv);
  P_.noalias() = Rinv * Rinv.transpose();
  Gt_ = RS.rightCols(m);
  R.solveInPlace(Gt_);
  g_.noalias() = P_ * Eigen::Map<const Vector<Scalar>>(z_next, d_);
  pred_.noalias() = Gt_.transpose() * Eigen::Map<const Vector<Scalar>>(z_pred, d_);
  h_.resize(d_);
  gn_.resize(d_);
}

template <typename Scalar>
void ShermanMorrisonState<Scalar>::assign_columns(const RowMatrix<Scalar>& RS, Eigen::Index j0, Eigen::Index j1) {
  const Eigen::Index d = d_, ld = RS.cols();
  const Scalar* R = RS.data();
  Scalar* ONLINEKF_RESTRICT v = gn_.data();
  for (Eigen::Index j = j0; j < j1; ++j) {
    // v = R^{-T} e_j: zero above j; forward substitution along the rows of R.
    for (Eigen::Index i = 0; i < d; ++i) v[i] = Scalar(0);
    v[j] = Scalar(1);
    for (Eigen::Index l = j; l < d; ++l) {
      const Scalar* ONLINEKF_RESTRICT Rl = R + l * ld;
      v[l] /= Rl[l];
      const Scalar vl = v[l];
      for (Eigen::Index i = l + 1; i < d; ++i) v[i] -= Rl[i] * vl;
    }
    back_substitute(R, ld, d, v, 1);  // x = R^{-1} v, in place
    for (Eigen::Index i = 0; i <= j; ++i) P_(i, j) = P_(j, i) = v[i];
  }
}

template <typename Scalar>
void ShermanMorrisonState<Scalar>::finish_assign(const RowMatrix<Scalar>& RS, const Scalar* z_next,
                                                 const Scalar* z_pred) {
  const Eigen::Index d = d_, m = m_, ld = RS.cols();
  for (Eigen::Index c = 0; c < m; ++c)
    for (Eigen::Index i = 0; i < d; ++i) Gt_(i, c) = RS(i, d + c);
  back_substitute(RS.data(), ld, d, Gt_.data(), m);
  g_.setZero();
  for (Eigen::Index l = 0; l < d; ++l) g_ += z_next[l] * P_.col(l);
  for (Eigen::Index c = 0; c < m; ++c) {
    Scalar acc = 0;
    for (Eigen::Index i = 0; i < d; ++i) acc += Gt_(i, c) * z_pred[i];
    pred_(c) = acc;
  }
}

template <typename Scalar>
void ShermanMorrisonState<Scalar>::read(const StateReader& r, Eigen::Index d, Eigen::Index m,
                                        const std::string& prefix) {
  Matrix<Scalar> P = read_finite_array<Scalar>(r, (prefix + "P").c_str(), d, d);
  Matrix<Scalar> Gt = read_finite_array<Scalar>(r, (prefix + "Gt").c_str(), d, m);
  Vector<Scalar> g = read_finite_array<Scalar>(r, (prefix + "g").c_str(), d, 1);
  Vector<Scalar> pred = read_finite_array<Scalar>(r, (prefix + "pred").c_str(), m, 1);
  Vector<Scalar> h(d), gn(d);
  P_.swap(P);
  Gt_.swap(Gt);
  g_.swap(g);
  pred_.swap(pred);
  h_.swap(h);
  gn_.swap(gn);
  set_shape(d, m);
}

template <typename Scalar>
auto ShermanMorrisonState<Scalar>::coefficients() const -> Matrix<Scalar> { return Gt_.transpose(); }

/// Square-root (QR-RLS) form: the upper-trapezoidal factor [R | S]
/// (d x (d + m), row-major) with R^T R = V_bar and G~^T = R^{-1} S.
///
/// A new row [z^T | y^T] is rotated in with d Givens rotations; the same pass
/// over each updated row j also runs the forward substitution
/// w = R'^{-T} z_{k+1} (w_j = (z_{k+1,j} - sum_{i<j} R'_ij w_i) / R'_jj), so
/// the next prediction S'^T w costs nothing extra.  Errors grow like
/// cond(R) eps = sqrt(cond(V_bar)) eps.
///
/// Numerical choice: plain Givens with one square root and one reciprocal
/// per row.  Gentleman's square-root-free rotations were tried (about 1.5x
/// faster at d = 6, measured on a loaded machine) but carry
/// x / sqrt(delta), which overflows or loses
/// all accuracy on rows with a huge dynamic range (an accepted 1e148
/// outlier); rotations stay bounded by the norms of the data.
template <typename Scalar>
class SquareRootState {
 public:
  /// Takes the factor [R | S] of the batch re-fit (R upper triangular with a
  /// nonzero diagonal, as lambda > 0 guarantees).  `z_next` (d entries) is the
  /// regressor of the next update, `z_pred` (d entries; null: z_next) the one
  /// to predict from; the square-root update itself does not need z_next.
  template <typename DR, typename DS>
  void assign(const Eigen::MatrixBase<DR>& R, const Eigen::MatrixBase<DS>& S, const Scalar* z_next,
              const Scalar* z_pred = nullptr) {
    assign_factor(stacked_factor(R, S), S.cols(), z_pred ? z_pred : z_next);
  }

  /// As above from the row-major factor [R | S] (d x (d + m), zero below
  /// the diagonal of R), predicting from `z_pred`.
  void assign_factor(const RowMatrix<Scalar>& RS, Eigen::Index m, const Scalar* z_pred);

  /// The prediction S^T R^{-T} z_pred (eq. 11) for the current factor, by
  /// forward substitution along the rows of R.
  void predict_from(const Scalar* z_pred);

  /// The prediction S^T R^{-T} z_pred for the regressor given to the last
  /// assign() or update().
  const Vector<Scalar>& prediction() const { return pred_; }

  /// Sizes the factor for d regressors and m targets without initialising
  /// it (allocates, touches no page): the spread re-fit zeroes its entries
  /// a page per update (storage()), then set_ridge().
  void resize(Eigen::Index d, Eigen::Index m) {
    RS_.resize(d, d + m);
    resize_scratch(d, m);
  }
  /// The d (d + m) entries of [R | S] (row-major), for that initialisation.
  Scalar* storage() { return RS_.data(); }
  /// Once every entry is zero: [R | S] = [sqrt(lambda) I | 0], the factor of
  /// no samples; the prediction is 0.
  void set_ridge(Scalar sqrt_lambda) {
    for (Eigen::Index j = 0; j < d_; ++j) RS_(j, j) = sqrt_lambda;
    x_.setZero();
    w_.setZero();
    pred_.setZero();
  }

  /// Rotates the row [z^T | y^T] (d + m entries from z and y) into the
  /// factor, then prepares the prediction for z_next.  Always succeeds
  /// (returns true, for symmetry with ShermanMorrisonState).
  bool update(const Scalar* z, const Scalar* y, const Scalar* z_next) { return step_(*this, z, y, z_next); }

  /// As above, predicting from `z_pred`; z_next is not needed by this form.
  bool update(const Scalar* z, const Scalar* y, const Scalar* /*z_next*/, const Scalar* z_pred) {
    return step_(*this, z, y, z_pred);
  }

  /// Rotates the row [z^T | y^T] into the factor like update(), with the
  /// same arithmetic (the same factor to the bit), but prepares no
  /// prediction (about 1/6 fewer operations): the rows of the spread re-fit,
  /// whose predictions nobody reads.  Plain loops for any d; no allocation.
  void rotate_in(const Scalar* z, const Scalar* y);

  /// update() through the kernel compiled for dimension D (Eigen::Dynamic:
  /// the dynamic-size one), whatever d is; for tests.  D must be d or Dynamic.
  template <int D>
  static bool run_kernel(SquareRootState& s, const Scalar* z, const Scalar* y, const Scalar* z_next) {
    eigen_assert(D == Eigen::Dynamic || D == s.d_);
    return Step<D>::run(s, z, y, z_next);
  }

  /// The dynamic-size step (any d) with the prediction from `z_pred`,
  /// compiled with the including translation unit's flags: the kernel that
  /// src/simd_dispatch.cpp compiles once per vector level.
  static bool dynamic_kernel(SquareRootState& s, const Scalar* z, const Scalar* y, const Scalar* z_pred) {
    return Step<Eigen::Dynamic>::run(s, z, y, z_pred);
  }

  /// G~ = (R^{-1} S)^T (m x d); allocates, not for the hot path.
  Matrix<Scalar> coefficients() const;
  /// The triangular factor [R | S] with R^T R = V_bar.
  const RowMatrix<Scalar>& factor() const { return RS_; }

  /// Writes the exact state ([R | S], the prediction).
  void write(StateWriter& w) const { w.put_array("sr_RS", RS_).put_array("sr_pred", pred_); }
  /// Reads a state of dimension d with m targets written by write();
  /// throws StateFormatError (and changes nothing) for other shapes,
  /// non-finite entries, a nonzero entry below the diagonal of R or a zero
  /// on it.
  void read(const StateReader& r, Eigen::Index d, Eigen::Index m);

 private:
  void resize_scratch(Eigen::Index d, Eigen::Index m) {
    d_ = d;
    m_ = m;
    x_.resize(d + m);
    w_.resize(d + m);
    pred_.resize(m);
    step_ = select_kernel<StepFn, Step>(d, dynamic_step());
  }

  using StepFn = bool (*)(SquareRootState&, const Scalar*, const Scalar*, const Scalar*);

  // The step for d > kMaxFixedDimension, as ShermanMorrisonState's.
  static bool dispatched_step(SquareRootState& s, const Scalar* z, const Scalar* y, const Scalar* zp) {
    return rank_one_kernels<Scalar>().sr_step(s, z, y, zp);
  }
  static StepFn dynamic_step() {
    if constexpr (kDispatchedRankOne<Scalar>)
      return &dispatched_step;
    else
      return &Step<Eigen::Dynamic>::run;
  }

  template <int D>
  struct Step {
    static bool run(SquareRootState& s, const Scalar* zp, const Scalar* yp, const Scalar* znp) {
      const Eigen::Index d = D == Eigen::Dynamic ? s.d_ : D;
      const Eigen::Index m = s.m_;
      const Eigen::Index w = d + m;
      Scalar* ONLINEKF_RESTRICT x = s.x_.data();
      Scalar* ONLINEKF_RESTRICT wn = s.w_.data();
      for (Eigen::Index l = 0; l < d; ++l) x[l] = zp[l], wn[l] = znp[l];
      for (Eigen::Index l = 0; l < m; ++l) x[d + l] = yp[l], wn[d + l] = Scalar(0);
      Scalar* RS = s.RS_.data();
      for (Eigen::Index j = 0; j < d; ++j) {
        Scalar* ONLINEKF_RESTRICT Rj = RS + j * w;
        const Scalar b = x[j];
        // |y| <= max_observation() keeps a^2 + b^2 finite (see OnlinePredictor).
        const Scalar a = Rj[j];
        const Scalar rad = b == Scalar(0) ? a : std::sqrt(a * a + b * b);
        const Scalar inv = Scalar(1) / rad;
        const Scalar c = a * inv, sn = b * inv;
        Rj[j] = rad;
        const Scalar wj = wn[j] * inv;  // w_j = (z_next,j - ...) / R'_jj
        if (b != Scalar(0)) {
          for (Eigen::Index l = j + 1; l < w; ++l) {
            const Scalar t = Rj[l];
            const Scalar r = c * t + sn * x[l];
            x[l] = c * x[l] - sn * t;
            Rj[l] = r;
            wn[l] -= r * wj;
          }
        } else {
          for (Eigen::Index l = j + 1; l < w; ++l) wn[l] -= Rj[l] * wj;
        }
      }
      for (Eigen::Index l = 0; l < m; ++l) s.pred_(l) = -wn[d + l];
      return true;
    }
  };

  RowMatrix<Scalar> RS_;
  Vector<Scalar> x_, w_, pred_;
  Eigen::Index d_ = 0, m_ = 0;
  StepFn step_ = nullptr;
};

template <typename Scalar>
void SquareRootState<Scalar>::assign_factor(const RowMatrix<Scalar>& RS, Eigen::Index m, const Scalar* z_pred) {
  RS_ = RS;
  resize_scratch(RS.rows(), m);
  predict_from(z_pred);
}

template <typename Scalar>
void SquareRootState<Scalar>::rotate_in(const Scalar* z, const Scalar* y) {
  const Eigen::Index d = d_, m = m_, w = d + m;
  Scalar* ONLINEKF_RESTRICT x = x_.data();
  for (Eigen::Index l = 0; l < d; ++l) x[l] = z[l];
  for (Eigen::Index l = 0; l < m; ++l) x[d + l] = y[l];
  Scalar* RS = RS_.data();
  for (Eigen::Index j = 0; j < d; ++j) {
    const Scalar b = x[j];
    if (b == Scalar(0)) continue;  // update() leaves row j unchanged too
    Scalar* ONLINEKF_RESTRICT Rj = RS + j * w;
    const Scalar a = Rj[j];
    const Scalar rad = std::sqrt(a * a + b * b);
    const Scalar inv = Scalar(1) / rad;
    const Scalar c = a * inv, sn = b * inv;
    Rj[j] = rad;
    for (Eigen::Index l = j + 1; l < w; ++l) {
      const Scalar t = Rj[l];
      const Scalar r = c * t + sn * x[l];
      x[l] = c * x[l] - sn * t;
      Rj[l] = r;
    }
  }
}

template <typename Scalar>
void SquareRootState<Scalar>::predict_from(const Scalar* z_pred) {
  const Eigen::Index w = d_ + m_;
  for (Eigen::Index l = 0; l < d_; ++l) w_(l) = z_pred[l];
  w_.tail(m_).setZero();
  for (Eigen::Index j = 0; j < d_; ++j) {
    w_(j) /= RS_(j, j);
    for (Eigen::Index l = j + 1; l < w; ++l) w_(l) -= w_(j) * RS_(j, l);
  }
  for (Eigen::Index l = 0; l < m_; ++l) pred_(l) = -w_(d_ + l);
}

template <typename Scalar>
auto SquareRootState<Scalar>::coefficients() const -> Matrix<Scalar> {
  Matrix<Scalar> Gt = RS_.rightCols(m_);
  back_substitute(RS_.data(), RS_.cols(), d_, Gt.data(), m_);
  return Gt.transpose();
}

template <typename Scalar>
void SquareRootState<Scalar>::read(const StateReader& r, Eigen::Index d, Eigen::Index m) {
  RowMatrix<Scalar> RS = read_finite_array<Scalar>(r, "sr_RS", d, d + m);
  Vector<Scalar> pred = read_finite_array<Scalar>(r, "sr_pred", m, 1);
  for (Eigen::Index j = 0; j < d; ++j) {
    if (RS(j, j) == Scalar(0))
      throw_state_format_error("state file: record 'sr_RS' has a zero on the diagonal of R");
    if (!RS.row(j).head(j).isZero(Scalar(0)))
      throw_state_format_error("state file: record 'sr_RS' is not upper triangular");
  }
  Vector<Scalar> x(d + m), w(d + m);
  RS_.swap(RS);
  pred_.swap(pred);
  x_.swap(x);
  w_.swap(w);
  d_ = d;
  m_ = m;
  step_ = select_kernel<StepFn, Step>(d_, dynamic_step());
}

/// The dynamic-size kernels compiled with the translation unit's flags.
template <typename Scalar>
inline constexpr RankOneKernelTable<Scalar> kPortableRankOneKernels{&ShermanMorrisonState<Scalar>::dynamic_kernel,
                                                                    &SquareRootState<Scalar>::dynamic_kernel};

template <typename Scalar>
const RankOneKernelTable<Scalar>& rank_one_kernels() noexcept {
  return kPortableRankOneKernels<Scalar>;
}

#if defined(ONLINEKF_PRECOMPILED)
/// For double, the table of the current simd_level() (src/simd_dispatch.cpp).
template <>
const RankOneKernelTable<double>& rank_one_kernels<double>() noexcept;

// Compiled once in onlinekf::precompiled (src/predictors.cpp).
extern template class ShermanMorrisonState<double>;
extern template class SquareRootState<double>;
#endif
#if defined(ONLINEKF_PRECOMPILED_FLOAT)
extern template class ShermanMorrisonState<float>;
extern template class SquareRootState<float>;
#endif

}  // namespace detail
}  // namespace onlinekf
