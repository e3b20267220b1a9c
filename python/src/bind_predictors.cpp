// onlinekf Python bindings: OnlinePredictor (Algorithm 1), the pieces every
// predictor binding shares, and the Monte Carlo runner.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <onlinekf/onlinekf.hpp>

#include <cmath>
#include <limits>
#include <list>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "convert.hpp"
#include "predictor_bindings.hpp"

namespace onlinekf_py {

onlinekf::UpdateMethod parse_method(const std::string& text) {
  if (text == "auto") return onlinekf::UpdateMethod::Auto;
  if (text == "square_root") return onlinekf::UpdateMethod::SquareRoot;
  if (text == "sherman_morrison") return onlinekf::UpdateMethod::ShermanMorrison;
  value_error("method must be 'auto', 'square_root' or 'sherman_morrison', got '" + text + "'");
}

std::size_t positive_count(const char* name, long long value) {
  if (value < 1) value_error(std::string(name) + " must be a positive integer, got " + std::to_string(value));
  return static_cast<std::size_t>(value);
}

onlinekf::OnlinePredictorOptions make_options(double beta, double lam, std::optional<long long> t_init,
                                              std::optional<long long> past_horizon, const std::string& method) {
  onlinekf::OnlinePredictorOptions o;
  o.beta = beta;
  o.lambda = lam;
  if (t_init) o.t_init = positive_count("t_init", *t_init);
  if (past_horizon) o.past_horizon = positive_count("past_horizon", *past_horizon);
  o.method = parse_method(method);
  return o;
}

std::vector<std::int64_t> skipped_rows(const std::vector<unsigned char>& skip) {
  std::vector<std::int64_t> rows;
  for (std::size_t k = 0; k < skip.size(); ++k)
    if (skip[k]) rows.push_back(static_cast<std::int64_t>(k));
  return rows;
}

py::array_t<std::int64_t> as_index_array(const std::vector<std::int64_t>& rows) {
  py::array_t<std::int64_t> out(static_cast<py::ssize_t>(rows.size()));
  for (std::size_t i = 0; i < rows.size(); ++i) out.mutable_data()[i] = rows[i];
  return out;
}

std::string fspath(py::handle path) {
  const py::object p = py::module_::import("os").attr("fspath")(path);
  if (!py::isinstance<py::str>(p)) throw py::type_error("path must be a str or an os.PathLike of str");
  return p.cast<std::string>();
}

const char* docstring(std::initializer_list<const char*> parts) {
  static std::list<std::string> store;  // stable addresses; lives as long as the module
  std::string text;
  for (const char* part : parts) text += part;
  store.push_back(std::move(text));
  return store.back().c_str();
}

namespace {

using Predictor = onlinekf::OnlinePredictor<double>;
using System = onlinekf::LinearSystem<double>;

BoundOnlinePredictor make_predictor(long long m, double beta, double lam, std::optional<long long> t_init,
                                    std::optional<long long> past_horizon, const std::string& method) {
  if (m < 1) value_error("m must be a positive integer, got " + std::to_string(m));
  return BoundOnlinePredictor(Predictor(static_cast<Eigen::Index>(m), make_options(beta, lam, t_init, past_horizon, method)));
}

onlinekf::PredictorKind parse_kind(const std::string& text, const std::string& where) {
  if (text == "one_step") return onlinekf::PredictorKind::OneStep;
  if (text == "multi_step") return onlinekf::PredictorKind::MultiStep;
  if (text == "input") return onlinekf::PredictorKind::Input;
  value_error(where + ": kind must be 'one_step', 'multi_step' or 'input', got '" + text + "'");
}

// The settings dict of one monte_carlo predictor.  kind defaults to
// "multi_step" when a horizon is given and to "one_step" otherwise; horizon
// belongs to multi_step predictors only.
onlinekf::PredictorSpec spec_from_dict(const py::dict& d, const std::string& where) {
  double beta = 2.0, lam = 1.0;
  std::optional<long long> t_init, past_horizon, horizon;
  std::optional<std::string> kind;
  std::string method = "auto";
  for (const auto& item : d) {
    const std::string key = py::str(item.first);
    try {
      if (key == "beta")
        beta = item.second.cast<double>();
      else if (key == "lam" || key == "lambda")
        lam = item.second.cast<double>();
      else if (key == "t_init")
        t_init = item.second.is_none() ? std::nullopt : std::optional<long long>(item.second.cast<long long>());
      else if (key == "past_horizon")
        past_horizon = item.second.is_none() ? std::nullopt : std::optional<long long>(item.second.cast<long long>());
      else if (key == "method")
        method = item.second.cast<std::string>();
      else if (key == "kind")
        kind = item.second.is_none() ? std::nullopt : std::optional<std::string>(item.second.cast<std::string>());
      else if (key == "horizon")
        horizon = item.second.is_none() ? std::nullopt : std::optional<long long>(item.second.cast<long long>());
      else
        value_error(where + ": unknown setting '" + key +
                    "' (expected beta, lam, t_init, past_horizon, method, kind, horizon)");
    } catch (const py::cast_error&) {
      value_error(where + ": setting '" + key + "' has the wrong type");
    }
  }
  onlinekf::PredictorSpec spec;
  spec.kind = kind ? parse_kind(*kind, where)
                   : (horizon ? onlinekf::PredictorKind::MultiStep : onlinekf::PredictorKind::OneStep);
  if (spec.kind == onlinekf::PredictorKind::MultiStep) {
    if (!horizon) value_error(where + ": a multi_step predictor needs a horizon");
    if (*horizon < 0) value_error(where + ": horizon must be >= 0, got " + std::to_string(*horizon));
    spec.horizon = static_cast<std::size_t>(*horizon);
  } else if (horizon) {
    value_error(where + ": horizon is a setting of multi_step predictors only");
  }
  spec.options = make_options(beta, lam, t_init, past_horizon, method);
  return spec;
}

CArray predict_sequence(BoundOnlinePredictor& p, py::handle Yobj, const std::string& missing) {
  const MissingPolicy policy = parse_missing(missing);
  const Eigen::Index m = p.m();
  const CArray Y = to_sequence(Yobj, "Y", m, /*allow_nan=*/true);
  std::vector<unsigned char> skip;
  scan_rows(Y, "Y", policy, Predictor::max_observation(), skip);
  const py::ssize_t N = Y.shape(0);
  CArray out({N, static_cast<py::ssize_t>(m)});
  const double* y = Y.data();
  double* o = out.mutable_data();
  run_rows(
      N, skip, "Y",
      [&](py::ssize_t k) {
        Eigen::Map<Eigen::VectorXd> row(o + k * m, m);
        if (!p.predict(row)) row.setConstant(std::numeric_limits<double>::quiet_NaN());
      },
      [&](py::ssize_t k) { p.update(Eigen::Map<const Eigen::VectorXd>(y + k * m, m)); });
  p.gaps = skipped_rows(skip);
  return out;
}

onlinekf::InputMode parse_inputs(const std::string& text) {
  if (text == "none") return onlinekf::InputMode::None;
  if (text == "open_loop") return onlinekf::InputMode::OpenLoop;
  if (text == "closed_loop") return onlinekf::InputMode::ClosedLoop;
  value_error("inputs must be None, 'open_loop' or 'closed_loop', got '" + text + "'");
}

CArray to_numpy(const onlinekf::MonteCarloSeries::Table& T) {
  CArray a({static_cast<py::ssize_t>(T.rows()), static_cast<py::ssize_t>(T.cols())});
  Eigen::Map<RowMatrix>(a.mutable_data(), T.rows(), T.cols()) = T;
  return a;
}

py::list monte_carlo_raw(const System& sys, long long n_steps, long long runs, const py::list& predictors,
                         py::handle seed, long long threads, long long first_run, const std::string& inputs,
                         double excitation, py::handle feedback) {
  onlinekf::MonteCarloOptions o;
  o.n_steps = positive_count("n_steps", n_steps);
  o.runs = positive_count("runs", runs);
  if (threads < 0) value_error("threads must be a positive integer or None, got " + std::to_string(threads));
  if (first_run < 0) value_error("first_run must be >= 0");
  o.seed = to_seed(seed);
  o.threads = static_cast<unsigned>(threads);
  o.first_run = static_cast<std::size_t>(first_run);
  o.inputs.mode = parse_inputs(inputs);
  if (o.inputs.mode != onlinekf::InputMode::None && sys.q() < 1)
    value_error("inputs = '" + inputs + "' needs a system with an input matrix B");
  if (!(excitation >= 0.0) || !std::isfinite(excitation))
    value_error("excitation must be >= 0 and finite, got " + std::to_string(excitation));
  o.inputs.excitation = excitation;
  if (o.inputs.mode == onlinekf::InputMode::ClosedLoop) {
    if (feedback.is_none()) value_error("feedback: inputs = 'closed_loop' needs a feedback gain L (q x n)");
    o.inputs.feedback = to_matrix(feedback, "feedback", /*one_d_as_row=*/true);
    if (o.inputs.feedback.rows() != sys.q() || o.inputs.feedback.cols() != sys.n())
      value_error("feedback must have shape (q, n) = (" + std::to_string(sys.q()) + ", " + std::to_string(sys.n()) +
                  "), got (" + std::to_string(o.inputs.feedback.rows()) + ", " +
                  std::to_string(o.inputs.feedback.cols()) + ")");
  } else if (!feedback.is_none()) {
    value_error("feedback is only used with inputs = 'closed_loop'");
  }
  std::vector<onlinekf::PredictorSpec> specs;
  for (std::size_t j = 0; j < predictors.size(); ++j) {
    if (!py::isinstance<py::dict>(predictors[j])) value_error("predictors[" + std::to_string(j) + "] must be a dict");
    specs.push_back(spec_from_dict(predictors[j].cast<py::dict>(), "predictors[" + std::to_string(j) + "]"));
  }
  std::vector<onlinekf::MonteCarloSeries> res;
  {
    py::gil_scoped_release release;
    res = onlinekf::monte_carlo(sys, specs, o);
  }
  py::list out;
  for (auto& r : res) {
    py::object by_step = py::none();
    if (!r.regret_by_step.empty()) {
      const auto& first = r.regret_by_step.front();
      CArray steps({static_cast<py::ssize_t>(r.regret_by_step.size()), static_cast<py::ssize_t>(first.rows()),
                    static_cast<py::ssize_t>(first.cols())});
      const Eigen::Index block = first.rows() * first.cols();
      for (std::size_t j = 0; j < r.regret_by_step.size(); ++j)
        Eigen::Map<RowMatrix>(steps.mutable_data() + static_cast<Eigen::Index>(j) * block, first.rows(), first.cols()) =
            r.regret_by_step[j];
      by_step = std::move(steps);
    }
    out.append(py::make_tuple(r.t_init, to_numpy(r.regret), to_numpy(r.square_loss), by_step));
  }
  return out;
}

}  // namespace

void bind_predictors(py::module_& m) {
  py::class_<BoundOnlinePredictor> cls(m, "OnlinePredictor", R"doc(
Algorithm 1 of Tsiamis & Pappas: online prediction of y_k from y_0 ... y_{k-1} by ridge
regression on the past p outputs (eqs. 7, 10, 11), with doubling epochs T_i = 2^{i-1} T_init
and past horizon p_i = max(1, ceil(beta ln T_i)). It knows nothing of A, C, Q, R or n.

Parameters
----------
m : int
    Number of outputs.
beta : float, default 2.0
    Horizon growth rate, beta > 0 (eq. 12).
lam : float, default 1.0
    Ridge regularisation lambda > 0 (eq. 10).
t_init : int, optional
    Warm-up / first epoch length; default ceil(2 beta ln 2 beta) (Lemma III.1), raised so p_1 < T_init.
past_horizon : int, optional
    Constant past horizon instead of beta ln T (e.g. the paper's p = 4 baseline).
method : {"auto", "square_root", "sherman_morrison"}
    Rank-one update inside an epoch; "auto" picks per epoch from cond(V_bar).
)doc");
  cls.def(py::init(&make_predictor), py::arg("m"), py::arg("beta") = 2.0, py::arg("lam") = 1.0,
          py::arg("t_init") = py::none(), py::arg("past_horizon") = py::none(), py::arg("method") = "auto")
      .def(
          "predict",
          [](const BoundOnlinePredictor& p) -> py::object {
            auto y = p.predict();
            if (!y) return py::none();
            return py::cast(Eigen::VectorXd(*y));
          },
          "Prediction of the next observation, shape (m,), or None during the warm-up (eq. 11).")
      .def(
          "update", [](BoundOnlinePredictor& p, py::handle y) { p.update(to_vector(y, "y", p.m())); }, py::arg("y"),
          "Consume y_k. Raises ValueError (changing nothing) for a wrong shape or a NaN/Inf.")
      .def("predict_sequence", &predict_sequence, py::arg("Y"), py::arg("missing") = "error",
           docstring({R"doc(
Predict each row of Y from the rows before it, consuming Y (predict() then update(y) per row).

Parameters
----------
Y : array_like, (N, m); (N,) when m = 1
    Observations y_k, one row per time step; C- or F-ordered, any real dtype.
)doc",
                      kMissingDoc, R"doc(

Returns
-------
ndarray, (N, m) float64
    Row k predicts y_k from the rows consumed before it; rows without a prediction
    (warm-up, k < t_init) are NaN.

Raises
------
ValueError
    Wrong shape, an infinite or too large entry, or (missing="error") a NaN; the message
    names Y and the row, and nothing has been consumed.
)doc"}))
      .def_property_readonly("G", &BoundOnlinePredictor::coefficients,
                             "Current estimate G~ (m x m p), oldest lag first.")
      .def("__repr__", [](const BoundOnlinePredictor& p) {
        std::ostringstream os;
        os << "OnlinePredictor(m=" << p.m() << ", beta=" << p.options().beta << ", lam=" << p.options().lambda
           << ", t_init=" << p.t_init() << ", method='" << onlinekf::to_string(p.options().method)
           << "', n_observed=" << p.n_observed() << ", epoch=" << p.epoch() << ")";
        return os.str();
      });
  def_schedule_properties(cls);
  def_persistence(cls, "OnlinePredictor");

  m.def("_monte_carlo", &monte_carlo_raw, py::arg("system"), py::arg("n_steps"), py::arg("runs"),
        py::arg("predictors"), py::arg("seed") = 0, py::arg("threads") = 0, py::arg("first_run") = 0,
        py::arg("inputs") = "none", py::arg("excitation") = 1.0, py::arg("feedback") = py::none(),
        "Raw Monte Carlo runner behind onlinekf.monte_carlo: a list of (t_init, regret, square_loss,\n"
        "regret_by_step) per predictor; regret_by_step is (f + 1, runs, steps) for multi_step\n"
        "predictors and None otherwise.");
}

}  // namespace onlinekf_py
