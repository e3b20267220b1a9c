// onlinekf: the interface shared by the three predictors of the paper --
// OnlinePredictor (Algorithm 1), MultiStepPredictor and InputPredictor
// (Section VI) -- written once.
//
// Predictor<Derived> is a CRTP base: it implements predict(), update(),
// coefficients(), serialize() / deserialize() and save() / load() for every
// predictor, on top of the shared engine detail::EpochRegression (epochs,
// re-fits, rank-one updates).  Each predictor adds only what is its own: its
// constructor, its shape (PredictorTraits) and its extra accessors.  The
// class is public to document that interface, like Spectra's SymEigsBase.
//
// Where each equation of the paper is computed:
//   eq. (7)   Z_k = [y_{k-p}; ...; y_{k-1}]: never copied; a window of the
//             stored history, EpochRegression::regressor(t);
//   eq. (10)  the ridge fit at an epoch start: EpochRegression::refit() ->
//             RidgeFactorizer::add_rows() (detail/ridge_refit.hpp);
//   eq. (11)  y~_k = G~_{k-1} Z_k: computed at the end of the update with
//             y_{k-1}, in the same pass over the state as the rank-one
//             update (ShermanMorrisonState / SquareRootState::update in
//             detail/rank_one.hpp), and returned by predict();
//   the recursion after eq. (11) (Section III): the same update functions.
#pragma once

#include <Eigen/Core>

#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>

#include "onlinekf/detail/epoch_regression.hpp"
#include "onlinekf/error.hpp"
#include "onlinekf/options.hpp"
#include "onlinekf/serialization.hpp"

namespace onlinekf {

/// The shape of a predictor: specialised next to each predictor class with
/// `Scalar`, `kName` (the class name, used in messages and state files),
/// `kInputs` (whether update() takes an input u_k) and `kMatrixPrediction`
/// (whether a prediction is an m x (f + 1) matrix rather than an m-vector).
template <typename Derived>
struct PredictorTraits;

/// The shared interface of OnlinePredictor, MultiStepPredictor and
/// InputPredictor (CRTP: Derived is the predictor class).
///
/// Usage per time step k: `predict()` (empty during the warm-up
/// k < T_init), then `update(y_k)` (`update(y_k, u_k)` with inputs).  The
/// allocation-free pair is `predict(out)` + `update(y)`.
template <typename Derived>
class Predictor : public detail::EpochRegression<typename PredictorTraits<Derived>::Scalar> {
  using Traits = PredictorTraits<Derived>;
  using Engine = detail::EpochRegression<typename Traits::Scalar>;

 public:
  using typename Engine::Matrix;
  using typename Engine::Scalar;
  using typename Engine::Vector;
  /// One prediction: an m-vector, or m x (f + 1) for MultiStepPredictor.
  using Prediction = std::conditional_t<Traits::kMatrixPrediction, Matrix, Vector>;

  /// The prediction of y_k (or of y_k ... y_{k+f}) from the data up to
  /// k - 1 (eq. 11), or empty during the warm-up k < T_init.  Allocates.
  std::optional<Prediction> predict() const {
    if (!this->ready()) return std::nullopt;
    return std::optional<Prediction>(std::in_place, prediction_map());
  }

  /// Allocation-free prediction into `out` (m entries, or m x (f + 1)).
  /// Returns false, leaving `out` untouched, during the warm-up.  Throws
  /// std::invalid_argument if `out` has the wrong shape.
  bool predict(Eigen::Ref<Prediction> out) const {
    if (out.rows() != this->m() || out.cols() != prediction_cols()) fail_out_shape(out.rows(), out.cols());
    if (!this->ready()) return false;
    if constexpr (Traits::kMatrixPrediction) {
      out = prediction_map();
    } else {
      // An m-vector (m >= 1): the first entry, then a plain loop over the
      // rest (a Ref to a vector has inner stride 1).  Eigen's assignment of
      // a dynamic-size map, and a loop the vectoriser versions, spend 10-15
      // instructions on alignment and overlap tests for m = 1; the copy is
      // the same bits either way.
      const Scalar* src = this->prediction().data();
      Scalar* dst = out.data();
      dst[0] = src[0];
      for (Eigen::Index i = 1; i < out.size(); ++i) dst[i] = src[i];
    }
    return true;
  }

