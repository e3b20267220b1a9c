// Soak run of OnlinePredictor with the default options: a long stream of
// one system, with the prediction compared at checkpoints (every power of
// two times 1000, and the end) with an exact ridge solve of eq. (10) over
// all the data so far, and the memory held compared with its prediction.
//
// Two references, both in long double (64-bit mantissa, eps = 5.4e-20 on
// x86-64):
//
//   lagsums  The normal equations, without storing the stream.
//            V_bar = lambda I + sum_{t=p}^{k-1} Z_t Z_t^T and sum y_t Z_t^T
//            for the Hankel regressors Z_t = [y_{t-p}; ...; y_{t-1}] are
//            made of the lag sums C_l(n) = sum_{s<n} y_s y_{s+l}^T (m x m):
//            block (i, j), j >= i, of V_bar is C_{j-i}(k-p+i) - C_{j-i}(i),
//            and block i of sum y_t Z_t^T is (C_{p-i}(k-p+i) - C_{p-i}(i))^T.
//            The program keeps C_l(n) for n <= P + 1 and for the last P + 2
//            values of n, l = 0 ... P, with P the largest past horizon of
//            the run: O(P m^2) work per step, O(P^2 m^2) memory.  At a
//            checkpoint the ridge system is solved by LDLT.  Forming V_bar
//            squares the condition number: the solve's relative error is
//            about cond(V_bar) eps (Higham, Accuracy and Stability of
//            Numerical Algorithms, 2nd ed., sec. 20.4), so this reference
//            is good only while cond(V_bar) << 1 / eps_ld = 1.8e19 -- true
//            on stable systems (cond ~ 10-100), false on the paper's
//            marginally stable system, whose outputs grow like k^1.5.
//   qr       Householder QR of the stacked data [sqrt(lambda) I | 0;
//            Z^T | Y^T] (the eq. (10) problem as a least-squares problem),
//            processed in chunks of rows: the triangular factor so far is
//            stacked on the next chunk and re-factored, so only
//            (d + m) x (d + m) plus one chunk is held besides the stored
//            outputs (8 m bytes per step).  Backward stable: relative error
//            about eps (kappa + kappa^2 |r| / (|A| |x|)) with kappa =
//            sqrt(cond(V_bar)) (Higham, secs. 20.1-20.2),
//            so its error stays small while sqrt(cond(V_bar)) eps_ld << 1
//            (the residual term is small on the paper's system, whose
//            residual is tiny next to |A| |x|): cond(V_bar) there grows about
//            5.6x per doubling (1.8e13 at T = 6144, tests/cpp/
//            test_float_precision.cpp), roughly 1e20-1e21 by N = 1e7, where
//            sqrt(cond) eps_ld ~ 3e-9.  O(k d^2) work per
//            checkpoint, O(d^2) per step amortised over the geometric
//            checkpoints.
//
// Default: lagsums for the stable system (no stored stream, so N = 1e8 fits
// in memory next to the predictor's own history), qr for the paper's.
//
// Printed per checkpoint: the largest |prediction - exact| / sqrt(R_bar_ii)
// over the outputs (R_bar the Kalman filter's innovation covariance), the
// update form in use, recoveries(), the history's capacity (records) and
// whether it was released, and the memory: the resident set (VmRSS) and its
// peak (VmHWM) from /proc/self/status next to the prediction
//   RSS_pred = RSS at start + 8 * (history size) + 8 * (stored outputs)
// (the history is a std::vector<double> whose untouched reserved pages are
// not resident, so RSS follows its size, not its capacity; the other state
// is O(d^2) and O(P^2 m^2)).
//
// Usage: soak [--system stable|paper] [--n-steps N] [--seed S]
//             [--reference lagsums|qr|both]
//   soak --system stable --n-steps 100000000
//   soak --system paper  --n-steps 10000000
// Exit status 0 iff every checkpoint's error is <= 1e-2 sqrt(R_bar_ii) and
// recoveries() stays below 1 per 1e6 steps (no recovery storm).
#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/online_predictor.hpp>
#include <onlinekf/simulator.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

