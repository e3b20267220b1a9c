// Long-run numerical accuracy of OnlinePredictor.
//
// On the paper's Section V system
//   A = [[1,1,0],[0,1,1],[0,0,0.9]], C = [1,0,0], Q = I, R = 1 (onlinekf::paper_system())
// (rho(A) = 1, a Jordan block of size 2: |y_k| grows like k^{3/2}), runs
// OnlinePredictor<double> and OnlinePredictor<float> with each update method
// on the same simulated data and, at checkpoints k, compares the prediction
// y~_k with the exact ridge prediction from the same data and the same past
// horizon p_i, computed independently in long double.  Reported:
//   * err = |y~_k(method) - y~_k(exact)| / sqrt(R_bar), R_bar the Kalman
//     innovation variance (for m > 1: the R_bar^{-1/2}-weighted 2-norm);
//   * cond_2(V_bar) of the exact fit, |y_k|, the active method, recoveries();
//   * the regret R_k (eq. 4) of every predictor, divided by ln^2 k;
//   * a summary: the first checkpoint at which err > 0.01 per method and
//     scalar, and the largest cond(V_bar) up to which err < 0.001.
// For float, the data are the double observations rounded to float, and the
// column "float-data floor" is the exact ridge prediction of those rounded
// data compared with the exact one of the double data: the error float
// cannot avoid, whatever the update method.
//
// Only the public API of OnlinePredictor is used (predict / update /
// past_horizon / epoch / active_method / recoveries / condition_estimate),
// so the program can be re-run against new rank-one kernels.
//
// Usage: long_run_accuracy [--n-steps 1000000] [--seed 0] [--t-init 20]
//          [--checkpoints k1,k2,...] [--methods auto,sm,sr]
//          [--scalar double|float|both] [--auto-threshold X]
//          [--max-recoveries 1000] [--csv FILE]
//
// Cost: a Sherman-Morrison breakdown makes the library re-fit the epoch from
// the stored history, O(k d^2); when that happens at nearly every step (float,
// or double at large N) the run would take hours.  A predictor is therefore
// retired (no longer updated, shown as "-") once recoveries() exceeds
// --max-recoveries: by then it is unusable in cost, whatever its accuracy.
#include <onlinekf/onlinekf.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <vector>

namespace {

using LongMatrix = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
using LongVector = Eigen::Matrix<long double, Eigen::Dynamic, 1>;

/// Command-line settings.
struct Settings {
  std::size_t n_steps = 1000000;  // observations y_0 ... y_{n_steps}
  std::size_t seed = 0;
  std::size_t t_init = 20;  // the paper's Section V value
  double lambda = 1.0;
  double beta = 2.0;
  double auto_threshold = 0.0;  // 0: the library default 1 / sqrt(eps)
  std::vector<std::size_t> checkpoints;  // empty: the default list
  std::vector<onlinekf::UpdateMethod> methods{onlinekf::UpdateMethod::Auto, onlinekf::UpdateMethod::ShermanMorrison,
                                              onlinekf::UpdateMethod::SquareRoot};
  bool use_double = true;
  bool use_float = true;
  std::size_t max_recoveries = 1000;
  std::string csv_path;
};

/// Exits with a usage message.
[[noreturn]] void usage_error(const std::string& message) {
  std::fprintf(stderr, "long_run_accuracy: %s\n", message.c_str());
  std::fprintf(stderr,
               "usage: long_run_accuracy [--n-steps N] [--seed S] [--t-init T] [--checkpoints k1,k2,...]\n"
               "         [--methods auto,sm,sr] [--scalar double|float|both] [--auto-threshold X]\n"
               "         [--max-recoveries R] [--csv FILE]\n");
  std::exit(2);
}

/// Parses a non-negative integer (allowing 1e6-style input for convenience).
std::size_t parse_count(const char* flag, const std::string& text) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0' || !(v >= 0) || v > 1e15 || v != std::floor(v))
    usage_error(std::string(flag) + " takes a non-negative integer, got '" + text + "'");
  return static_cast<std::size_t>(v);
}

