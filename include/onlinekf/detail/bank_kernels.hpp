// onlinekf (internal): the lane-parallel kernels of OnlinePredictorBank --
// Algorithm 1's rank-one updates and its batch re-fit (eq. 10) for L
// independent streams side by side.
//
// Layout (structure of arrays, the stream index innermost): the streams of
// a bank are grouped in blocks of L = kBankLanes lanes (64 bytes: 8 doubles
// or 16 floats, one AVX-512 register, two AVX2 or four SSE2 registers).
// Every array of a block stores entry e of lane l at [e * L + l], so every
// kernel is a loop over the entries of the scalar algorithm whose innermost
// loop runs over the L lanes with the same operations; the compiler turns
// that loop into vector instructions whatever the vector width.
//
// Operation order: each lane performs exactly the floating-point operations
// of the scalar kernels of rank_one.hpp and ridge_refit.hpp, in the same
// order, wherever that order is a plain loop there:
//   * the square-root (QR-RLS) step and its forward substitution;
//   * the Sherman-Morrison step of the fixed-size kernels (d <= 16), with
//     the four partial sums of dot<D>;
//   * the chunked Householder re-fit (same chunks, same reflections);
// and Sherman-Morrison's initialisation at a re-fit (P = R^{-1} R^{-T},
// G~^T = R^{-1} S) runs per lane with the scalar code's own Eigen
// expressions; so a lane reproduces a scalar OnlinePredictor bit for bit
// there.  Only Sherman-Morrison's dynamic-size kernel (d > 16: the scalar
// one passes over P's upper triangle with eight-lane partial sums,
// rank_one.hpp dot_lanes()) has a different order in the lanes, and agrees
// to rounding (cond(V_bar) eps relative).  Auto's estimate
// of cond(V_bar) is the scalar gram_condition_estimate() itself, run per
// lane on the lane's R, so the method chosen is the scalar predictor's.
//
// Data-dependent branches of the scalar code become per-lane selects: the
// skipped Householder reflection of an already-zero column (tau = 0, the
// column kept), the Givens rotation of a zero entry (the row kept).
//
// Vector width (onlinekf/simd.hpp): the per-step kernels and the re-fit's
// Householder pass are reached through a BankKernelTable.  With the headers
// alone it holds the templates below, compiled with the user's flags.  In
// onlinekf::precompiled the table for double is chosen at run time among
// copies of the same templates inlined into functions compiled for SSE2,
// AVX2 and AVX-512 (src/simd_dispatch.cpp, -ffp-contract=off, no FMA): the
// lanes' operations and their order are the same at every width, so every
// level gives the same bits.
// IWYU pragma: private, include "onlinekf/predictor_bank.hpp"
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "onlinekf/detail/ridge_refit.hpp"
#include "onlinekf/detail/types.hpp"
#include "onlinekf/options.hpp"

namespace onlinekf {
namespace detail {

/// Lanes per block: 64 bytes of Scalar.
template <typename Scalar>
inline constexpr int kBankLanes = static_cast<int>(64 / sizeof(Scalar));

/// The rank-one state of one block of L lanes at regressor dimension d with
/// m targets (see the header comment for the layout).  Both forms are kept
/// for every lane; a lane's `method` says which one predicts.  The unused
/// form of a lane is harmless: a Sherman-Morrison state of zeros stays zero,
/// and a square-root lane-state always is a valid factor.
template <typename Scalar>
struct BankLaneState {
  static constexpr int L = kBankLanes<Scalar>;  ///< lanes of the block
  Eigen::Index d = 0;                           ///< regressor dimension p m
  Eigen::Index m = 0;                           ///< targets
  std::vector<Scalar> P;        ///< Sherman-Morrison P = V_bar^{-1}, d x d column-major, x L
  std::vector<Scalar> Gt;       ///< G~^T, d x m column-major, x L
  std::vector<Scalar> g;        ///< P z_next, d x L
  std::vector<Scalar> sm_pred;  ///< Sherman-Morrison prediction, m x L
  std::vector<Scalar> RS;       ///< square-root factor [R | S], d x (d + m) row-major, x L
  std::vector<Scalar> sr_pred;  ///< square-root prediction, m x L
  std::array<std::uint8_t, L> method{};  ///< UpdateMethod of each lane
  std::array<Scalar, L> cond{};          ///< cond(V_bar) estimate at the lane's last re-fit
  std::array<std::uint64_t, L> recoveries{};  ///< Sherman-Morrison breakdowns repaired
  bool run_sm = false;  ///< some real lane uses Sherman-Morrison
  bool run_sr = false;  ///< some real lane uses the square-root form