namespace {

using Ld = long double;
using LdMatrix = Eigen::Matrix<Ld, Eigen::Dynamic, Eigen::Dynamic>;
using LdVector = Eigen::Matrix<Ld, Eigen::Dynamic, 1>;

// The lag sums C_l(n) of the file comment, in flat arrays (column-major
// m x m blocks): no per-step allocation and no small dynamic matrices.
class LagSums {
 public:
  LagSums(std::size_t m, std::size_t P)
      : m_(m), mm_(m * m), P_(P), W_(P + 2), current_((P + 1) * mm_, 0), first_((P + 1) * (P + 2) * mm_, 0),
        ring_((P + 1) * W_ * mm_, 0), y_(W_ * m, 0) {}

  // Adds y_k (k = the number of observations before it).
  void add(const double* y) {
    const std::size_t k = k_;
    std::copy(y, y + m_, &y_[(k % W_) * m_]);
    for (std::size_t l = 0; l <= std::min(P_, k); ++l) {
      // C_l(n + 1) = C_l(n) + y_n y_{n+l}^T with n = k - l.
      const std::size_t n = k - l;
      const double* yn = &y_[(n % W_) * m_];
      Ld* C = &current_[l * mm_];
      for (std::size_t b = 0; b < m_; ++b)
        for (std::size_t a = 0; a < m_; ++a) C[b * m_ + a] += static_cast<Ld>(yn[a]) * static_cast<Ld>(y[b]);
      if (n + 1 <= P_ + 1) std::copy(C, C + mm_, &first_[(l * (P_ + 2) + n + 1) * mm_]);
      std::copy(C, C + mm_, &ring_[(l * W_ + (n + 1) % W_) * mm_]);
    }
    ++k_;
  }

  // C_l(n) as an m x m matrix; n must be <= P + 1 or among the last P + 2 values.
  LdMatrix at(std::size_t l, std::size_t n) const {
    const Ld* src = n <= P_ + 1 ? &first_[(l * (P_ + 2) + n) * mm_] : &ring_[(l * W_ + n % W_) * mm_];
    const Eigen::Index m = static_cast<Eigen::Index>(m_);
    return Eigen::Map<const LdMatrix>(src, m, m);
  }

  std::size_t size() const { return k_; }
  std::size_t bytes() const { return sizeof(Ld) * (current_.size() + first_.size() + ring_.size()); }

