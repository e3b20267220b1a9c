// onlinekf Python bindings: monte_carlo.hpp's specification as typed classes, and the runner
// (onlinekf.monte_carlo, in Python, turns its settings dicts into PredictorSpec objects).
#include <pybind11/stl.h>

#include <onlinekf/monte_carlo.hpp>

#include "convert.hpp"

namespace onlinekf_py {

void bind_monte_carlo(py::module_& m) {
  using onlinekf::MonteCarloInputs, onlinekf::MonteCarloOptions, onlinekf::MonteCarloSeries, onlinekf::PredictorSpec,
      onlinekf::PredictorKind;
  bind_enum<PredictorKind>(m, "PredictorKind", "OnlinePredictor, MultiStepPredictor, InputPredictor or "
                                               "AggregatedPredictor.");
  bind_enum<onlinekf::InputMode>(m, "InputMode", "The inputs of the runs: none, white N(0, excitation^2 I) (open "
                                                 "loop) or -L x^_k + excitation xi_k (closed loop).");
  auto betas = [](const PredictorSpec& s) { return s.kind == PredictorKind::Aggregated ? py::cast(s.betas) : py::none(); };
  py::class_<PredictorSpec>(m, "PredictorSpec", "One predictor of a Monte Carlo experiment: its kind, its options (as "
                                                "in OnlinePredictor; checked when\nmonte_carlo runs), the horizon f of "
                                                "a multi_step one and the betas of an aggregated one\n(default (0.5, 1, "
                                                "2, 4)).  Enums may be given by name.")
      .def(py::init([](py::handle kind, py::handle beta, py::handle lam, py::handle t_init, py::handle past_horizon,
                       py::handle method, py::handle horizon, py::handle betas) {
             PredictorSpec s{to_enum<PredictorKind>(kind), make_options(beta, lam, t_init, past_horizon, method),
                             to_count(horizon, "horizon")};
             if (betas.is_none()) return s;
             if (s.kind != PredictorKind::Aggregated) value_error("betas is a setting of aggregated predictors only");
             const CArray a = as_real_array(betas, "betas");  // the values are checked when monte_carlo runs
             if (a.ndim() != 1) value_error("betas must be 1-D, got shape " + std::string(py::str(a.attr("shape"))));
             s.betas.assign(a.data(), a.data() + a.size());
             return s;
           }), py::arg("kind") = "one_step", py::arg("beta") = 2.0, py::arg("lam") = 1.0, py::arg("t_init") = py::none(),
           py::arg("past_horizon") = py::none(), py::arg("method") = "auto", py::arg("horizon") = 0,
           py::arg("betas") = py::none())
      .def_readonly("kind", &PredictorSpec::kind, "The predictor class.")
      .def_property_readonly("beta", [](const PredictorSpec& s) { return s.options.beta; }, "beta.")
      .def_property_readonly("lam", [](const PredictorSpec& s) { return s.options.lambda; }, "lambda.")
      .def_property_readonly("t_init", [](const PredictorSpec& s) { return s.options.t_init; }, "T_init or None.")
      .def_property_readonly("past_horizon", [](const PredictorSpec& s) { return s.options.past_horizon; },
                             "The constant past horizon, or None for beta ln T.")
      .def_property_readonly("method", [](const PredictorSpec& s) { return onlinekf::to_string(s.options.method); },
                             "The update method.")
      .def_readonly("horizon", &PredictorSpec::horizon, "The future horizon f of a multi_step predictor.")
      .def_property_readonly("betas", betas, "The members' betas of an aggregated predictor (None for the other kinds).")
      .def("__repr__", [=](const PredictorSpec& s) {
        return py::str("PredictorSpec(kind='{}', beta={!r}, lam={!r}, t_init={!r}, past_horizon={!r}, method='{}', "
                       "horizon={}, betas={!r})").format(py::cast(s.kind).attr("name"), s.options.beta,
                       s.options.lambda, s.options.t_init, s.options.past_horizon,
                       onlinekf::to_string(s.options.method), s.horizon, betas(s));
      });

  py::class_<MonteCarloInputs>(m, "MonteCarloInputs", "The inputs of the runs: mode, excitation sigma, feedback L.")
      .def(py::init([](py::handle mode, py::handle excitation, py::handle feedback) {
             return MonteCarloInputs{to_enum<onlinekf::InputMode>(mode), to_real(excitation, "excitation"),
                                     feedback.is_none() ? Eigen::MatrixXd() : to_matrix(feedback, "feedback", true)};
           }), py::arg("mode") = "none", py::arg("excitation") = 1.0, py::arg("feedback") = py::none())
      .def_readonly("mode", &MonteCarloInputs::mode, "Which inputs.")
      .def_readonly("excitation", &MonteCarloInputs::excitation, "Standard deviation of the input or excitation.")
      .def_readonly("feedback", &MonteCarloInputs::feedback, "The feedback gain L (q x n) of closed_loop.");

  py::class_<MonteCarloOptions>(m, "MonteCarloOptions", "Settings of monte_carlo(); threads=None uses every core.")
      .def(py::init([](py::handle n_steps, py::handle runs, py::handle seed, py::handle first_run, py::handle threads,
                       const MonteCarloInputs& inputs) {
             MonteCarloOptions o{to_count(n_steps, "n_steps"), to_count(runs, "runs"), to_count(seed, "seed", ~0ull),
                                 to_count(first_run, "first_run"), 0, inputs};
             if (!threads.is_none() && (o.threads = unsigned(to_count(threads, "threads", ~0u))) == 0)
               value_error("threads must be >= 1, or None for every core, got 0");  // C++'s 0 is Python's None
             return o;
           }), py::arg("n_steps") = 1000, py::arg("runs") = 100, py::arg("seed") = 0, py::arg("first_run") = 0,
           py::arg("threads") = py::none(), py::arg("inputs") = MonteCarloInputs{})
      .def_readonly("n_steps", &MonteCarloOptions::n_steps, "Time steps per run (N).")
      .def_readonly("runs", &MonteCarloOptions::runs, "Number of runs.")
      .def_readonly("seed", &MonteCarloOptions::seed, "Base seed: run r uses derive_seed(seed, first_run + r).")
      .def_readonly("first_run", &MonteCarloOptions::first_run, "Index of the first run.")
      .def_readonly("threads", &MonteCarloOptions::threads, "Worker threads (0: every core).")
      .def_readonly("inputs", &MonteCarloOptions::inputs, "The inputs of the runs.");

  py::class_<MonteCarloSeries>(m, "MonteCarloSeries", "One predictor's results, a row per run, a column per scored step.")
      .def_readonly("t_init", &MonteCarloSeries::t_init, "The first scored step, T_init.")
      .def_readonly("regret", &MonteCarloSeries::regret, "Cumulative regret R_k (eq. 4), runs x (n_steps - t_init).")
      .def_readonly("square_loss", &MonteCarloSeries::square_loss, "Cumulative square loss (eq. 16).")
      .def_readonly("regret_by_step", &MonteCarloSeries::regret_by_step,
                    "multi_step only: the cumulative regret of each step j = 0 ... f (empty otherwise).");

  m.def("monte_carlo", [](py::handle system, const std::vector<PredictorSpec>& predictors, const MonteCarloOptions& o) {
    if (!py::isinstance<onlinekf::LinearSystem<double>>(system))
      value_error("system must be an onlinekf.LinearSystem, got " + std::string(py::str(py::type::of(system).attr("__name__"))));
    const auto& sys = system.cast<const onlinekf::LinearSystem<double>&>();
    py::gil_scoped_release release;
    return onlinekf::monte_carlo(sys, predictors, o);
  }, py::arg("system"), py::arg("predictors"), py::arg("options"),
        "Runs options.runs simulations of `system`, scoring each predictor against the Kalman filter\n"
        "(monte_carlo.hpp): one MonteCarloSeries per predictor.  onlinekf.monte_carlo wraps it.");
}

}  // namespace onlinekf_py