  /// Sizes every array for dimension d and m targets (zeros).
  void resize(Eigen::Index d_, Eigen::Index m_) {
    d = d_;
    m = m_;
    const std::size_t D = static_cast<std::size_t>(d), M = static_cast<std::size_t>(m);
    P.assign(D * D * L, Scalar(0));
    Gt.assign(D * M * L, Scalar(0));
    g.assign(D * L, Scalar(0));
    sm_pred.assign(M * L, Scalar(0));
    RS.assign(D * (D + M) * L, Scalar(0));
    sr_pred.assign(M * L, Scalar(0));
  }
  /// Sets run_sm / run_sr from the methods of the first `real` lanes.
  void update_flags(int real) {
    run_sm = run_sr = false;
    for (int l = 0; l < real; ++l) {
      if (method[l] == static_cast<std::uint8_t>(UpdateMethod::SquareRoot))
        run_sr = true;
      else
        run_sm = true;
    }
  }
};

/// Per-block scratch of the rank-one kernels (d + m entries x L each).
template <typename Scalar>
struct BankScratch {
  static constexpr int L = kBankLanes<Scalar>;  ///< lanes of the block
  std::vector<Scalar> h, gn, x, w;              ///< kernel temporaries
  /// Room for dimension d with m targets.
  void resize(Eigen::Index d, Eigen::Index m) {
    const std::size_t n = static_cast<std::size_t>(d + m) * L;
    h.assign(n, Scalar(0));
    gn.assign(n, Scalar(0));
    x.assign(n, Scalar(0));
    w.assign(n, Scalar(0));
  }
};

/// dot<D> of rank_one.hpp for every lane: four partial sums over the d
/// entries, combined as (s0 + s1) + (s2 + s3).  x, y: d x L; out: L.
template <typename Scalar, int L>
inline void lane_dot4(const Scalar* ONLINEKF_RESTRICT x, const Scalar* ONLINEKF_RESTRICT y, Eigen::Index d,
                      Scalar* ONLINEKF_RESTRICT out) {
  // One pass per partial sum q (entries q, q + 4, ...): the same additions
  // in the same order as four interleaved sums, with L accumulators live
  // instead of 4 L (no register spills with narrow vectors).
  Scalar acc[4][L];
  for (int q = 0; q < 4; ++q) {
    Scalar a[L] = {};
    for (Eigen::Index i = q; i < d; i += 4)
      for (int l = 0; l < L; ++l) a[l] += x[i * L + l] * y[i * L + l];
    for (int l = 0; l < L; ++l) acc[q][l] = a[l];
  }
  for (int l = 0; l < L; ++l) out[l] = (acc[0][l] + acc[1][l]) + (acc[2][l] + acc[3][l]);
}

/// Sherman-Morrison breakdown test of every lane before its step (as
/// ShermanMorrisonState::update): 1 + z^T g not finite, or z^T g negative
/// beyond its rounding error 10 d eps |z| |g|.  Sets broken[l]; returns
/// whether any of the first `real` lanes using Sherman-Morrison is broken.
/// z: d x L (lane-interleaved history).
template <typename Scalar>
bool bank_sm_broken(const BankLaneState<Scalar>& s, const Scalar* z, int real, std::array<bool, kBankLanes<Scalar>>& broken) {
  constexpr int L = kBankLanes<Scalar>;
  Scalar zg[L];
  lane_dot4<Scalar, L>(z, s.g.data(), s.d, zg);
  bool any = false;
  for (int l = 0; l < L; ++l) {
    bool b = !std::isfinite(Scalar(1) + zg[l]);
    if (!b && zg[l] < Scalar(0)) {  // rare: the norms only then
      Scalar zz = 0, gg = 0;
      for (Eigen::Index i = 0; i < s.d; ++i) zz += z[i * L + l] * z[i * L + l], gg += s.g[i * L + l] * s.g[i * L + l];
      b = -zg[l] > Scalar(10) * Scalar(s.d) * std::numeric_limits<Scalar>::epsilon() * std::sqrt(zz) * std::sqrt(gg);
    }
    broken[static_cast<std::size_t>(l)] = b;
    any = any || (b && l < real && s.method[static_cast<std::size_t>(l)] != static_cast<std::uint8_t>(UpdateMethod::SquareRoot));
  }
  return any;
}

/// One Sherman-Morrison step of every lane (Section III, after eq. 11), the
/// operations of ShermanMorrisonState's fixed-size kernel:
///   a = 1 / (1 + z^T g), h = a g, P <- P - h g^T, g_next = P z_next,
///   G~ <- G~ + (y - G~ z) h^T, prediction G~ z_pred;
/// z, zn, zp: d x L, y: m x L (lane-interleaved history).
template <typename Scalar>
void bank_sm_step(BankLaneState<Scalar>& s, BankScratch<Scalar>& w, const Scalar* z, const Scalar* y,
                  const Scalar* zn, const Scalar* zp) {
  constexpr int L = kBankLanes<Scalar>;
  const Eigen::Index d = s.d, m = s.m;
  Scalar* ONLINEKF_RESTRICT g = s.g.data();
  Scalar* ONLINEKF_RESTRICT h = w.h.data();
  Scalar* ONLINEKF_RESTRICT gn = w.gn.data();
  Scalar* ONLINEKF_RESTRICT P = s.P.data();
  Scalar a[L];
  lane_dot4<Scalar, L>(z, g, d, a);
  for (int l = 0; l < L; ++l) a[l] = Scalar(1) / (Scalar(1) + a[l]);
  for (Eigen::Index i = 0; i < d; ++i)
    for (int l = 0; l < L; ++l) h[i * L + l] = a[l] * g[i * L + l], gn[i * L + l] = Scalar(0);
  for (Eigen::Index j = 0; j < d; ++j) {
    Scalar* ONLINEKF_RESTRICT Pj = P + j * d * L;
    Scalar gj[L], znj[L];  // loop invariants, kept in registers
    for (int l = 0; l < L; ++l) gj[l] = g[j * L + l], znj[l] = zn[j * L + l];
    for (Eigen::Index i = 0; i < d; ++i)
      for (int l = 0; l < L; ++l) {
        const Scalar v = Pj[i * L + l] - gj[l] * h[i * L + l];
        Pj[i * L + l] = v;
        gn[i * L + l] += znj[l] * v;
      }
  }
  for (Eigen::Index r = 0; r < m; ++r) {
    Scalar* ONLINEKF_RESTRICT Gr = s.Gt.data() + r * d * L;
    Scalar e[L];
    lane_dot4<Scalar, L>(Gr, z, d, e);
    for (int l = 0; l < L; ++l) e[l] = y[r * L + l] - e[l];
    for (Eigen::Index i = 0; i < d; ++i)
      for (int l = 0; l < L; ++l) Gr[i * L + l] += e[l] * h[i * L + l];
    lane_dot4<Scalar, L>(Gr, zp, d, s.sm_pred.data() + r * L);
  }
  s.g.swap(w.gn);  // g <- P_k z_next (swaps buffers, no copy)
}

/// One square-root (QR-RLS) step of every lane, the operations of
/// SquareRootState's kernel: the row [z^T | y^T] is rotated into [R | S]
/// by d Givens rotations, and the same pass runs the forward substitution
/// for the prediction from zp.  z, zp: d x L, y: m x L.
template <typename Scalar>
void bank_sr_step(BankLaneState<Scalar>& s, BankScratch<Scalar>& sc, const Scalar* z, const Scalar* y,
                  const Scalar* zp) {
  constexpr int L = kBankLanes<Scalar>;
  const Eigen::Index d = s.d, m = s.m, w = d + m;
  Scalar* ONLINEKF_RESTRICT x = sc.x.data();
  Scalar* ONLINEKF_RESTRICT wn = sc.w.data();
  for (Eigen::Index i = 0; i < d; ++i)
    for (int l = 0; l < L; ++l) x[i * L + l] = z[i * L + l], wn[i * L + l] = zp[i * L + l];
  for (Eigen::Index i = 0; i < m; ++i)
    for (int l = 0; l < L; ++l) x[(d + i) * L + l] = y[i * L + l], wn[(d + i) * L + l] = Scalar(0);
  Scalar* RS = s.RS.data();
  for (Eigen::Index j = 0; j < d; ++j) {
    Scalar* ONLINEKF_RESTRICT Rj = RS + j * w * L;
    Scalar c[L], sn[L], wj[L], bj[L];  // bj: the entry rotated out (0: no rotation)
    for (int l = 0; l < L; ++l) {
      const Scalar b = x[j * L + l], a = Rj[j * L + l];
      bj[l] = b;
      const Scalar rad = b != Scalar(0) ? std::sqrt(a * a + b * b) : a;
      const Scalar inv = Scalar(1) / rad;
      c[l] = a * inv;
      sn[l] = b * inv;
      Rj[j * L + l] = rad;
      wj[l] = wn[j * L + l] * inv;
    }
    // Half a block of lanes at a time: four loop invariants per lane stay
    // in registers with narrow vectors (the operations per lane are the same).
    constexpr int H = L >= 8 ? L / 2 : L;
    for (int l0 = 0; l0 < L; l0 += H)
      for (Eigen::Index i = j + 1; i < w; ++i)
        for (int l = l0; l < l0 + H; ++l) {
          // Both rotated entries in every lane, then a select (the scalar
          // kernel's values where it rotates): a loop without branches, which
          // GCC vectorises where floating-point operations may be assumed
          // not to trap (src/simd_dispatch.cpp is compiled so).
          const Scalar t = Rj[i * L + l], xi = x[i * L + l];
          const Scalar rt = c[l] * t + sn[l] * xi, rx = c[l] * xi - sn[l] * t;
          const Scalar r = bj[l] != Scalar(0) ? rt : t;
          x[i * L + l] = bj[l] != Scalar(0) ? rx : xi;
          Rj[i * L + l] = r;
          wn[i * L + l] -= r * wj[l];
        }
  }
  for (Eigen::Index i = 0; i < m; ++i)
    for (int l = 0; l < L; ++l) s.sr_pred[i * L + l] = -wn[(d + i) * L + l];
}

/// householder_triangularize() of ridge_refit.hpp for every lane: A is
/// rows x cols column-major with leading dimension lda, x L.  A column that
/// is already zero below the diagonal is left as it is (tau = 0), as there.
template <typename Scalar>
void bank_householder(Scalar* A, Eigen::Index rows, Eigen::Index cols, Eigen::Index lda) {
  constexpr int L = kBankLanes<Scalar>;
  for (Eigen::Index j = 0; j < cols; ++j) {
    Scalar* ONLINEKF_RESTRICT aj = A + j * lda * L;
    Scalar tail[L] = {};
    for (Eigen::Index i = j + 1; i < rows; ++i)
      for (int l = 0; l < L; ++l) tail[l] += aj[i * L + l] * aj[i * L + l];
    Scalar tau[L], scale[L];
    bool any = false;
    for (int l = 0; l < L; ++l) {
      const bool act = tail[l] != Scalar(0);
      any = any || act;
      const Scalar alpha = aj[j * L + l];
      const Scalar norm = std::sqrt(alpha * alpha + tail[l]);
      const Scalar beta = alpha >= Scalar(0) ? -norm : norm;
      tau[l] = act ? (beta - alpha) / beta : Scalar(0);
      scale[l] = act ? Scalar(1) / (alpha - beta) : Scalar(1);
      aj[j * L + l] = act ? beta : alpha;
    }
    if (!any) continue;
    for (Eigen::Index i = j + 1; i < rows; ++i)
      for (int l = 0; l < L; ++l) aj[i * L + l] *= scale[l];
    for (Eigen::Index c = j + 1; c < cols; ++c) {
      Scalar* ONLINEKF_RESTRICT ac = A + c * lda * L;
      Scalar s[L];
      for (int l = 0; l < L; ++l) s[l] = ac[j * L + l];
      for (Eigen::Index i = j + 1; i < rows; ++i)
        for (int l = 0; l < L; ++l) s[l] += aj[i * L + l] * ac[i * L + l];
      for (int l = 0; l < L; ++l) {
        s[l] *= tau[l];
        ac[j * L + l] -= s[l];
      }
      for (Eigen::Index i = j + 1; i < rows; ++i)
        for (int l = 0; l < L; ++l) ac[i * L + l] -= s[l] * aj[i * L + l];
    }
  }
}

/// The kernels OnlinePredictorBank calls through a pointer, so that the
/// precompiled library can pick their instruction set at run time.
template <typename Scalar>
struct BankKernelTable {
  /// bank_sm_broken
  bool (*sm_broken)(const BankLaneState<Scalar>&, const Scalar*, int, std::array<bool, kBankLanes<Scalar>>&);
  /// bank_sm_step
  void (*sm_step)(BankLaneState<Scalar>&, BankScratch<Scalar>&, const Scalar*, const Scalar*, const Scalar*,
                  const Scalar*);
  /// bank_sr_step
  void (*sr_step)(BankLaneState<Scalar>&, BankScratch<Scalar>&, const Scalar*, const Scalar*, const Scalar*);
  /// bank_householder
  void (*householder)(Scalar*, Eigen::Index, Eigen::Index, Eigen::Index);
};

/// The kernels compiled with this translation unit's flags.
template <typename Scalar>
inline constexpr BankKernelTable<Scalar> kPortableBankKernels{&bank_sm_broken<Scalar>, &bank_sm_step<Scalar>,
                                                              &bank_sr_step<Scalar>, &bank_householder<Scalar>};

/// The kernels the bank runs: with the headers alone the portable ones.
template <typename Scalar>
inline const BankKernelTable<Scalar>& bank_kernels() {
  return kPortableBankKernels<Scalar>;
}
#if defined(ONLINEKF_PRECOMPILED)
/// For double, the table of the level chosen at run time (onlinekf/simd.hpp;
/// defined in src/simd_dispatch.cpp).  Throws std::invalid_argument for a bad
/// ONLINEKF_SIMD.
template <>
const BankKernelTable<double>& bank_kernels<double>();
#endif

/// RidgeFactorizer of ridge_refit.hpp for every lane: the factor of
/// [sqrt(lambda) I, 0; Z_t^T, y_t^T] accumulated chunk by chunk (the same
/// chunks), w x w upper triangular, column-major, x L.
template <typename Scalar>
class BankRidgeFactorizer {
 public:
  static constexpr int L = kBankLanes<Scalar>;  ///< lanes of the block
  /// d regressors, m targets, ridge lambda, records of m entries.
  BankRidgeFactorizer(Eigen::Index d, Eigen::Index m, Scalar lambda)
      : d_(d), m_(m), w_(d + m), chunk_(std::max<Eigen::Index>(256, 4 * (d + m))) {
    F_.assign(static_cast<std::size_t>(w_ * w_ * L), Scalar(0));
    stack_.assign(static_cast<std::size_t>((w_ + chunk_) * w_ * L), Scalar(0));
    const Scalar sl = std::sqrt(lambda);
    for (Eigen::Index j = 0; j < d; ++j)
      for (int l = 0; l < L; ++l) F_[static_cast<std::size_t>((j * w_ + j) * L + l)] = sl;
  }
  /// Appends the rows t = t_begin ... t_end - 1 (t_begin >= p) from the
  /// lane-interleaved history of records of m entries that starts at time base.
  void add_rows(const Scalar* history, std::size_t base, std::size_t p, std::size_t t_begin, std::size_t t_end) {
    const Eigen::Index w = w_, lda = w_ + chunk_;
    const auto householder = bank_kernels<Scalar>().householder;
    for (std::size_t t0 = t_begin; t0 < t_end; t0 += static_cast<std::size_t>(chunk_)) {
      const Eigen::Index rows = static_cast<Eigen::Index>(std::min<std::size_t>(static_cast<std::size_t>(chunk_), t_end - t0));
      Scalar* S = stack_.data();
      for (Eigen::Index c = 0; c < w; ++c) {
        for (Eigen::Index i = 0; i < w * L; ++i) S[c * lda * L + i] = F_[static_cast<std::size_t>(c * w * L + i)];
        for (Eigen::Index r = 0; r < rows; ++r) {
          const Scalar* row = history + ((t0 + static_cast<std::size_t>(r) - p - base) * static_cast<std::size_t>(m_) +
                                         static_cast<std::size_t>(c)) * L;
          for (int l = 0; l < L; ++l) S[(c * lda + w + r) * L + l] = row[l];
        }
      }
      householder(S, w + rows, w, lda);
      for (Eigen::Index c = 0; c < w; ++c)
        for (Eigen::Index i = 0; i < w; ++i)
          for (int l = 0; l < L; ++l)
            F_[static_cast<std::size_t>((c * w + i) * L + l)] = i <= c ? S[(c * lda + i) * L + l] : Scalar(0);
    }
  }
  /// Entry (i, c) of the factor in lane l.
  Scalar at(Eigen::Index i, Eigen::Index c, int l) const { return F_[static_cast<std::size_t>((c * w_ + i) * L + l)]; }
  /// Whether every entry of [R | S] is finite in the first `real` lanes.
  bool finite(int real) const {
    for (Eigen::Index c = 0; c < w_; ++c)
      for (Eigen::Index i = 0; i < std::min(c + 1, d_); ++i)
        for (int l = 0; l < real; ++l)
          if (!std::isfinite(at(i, c, l))) return false;
    return true;
  }
  /// gram_condition_estimate() (ridge_refit.hpp) of lane l's R: the scalar
  /// estimate itself, on a copy of the lane's factor.  Allocates.
  Scalar condition_estimate(int l) const {
    Matrix<Scalar> R = Matrix<Scalar>::Zero(d_, d_);
    for (Eigen::Index c = 0; c < d_; ++c)
      for (Eigen::Index i = 0; i <= c; ++i) R(i, c) = at(i, c, l);
    return gram_condition_estimate(R);
  }

