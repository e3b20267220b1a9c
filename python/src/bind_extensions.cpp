// onlinekf Python bindings: the Section VI extensions of Algorithm 1 --
// MultiStepPredictor (f-step-ahead prediction) and InputPredictor
// (prediction with exogenous inputs).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <onlinekf/input_predictor.hpp>
#include <onlinekf/multi_step_predictor.hpp>

#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "convert.hpp"
#include "predictor_bindings.hpp"

namespace onlinekf_py {

namespace {

using MultiStep = onlinekf::MultiStepPredictor<double>;
using WithInputs = onlinekf::InputPredictor<double>;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

BoundMultiStepPredictor make_multi_step(long long m, long long horizon, double beta, double lam,
                                        std::optional<long long> t_init, std::optional<long long> past_horizon,
                                        const std::string& method) {
  if (m < 1) value_error("m must be a positive integer, got " + std::to_string(m));
  if (horizon < 0) value_error("horizon must be a non-negative integer, got " + std::to_string(horizon));
  return BoundMultiStepPredictor(MultiStep(static_cast<Eigen::Index>(m), static_cast<std::size_t>(horizon),
                                           make_options(beta, lam, t_init, past_horizon, method)));
}

BoundInputPredictor make_input(long long m, long long q, double beta, double lam, std::optional<long long> t_init,
                               std::optional<long long> past_horizon, const std::string& method) {
  if (m < 1) value_error("m must be a positive integer, got " + std::to_string(m));
  if (q < 1) value_error("q must be a positive integer, got " + std::to_string(q));
  return BoundInputPredictor(WithInputs(static_cast<Eigen::Index>(m), static_cast<Eigen::Index>(q),
                                        make_options(beta, lam, t_init, past_horizon, method)));
}

// The m x (f + 1) column-major prediction is laid out exactly like a
// C-ordered (f + 1, m) array: column j (the prediction of y_{k+j}) is row j.
py::object multi_step_predict(const BoundMultiStepPredictor& p) {
  const auto pred = p.predict();
  if (!pred) return py::none();
  CArray out({static_cast<py::ssize_t>(pred->cols()), static_cast<py::ssize_t>(pred->rows())});
  std::copy(pred->data(), pred->data() + pred->size(), out.mutable_data());
  return std::move(out);
}

py::array multi_step_predict_sequence(BoundMultiStepPredictor& p, py::handle Yobj, const std::string& missing) {
  const MissingPolicy policy = parse_missing(missing);
  const Eigen::Index m = p.m();
  const Eigen::Index w = static_cast<Eigen::Index>(p.horizon()) + 1;
  const CArray Y = to_sequence(Yobj, "Y", m, /*allow_nan=*/true);
  std::vector<unsigned char> skip;
  scan_rows(Y, "Y", policy, MultiStep::max_observation(), skip);
  const py::ssize_t N = Y.shape(0);
  CArray out({N, static_cast<py::ssize_t>(w), static_cast<py::ssize_t>(m)});
  const double* y = Y.data();
  double* o = out.mutable_data();
  run_rows(
      N, skip, "Y",
      [&](py::ssize_t k) {
        Eigen::Map<Eigen::MatrixXd> block(o + k * w * m, m, w);
        if (!p.predict(block)) block.setConstant(kNaN);
      },
      [&](py::ssize_t k) { p.update(Eigen::Map<const Eigen::VectorXd>(y + k * m, m)); });
  p.gaps = skipped_rows(skip);
  return std::move(out);
}

CArray input_predict_sequence(BoundInputPredictor& p, py::handle Yobj, py::handle Uobj, const std::string& missing) {
  const MissingPolicy policy = parse_missing(missing);
  const Eigen::Index m = p.m(), q = p.q();
  const CArray Y = to_sequence(Yobj, "Y", m, /*allow_nan=*/true);
  const CArray U = to_sequence(Uobj, "U", q, /*allow_nan=*/true);
  check_same_rows(Y, "Y", U, "U");
  std::vector<unsigned char> skip;
  scan_rows(Y, "Y", policy, WithInputs::max_observation(), skip);
  scan_rows(U, "U", policy, WithInputs::max_observation(), skip);
  const py::ssize_t N = Y.shape(0);
  CArray out({N, static_cast<py::ssize_t>(m)});
  const double* y = Y.data();
  const double* u = U.data();
  double* o = out.mutable_data();
  run_rows(
      N, skip, "Y",
      [&](py::ssize_t k) {
        Eigen::Map<Eigen::VectorXd> row(o + k * m, m);
        if (!p.predict(row)) row.setConstant(kNaN);
      },
      [&](py::ssize_t k) {
        p.update(Eigen::Map<const Eigen::VectorXd>(y + k * m, m), Eigen::Map<const Eigen::VectorXd>(u + k * q, q));
      });
  p.gaps = skipped_rows(skip);
  return out;
}

constexpr const char* kOptionsDoc = R"doc(beta : float, default 2.0
    Horizon growth rate, beta > 0: p_i = max(1, ceil(beta ln T_i)) (eq. 12).
lam : float, default 1.0
    Ridge regularisation lambda > 0 (eq. 10).
t_init : int, optional
    Warm-up / first epoch length; default ceil(2 beta ln 2 beta) (Lemma III.1), raised
    until every epoch has a sample (see below).
past_horizon : int, optional
    Constant past horizon p instead of beta ln T (a short constant p is the paper's
    linear-regret baseline).
method : {"auto", "square_root", "sherman_morrison"}
    Rank-one update inside an epoch; "auto" picks per epoch from cond(V_bar).
)doc";

}  // namespace

