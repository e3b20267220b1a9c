// Tests of RegretTracker (onlinekf/regret.hpp), float and double:
//   R_N = sum_{k >= start} ||y_k - y~_k||^2 - ||y_k - y^_k||^2   (eq. 4)
//   L_N = sum_{k >= start} ||y^_k - y~_k||^2                      (eq. 16)
// Expected values: hand computations, closed-form sums, sums written here,
// and the identity R_N = L_N + 2 sum e_k^T (y^_k - y~_k), e_k = y_k - y^_k
// (Section IV-A of the paper).

#include <catch2/catch.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "onlinekf/regret.hpp"

template class onlinekf::RegretTracker<float>;
template class onlinekf::RegretTracker<double>;

namespace {

using Vec = Eigen::VectorXd;
using Tracker = onlinekf::RegretTracker<double>;

Vec vec1(double a) {
  Vec v(1);
  v << a;
  return v;
}
Vec vec2(double a, double b) {
  Vec v(2);
  v << a, b;
  return v;
}

// Uniform in [-1, 1) from mt19937_64 (output fixed by the standard), mapped by hand.
double uniform_pm1(std::mt19937_64& eng) { return 2.0 * (static_cast<double>(eng() >> 11) * 0x1.0p-53) - 1.0; }

}  // namespace

TEST_CASE("regret_tracker: hand-computed scalar sequence", "[regret_tracker]") {
  // y = (1, 2, 3), y~ = (0, 2, 5), y^ = (1, 1, 1):
  //   ||y - y~||^2 = 1, 0, 4;  ||y - y^||^2 = 0, 1, 4  -> R path 1, 0, 0
  //   ||y^ - y~||^2 = 1, 1, 16                          -> L path 1, 2, 18
  Tracker t(1, onlinekf::RegretTrackerOptions{0, true});
  CHECK(t.regret() == 0.0);
  CHECK(t.square_loss() == 0.0);
  CHECK(t.steps() == 0);
  t.add(vec1(1), vec1(0), vec1(1));
  t.add(vec1(2), vec1(2), vec1(1));
  t.add(vec1(3), vec1(5), vec1(1));
  CHECK(t.regret() == 0.0);
  CHECK(t.square_loss() == 18.0);
  CHECK(t.steps() == 3);
  CHECK(t.regret_path() == std::vector<double>{1.0, 0.0, 0.0});
  CHECK(t.square_loss_path() == std::vector<double>{1.0, 2.0, 18.0});
}

TEST_CASE("regret_tracker: hand-computed two-output sequence with start = 2", "[regret_tracker]") {
  // Steps 0 and 1 are not scored (start = 2).  Scored steps:
  //  k = 2: y = (1, 1), y~ = (0, 3), y^ = (1, 0):
  //         ||y-y~||^2 = 1 + 4 = 5, ||y-y^||^2 = 0 + 1 = 1, ||y^-y~||^2 = 1 + 9 = 10
  //  k = 3: y = (-2, 0.5), y~ = (-2, 0.5), y^ = (0, 0):
  //         ||y-y~||^2 = 0, ||y-y^||^2 = 4 + 0.25 = 4.25, ||y^-y~||^2 = 4.25
  //  R path: 4, -0.25;  L path: 10, 14.25.
  Tracker t(2, onlinekf::RegretTrackerOptions{2, true});
  t.add(vec2(100, 100), vec2(-100, 0), vec2(0, 0));  // ignored
  t.add(vec2(7, -7), vec2(0, 0), vec2(7, 7));         // ignored
  CHECK(t.steps() == 2);
  CHECK(t.regret() == 0.0);
  CHECK(t.square_loss() == 0.0);
  CHECK(t.regret_path().empty());
  CHECK(t.square_loss_path().empty());
  t.add(vec2(1, 1), vec2(0, 3), vec2(1, 0));
  t.add(vec2(-2, 0.5), vec2(-2, 0.5), vec2(0, 0));
  CHECK(t.steps() == 4);
  CHECK(t.regret() == -0.25);
  CHECK(t.square_loss() == 14.25);
  CHECK(t.regret_path() == std::vector<double>{4.0, -0.25});
  CHECK(t.square_loss_path() == std::vector<double>{10.0, 14.25});
}