 private:
  Eigen::Index d_, m_, w_, chunk_;
  std::vector<Scalar> F_, stack_;
};

/// Square-root lane-state from the factor: RS = [R | S] and the prediction
/// S^T R^{-T} zp by forward substitution (SquareRootState::assign_factor and
/// predict_from, same order).  zp: d x L.
template <typename Scalar>
void bank_sr_assign(BankLaneState<Scalar>& s, BankScratch<Scalar>& sc, const BankRidgeFactorizer<Scalar>& f,
                    const Scalar* zp) {
  constexpr int L = kBankLanes<Scalar>;
  const Eigen::Index d = s.d, m = s.m, w = d + m;
  for (Eigen::Index j = 0; j < d; ++j)
    for (Eigen::Index c = 0; c < w; ++c)
      for (int l = 0; l < L; ++l) s.RS[static_cast<std::size_t>((j * w + c) * L + l)] = c >= j ? f.at(j, c, l) : Scalar(0);
  Scalar* ONLINEKF_RESTRICT wv = sc.w.data();
  for (Eigen::Index i = 0; i < d; ++i)
    for (int l = 0; l < L; ++l) wv[i * L + l] = zp[i * L + l];
  for (Eigen::Index i = d; i < w; ++i)
    for (int l = 0; l < L; ++l) wv[i * L + l] = Scalar(0);
  const Scalar* RS = s.RS.data();
  for (Eigen::Index j = 0; j < d; ++j) {
    for (int l = 0; l < L; ++l) wv[j * L + l] /= RS[(j * w + j) * L + l];
    for (Eigen::Index i = j + 1; i < w; ++i)
      for (int l = 0; l < L; ++l) wv[i * L + l] -= wv[j * L + l] * RS[(j * w + i) * L + l];
  }
  for (Eigen::Index i = 0; i < m; ++i)
    for (int l = 0; l < L; ++l) s.sr_pred[static_cast<std::size_t>(i * L + l)] = -wv[(d + i) * L + l];
}

/// Sherman-Morrison state of lane l from the factor: the operations of
/// ShermanMorrisonState::assign_factor (rank_one.hpp), with the same Eigen
/// expressions on the same dynamic-size types, so that the lane starts its
/// epoch bit for bit where the scalar predictor does:
///   R^{-1} by triangular solves against the identity (V_bar is never
///   formed or inverted), P = R^{-1} R^{-T}, G~^T = R^{-1} S, g = P zn,
///   prediction G~ zp.
/// O(d^3) per lane, once per epoch (as for the scalar predictor); allocates.
template <typename Scalar>
void bank_sm_assign_lane(BankLaneState<Scalar>& s, const BankRidgeFactorizer<Scalar>& f, const Scalar* zn,
                         const Scalar* zp, int l) {
  constexpr int L = kBankLanes<Scalar>;
  const Eigen::Index d = s.d, m = s.m;
  RowMatrix<Scalar> RS = RowMatrix<Scalar>::Zero(d, d + m);
  Vector<Scalar> z_next(d), z_pred(d);
  for (Eigen::Index i = 0; i < d; ++i) {
    for (Eigen::Index c = i; c < d + m; ++c) RS(i, c) = f.at(i, c, l);
    z_next(i) = zn[i * L + l];
    z_pred(i) = zp[i * L + l];
  }
  const auto R = RS.leftCols(d).template triangularView<Eigen::Upper>();
  Matrix<Scalar> Rinv = Matrix<Scalar>::Identity(d, d);
  R.solveInPlace(Rinv);
  Matrix<Scalar> P(d, d);
  P.noalias() = Rinv * Rinv.transpose();
  Matrix<Scalar> Gt = RS.rightCols(m);
  R.solveInPlace(Gt);
  Vector<Scalar> g(d), pred(m);
  g.noalias() = P * z_next;
  pred.noalias() = Gt.transpose() * z_pred;
  const std::size_t ul = static_cast<std::size_t>(l);
  for (Eigen::Index e = 0; e < d * d; ++e) s.P[static_cast<std::size_t>(e) * L + ul] = P.data()[e];
  for (Eigen::Index e = 0; e < d * m; ++e) s.Gt[static_cast<std::size_t>(e) * L + ul] = Gt.data()[e];
  for (Eigen::Index e = 0; e < d; ++e) s.g[static_cast<std::size_t>(e) * L + ul] = g(e);
  for (Eigen::Index e = 0; e < m; ++e) s.sm_pred[static_cast<std::size_t>(e) * L + ul] = pred(e);
}

/// Copies lane l of `from` into lane l of `to` (same d and m).
template <typename Scalar>
void bank_copy_lane(const BankLaneState<Scalar>& from, BankLaneState<Scalar>& to, int l) {
  constexpr int L = kBankLanes<Scalar>;
  auto copy = [l](const std::vector<Scalar>& a, std::vector<Scalar>& b) {
    for (std::size_t e = 0; e < a.size() / L; ++e) b[e * L + static_cast<std::size_t>(l)] = a[e * L + static_cast<std::size_t>(l)];
  };
  copy(from.P, to.P);
  copy(from.Gt, to.Gt);
  copy(from.g, to.g);
  copy(from.sm_pred, to.sm_pred);
  copy(from.RS, to.RS);
  copy(from.sr_pred, to.sr_pred);
  to.method[static_cast<std::size_t>(l)] = from.method[static_cast<std::size_t>(l)];
  to.cond[static_cast<std::size_t>(l)] = from.cond[static_cast<std::size_t>(l)];
}

/// Zeros the Sherman-Morrison form of lane l (a lane using the square-root
/// form: zeros stay zeros under the Sherman-Morrison step).
template <typename Scalar>
void bank_zero_sm_lane(BankLaneState<Scalar>& s, int l) {
  constexpr int L = kBankLanes<Scalar>;
  for (auto* a : {&s.P, &s.Gt, &s.g, &s.sm_pred})
    for (std::size_t e = 0; e < a->size() / L; ++e) (*a)[e * L + static_cast<std::size_t>(l)] = Scalar(0);
}

}  // namespace detail
}  // namespace onlinekf
