// onlinekf Python bindings: OnlinePredictor (Algorithm 1) and the Monte Carlo
// runner.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <onlinekf/onlinekf.hpp>

#include <cmath>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "convert.hpp"

namespace onlinekf_py {

namespace {

using Predictor = onlinekf::OnlinePredictor<double>;
using System = onlinekf::LinearSystem<double>;

onlinekf::UpdateMethod parse_method(const std::string& s) {
  if (s == "auto") return onlinekf::UpdateMethod::Auto;
  if (s == "square_root") return onlinekf::UpdateMethod::SquareRoot;
  if (s == "sherman_morrison") return onlinekf::UpdateMethod::ShermanMorrison;
  value_error("method must be 'auto', 'square_root' or 'sherman_morrison', got '" + s + "'");
}

std::size_t positive_count(const char* name, long long v) {
  if (v < 1) value_error(std::string(name) + " must be a positive integer, got " + std::to_string(v));
  return static_cast<std::size_t>(v);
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

Predictor make_predictor(long long m, double beta, double lam, std::optional<long long> t_init,
                         std::optional<long long> past_horizon, const std::string& method) {
  if (m < 1) value_error("m must be a positive integer, got " + std::to_string(m));
  return Predictor(static_cast<Eigen::Index>(m), make_options(beta, lam, t_init, past_horizon, method));
}

// The settings dict of one monte_carlo predictor.
onlinekf::OnlinePredictorOptions options_from_dict(const py::dict& d, const std::string& where) {
  double beta = 2.0, lam = 1.0;
  std::optional<long long> t_init, past_horizon;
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
      else
        value_error(where + ": unknown setting '" + key + "' (expected beta, lam, t_init, past_horizon, method)");
    } catch (const py::cast_error&) {
      value_error(where + ": setting '" + key + "' has the wrong type");
    }
  }
  return make_options(beta, lam, t_init, past_horizon, method);
}

CArray predict_sequence(Predictor& p, py::handle Yobj) {
  const Eigen::Index m = p.m();
  const CArray Y = to_sequence(Yobj, "Y", m);
  const py::ssize_t N = Y.shape(0);
  CArray out({N, static_cast<py::ssize_t>(m)});
  const double* y = Y.data();
  double* o = out.mutable_data();
  py::gil_scoped_release release;
  Eigen::VectorXd yo(m);
  for (py::ssize_t k = 0; k < N; ++k) {
    if (p.predict(yo))
      Eigen::Map<Eigen::VectorXd>(o + k * m, m) = yo;
    else
      Eigen::Map<Eigen::VectorXd>(o + k * m, m).setConstant(std::numeric_limits<double>::quiet_NaN());
    p.update(Eigen::Map<const Eigen::VectorXd>(y + k * m, m));
  }
  return out;
}

py::list monte_carlo_raw(const System& sys, long long n_steps, long long runs, const py::list& predictors,
                         py::handle seed, long long threads, long long first_run) {
  onlinekf::MonteCarloOptions o;
  o.n_steps = positive_count("n_steps", n_steps);
  o.runs = positive_count("runs", runs);
  if (threads < 0) value_error("threads must be a positive integer or None, got " + std::to_string(threads));
  if (first_run < 0) value_error("first_run must be >= 0");
  o.seed = to_seed(seed);
  o.threads = static_cast<unsigned>(threads);
  o.first_run = static_cast<std::size_t>(first_run);
  std::vector<onlinekf::OnlinePredictorOptions> opts;
  for (std::size_t j = 0; j < predictors.size(); ++j) {
    if (!py::isinstance<py::dict>(predictors[j])) value_error("predictors[" + std::to_string(j) + "] must be a dict");
    opts.push_back(options_from_dict(predictors[j].cast<py::dict>(), "predictors[" + std::to_string(j) + "]"));
  }
  std::vector<onlinekf::MonteCarloSeries> res;
  {
    py::gil_scoped_release release;
    res = onlinekf::monte_carlo(sys, opts, o);
  }
  py::list out;
  for (auto& r : res) {
    auto to_np = [](const onlinekf::MonteCarloSeries::Table& T) {
      CArray a({static_cast<py::ssize_t>(T.rows()), static_cast<py::ssize_t>(T.cols())});
      Eigen::Map<RowMatrix>(a.mutable_data(), T.rows(), T.cols()) = T;
      return a;
    };
    out.append(py::make_tuple(r.t_init, to_np(r.regret), to_np(r.square_loss)));
  }
  return out;
}

}  // namespace