/// Parses a non-negative finite real.
double parse_real(const char* flag, const std::string& text) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0' || !(v >= 0) || !std::isfinite(v))
    usage_error(std::string(flag) + " takes a non-negative number, got '" + text + "'");
  return v;
}

/// Splits "a,b,c" into its items.
std::vector<std::string> split_commas(const std::string& text) {
  std::vector<std::string> items;
  std::size_t from = 0;
  while (from <= text.size()) {
    const std::size_t to = std::min(text.find(',', from), text.size());
    if (to > from) items.push_back(text.substr(from, to - from));
    from = to + 1;
  }
  return items;
}

/// Parses one method name: auto, sm / sherman_morrison, sr / square_root.
onlinekf::UpdateMethod parse_method(const std::string& name) {
  if (name == "auto") return onlinekf::UpdateMethod::Auto;
  if (name == "sm" || name == "sherman_morrison") return onlinekf::UpdateMethod::ShermanMorrison;
  if (name == "sr" || name == "square_root") return onlinekf::UpdateMethod::SquareRoot;
  usage_error("unknown method '" + name + "' (auto, sm, sr)");
}

/// Short label of a method for the tables.
const char* short_name(onlinekf::UpdateMethod method) {
  switch (method) {
    case onlinekf::UpdateMethod::Auto: return "auto";
    case onlinekf::UpdateMethod::ShermanMorrison: return "SM";
    case onlinekf::UpdateMethod::SquareRoot: return "SR";
  }
  return "?";
}

/// Reads the command line into Settings.
Settings parse_settings(int argc, char** argv) {
  Settings s;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (i + 1 >= argc) usage_error("missing value after " + flag);
    const std::string value = argv[++i];
    if (flag == "--n-steps") {
      s.n_steps = parse_count("--n-steps", value);
    } else if (flag == "--seed") {
      s.seed = parse_count("--seed", value);
    } else if (flag == "--t-init") {
      s.t_init = parse_count("--t-init", value);
    } else if (flag == "--auto-threshold") {
      s.auto_threshold = parse_real("--auto-threshold", value);
    } else if (flag == "--checkpoints") {
      for (const auto& item : split_commas(value)) s.checkpoints.push_back(parse_count("--checkpoints", item));
    } else if (flag == "--methods") {
      s.methods.clear();
      for (const auto& item : split_commas(value)) s.methods.push_back(parse_method(item));
      if (s.methods.empty()) usage_error("--methods needs at least one method");
    } else if (flag == "--scalar") {
      if (value != "double" && value != "float" && value != "both")
        usage_error("--scalar takes double, float or both, got '" + value + "'");
      s.use_double = value != "float";
      s.use_float = value != "double";
    } else if (flag == "--max-recoveries") {
      s.max_recoveries = parse_count("--max-recoveries", value);
    } else if (flag == "--csv") {
      s.csv_path = value;
    } else {
      usage_error("unknown flag " + flag);
    }
  }
  if (s.n_steps < 1) usage_error("--n-steps must be >= 1");
  return s;
}

/// Default checkpoints: 1e2, 3e2, 1e3, 3e3, ... up to N, N itself, and the pair
/// (T_i - 1, T_i) -- the last prediction of epoch i - 1 (most rank-one
/// updates since a re-fit) and the first of epoch i (straight from the batch
/// re-fit) -- for every epoch start T_i in [N / 100, N].
std::vector<std::size_t> default_checkpoints(std::size_t n, std::size_t t_init) {
  std::vector<std::size_t> c;
  for (std::size_t decade = 100; decade <= n; decade *= 10)
    for (std::size_t f : {1u, 3u})
      if (decade * f <= n) c.push_back(decade * f);
  c.push_back(n);
  for (std::size_t T = t_init; T <= n; T *= 2)
    if (T >= n / 100 && T >= 2) {
      c.push_back(T - 1);
      c.push_back(T);
    }
  return c;
}