TEST_CASE("regret_tracker: closed-form sums and start", "[regret_tracker]") {
  // y_k = k, y~_k = 0, y^_k = k (scalar): each scored step adds k^2 to both
  // R and L, so with start s and N steps R_N = L_N = sum_{k=s}^{N-1} k^2
  //   = (N-1) N (2N-1)/6 - (s-1) s (2s-1)/6.
  // (All partial sums are integers below 2^53: exact in double.)
  const long N = 1000;
  for (long s : {0L, 1L, 10L, 999L, 1000L, 5000L}) {
    INFO("start = " << s);
    Tracker t(1, onlinekf::RegretTrackerOptions{static_cast<std::size_t>(s), true});
    for (long k = 0; k < N; ++k) t.add(vec1(double(k)), vec1(0.0), vec1(double(k)));
    const auto cube = [](long a) { return a <= 0 ? 0.0 : double((a - 1) * a * (2 * a - 1) / 6); };
    const double expected = cube(N) - cube(std::min(s, N));
    CHECK(t.regret() == expected);
    CHECK(t.square_loss() == expected);
    CHECK(t.steps() == static_cast<std::size_t>(N));
    const std::size_t scored = static_cast<std::size_t>(N - std::min(s, N));
    REQUIRE(t.regret_path().size() == scored);
    REQUIRE(t.square_loss_path().size() == scored);
    if (scored > 0) {
      CHECK(t.regret_path().back() == expected);
      CHECK(t.square_loss_path().back() == expected);
      // First scored step is k = s: path starts at s^2.
      CHECK(t.regret_path().front() == double(s * s));
    }
  }
  // y~ = y (a perfect learner) and y^ = y + 1 (m = 3): each step contributes
  // -3 to R and +3 to L.
  Tracker t(3, onlinekf::RegretTrackerOptions{5, false});
  for (int k = 0; k < 25; ++k) {
    const Vec y = Vec::Constant(3, 0.5 * k);
    t.add(y, y, Vec(y.array() + 1.0));
  }
  CHECK(t.regret() == -60.0);
  CHECK(t.square_loss() == 60.0);
  CHECK(t.steps() == 25);
  // record = false keeps no path.
  CHECK(t.regret_path().empty());
  CHECK(t.square_loss_path().empty());
}

