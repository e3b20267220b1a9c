// The rank-one update kernels behind the predictors
// (include/onlinekf/detail/rank_one.hpp), tested directly:
//   * the fixed-size kernels (d <= kMaxFixedDimension) and the dynamic ones
//     (d > kMaxFixedDimension, the fused upper-triangle Sherman-Morrison pass)
//     both track an exact ridge solve computed by a second algorithm (normal
//     equations solved by Cholesky in long double on well-conditioned data);
//   * the square-root factor satisfies R^T R = V_bar;
//   * at every SIMD level (onlinekf/simd.hpp), update() at d > 16 gives the
//     bits of the dynamic kernel compiled in this file.
// The states start from the batch re-fit of detail/ridge_refit.hpp.
#include <catch2/catch.hpp>

#include <onlinekf/random.hpp>
#include <onlinekf/simd.hpp>
#include <onlinekf/detail/rank_one.hpp>
#include <onlinekf/detail/ridge_refit.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace {

using LdMatrix = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
using LdVector = Eigen::Matrix<long double, Eigen::Dynamic, 1>;

// A well-conditioned regression stream: rows [z_t^T | y_t^T] with z_t ~ N(0, I)
// and y_t = Theta z_t + noise; z_{t+1} is the regressor of the next row.
struct RegressionStream {
  Eigen::MatrixXd Z;  // d x n
  Eigen::MatrixXd Y;  // m x n
};

RegressionStream regression_stream(Eigen::Index d, Eigen::Index m, Eigen::Index n, std::uint64_t seed) {
  onlinekf::NormalGenerator gen(seed);
  RegressionStream s{Eigen::MatrixXd(d, n), Eigen::MatrixXd(m, n)};
  gen.fill(s.Z);
  Eigen::MatrixXd theta(m, d), noise(m, n);
  gen.fill(theta);
  gen.fill(noise);
  s.Y = theta * s.Z + 0.1 * noise;
  return s;
}

// Exact ridge prediction G z for G from rows t < n_rows: Cholesky of the
// long-double normal equations (fine here: the data are well conditioned,
// cond(V_bar) < 1e3, so long double leaves ~1e-16 relative error).
Eigen::VectorXd exact_prediction(const RegressionStream& s, Eigen::Index n_rows, double lambda,
                                            const Eigen::VectorXd& z) {
  const Eigen::Index d = s.Z.rows();
  const LdMatrix Z = s.Z.leftCols(n_rows).cast<long double>();
  const LdMatrix Y = s.Y.leftCols(n_rows).cast<long double>();
  LdMatrix V = LdMatrix::Identity(d, d) * static_cast<long double>(lambda);
  V.noalias() += Z * Z.transpose();
  const LdMatrix B = Z * Y.transpose();  // d x m
  const LdMatrix Gt = V.llt().solve(B);  // G^T
  return (Gt.transpose() * z.cast<long double>()).cast<double>();
}

// Upper-triangular factor [R | S] of [sqrt(lambda) I, 0; Z^T, Y^T] over rows
// t < n_rows, by the library's batch re-fit (itself checked below through
// R^T R = V_bar).
onlinekf::detail::RidgeFactorizer<double> batch_factor(const RegressionStream& s, Eigen::Index n_rows,
                                                             double lambda) {
  const Eigen::Index d = s.Z.rows(), m = s.Y.rows();
  // RidgeFactorizer reads rows as windows of a history; build a history in
  // which row t is the window [(t - p) m, (t + 1) m) with p = d / m... the
  // stream is not a Hankel one, so factor through the stacked rows instead.
  onlinekf::detail::RidgeFactorizer<double> f(d, m, lambda);
  // add_rows(h, p, t, t + 1) appends the window h[(t - p) m', (t - p) m' + d + m)
  // as one row; with p = t = 0 that is h[0, d + m), so pass each stacked row
  // [z_t^T | y_t^T] as its own one-row "history".
  std::vector<double> row(static_cast<std::size_t>(d + m));
  for (Eigen::Index t = 0; t < n_rows; ++t) {
    for (Eigen::Index i = 0; i < d; ++i) row[static_cast<std::size_t>(i)] = s.Z(i, t);
    for (Eigen::Index i = 0; i < m; ++i) row[static_cast<std::size_t>(d + i)] = s.Y(i, t);
    f.add_rows(row.data(), 0, 0, 1);
  }
  return f;
}