/// Exact ridge regression of y_t on Z_t = [y_{t-p}; ...; y_{t-1}] over
/// t = p ... k - 1 (eq. 10), computed independently of the library.
///
/// Numerical choices: long double throughout (64-bit mantissa on x86, eps
/// 1.1e-19 vs 2.2e-16 for double); V_bar is never formed: the stacked matrix
/// [sqrt(lambda) I, 0; Z_t^T, y_t^T] is reduced by Householder QR (Eigen's
/// HouseholderQR) to its triangular factor [R, S; 0, *], so R^T R = V_bar,
/// and y~_k = S^T R^{-T} Z_k by one triangular solve.  To keep memory at
/// O(d^2) the rows are fed in chunks, the triangle of the previous chunks
/// stacked on top of the next one (the same factor as one QR of all rows, up
/// to row signs).  Within one epoch (fixed p) the factor is extended from one
/// checkpoint to the next rather than recomputed; a new p starts afresh.
class ExactRidge {
 public:
  /// Ridge lambda > 0, m outputs.
  ExactRidge(long double lambda, Eigen::Index m) : lambda_(lambda), m_(m) {}

  /// Brings the fit to rows t = p ... k - 1 of `data` (y_t = data[t m .. t m + m)).
  void fit_to(const std::vector<double>& data, std::size_t p, std::size_t k) {
    if (p != p_ || k < t_end_) {
      p_ = p;
      d_ = static_cast<Eigen::Index>(p) * m_;
      const Eigen::Index w = d_ + m_;
      F_ = LongMatrix::Zero(w, w);
      F_.topLeftCorner(d_, d_).diagonal().setConstant(std::sqrt(lambda_));
      t_end_ = p;
    }
    const Eigen::Index w = d_ + m_;
    const std::size_t chunk = 4096;
    for (std::size_t t0 = t_end_; t0 < k; t0 += chunk) {
      const std::size_t rows = std::min(chunk, k - t0);
      LongMatrix stack(w + static_cast<Eigen::Index>(rows), w);
      stack.topRows(w) = F_;
      for (std::size_t r = 0; r < rows; ++r) {
        // Row t = [y_{t-p}^T ... y_{t-1}^T | y_t^T], contiguous in data.
        const std::size_t t = t0 + r;
        const double* row = data.data() + (t - p) * static_cast<std::size_t>(m_);
        for (Eigen::Index j = 0; j < w; ++j) stack(w + static_cast<Eigen::Index>(r), j) = row[j];
      }
      const Eigen::HouseholderQR<LongMatrix> qr(stack);
      F_ = qr.matrixQR().topRows(w).triangularView<Eigen::Upper>();
    }
    t_end_ = std::max(t_end_, k);
  }

  /// y~_k = G~ Z_k with Z_k = [y_{k-p}; ...; y_{k-1}] (after fit_to(data, p, k)).
  LongVector predict(const std::vector<double>& data, std::size_t k) const {
    LongVector z(d_);
    const double* from = data.data() + (k - p_) * static_cast<std::size_t>(m_);
    for (Eigen::Index j = 0; j < d_; ++j) z(j) = from[j];
    // R^T w = z (forward substitution), then y~ = S^T w.
    F_.topLeftCorner(d_, d_).triangularView<Eigen::Upper>().transpose().solveInPlace(z);
    return F_.topRightCorner(d_, m_).transpose() * z;
  }

  /// cond_2(V_bar) = (s_max(R) / s_min(R))^2 from the SVD of the long double R.
  long double gram_condition() const {
    const LongMatrix R = F_.topLeftCorner(d_, d_).triangularView<Eigen::Upper>();
    const Eigen::JacobiSVD<LongMatrix> svd(R);
    const LongVector s = svd.singularValues();
    const long double ratio = s(0) / s(s.size() - 1);
    return ratio * ratio;
  }

 private:
  long double lambda_;
  Eigen::Index m_;
  std::size_t p_ = 0;
  Eigen::Index d_ = 0;
  std::size_t t_end_ = 0;
  LongMatrix F_;
};