TEST_CASE("regret_tracker: invalid input throws std::invalid_argument and changes nothing", "[regret_tracker]") {
  Tracker t(2, onlinekf::RegretTrackerOptions{1, true});
  t.add(vec2(1, 2), vec2(0, 0), vec2(1, 1));  // not scored
  t.add(vec2(1, 2), vec2(0, 0), vec2(1, 1));  // R += 5 - 1, L += 2
  REQUIRE(t.regret() == 4.0);
  REQUIRE(t.square_loss() == 2.0);
  const auto check_unchanged = [&] {
    CHECK(t.regret() == 4.0);
    CHECK(t.square_loss() == 2.0);
    CHECK(t.steps() == 2);
    CHECK(t.regret_path() == std::vector<double>{4.0});
    CHECK(t.square_loss_path() == std::vector<double>{2.0});
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const Vec good = vec2(0.5, -0.5);
  const Vec three = Vec::Ones(3);
  const Vec one = Vec::Ones(1);
  const Vec empty(0);
  const Vec with_nan = vec2(nan, 0.0);
  const Vec with_inf = vec2(0.0, -inf);
  // Wrong size in each argument position.
  CHECK_THROWS_AS(t.add(three, good, good), std::invalid_argument);
  check_unchanged();
  CHECK_THROWS_AS(t.add(good, one, good), std::invalid_argument);
  check_unchanged();
  CHECK_THROWS_AS(t.add(good, good, three), std::invalid_argument);
  check_unchanged();
  CHECK_THROWS_AS(t.add(empty, good, good), std::invalid_argument);
  check_unchanged();
  // Non-finite entry in each argument position.
  CHECK_THROWS_AS(t.add(with_nan, good, good), std::invalid_argument);
  check_unchanged();
  CHECK_THROWS_AS(t.add(good, with_nan, good), std::invalid_argument);
  check_unchanged();
  CHECK_THROWS_AS(t.add(good, good, with_nan), std::invalid_argument);
  check_unchanged();
  CHECK_THROWS_AS(t.add(with_inf, good, good), std::invalid_argument);
  check_unchanged();
  CHECK_THROWS_AS(t.add(good, with_inf, good), std::invalid_argument);
  check_unchanged();
  CHECK_THROWS_AS(t.add(good, good, with_inf), std::invalid_argument);
  check_unchanged();
  // An unscored step is validated too (start = 3, first call).
  Tracker u(2, onlinekf::RegretTrackerOptions{3, false});
  CHECK_THROWS_AS(u.add(with_nan, good, good), std::invalid_argument);
  CHECK_THROWS_AS(u.add(good, three, good), std::invalid_argument);
  CHECK(u.steps() == 0);
  // Still usable after a rejected call.
  t.add(good, good, good);
  CHECK(t.steps() == 3);
  CHECK(t.regret() == 4.0);
  CHECK(t.square_loss() == 2.0);
  CHECK(t.regret_path().size() == 2);
  // m < 1 is rejected.
  CHECK_THROWS_AS(Tracker(0), std::invalid_argument);
  CHECK_THROWS_AS(Tracker(-3), std::invalid_argument);
}

TEST_CASE("regret_tracker: R_N = L_N + 2 sum e_k^T (y^_k - y~_k) on random data", "[regret_tracker]") {
  // ||y - y~||^2 - ||y - y^||^2 = ||e + (y^ - y~)||^2 - ||e||^2
  //                             = ||y^ - y~||^2 + 2 e^T (y^ - y~),  e = y - y^.
  // Rounding: each of the N terms is computed with error ~ eps times its
  // magnitude; 1e-12 relative to sum |terms| is far above that.
  std::mt19937_64 eng(20240611u);
  const int m = 3, N = 5000;
  const std::size_t start = 100;
  Tracker t(m, onlinekf::RegretTrackerOptions{start, true});
  double cross = 0, R = 0, L = 0, abs_sum = 0;
  std::vector<double> Rpath, Lpath;
  for (int k = 0; k < N; ++k) {
    Vec y(m), yt(m), yh(m);
    for (int i = 0; i < m; ++i) {
      y(i) = 3.0 * uniform_pm1(eng);
      yh(i) = y(i) + uniform_pm1(eng);         // Kalman-like: close to y
      yt(i) = yh(i) + 0.5 * uniform_pm1(eng);  // learner: near the Kalman prediction
    }
    t.add(y, yt, yh);
    if (static_cast<std::size_t>(k) >= start) {
      const Vec e = y - yh;
      cross += e.dot(yh - yt);
      // Direct sums written here (a second computation of R and L).
      double ro = 0, rk = 0, l = 0;
      for (int i = 0; i < m; ++i) {
        ro += (y(i) - yt(i)) * (y(i) - yt(i));
        rk += (y(i) - yh(i)) * (y(i) - yh(i));
        l += (yh(i) - yt(i)) * (yh(i) - yt(i));
      }
      R += ro - rk;
      L += l;
      abs_sum += ro + rk + l;
      Rpath.push_back(R);
      Lpath.push_back(L);
    }
  }
  const double tol = 1e-12 * abs_sum;
  CHECK(std::abs(t.regret() - (t.square_loss() + 2.0 * cross)) <= tol);
  CHECK(std::abs(t.regret() - R) <= tol);
  CHECK(std::abs(t.square_loss() - L) <= tol);
  CHECK(t.steps() == static_cast<std::size_t>(N));
  REQUIRE(t.regret_path().size() == Rpath.size());
  REQUIRE(t.square_loss_path().size() == Lpath.size());
  double worst = 0;
  for (std::size_t i = 0; i < Rpath.size(); ++i) {
    worst = std::max(worst, std::abs(t.regret_path()[i] - Rpath[i]));
    worst = std::max(worst, std::abs(t.square_loss_path()[i] - Lpath[i]));
  }
  CHECK(worst <= tol);
  // The data are not degenerate: the cross term matters.
  CHECK(std::abs(2.0 * cross) > 1e-3 * t.square_loss());
}

TEST_CASE("regret_tracker: float instantiation", "[regret_tracker]") {
  onlinekf::RegretTracker<float> t(1, onlinekf::RegretTrackerOptions{0, true});
  Eigen::VectorXf a(1), b(1), c(1);
  a << 1.0f;
  b << 0.0f;
  c << 1.0f;
  t.add(a, b, c);
  a << 3.0f;
  b << 5.0f;
  t.add(a, b, c);
  // Hand computation: R = (1 - 0) + (4 - 4) = 1, L = 1 + 16 = 17.
  CHECK(t.regret() == 1.0f);
  CHECK(t.square_loss() == 17.0f);
  CHECK(t.regret_path() == std::vector<float>{1.0f, 1.0f});
}

TEST_CASE("regret_tracker: RegretTracker<float> and <double> accumulate the same sums", "[regret_tracker][float]") {
  // y = 1, online = 0.5, kalman = 0.75: regret = 0.25 - 0.0625 = 0.1875,
  // square loss = 0.0625 (exact in binary).
  onlinekf::RegretTracker<float> f(1);
  onlinekf::RegretTracker<double> d(1);
  const Eigen::VectorXf yf = Eigen::VectorXf::Constant(1, 1.0f), of = Eigen::VectorXf::Constant(1, 0.5f),
                        kf = Eigen::VectorXf::Constant(1, 0.75f);
  f.add(yf, of, kf);
  d.add(yf.cast<double>(), of.cast<double>(), kf.cast<double>());
  REQUIRE(f.regret() == 0.1875f);
  REQUIRE(d.regret() == 0.1875);
  REQUIRE(f.square_loss() == 0.0625f);
  REQUIRE(d.square_loss() == 0.0625);
}