// Runs `steps` updates of a state initialised from the first n0 rows and
// compares its cached prediction with the exact one after every update.
template <typename State>
void check_tracking(Eigen::Index d, Eigen::Index m, std::uint64_t seed) {
  const Eigen::Index n0 = 3 * d + 10, steps = 60;
  const double lambda = 0.5;
  const RegressionStream s = regression_stream(d, m, n0 + steps + 1, seed);
  const auto f = batch_factor(s, n0, lambda);
  State st;
  Eigen::VectorXd z = s.Z.col(n0);
  st.assign(f.R(), f.S(), z.data());
  double worst = 0.0;
  for (Eigen::Index t = n0; t <= n0 + steps; ++t) {
    // The prediction for z_t from rows < t.
    const Eigen::VectorXd exact = exact_prediction(s, t, lambda, s.Z.col(t));
    const double scale = std::max(1.0, exact.cwiseAbs().maxCoeff());
    worst = std::max(worst, (st.prediction() - exact).cwiseAbs().maxCoeff() / scale);
    if (t == n0 + steps) break;
    const Eigen::VectorXd zt = s.Z.col(t), yt = s.Y.col(t), zn = s.Z.col(t + 1);
    REQUIRE(st.update(zt.data(), yt.data(), zn.data()));
  }
  INFO("d = " << d << ", m = " << m << ", worst relative error " << worst);
  // cond(V_bar) < 1e3 here: forward error of either form ~ cond * eps.
  REQUIRE(worst < 1e-11);
}

}  // namespace

TEST_CASE("rank_one: fixed-size and dynamic kernels track the exact ridge solve", "[rank_one]") {
  static_assert(onlinekf::detail::kMaxFixedDimension == 16, "update the dimensions below");
  // Around the fixed/dynamic switch, and both ends of the table.
  for (Eigen::Index d : {1, 2, 6, 13, 15, 16, 17, 40}) {
    for (Eigen::Index m : {1, 3}) {
      const std::uint64_t seed = 1000u + static_cast<std::uint64_t>(10 * d + m);
      SECTION("Sherman-Morrison d = " + std::to_string(d) + " m = " + std::to_string(m)) {
        check_tracking<onlinekf::detail::ShermanMorrisonState<double>>(d, m, seed);
      }
      SECTION("square root d = " + std::to_string(d) + " m = " + std::to_string(m)) {
        check_tracking<onlinekf::detail::SquareRootState<double>>(d, m, seed);
      }
    }
  }
}

TEST_CASE("rank_one: the fixed-size and the dynamic Sherman-Morrison kernels agree", "[rank_one]") {
  // The same update run through Step<D> (full matrix) and Step<Dynamic>
  // (upper triangle, fused pass): equal up to rounding.
  using State = onlinekf::detail::ShermanMorrisonState<double>;
  const Eigen::Index d = 12, m = 2, n0 = 50;
  const RegressionStream s = regression_stream(d, m, n0 + 41, 7);
  const auto f = batch_factor(s, n0, 1.0);
  State fixed_state, dynamic_state;
  Eigen::VectorXd z = s.Z.col(n0);
  fixed_state.assign(f.R(), f.S(), z.data());
  dynamic_state.assign(f.R(), f.S(), z.data());
  for (Eigen::Index t = n0; t < n0 + 40; ++t) {
    const Eigen::VectorXd zt = s.Z.col(t), yt = s.Y.col(t), zn = s.Z.col(t + 1);
    REQUIRE(State::run_kernel<12>(fixed_state, zt.data(), yt.data(), zn.data()));
    REQUIRE(State::run_kernel<Eigen::Dynamic>(dynamic_state, zt.data(), yt.data(), zn.data()));
  }
  const double scale = fixed_state.coefficients().cwiseAbs().maxCoeff();
  REQUIRE((fixed_state.coefficients() - dynamic_state.coefficients()).cwiseAbs().maxCoeff() <= 1e-13 * scale);
  REQUIRE((fixed_state.inverse_gram() - dynamic_state.inverse_gram()).cwiseAbs().maxCoeff() <=
          1e-13 * fixed_state.inverse_gram().cwiseAbs().maxCoeff());
  REQUIRE((fixed_state.prediction() - dynamic_state.prediction()).cwiseAbs().maxCoeff() <=
          1e-13 * std::max(1.0, fixed_state.prediction().cwiseAbs().maxCoeff()));
}