  /// Consumes y_k (predictors without inputs).  Throws
  /// std::invalid_argument if y does not have m finite entries or one exceeds
  /// max_observation(), std::domain_error if the re-fit overflows; in every
  /// case nothing changes (time does not advance, the statistics are
  /// untouched).
  template <typename DY, bool WithInputs = Traits::kInputs, std::enable_if_t<!WithInputs, int> = 0>
  void update(const Eigen::MatrixBase<DY>& y) {
    this->check_entries("y", y, this->m());
    this->reserve_record();
    this->append(y);
    this->advance();
  }

  /// Consumes y_k and the input u_k applied at time k (InputPredictor).
  /// Throws std::invalid_argument if y does not have m (or u q) finite
  /// entries or one exceeds max_observation(), std::domain_error if the
  /// re-fit overflows; in every case nothing changes.
  template <typename DY, typename DU, bool WithInputs = Traits::kInputs, std::enable_if_t<WithInputs, int> = 0>
  void update(const Eigen::MatrixBase<DY>& y, const Eigen::MatrixBase<DU>& u) {
    this->check_entries("y", y, this->m());
    this->check_entries("u", u, this->layout().inputs);
    this->reserve_record();
    this->append(y);
    this->append(u);
    this->advance();
  }

  /// The limit on rounding_error_bound() above which precision_exhausted()
  /// holds (see there for the choice).
  static constexpr double kPrecisionLimit = 1e-2;

  /// First-order bound on the relative rounding error of the current fit in
  /// the working precision eps = std::numeric_limits<Scalar>::epsilon(),
  /// from the cond(V_bar) estimate of the last re-fit (condition_estimate())
  /// and the update form of the current epoch:
  ///   square-root form:  sqrt(cond(V_bar)) eps -- the state is the
  ///     triangular factor R of V_bar = R^T R, cond(R) = sqrt(cond(V_bar)),
  ///     and a backward-stable orthogonal (QR / Givens) least-squares solve
  ///     has relative error about cond(R) eps;
  ///   Sherman-Morrison:  cond(V_bar) eps -- it propagates P = V_bar^{-1},
  ///     the normal-equations form, whose relative error is about
  ///     cond(V_bar) eps
  /// (Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed.,
  /// ch. 20: sec. 20.2 for QR, sec. 20.4 for the normal equations; the
  /// term in cond(R)^2 eps |residual| / (|Z| |G|) of the QR bound is left
  /// out).  0 during the warm-up.  For the Sherman-Morrison form the limit
  /// 1e-2 is Auto's default switching point 0.01 / eps, so an Auto epoch in
  /// that form never exceeds it at its re-fit.
  Scalar rounding_error_bound() const {
    if (!this->ready()) return Scalar(0);
    const Scalar kappa = this->condition_estimate();
    const Scalar eps = std::numeric_limits<Scalar>::epsilon();
    return this->active_method() == UpdateMethod::ShermanMorrison ? kappa * eps : std::sqrt(kappa) * eps;
  }