/// One predictor under test, type-erased over the scalar.
class Runner {
 public:
  virtual ~Runner() = default;
  /// Writes y~_k into out (double); false during the warm-up.
  virtual bool predict(Eigen::VectorXd& out) = 0;
  /// Consumes y_k (cast to the predictor's scalar).
  virtual void update(const Eigen::VectorXd& y) = 0;
  /// Public-API state of the predictor.
  virtual std::size_t past_horizon() const = 0;
  virtual std::size_t epoch() const = 0;
  virtual std::size_t epoch_length() const = 0;
  virtual onlinekf::UpdateMethod active_method() const = 0;
  virtual std::size_t recoveries() const = 0;
  virtual double condition_estimate() const = 0;

  onlinekf::UpdateMethod method{};
  const char* scalar_name = "";
  long double regret = 0;       // R_k of eq. 4, accumulated in long double
  bool retired = false;         // too many recoveries: no longer run
  std::size_t retired_at = 0;   // k of the first update skipped
  std::size_t first_sr_k = 0;   // first k predicted with SquareRoot active (0: never)
  double seconds = 0;           // time in predict() + update()
};

/// Runner for OnlinePredictor<Scalar>.
template <typename Scalar>
class TypedRunner final : public Runner {
 public:
  TypedRunner(Eigen::Index m, const onlinekf::OnlinePredictorOptions& options, const char* name)
      : predictor_(m, options), out_(m), y_(m) {
    method = options.method;
    scalar_name = name;
  }
  bool predict(Eigen::VectorXd& out) override {
    if (!predictor_.predict(out_)) return false;
    out = out_.template cast<double>();
    return true;
  }
  void update(const Eigen::VectorXd& y) override {
    y_ = y.cast<Scalar>();  // float: the double observation rounded to nearest
    predictor_.update(y_);
  }
  std::size_t past_horizon() const override { return predictor_.past_horizon(); }
  std::size_t epoch() const override { return predictor_.epoch(); }
  std::size_t epoch_length() const override { return predictor_.epoch_length(); }
  onlinekf::UpdateMethod active_method() const override { return predictor_.active_method(); }
  std::size_t recoveries() const override { return predictor_.recoveries(); }
  double condition_estimate() const override { return static_cast<double>(predictor_.condition_estimate()); }

 private:
  onlinekf::OnlinePredictor<Scalar> predictor_;
  typename onlinekf::OnlinePredictor<Scalar>::Vector out_, y_;
};

/// What one predictor looked like at one checkpoint.
struct Sample {
  bool valid = false;  // false once the runner is retired
  double err = 0;  // |y~ - y~_exact| in sqrt(R_bar) units
  onlinekf::UpdateMethod active{};
  std::size_t recoveries = 0;
  double lib_cond = 0;  // the predictor's own cond estimate at its last re-fit
  double regret = 0;
};

/// One checkpoint row: shared quantities plus one Sample per runner.
struct Row {
  std::size_t k = 0;
  const char* tag = "";  // "", "start" (k = T_i), "end" (k = 2 T_i - 1)
  std::size_t epoch = 0, p = 0;
  double cond = 0;         // cond_2(V_bar), long double SVD
  double abs_y = 0;        // |y_k|
  double float_floor = 0;  // exact fit of float-rounded data vs exact fit
  std::vector<Sample> samples;
};

/// R_bar^{-1/2}-weighted norm of v (L the Cholesky factor of R_bar).
double whitened_norm(const Eigen::MatrixXd& L, const LongVector& v) {
  const Eigen::VectorXd vd = v.cast<double>();
  return L.triangularView<Eigen::Lower>().solve(vd).norm();
}