TEST_CASE("rank_one: the square-root factor satisfies R^T R = V_bar and R^T S = Z Y^T", "[rank_one]") {
  for (Eigen::Index d : {5, 40}) {
    const Eigen::Index m = 2, n0 = 2 * d, steps = 30;
    const double lambda = 2.0;
    const RegressionStream s = regression_stream(d, m, n0 + steps + 1, 11 + static_cast<std::uint64_t>(d));
    const auto f = batch_factor(s, n0, lambda);
    onlinekf::detail::SquareRootState<double> st;
    Eigen::VectorXd z = s.Z.col(n0);
    st.assign(f.R(), f.S(), z.data());
    for (Eigen::Index t = n0; t < n0 + steps; ++t) {
      const Eigen::VectorXd zt = s.Z.col(t), yt = s.Y.col(t), zn = s.Z.col(t + 1);
      st.update(zt.data(), yt.data(), zn.data());
    }
    const Eigen::MatrixXd F = st.factor();  // [R | S], d x (d + m)
    const Eigen::MatrixXd R = F.leftCols(d), S = F.rightCols(m);
    // Strictly lower part is zero and the Gram identities hold.
    REQUIRE(R.triangularView<Eigen::StrictlyLower>().toDenseMatrix().cwiseAbs().maxCoeff() == 0.0);
    const Eigen::MatrixXd Zs = s.Z.leftCols(n0 + steps), Ys = s.Y.leftCols(n0 + steps);
    const Eigen::MatrixXd V = lambda * Eigen::MatrixXd::Identity(d, d) + Zs * Zs.transpose();
    const Eigen::MatrixXd B = Zs * Ys.transpose();
    INFO("d = " << d);
    REQUIRE((R.transpose() * R - V).cwiseAbs().maxCoeff() <= 1e-12 * V.cwiseAbs().maxCoeff());
    REQUIRE((R.transpose() * S - B).cwiseAbs().maxCoeff() <= 1e-12 * V.cwiseAbs().maxCoeff());
  }
}

TEST_CASE("rank_one: square-root steps with exact zeros in the regressor (b == 0) track the exact solve",
          "[rank_one]") {
  // A Givens step skips the rotation of column j when the entry it would
  // annihilate is exactly zero (b == 0): then R'_jj = R_jj and only the
  // prediction's back substitution runs.  With the leading k entries of z_t
  // exactly zero, columns 0 ... k - 1 take that branch (the rotations of
  // earlier columns have not touched x yet); z_t = 0 takes it for every
  // column.  Reference: the long-double normal equations (exact_prediction).
  for (Eigen::Index d : {3, 6, 20}) {  // fixed-size and dynamic kernels
    const Eigen::Index m = 2, n0 = 3 * d + 10, steps = 40;
    const double lambda = 0.5;
    RegressionStream s = regression_stream(d, m, n0 + steps + 1, 300 + static_cast<std::uint64_t>(d));
    for (Eigen::Index t = n0; t <= n0 + steps; ++t) {
      const Eigen::Index k = t % 4 == 0 ? d : (t % 4 == 1 ? 1 : (t % 4 == 2 ? d - 1 : 0));  // zeros in front
      s.Z.col(t).head(k).setZero();
    }
    const auto f = batch_factor(s, n0, lambda);
    onlinekf::detail::SquareRootState<double> st;
    Eigen::VectorXd z = s.Z.col(n0);
    st.assign(f.R(), f.S(), z.data());
    double worst = 0.0;
    for (Eigen::Index t = n0; t <= n0 + steps; ++t) {
      const Eigen::VectorXd exact = exact_prediction(s, t, lambda, s.Z.col(t));
      const double scale = std::max(1.0, exact.cwiseAbs().maxCoeff());
      worst = std::max(worst, (st.prediction() - exact).cwiseAbs().maxCoeff() / scale);
      if (t == n0 + steps) break;
      const Eigen::VectorXd zt = s.Z.col(t), yt = s.Y.col(t), zn = s.Z.col(t + 1);
      const Eigen::MatrixXd before = st.factor();
      REQUIRE(st.update(zt.data(), yt.data(), zn.data()));
      if (zt.isZero(0.0)) {
        // z = 0 adds nothing to V_bar = R^T R or to Z Y^T = R^T S: the factor
        // is bit-for-bit unchanged.
        CHECK((st.factor().array() == before.array()).all());
      }
    }
    INFO("d = " << d << ", worst relative error " << worst);
    CHECK(worst < 1e-11);
  }
}