  /// Whether the working precision no longer supports the fit:
  /// rounding_error_bound() > kPrecisionLimit = 1e-2 (or is not finite).
  /// With float (eps = 1.2e-7) the square-root form reaches it at
  /// cond(V_bar) = 7e9 -- on the paper's Section V system, whose outputs
  /// grow like k^1.5, at the epoch start T = 768 (cond 4e10; measured in
  /// tests/cpp/test_float_precision.cpp), after which float's prediction
  /// drifts to several sqrt(R_bar) from double's -- and Sherman-Morrison at
  /// 8.4e4; with double at 2e27 and 4.5e13.
  ///
  /// Why 1e-2: the bound is a worst case (measured errors are one to two
  /// orders below it, see bench/long_run_accuracy.cpp), so at the limit the
  /// fit is typically still good to 1e-3-1e-4 relative, and the alarm comes
  /// before the error reaches the prediction's scale; and the cond(V_bar)
  /// estimate is itself computed in Scalar from the factor R, whose smallest
  /// singular value is resolved only while cond(R) eps << 1: at
  /// cond(R) eps = 1e-2 it still has about two correct digits, so the test
  /// is made while its input is still meaningful (at cond(R) eps ~ 1 it
  /// would not be).
  ///
  /// A status, not a refusal: update() keeps working and never throws for
  /// it, because a predictor fed for days by a control loop should degrade
  /// visibly (the caller polls this and switches to a double predictor, or
  /// caps the past horizon) rather than stop consuming data at an arbitrary
  /// step; the Python bindings emit one RuntimeWarning per object when it
  /// first holds.  It is a function of the state (condition_estimate() and
  /// active_method()), so a restored predictor reports the same.  The
  /// estimate is refreshed at each re-fit (every epoch start while p grows,
  /// and at a Sherman-Morrison recovery); once p is final (max_past_horizon
  /// reached, or a constant past_horizon, in the square-root form) no
  /// re-fit runs and the estimate, hence this status, stays that of the last
  /// re-fit although cond(V_bar) may keep growing.
  bool precision_exhausted() const { return !(rounding_error_bound() <= Scalar(kPrecisionLimit)); }

  /// Current estimate G~ (targets x d, oldest lag first; empty during the
  /// warm-up).  Allocates.
  Matrix coefficients() const { return this->raw_coefficients(); }

  /// The exact state as a versioned binary image (serialization.hpp):
  /// deserialize() of it continues bit for bit like this predictor.
  std::string serialize() const { return serialize_state(true); }

  /// The predictor saved by serialize().  Throws StateFormatError (a
  /// std::invalid_argument) for a corrupted, truncated or foreign image.
  static Derived deserialize(std::string_view bytes) { return deserialize_state(bytes, nullptr); }

  /// Writes serialize() to the file `path` (std::runtime_error if it cannot).
  void save(const std::string& path) const { save_state_file(path, serialize()); }

  /// The predictor saved to `path` by save(); StateFormatError for a bad file.
  static Derived load(const std::string& path) { return deserialize(load_state_file(path)); }

 protected:
  /// Validates `options` for `layout` (std::invalid_argument otherwise).
  Predictor(const detail::RegressionLayout& layout, const OnlinePredictorOptions& options)
      : Engine(Traits::kName, layout, options) {}

 private:
  template <typename>
  friend class AggregatedPredictor;
  // serialize() and deserialize() for the members of an AggregatedPredictor
  // too: without the records (a member that reads the aggregate's one
  // history), and reading them from the member `owner` that stores them
  // (EpochRegression::write_state / read_state).
  std::string serialize_state(bool with_history) const {
    StateWriter w(Traits::kName, Engine::kStateVersion);
    this->write_state(w, with_history);
    return w.bytes();
  }
  static Derived deserialize_state(std::string_view bytes, const Engine* owner) {
    const StateReader r(bytes, Traits::kName, Engine::kStateVersion);
    return Engine::template restore<Derived>(
        r, [](const typename Engine::StoredSettings& s) { return Derived::from_settings(s.layout, s.options); },
        owner);
  }

  // predict(out)'s error for an `out` of rows x cols (out of line, so that
  // predict(out) itself stays small enough to inline).
  [[noreturn]] void fail_out_shape(Eigen::Index rows, Eigen::Index cols) const {
    if constexpr (Traits::kMatrixPrediction)
      detail::throw_invalid_argument(std::string(Traits::kName) + "::predict: out must be " +
                                     detail::shape_string(this->m(), prediction_cols()) + ", got " +
                                     detail::shape_string(rows, cols));
    else
      detail::throw_invalid_argument(std::string(Traits::kName) + "::predict: out must have " +
                                     std::to_string(this->m()) + " entries, got " + std::to_string(rows * cols));
  }
  Eigen::Index prediction_cols() const { return static_cast<Eigen::Index>(this->layout().lead + 1); }
  Eigen::Map<const Matrix> prediction_map() const {
    return Eigen::Map<const Matrix>(this->prediction().data(), this->m(), prediction_cols());
  }
};

}  // namespace onlinekf