/// Formats v as %.2e, or "inf" when not finite.
std::string sci(double v) {
  char buf[32];
  if (!std::isfinite(v)) return "inf";
  std::snprintf(buf, sizeof buf, "%.2e", v);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  const Settings settings = parse_settings(argc, argv);
  const auto clock_start = std::chrono::steady_clock::now();

  const onlinekf::LinearSystem<double> sys = onlinekf::paper_system<double>();
  const Eigen::Index m = sys.m();

  onlinekf::Simulator<double> sim(sys, settings.seed);
  onlinekf::SteadyStateKalmanFilter<double> kf(sys);
  const Eigen::MatrixXd Rbar = kf.innovation_covariance();
  const Eigen::MatrixXd L = Rbar.llt().matrixL();

  // The predictors under test, all on the same data.
  std::vector<std::unique_ptr<Runner>> runners;
  for (int pass = 0; pass < 2; ++pass) {
    if ((pass == 0 && !settings.use_double) || (pass == 1 && !settings.use_float)) continue;
    for (auto method : settings.methods) {
      onlinekf::OnlinePredictorOptions o;
      o.beta = settings.beta;
      o.lambda = settings.lambda;
      o.t_init = settings.t_init;
      o.method = method;
      o.auto_condition_threshold = settings.auto_threshold;
      if (pass == 0)
        runners.push_back(std::make_unique<TypedRunner<double>>(m, o, "double"));
      else
        runners.push_back(std::make_unique<TypedRunner<float>>(m, o, "float"));
    }
  }
  const std::size_t nr = runners.size();

  std::vector<std::size_t> checkpoints =
      settings.checkpoints.empty() ? default_checkpoints(settings.n_steps, settings.t_init) : settings.checkpoints;
  std::sort(checkpoints.begin(), checkpoints.end());
  checkpoints.erase(std::unique(checkpoints.begin(), checkpoints.end()), checkpoints.end());
  checkpoints.erase(std::remove_if(checkpoints.begin(), checkpoints.end(),
                                   [&](std::size_t k) { return k < settings.t_init || k > settings.n_steps; }),
                    checkpoints.end());

  // data: y_0 ... y_k in double; data_f: the same rounded to float.
  std::vector<double> data, data_f;
  data.reserve((settings.n_steps + 1) * static_cast<std::size_t>(m));
  if (settings.use_float) data_f.reserve(data.capacity());
  ExactRidge exact(static_cast<long double>(settings.lambda), m);
  ExactRidge exact_f(static_cast<long double>(settings.lambda), m);

  std::vector<Row> rows;
  std::vector<Eigen::VectorXd> pred(nr, Eigen::VectorXd(m));
  std::vector<char> has_pred(nr, 0);
  Eigen::VectorXd y(m), yk(m);
  std::size_t ci = 0;
  double exact_seconds = 0;
  for (std::size_t k = 0; k <= settings.n_steps; ++k) {
    sim.step_into(y);
    kf.predict(yk);
    for (Eigen::Index i = 0; i < m; ++i) {
      data.push_back(y(i));
      if (settings.use_float) data_f.push_back(static_cast<double>(static_cast<float>(y(i))));
    }
    const long double e_kalman = (y - yk).cast<long double>().squaredNorm();
    for (std::size_t j = 0; j < nr; ++j) {
      Runner& r = *runners[j];
      has_pred[j] = 0;
      if (r.retired) continue;
      const auto t0 = std::chrono::steady_clock::now();
      has_pred[j] = r.predict(pred[j]);
      r.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (!has_pred[j]) continue;
      // Regret (eq. 4) from k = T_init on: the warm-up is not scored.
      r.regret += (y - pred[j]).cast<long double>().squaredNorm() - e_kalman;
      if (r.first_sr_k == 0 && r.active_method() == onlinekf::UpdateMethod::SquareRoot) r.first_sr_k = k;
    }

    if (ci < checkpoints.size() && checkpoints[ci] == k) {
      ++ci;
      const auto t0 = std::chrono::steady_clock::now();
      Row row;
      row.k = k;
      // The schedule is the same for every predictor (it depends on
      // T_init and beta only); read it from one that is still running.
      std::size_t ref = 0;
      while (ref + 1 < nr && runners[ref]->retired) ++ref;
      if (runners[ref]->retired) break;  // nothing left to measure
      row.p = runners[ref]->past_horizon();
      row.epoch = runners[ref]->epoch();
      const std::size_t T = runners[ref]->epoch_length();
      row.tag = k == T ? "start" : (k + 1 == 2 * T ? "end" : "");
      for (std::size_t j = 0; j < nr; ++j)
        if (!runners[j]->retired && (runners[j]->past_horizon() != row.p || runners[j]->epoch() != row.epoch)) {
          std::fprintf(stderr, "long_run_accuracy: predictors disagree on the schedule at k = %zu\n", k);
          return 1;
        }
      exact.fit_to(data, row.p, k);
      const LongVector y_exact = exact.predict(data, k);
      row.cond = static_cast<double>(exact.gram_condition());
      row.abs_y = y.norm();
      if (settings.use_float) {
        exact_f.fit_to(data_f, row.p, k);
        row.float_floor = whitened_norm(L, exact_f.predict(data_f, k) - y_exact);
      }
      for (std::size_t j = 0; j < nr; ++j) {
        Sample s;
        s.valid = has_pred[j];
        s.err = s.valid ? whitened_norm(L, pred[j].cast<long double>() - y_exact) : 0.0;
        s.active = runners[j]->active_method();
        s.recoveries = runners[j]->recoveries();
        s.lib_cond = runners[j]->condition_estimate();
        s.regret = static_cast<double>(runners[j]->regret);
        row.samples.push_back(s);
      }
      rows.push_back(row);
      exact_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }

    for (auto& r : runners) {
      if (r->retired) continue;
      const auto t0 = std::chrono::steady_clock::now();
      r->update(y);
      r->seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (r->recoveries() > settings.max_recoveries) {
        r->retired = true;
        r->retired_at = k + 1;
      }
    }
    kf.update(y);
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - clock_start).count();

  // ---- Tables -------------------------------------------------------------
  std::printf("Long-run accuracy of OnlinePredictor, paper Section V system (rho(A) = 1, Jordan block 2)\n");
  std::printf("seed %zu, y_0 ... y_%zu, T_init = %zu, beta = %g, lambda = %g, R_bar = %.6g, auto threshold = %s\n",
              settings.seed, settings.n_steps, settings.t_init, settings.beta, settings.lambda, Rbar(0, 0),
              settings.auto_threshold > 0 ? sci(settings.auto_threshold).c_str() : "default (0.01/eps)");
  std::printf("err = |y~_k - y~_k(exact, long double QR)| / sqrt(R_bar); method letter = active update form\n");
  std::printf("(s: SM, r: SR), +n = recoveries so far; tag start: k = T_i, end: k = 2 T_i - 1\n");
  for (const char* scalar : {"double", "float"}) {
    std::vector<std::size_t> cols;
    for (std::size_t j = 0; j < nr; ++j)
      if (!std::strcmp(runners[j]->scalar_name, scalar)) cols.push_back(j);
    if (cols.empty()) continue;
    const bool is_float = !std::strcmp(scalar, "float");
    std::printf("\n[%s]\n%8s %5s %3s %3s %9s %9s", scalar, "k", "tag", "ep", "p", "cond(V)", "|y_k|");
    if (is_float) std::printf(" %11s", "data floor");
    for (std::size_t j : cols) std::printf(" %16s", short_name(runners[j]->method));
    std::printf("\n");
    for (const auto& row : rows) {
      std::printf("%8zu %5s %3zu %3zu %9s %9s", row.k, row.tag, row.epoch, row.p, sci(row.cond).c_str(),
                  sci(row.abs_y).c_str());
      if (is_float) std::printf(" %11s", sci(row.float_floor).c_str());
      for (std::size_t j : cols) {
        const Sample& s = row.samples[j];
        if (!s.valid) {
          std::printf(" %16s", "-");
          continue;
        }
        char cell[48];
        std::snprintf(cell, sizeof cell, "%s %c%s", sci(s.err).c_str(),
                      s.active == onlinekf::UpdateMethod::SquareRoot ? 'r' : 's',
                      s.recoveries ? ("+" + std::to_string(s.recoveries)).c_str() : "");
        std::printf(" %16s", cell);
      }
      std::printf("\n");
    }
  }

  std::printf("\nRegret R_k / ln^2 k (eq. 4, summed over T_init <= j <= k)\n%8s", "k");
  for (std::size_t j = 0; j < nr; ++j) {
    const std::string name = std::string(short_name(runners[j]->method)) + "/" + runners[j]->scalar_name;
    std::printf(" %12s", name.c_str());
  }
  std::printf(" %12s\n", "R_k (auto)");
  for (const auto& row : rows) {
    if (row.tag[0] != '\0' && row.k != settings.n_steps) continue;  // the log-spaced rows
    const double l2 = std::log(static_cast<double>(row.k)) * std::log(static_cast<double>(row.k));
    std::printf("%8zu", row.k);
    for (std::size_t j = 0; j < nr; ++j) {
      if (row.samples[j].valid)
        std::printf(" %12.3f", row.samples[j].regret / l2);
      else
        std::printf(" %12s", "-");
    }
    std::printf(" %12.1f\n", row.samples[0].regret);
  }

  // ---- Summary ------------------------------------------------------------
  std::printf("\nSummary per predictor: first k with err > 0.01 (cond there); largest cond(V) with err < 1e-3 at\n"
              "every checkpoint of no larger cond; max err over all checkpoints\n");
  for (std::size_t j = 0; j < nr; ++j) {
    std::size_t first_bad = 0;
    double cond_bad = 0, max_err = 0;
    for (const auto& row : rows) {
      if (!row.samples[j].valid) continue;
      max_err = std::max(max_err, row.samples[j].err);
      if (first_bad == 0 && !(row.samples[j].err <= 0.01)) {
        first_bad = row.k;
        cond_bad = row.cond;
      }
    }
    // Scan in order of cond: the largest cond before the first err >= 1e-3.
    std::vector<const Row*> by_cond;
    for (const auto& row : rows)
      if (row.samples[j].valid) by_cond.push_back(&row);
    std::sort(by_cond.begin(), by_cond.end(), [](const Row* a, const Row* b) { return a->cond < b->cond; });
    double good_cond = 0;
    for (const Row* row : by_cond) {
      if (!(row->samples[j].err < 1e-3)) break;
      good_cond = row->cond;
    }
    const std::string name = std::string(short_name(runners[j]->method)) + "/" + runners[j]->scalar_name;
    const Runner& r = *runners[j];
    std::printf("  %-12s first err > 0.01: %-30s cond <= %s ok at 1e-3; max err %s; %zu recoveries; %.1f s",
                name.c_str(),
                first_bad ? ("k = " + std::to_string(first_bad) + " (cond " + sci(cond_bad) + ")").c_str() : "never",
                sci(good_cond).c_str(), sci(max_err).c_str(), r.recoveries(), r.seconds);
    if (r.method == onlinekf::UpdateMethod::Auto)
      std::printf("; SR from k = %s", r.first_sr_k ? std::to_string(r.first_sr_k).c_str() : "never");
    if (r.retired) std::printf("; retired at k = %zu", r.retired_at);
    std::printf("\n");
  }
  std::printf("\n%.1f s total, %.1f s in the long double reference\n", seconds, exact_seconds);

  // ---- CSV (long format) --------------------------------------------------
  if (!settings.csv_path.empty()) {
    std::FILE* f = std::fopen(settings.csv_path.c_str(), "w");
    if (!f) {
      std::fprintf(stderr, "long_run_accuracy: cannot write %s\n", settings.csv_path.c_str());
      return 1;
    }
    std::fprintf(f, "seed,scalar,method,k,tag,epoch,p,cond,abs_y,float_floor,err,active,recoveries,lib_cond,regret\n");
    for (const auto& row : rows)
      for (std::size_t j = 0; j < nr; ++j) {
        const Sample& s = row.samples[j];
        if (!s.valid) continue;
        std::fprintf(f, "%zu,%s,%s,%zu,%s,%zu,%zu,%.6e,%.6e,%.6e,%.6e,%s,%zu,%.6e,%.6e\n", settings.seed,
                     runners[j]->scalar_name, onlinekf::to_string(runners[j]->method), row.k, row.tag, row.epoch,
                     row.p, row.cond, row.abs_y, row.float_floor, s.err, onlinekf::to_string(s.active), s.recoveries,
                     s.lib_cond, s.regret);
      }
    std::fclose(f);
  }
  return 0;
}