// The staged pieces of the spread re-fit (RefitSchedule::Spread), tested on
// their own against references that do not use them.

TEST_CASE("rank_one: rotate_in builds the factor of the stacked rows (Householder QR) and equals update()'s",
          "[rank_one][spread]") {
  // rotate_in() from [sqrt(lambda) I | 0] over rows [z_t^T | y_t^T] gives the
  // first d rows of the triangular factor of the stacked matrix
  // [sqrt(lambda) I, 0; Z^T, Y^T]; the reference is a long-double Householder
  // QR of that matrix, whose rows are unique up to sign (the Givens factor has
  // a positive diagonal).  rotate_in() promises update()'s arithmetic without
  // the prediction: the same factor to the bit.  Every fourth row starts with
  // exact zeros (the b == 0 branch of both).
  using State = onlinekf::detail::SquareRootState<double>;
  for (Eigen::Index d : {3, 20}) {
    for (Eigen::Index m : {1, 3}) {
      const Eigen::Index n = 2 * d + 5;
      const double lambda = 0.7;
      RegressionStream s = regression_stream(d, m, n + 1, 500 + static_cast<std::uint64_t>(10 * d + m));
      for (Eigen::Index t = 0; t < n; t += 4) s.Z.col(t).head(std::min<Eigen::Index>(d, 1 + t % 3)).setZero();
      State staged, stepped;
      for (State* st : {&staged, &stepped}) {
        st->resize(d, m);
        std::fill(st->storage(), st->storage() + d * (d + m), 0.0);
        st->set_ridge(std::sqrt(lambda));
      }
      for (Eigen::Index t = 0; t < n; ++t) {
        const Eigen::VectorXd zt = s.Z.col(t), yt = s.Y.col(t), zn = s.Z.col(t + 1);
        staged.rotate_in(zt.data(), yt.data());
        REQUIRE(stepped.update(zt.data(), yt.data(), zn.data()));
      }
      INFO("d = " << d << ", m = " << m);
      CHECK((staged.factor().array() == stepped.factor().array()).all());

      LdMatrix A = LdMatrix::Zero(d + n, d + m);
      A.topLeftCorner(d, d) = LdMatrix::Identity(d, d) * std::sqrt(static_cast<long double>(lambda));
      A.bottomLeftCorner(n, d) = s.Z.leftCols(n).transpose().cast<long double>();
      A.bottomRightCorner(n, m) = s.Y.leftCols(n).transpose().cast<long double>();
      const Eigen::HouseholderQR<LdMatrix> qr(A);
      LdMatrix ref = qr.matrixQR().topRows(d).triangularView<Eigen::Upper>();
      for (Eigen::Index i = 0; i < d; ++i)
        if (ref(i, i) < 0) ref.row(i) *= -1;
      const Eigen::MatrixXd F = staged.factor();
      const double scale = static_cast<double>(A.cwiseAbs().maxCoeff());
      CHECK(F.leftCols(d).triangularView<Eigen::StrictlyLower>().toDenseMatrix().cwiseAbs().maxCoeff() == 0.0);
      CHECK((F - ref.cast<double>()).cwiseAbs().maxCoeff() <= 1e-12 * scale);
    }
  }
}