void bind_extensions(py::module_& m) {
  py::class_<BoundMultiStepPredictor> multi(
      m, "MultiStepPredictor",
      docstring({R"doc(
The f-step-ahead predictor of Tsiamis & Pappas, Section VI ("f-steps ahead predictor").

At time k it predicts Y_k = [y_k; ...; y_{k+f}] from y_0 ... y_{k-1} as
Y~_k = G~_{k,f,p} Z_k, Z_k = [y_{k-p}; ...; y_{k-1}] (eq. 7), where G~ is the ridge
regression (eq. 10) of the future outputs Y_t on Z_t over the samples whose targets are
complete, t = p ... k - 1 - f.  Same epochs, horizon schedule and update forms as
OnlinePredictor (Algorithm 1); with horizon = 0 it is OnlinePredictor, bit for bit.  The
Kalman oracle of step j is C A^j x^_k (SteadyStateKalmanFilter.predict_sequence with
horizon); the regret is eq. (4) with Y in place of y.

Parameters
----------
m : int
    Number of outputs.
horizon : int
    f >= 0: predictions of y_k ... y_{k+f}.
)doc",
                 kOptionsDoc, R"doc(
Every epoch needs p_i + f < T_i (at least one complete sample at its re-fit); the default
t_init is the smallest that allows it, an explicit one that does not raises ValueError.
)doc"}));
  multi
      .def(py::init(&make_multi_step), py::arg("m"), py::arg("horizon"), py::arg("beta") = 2.0, py::arg("lam") = 1.0,
           py::arg("t_init") = py::none(), py::arg("past_horizon") = py::none(), py::arg("method") = "auto")
      .def("predict", &multi_step_predict,
           "Predictions of y_k ... y_{k+f} as an (f + 1, m) array (row j predicts y_{k+j}), or None\n"
           "during the warm-up k < t_init.")
      .def(
          "update", [](BoundMultiStepPredictor& p, py::handle y) { p.update(to_vector(y, "y", p.m())); },
          py::arg("y"), "Consume y_k. Raises ValueError (changing nothing) for a wrong shape or a NaN/Inf.")
      .def("predict_sequence", &multi_step_predict_sequence, py::arg("Y"), py::arg("missing") = "error",
           docstring({R"doc(
Predict, at each row k, rows k ... k + f of Y from the rows before k, consuming Y
(predict() then update(y) per row).

Parameters
----------
Y : array_like, (N, m); (N,) when m = 1
    Observations y_k, one row per time step; C- or F-ordered, any real dtype.
)doc",
                      kMissingDoc, R"doc(

Returns
-------
ndarray, (N, f + 1, m) float64
    Element [k, j] predicts y_{k+j} from y_0 ... y_{k-1} (the rows consumed before row k);
    NaN while no prediction is available (warm-up, k < t_init).  Predictions of rows
    beyond N - 1 are returned too: they are forecasts past the end of Y.

Raises
------
ValueError
    Wrong shape, an infinite or too large entry, or (missing="error") a NaN; the message
    names Y and the row, and nothing has been consumed.
)doc"}))
      .def_property_readonly("horizon", &BoundMultiStepPredictor::horizon, "The future horizon f.")
      .def_property_readonly("G", &BoundMultiStepPredictor::coefficients,
                             "Current estimate G~_{k,f,p} (m (f + 1) x m p): block row j predicts y_{k+j},\n"
                             "columns oldest lag first (empty during the warm-up).")
      .def("__repr__", [](const BoundMultiStepPredictor& p) {
        std::ostringstream os;
        os << "MultiStepPredictor(m=" << p.m() << ", horizon=" << p.horizon() << ", beta=" << p.options().beta
           << ", lam=" << p.options().lambda << ", t_init=" << p.t_init() << ", method='"
           << onlinekf::to_string(p.options().method) << "', n_observed=" << p.n_observed()
           << ", epoch=" << p.epoch() << ")";
        return os.str();
      });
  def_schedule_properties(multi);
  def_persistence(multi, "MultiStepPredictor");

  py::class_<BoundInputPredictor> input(
      m, "InputPredictor",
      docstring({R"doc(
The predictor with exogenous inputs of Tsiamis & Pappas, Section VI ("Prediction with inputs").

For x_{k+1} = A x_k + B u_k + w_k, y_k = C x_k + v_k (B unknown), it predicts y_k from
y_0 ... y_{k-1} and u_0 ... u_{k-1} as y~_k = [G~_p  G~_p^in] Z^c_k with
Z^c_k = [y_{k-p}; ...; y_{k-1}; u_{k-p}; ...; u_{k-1}], the ridge regression (eq. 10) of
y_t on Z^c_t over t = p ... k - 1.  It learns
y_k = [G_p  G_p^in] Z^c_k + e_k + C (A - K C)^p x^_{k-p}, with
G_p^in = [C (A - K C)^{p-1} B, ..., C B] (input_markov_parameters).  Same epochs, horizon
schedule and update forms as OnlinePredictor (Algorithm 1).  The inputs may be open loop
(bounded) or closed loop (u_k depending on the past outputs, plus an excitation that keeps
G_p^in identifiable); u_k may not depend on y_k or later.

Parameters
----------
m : int
    Number of outputs.
q : int
    Number of inputs.
)doc",
                 kOptionsDoc}));
  input
      .def(py::init(&make_input), py::arg("m"), py::arg("q"), py::arg("beta") = 2.0, py::arg("lam") = 1.0,
           py::arg("t_init") = py::none(), py::arg("past_horizon") = py::none(), py::arg("method") = "auto")
      .def(
          "predict",
          [](const BoundInputPredictor& p) -> py::object {
            auto y = p.predict();
            if (!y) return py::none();
            return py::cast(Eigen::VectorXd(*y));
          },
          "Prediction y~_k of the next observation from y_0 ... y_{k-1} and u_0 ... u_{k-1}, shape (m,),\n"
          "or None during the warm-up.")
      .def(
          "update",
          [](BoundInputPredictor& p, py::handle y, py::handle u) {
            const Eigen::VectorXd yv = to_vector(y, "y", p.m());
            p.update(yv, to_vector(u, "u", p.q()));
          },
          py::arg("y"), py::arg("u"),
          "Consume y_k and the input u_k applied at time k. Raises ValueError (changing nothing) for a\n"
          "wrong shape or a NaN/Inf in either.")
      .def("predict_sequence", &input_predict_sequence, py::arg("Y"), py::arg("U"), py::arg("missing") = "error",
           docstring({R"doc(
Predict each row of Y from the rows of Y and U before it, consuming both (predict() then
update(y, u) per row).

Parameters
----------
Y : array_like, (N, m); (N,) when m = 1
    Observations y_k.
U : array_like, (N, q); (N,) when q = 1
    Inputs u_k, row k applied at time k (it affects y_{k+1} onward).
)doc",
                      kMissingDoc, R"doc(
    A row is missing when Y or U has a NaN in it.

Returns
-------
ndarray, (N, m) float64
    Row k predicts y_k; NaN during the warm-up.

Raises
------
ValueError
    Wrong shapes, Y and U of different lengths, an infinite or too large entry, or
    (missing="error") a NaN; the message names the array and the row, and nothing has been
    consumed.
)doc"}))
      .def_property_readonly("q", &BoundInputPredictor::q, "Number of inputs q.")
      .def_property_readonly("G", &BoundInputPredictor::coefficients,
                             "Current estimate [G~_p  G~_p^in] (m x p (m + q)) in the order of Z^c: the p output\n"
                             "lags, then the p input lags, each oldest first (empty during the warm-up).")
      .def_property_readonly("G_out", &BoundInputPredictor::output_coefficients,
                             "G~_p (m x m p): the coefficients of y_{k-p} ... y_{k-1}; compare with\n"
                             "markov_parameters(system, p).")
      .def_property_readonly("G_in", &BoundInputPredictor::input_coefficients,
                             "G~_p^in (m x q p): the coefficients of u_{k-p} ... u_{k-1}, oldest first; compare\n"
                             "with input_markov_parameters(system, p) = [C (A-KC)^{p-1} B, ..., C B].")
      .def("__repr__", [](const BoundInputPredictor& p) {
        std::ostringstream os;
        os << "InputPredictor(m=" << p.m() << ", q=" << p.q() << ", beta=" << p.options().beta
           << ", lam=" << p.options().lambda << ", t_init=" << p.t_init() << ", method='"
           << onlinekf::to_string(p.options().method) << "', n_observed=" << p.n_observed()
           << ", epoch=" << p.epoch() << ")";
        return os.str();
      });
  def_schedule_properties(input);
  def_persistence(input, "InputPredictor");
}

}  // namespace onlinekf_py