 private:
  std::size_t m_, mm_, P_, W_, k_ = 0;
  std::vector<Ld> current_, first_, ring_;
  std::vector<double> y_;
};

// Z_k = [y_{k-p}; ...; y_{k-1}] (oldest first) from the last observations.
LdVector last_regressor(const std::vector<double>& last, Eigen::Index d) {
  LdVector z(d);
  for (Eigen::Index r = 0; r < d; ++r)
    z(r) = last[last.size() - static_cast<std::size_t>(d) + static_cast<std::size_t>(r)];
  return z;
}

// The exact ridge prediction G Z_k (normal equations from the lag sums).
Eigen::VectorXd lagsum_prediction(const LagSums& c, std::size_t p, double lambda, const std::vector<double>& last,
                                  Eigen::Index m) {
  const std::size_t k = c.size();
  const Eigen::Index d = m * static_cast<Eigen::Index>(p);
  LdMatrix V = LdMatrix::Identity(d, d) * static_cast<Ld>(lambda);
  LdMatrix B(m, d);
  for (std::size_t i = 0; i < p; ++i) {
    const Eigen::Index oi = static_cast<Eigen::Index>(i) * m;
    for (std::size_t j = i; j < p; ++j) {
      const Eigen::Index oj = static_cast<Eigen::Index>(j) * m;
      const LdMatrix blk = c.at(j - i, k - p + i) - c.at(j - i, i);
      V.block(oi, oj, m, m) = blk;
      V.block(oj, oi, m, m) = blk.transpose();
    }
    V.block(oi, oi, m, m).diagonal().array() += static_cast<Ld>(lambda);
    B.block(0, oi, m, m) = (c.at(p - i, k - p + i) - c.at(p - i, i)).transpose();
  }
  const LdMatrix Gt = V.ldlt().solve(B.transpose());
  return (Gt.transpose() * last_regressor(last, d)).cast<double>();
}

// The exact ridge prediction G Z_k by chunked Householder QR of the stacked
// data (file comment), from the stored outputs y_0 ... y_{k-1} (flat).
Eigen::VectorXd qr_prediction(const std::vector<double>& ys, std::size_t p, double lambda,
                              const std::vector<double>& last, Eigen::Index m) {
  const std::size_t k = ys.size() / static_cast<std::size_t>(m);
  const Eigen::Index d = m * static_cast<Eigen::Index>(p);
  const Eigen::Index w = d + m;  // [regressor | target]
  constexpr Eigen::Index kChunk = 1024;
  LdMatrix S = LdMatrix::Zero(w + kChunk, w);
  LdMatrix R = LdMatrix::Zero(w, w);
  R.topLeftCorner(d, d).diagonal().setConstant(std::sqrt(static_cast<Ld>(lambda)));
  Eigen::HouseholderQR<LdMatrix> qr(w + kChunk, w);
  for (std::size_t t0 = p; t0 < k; t0 += kChunk) {
    const Eigen::Index rows = static_cast<Eigen::Index>(std::min<std::size_t>(kChunk, k - t0));
    S.topRows(w) = R;
    for (Eigen::Index r = 0; r < rows; ++r) {
      // Sample t: regressor records t - p ... t - 1, then the target y_t --
      // consecutive in the flat store.
      const double* src = &ys[(t0 + static_cast<std::size_t>(r) - p) * static_cast<std::size_t>(m)];
      for (Eigen::Index c = 0; c < w; ++c) S(w + r, c) = static_cast<Ld>(src[c]);
    }
    qr.compute(S.topRows(w + rows));
    R = qr.matrixQR().topRows(w).triangularView<Eigen::Upper>();
  }
  // G^T = R11^{-1} R12, so G Z_k = R12^T R11^{-T} Z_k.
  const LdVector v = R.topLeftCorner(d, d).triangularView<Eigen::Upper>().transpose().solve(last_regressor(last, d));
  return (R.topRightCorner(d, m).transpose() * v).cast<double>();
}

// VmRSS and VmHWM of this process in bytes (0 if /proc is not there).
void memory_status(double& rss, double& hwm) {
  rss = hwm = 0;
  std::ifstream f("/proc/self/status");
  std::string key;
  while (f >> key) {
    double kb = 0;
    if (key == "VmRSS:" && f >> kb) rss = kb * 1024;
    else if (key == "VmHWM:" && f >> kb) hwm = kb * 1024;
  }
}

unsigned long long parse(const char* text) {
  char* end = nullptr;
  const unsigned long long v = std::strtoull(text, &end, 10);
  if (end == text || *end != '\0') {
    std::fprintf(stderr, "soak: not a number: '%s'\n", text);
    std::exit(2);
  }
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  std::string system = "stable", reference;
  unsigned long long n_steps = 1000000, seed = 1;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--system")) {
      system = argv[i + 1];
    } else if (!std::strcmp(argv[i], "--n-steps")) {
      n_steps = parse(argv[i + 1]);
    } else if (!std::strcmp(argv[i], "--seed")) {
      seed = parse(argv[i + 1]);
    } else if (!std::strcmp(argv[i], "--reference")) {
      reference = argv[i + 1];
    } else {
      std::fprintf(stderr, "usage: soak [--system stable|paper] [--n-steps N] [--seed S] [--reference lagsums|qr|both]\n");
      return 2;
    }
  }
  if (reference.empty()) reference = system == "paper" ? "qr" : "lagsums";
  if ((system != "stable" && system != "paper") || n_steps < 1000 ||
      (reference != "lagsums" && reference != "qr" && reference != "both")) {
    std::fprintf(stderr, "soak: --system is stable or paper, --n-steps at least 1000, --reference lagsums, qr or both\n");
    return 2;
  }
  const bool use_lagsums = reference != "qr", use_qr = reference != "lagsums";
  double rss0 = 0, hwm0 = 0;
  memory_status(rss0, hwm0);
  const onlinekf::LinearSystem<double> sys =
      system == "paper" ? onlinekf::paper_system<double>() : onlinekf::stable_two_output_system<double>();
  const Eigen::Index m = sys.C().rows();
  onlinekf::Simulator<double> sim(sys, seed);
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const onlinekf::OnlinePredictorOptions options{};  // the defaults
  onlinekf::OnlinePredictor<double> pred(m, options);
  const Eigen::VectorXd sd = kf.innovation_covariance().diagonal().cwiseSqrt();
  // The largest past horizon of the run: that of the last epoch start.
  std::size_t T_last = pred.t_init();
  while (2 * T_last <= n_steps) T_last *= 2;
  const std::size_t P = pred.horizon_for(T_last);
  LagSums sums(use_lagsums ? static_cast<std::size_t>(m) : 0, use_lagsums ? P : 0);
  std::vector<double> ys;  // every output, for the qr reference
  if (use_qr) ys.reserve(static_cast<std::size_t>(n_steps) * static_cast<std::size_t>(m));
  std::vector<double> last(static_cast<std::size_t>(m) * (P + 1), 0.0);  // the last P + 1 observations, flattened

  std::printf("# soak: %s system (m = %ld), default options (T_init %zu), seed %llu, N = %llu, largest p %zu, "
              "reference %s\n",
              system.c_str(), static_cast<long>(m), pred.t_init(), seed, n_steps, P, reference.c_str());
  std::printf("# RSS at start %.1f MB; memory columns in MB; RSS_pred = RSS at start + 8 (history size + stored outputs)\n",
              rss0 / 1e6);
  std::printf("# %11s %5s %3s %11s %11s %16s %5s %10s %4s %8s %8s %8s %8s\n", "k", "epoch", "p", "err/sd",
              use_qr && use_lagsums ? "qr-lagsums" : "-", "form", "recov", "hist_cap", "rel", "RSS", "RSS_pred",
              "HWM", "seconds");
  const auto start = std::chrono::steady_clock::now();
  double worst = 0;
  std::size_t next = 1000;
  Eigen::VectorXd y(m), out(m);
  for (unsigned long long k = 0; k < n_steps; ++k) {
    sim.step_into(y);
    pred.update(y);
    if (use_lagsums) sums.add(y.data());
    if (use_qr) ys.insert(ys.end(), y.data(), y.data() + m);
    std::rotate(last.begin(), last.begin() + m, last.end());
    std::copy(y.data(), y.data() + m, last.end() - m);
    const unsigned long long n = k + 1;
    if (n == next || n == n_steps) {
      next *= 2;
      const std::size_t p = pred.past_horizon();
      double err = 0, ref_diff = 0;
      if (pred.predict(out) && n > 2 * p + 1) {
        Eigen::VectorXd exact;
        if (use_qr) exact = qr_prediction(ys, p, options.lambda, last, m);
        if (use_lagsums) {
          const Eigen::VectorXd normal = lagsum_prediction(sums, p, options.lambda, last, m);
          if (use_qr) ref_diff = ((exact - normal).array() / sd.array()).abs().maxCoeff();
          else exact = normal;
        }
        err = ((out - exact).array() / sd.array()).abs().maxCoeff();
        worst = std::max(worst, err);
      }
      double rss = 0, hwm = 0;
      memory_status(rss, hwm);
      const double rss_pred = rss0 + 8.0 * static_cast<double>(pred.history().size() + ys.size());
      const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      std::printf("  %11llu %5zu %3zu %11.3e %11.3e %16s %5zu %10zu %4s %8.1f %8.1f %8.1f %8.1f\n", n, pred.epoch(),
                  p, err, ref_diff, onlinekf::to_string(pred.active_method()), pred.recoveries(),
                  pred.history().capacity() / static_cast<std::size_t>(m), pred.history_released() ? "yes" : "no",
                  rss / 1e6, rss_pred / 1e6, hwm / 1e6, secs);
      std::fflush(stdout);
    }
  }
  // A recovery storm: more than one Sherman-Morrison breakdown per 1e6 steps.
  const bool storm = static_cast<double>(pred.recoveries()) > static_cast<double>(n_steps) / 1e6;
  std::printf("# largest error / sqrt(R_bar_ii) at the checkpoints: %.3e (bound 1e-2: %s); recoveries %zu (%s)\n",
              worst, worst <= 1e-2 ? "met" : "EXCEEDED", pred.recoveries(), storm ? "STORM" : "no storm");
  return worst <= 1e-2 && !storm ? 0 : 1;
}