TEST_CASE("rank_one: the assignment by columns gives P = V_bar^{-1} and G~^T = V_bar^{-1} Z Y^T",
          "[rank_one][spread]") {
  // assign_columns() over uneven slices of columns, then finish_assign(),
  // from the factor [R | S] of n0 rows (R^T R = V_bar, checked above).
  // Reference: the long-double normal equations solved by Cholesky against
  // the identity and against Z Y^T.  Then rank-one updates from that state
  // track the exact ridge solve (they read g = P z_next and all of P: the
  // fixed-size kernels the full matrix, the dynamic one its upper triangle).
  using State = onlinekf::detail::ShermanMorrisonState<double>;
  for (Eigen::Index d : {5, 20}) {
    const Eigen::Index m = 2, n0 = 3 * d + 10, steps = 30;
    const double lambda = 0.5;
    const RegressionStream s = regression_stream(d, m, n0 + steps + 1, 700 + static_cast<std::uint64_t>(d));
    const auto f = batch_factor(s, n0, lambda);
    onlinekf::detail::RowMatrix<double> RS(d, d + m);
    RS << f.R().triangularView<Eigen::Upper>().toDenseMatrix(), f.S();
    State st;
    st.reserve(d, m);
    const Eigen::Index cuts[] = {0, 1, d / 2, d - 1, d};
    for (int c = 0; c + 1 < 5; ++c) st.assign_columns(RS, cuts[c], cuts[c + 1]);
    const Eigen::VectorXd z_next = s.Z.col(n0);
    st.finish_assign(RS, z_next.data(), z_next.data());

    const LdMatrix Z = s.Z.leftCols(n0).cast<long double>(), Y = s.Y.leftCols(n0).cast<long double>();
    LdMatrix V = LdMatrix::Identity(d, d) * static_cast<long double>(lambda);
    V.noalias() += Z * Z.transpose();
    const Eigen::LLT<LdMatrix> llt(V);
    const Eigen::MatrixXd P_ref = llt.solve(LdMatrix::Identity(d, d)).cast<double>();
    const Eigen::MatrixXd Gt_ref = llt.solve(LdMatrix(Z * Y.transpose())).cast<double>();
    INFO("d = " << d);
    // cond(V_bar) < 1e3: the forward error of the triangular solves ~ cond * eps.
    CHECK((st.inverse_gram() - P_ref).cwiseAbs().maxCoeff() <= 1e-12 * P_ref.cwiseAbs().maxCoeff());
    CHECK((st.coefficients().transpose() - Gt_ref).cwiseAbs().maxCoeff() <= 1e-12 * Gt_ref.cwiseAbs().maxCoeff());
    const Eigen::VectorXd pred_ref = Gt_ref.transpose() * z_next;
    CHECK((st.prediction() - pred_ref).cwiseAbs().maxCoeff() <=
          1e-12 * std::max(1.0, pred_ref.cwiseAbs().maxCoeff()));

    double worst = 0.0;
    for (Eigen::Index t = n0; t < n0 + steps; ++t) {
      const Eigen::VectorXd zt = s.Z.col(t), yt = s.Y.col(t), zn = s.Z.col(t + 1);
      REQUIRE(st.update(zt.data(), yt.data(), zn.data()));
      const Eigen::VectorXd exact = exact_prediction(s, t + 1, lambda, zn);
      const double scale = std::max(1.0, exact.cwiseAbs().maxCoeff());
      worst = std::max(worst, (st.prediction() - exact).cwiseAbs().maxCoeff() / scale);
    }
    INFO("worst relative error of the updates after the assignment " << worst);
    CHECK(worst < 1e-11);
  }
}

namespace {

// The same bits (signed zeros and NaN payloads included).
bool same_bits(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(double) * static_cast<std::size_t>(a.size())) == 0;
}