void bind_predictors(py::module_& m) {
  py::class_<Predictor>(m, "OnlinePredictor", R"doc(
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
)doc")
      .def(py::init(&make_predictor), py::arg("m"), py::arg("beta") = 2.0, py::arg("lam") = 1.0,
           py::arg("t_init") = py::none(), py::arg("past_horizon") = py::none(), py::arg("method") = "auto")
      .def(
          "predict",
          [](const Predictor& p) -> py::object {
            auto y = p.predict();
            if (!y) return py::none();
            return py::cast(Eigen::VectorXd(*y));
          },
          "Prediction of the next observation, shape (m,), or None during the warm-up (eq. 11).")
      .def(
          "update", [](Predictor& p, py::handle y) { p.update(to_vector(y, "y", p.m())); }, py::arg("y"),
          "Consume y_k. Raises ValueError (changing nothing) for a wrong shape or a NaN/Inf.")
      .def("predict_sequence", &predict_sequence, py::arg("Y"), R"doc(
Predict each row of Y from the rows before it, consuming Y (predict() then update(y) per row).

Returns (N, m) float64; rows without a prediction (warm-up, k < t_init) are NaN.
)doc")
      .def_property_readonly("m", &Predictor::m, "Number of outputs.")
      .def_property_readonly("t_init", &Predictor::t_init, "Warm-up length T_init.")
      .def_property_readonly("epoch", &Predictor::epoch, "Current epoch i (0 during the warm-up).")
      .def_property_readonly("epoch_length", &Predictor::epoch_length, "Length T_i of the current epoch.")
      .def_property_readonly("past_horizon", &Predictor::past_horizon, "Past horizon p_i (0 during the warm-up).")
      .def_property_readonly("n_observed", &Predictor::n_observed, "Observations consumed so far.")
      .def_property_readonly("G", &Predictor::coefficients, "Current estimate G~ (m x m p), oldest lag first.")
      .def_property_readonly("beta", [](const Predictor& p) { return p.options().beta; }, "beta.")
      .def_property_readonly("lam", [](const Predictor& p) { return p.options().lambda; }, "lambda.")
      .def_property_readonly("method", [](const Predictor& p) { return onlinekf::to_string(p.options().method); },
                             "The requested update method.")
      .def_property_readonly("active_method", [](const Predictor& p) { return onlinekf::to_string(p.active_method()); },
                             "The update method of the current epoch.")
      .def_property_readonly("condition_estimate", &Predictor::condition_estimate,
                             "Estimated cond(V_bar) at the last re-fit.")
      .def_property_readonly("recoveries", &Predictor::recoveries,
                             "Sherman-Morrison breakdowns that were repaired by a re-fit.")
      .def("__repr__", [](const Predictor& p) {
        std::ostringstream os;
        os << "OnlinePredictor(m=" << p.m() << ", beta=" << p.options().beta << ", lam=" << p.options().lambda
           << ", t_init=" << p.t_init() << ", method='" << onlinekf::to_string(p.options().method)
           << "', n_observed=" << p.n_observed() << ", epoch=" << p.epoch() << ")";
        return os.str();
      });

  m.def("_monte_carlo", &monte_carlo_raw, py::arg("system"), py::arg("n_steps"), py::arg("runs"),
        py::arg("predictors"), py::arg("seed") = 0, py::arg("threads") = 0, py::arg("first_run") = 0,
        "Raw Monte Carlo runner behind onlinekf.monte_carlo: a list of (t_init, regret, square_loss) per predictor.");
}

}  // namespace onlinekf_py