struct LevelGuard {
  ~LevelGuard() { onlinekf::set_simd_level("auto"); }
};

}  // namespace

TEST_CASE("rank_one: update() at d > 16 gives the bits of this file's dynamic kernel at every SIMD level",
          "[rank_one][simd]") {
  // update() at d > kMaxFixedDimension runs the state's dynamic step: with
  // onlinekf::precompiled the library's copy for simd_level()
  // (src/simd_dispatch.cpp), with the headers alone Step<Dynamic> itself.
  // run_kernel<Eigen::Dynamic> is that kernel instantiated here, with this
  // file's flags.  Plain loops, fixed-order sums (dot_lanes) and no FMA on
  // either side: the bits must agree at every level.  d = 17, 23, 40 cover
  // the tails of the eight-lane sums (d mod 8 = 1, 7, 0); every fourth row
  // starts with exact zeros (the square-root form's unrotated columns).
#if defined(__FMA__) || defined(__FAST_MATH__)
  WARN("this file is compiled with FMA or -ffast-math: its copy of the kernels may round differently; not tested");
#else
  using SM = onlinekf::detail::ShermanMorrisonState<double>;
  using SR = onlinekf::detail::SquareRootState<double>;
  LevelGuard guard;
  for (const std::string& level : onlinekf::simd_levels()) {
    onlinekf::set_simd_level(level);
    REQUIRE(onlinekf::simd_level() == level);
    for (Eigen::Index d : {17, 23, 40}) {
      const Eigen::Index m = d == 23 ? 1 : 3, n0 = 2 * d, steps = 30;
      INFO("level " << level << ", d = " << d << ", m = " << m);
      RegressionStream s = regression_stream(d, m, n0 + steps + 1, 500 + static_cast<std::uint64_t>(d));
      for (Eigen::Index t = n0; t <= n0 + steps; t += 4) s.Z.col(t).head(d / 3).setZero();
      const auto f = batch_factor(s, n0, 0.5);
      const Eigen::VectorXd z0 = s.Z.col(n0);
      SM sm_lib, sm_here;
      SR sr_lib, sr_here;
      sm_lib.assign(f.R(), f.S(), z0.data());
      sm_here.assign(f.R(), f.S(), z0.data());
      sr_lib.assign(f.R(), f.S(), z0.data());
      sr_here.assign(f.R(), f.S(), z0.data());
      for (Eigen::Index t = n0; t < n0 + steps; ++t) {
        const Eigen::VectorXd zt = s.Z.col(t), yt = s.Y.col(t), zn = s.Z.col(t + 1);
        REQUIRE(sm_lib.update(zt.data(), yt.data(), zn.data()));
        REQUIRE(SM::run_kernel<Eigen::Dynamic>(sm_here, zt.data(), yt.data(), zn.data()));
        REQUIRE(sr_lib.update(zt.data(), yt.data(), zn.data()));
        REQUIRE(SR::run_kernel<Eigen::Dynamic>(sr_here, zt.data(), yt.data(), zn.data()));
      }
      CHECK(same_bits(sm_lib.inverse_gram(), sm_here.inverse_gram()));
      CHECK(same_bits(sm_lib.coefficients(), sm_here.coefficients()));
      CHECK(same_bits(sm_lib.prediction(), sm_here.prediction()));
      CHECK(same_bits(sr_lib.factor(), sr_here.factor()));
      CHECK(same_bits(sr_lib.prediction(), sr_here.prediction()));
      // And the common result is the ridge solve (cond(V_bar) < 1e3 here).
      const Eigen::VectorXd exact = exact_prediction(s, n0 + steps, 0.5, s.Z.col(n0 + steps));
      const double scale = std::max(1.0, exact.cwiseAbs().maxCoeff());
      CHECK((sm_lib.prediction() - exact).cwiseAbs().maxCoeff() <= 1e-11 * scale);
      CHECK((sr_lib.prediction() - exact).cwiseAbs().maxCoeff() <= 1e-11 * scale);
    }
  }
#endif
}
