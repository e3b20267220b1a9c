// onlinekf Python bindings: OnlinePredictor (Algorithm 1), MultiStepPredictor and InputPredictor
// (Section VI).  bind_predictor<P>() binds onlinekf::Predictor<P>'s API once for the three (init,
// predict, update, predict_sequence, coefficients, schedule, repr, persistence); each adds its extras.
#include <onlinekf/input_predictor.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>

#include <array>

#include "convert.hpp"

namespace onlinekf_py {

namespace {

/// The RuntimeWarning of a predictor whose precision_exhausted() holds, emitted once per
/// object (the first update after which it holds; a copy from to_bytes / pickle warns anew).
/// A status, not an error: the observation was consumed, and the object keeps working.  With
/// warnings turned into errors (-W error) the warning raises after the update.
template <class Bound>
void warn_precision_once(Bound& p, const char* name) {
  if (p.precision_warned || !p.precision_exhausted()) return;
  p.precision_warned = true;
  char numbers[96];
  std::snprintf(numbers, sizeof numbers, "rounding_error_bound = %.3g > 0.01 (estimated cond(V_bar) %.3g, ",
                static_cast<double>(p.rounding_error_bound()), static_cast<double>(p.condition_estimate()));
  const std::string message =
      std::string(name) + ": the working precision no longer supports the fit after " +
      std::to_string(p.n_observed()) + " observations: " + numbers + onlinekf::to_string(p.active_method()) +
      " form); its predictions may have lost their accuracy (the square-root form, method='square_root' "
      "or 'auto', stays accurate to a far larger cond(V_bar))";
  if (PyErr_WarnEx(PyExc_RuntimeWarning, message.c_str(), 1) != 0) throw py::error_already_set();
}

/// The data of obj if it is a C-contiguous float64 ndarray (writeable, when asked) with `nd`
/// dimensions of sizes `dims`, else nullptr: the allocation-free paths of update() and predict(out).
double* array_data(py::handle obj, int nd, std::array<py::ssize_t, 2> dims, bool writeable = false) {
  if (!py::isinstance<CArray>(obj)) return nullptr;
  const auto* a = py::detail::array_proxy(obj.ptr());
  if (a->nd != nd || (writeable && !(a->flags & py::detail::npy_api::NPY_ARRAY_WRITEABLE_))) return nullptr;
  for (int i = 0; i < nd; ++i) {
    if (a->dimensions[i] != dims[std::size_t(i)]) return nullptr;
  }
  return reinterpret_cast<double*>(a->data);
}

/// A vector argument of `size` finite entries (update()'s y and u), valid while obj is alive
/// (the call).  The streaming fast path copies and allocates nothing: a Python float (size 1) or
/// a C-contiguous float64 ndarray of shape (size,) is read in place; anything else is converted
/// into `copy` by to_vector(), whose ValueErrors name the argument.  The same check_finite() runs
/// on both paths, so the messages agree.
Eigen::Map<const Eigen::VectorXd> vector_arg(py::handle obj, const char* name, Eigen::Index size,
                                             Eigen::VectorXd& copy) {
  const double* data = size == 1 && PyFloat_Check(obj.ptr()) ? &reinterpret_cast<PyFloatObject*>(obj.ptr())->ob_fval
                                                             : array_data(obj, 1, {size, 0});
  if (!data) {
    copy = to_vector(obj, name, size);  // the general path: any array_like, checked
    return {copy.data(), size};
  }
  check_finite(data, size, name);
  return {data, size};
}

/// Docstring of the options every predictor shares.
constexpr const char* kOptionsDoc = R"doc(beta : float, default 2.0
    Horizon growth rate beta > 0: p_i = max(1, ceil(beta ln T_i)) (eq. 12).
lam : float, default 1.0
    Ridge regularisation lambda > 0 (eq. 10).
t_init : int, optional
    Warm-up / first epoch; default ceil(2 beta ln 2 beta) (Lemma III.1), raised until p_1 + f < T_init.
past_horizon : int, optional
    Constant past horizon p instead of beta ln T (a short one: the paper's linear-regret baseline).
method : {"auto", "square_root", "sherman_morrison"}
    Rank-one update inside an epoch; "auto" picks per epoch from cond(V_bar).
max_past_horizon : int, optional
    Cap P on the schedule, p_i = min(ceil(beta ln T_i), P).  Once p is final (P reached, or a
    constant past_horizon) no epoch start re-fits and the history the regressors no longer need
    is released: memory O(d^2 + p m) instead of O(N m).
refit : {"epoch_start", "spread"}, default "epoch_start"
    "spread" builds the next epoch's re-fit during the current epoch, a bounded amount of work
    per step, instead of all at once in the update that starts the epoch.
)doc";

/// Binds P as Python class `PredictorTraits<P>::kName` with the docstring `intro` + kOptionsDoc.
/// `make(options, lead...)` builds it from the options and the leading constructor arguments
/// `lead_args` (m, and horizon or q); `returns` documents predict_sequence's result.
template <class P, class... Lead, class... LeadArgs>
py::class_<WithGaps<P>> bind_predictor(py::module_& mod, const char* intro, const char* returns,
                                       P (*make)(const onlinekf::OnlinePredictorOptions&, Lead...), LeadArgs... lead_args) {
  using Traits = onlinekf::PredictorTraits<P>;
  using Bound = WithGaps<P>;
  constexpr bool kStacked = Traits::kMatrixPrediction, kInputs = Traits::kInputs;
  // A prediction is an m x w column-major block: row j of a C-ordered (w, m) array.
  auto width = [](const P& p) -> Eigen::Index { if constexpr (kStacked) return p.horizon() + 1; else return 1; };
  // update(y[, u]) and predict_sequence(Y[, U], missing): u and U are an InputPredictor's only.
  auto update = [](Bound& p, py::handle y, py::handle u) {
    Eigen::VectorXd y_copy, u_copy;  // empty (no allocation) on the fast path
    const auto yv = vector_arg(y, "y", p.m(), y_copy);  // y is checked first
    if constexpr (kInputs) p.update(yv, vector_arg(u, "u", p.q(), u_copy)); else p.update(yv);
    warn_precision_once(p, Traits::kName);
  };
  auto sequence = [](Bound& p, py::handle Y, py::handle U, py::handle missing) {
    CArray out = predictor_sequence(p, Y, U, missing, P::max_observation());
    warn_precision_once(p, Traits::kName);
    return out;
  };
  py::class_<Bound> cls(mod, Traits::kName, docstring({intro, kOptionsDoc}));
  cls.def(py::init([make](Lead... lead, py::handle beta, py::handle lam, py::handle t_init, py::handle past_horizon,
                          py::handle method, py::handle max_past_horizon, py::handle refit) {
            return Bound(make(make_options(beta, lam, t_init, past_horizon, method, max_past_horizon, refit), lead...));
          }), lead_args..., py::arg("beta") = 2.0, py::arg("lam") = 1.0, py::arg("t_init") = py::none(),
          py::arg("past_horizon") = py::none(), py::arg("method") = "auto", py::arg("max_past_horizon") = py::none(),
          py::arg("refit") = "epoch_start")
      .def("predict", [=](const Bound& p, py::handle out) -> py::object {
        // A given `out` is the reusable output: written in place, no allocation (the streaming fast path).
        const py::ssize_t rows = kStacked ? py::ssize_t(width(p)) : py::ssize_t(p.m()), cols = p.m();
        const py::object result = !out.is_none() ? py::reinterpret_borrow<py::object>(out)
                                  : kStacked     ? py::object(CArray({rows, cols}))
                                                 : py::object(CArray(rows));
        double* data = array_data(result, kStacked ? 2 : 1, {rows, cols}, true);
        if (!data)
          value_error("out must be a writeable C-contiguous float64 array of shape (" + std::to_string(rows) +
                      (kStacked ? ", " + std::to_string(cols) + ")" : ",)") + ", got " + std::string(py::repr(out)));
        Eigen::Map<Eigen::MatrixXd> block(data, p.m(), width(p));
        bool ready;
        if constexpr (kStacked) ready = p.predict(block); else ready = p.predict(block.col(0));
        if (ready) return result;
        block.setConstant(std::numeric_limits<double>::quiet_NaN());
        return py::none();
      }, py::arg("out") = py::none(), docstring({kStacked
         ? "Predictions of y_k ... y_{k+f}, (f + 1, m) (row j predicts y_{k+j}), or None in the warm-up.\n"
           "out: optional float64 C-contiguous array of that shape"
         : "Prediction y~_k of the next observation (eq. 11), shape (m,), or None in the warm-up.\n"
           "out: optional float64 C-contiguous array of shape (m,)",
         ", written in place and returned (NaN and\nNone in the warm-up), so that a streaming loop allocates nothing."}))
      .def_property_readonly("G", &P::coefficients, kStacked ? "Current estimate G~ (m (f + 1) x m p), block row j "
                             "predicting y_{k+j}, columns oldest lag first." : kInputs ? "Current estimate [G~_p  "
                             "G~_p^in] (m x p (m + q)): the p output lags, then the p input lags, each oldest first."
                             : "Current estimate G~ (m x m p), oldest lag first.")
      .def_property_readonly("m", &P::m, "Number of outputs.")
      .def_property_readonly("t_init", &P::t_init, "Warm-up length T_init.")
      .def_property_readonly("epoch", &P::epoch, "Current epoch i (0 during the warm-up).")
      .def_property_readonly("epoch_length", &P::epoch_length, "Length T_i of the current epoch.")
      .def_property_readonly("past_horizon", &P::past_horizon, "Past horizon p_i (0 during the warm-up).")
      .def_property_readonly("n_observed", &P::n_observed, "Observations consumed so far.")
      .def_property_readonly("beta", [](const Bound& p) { return p.options().beta; }, "beta.")
      .def_property_readonly("lam", [](const Bound& p) { return p.options().lambda; }, "lambda.")
      .def_property_readonly("method", [](const Bound& p) { return onlinekf::to_string(p.options().method); }, "The requested method.")
      .def_property_readonly("active_method", [](const Bound& p) { return onlinekf::to_string(p.active_method()); },
                             "The update method of the current epoch.")
      .def_property_readonly("condition_estimate", &P::condition_estimate, "Estimated cond(V_bar) at the last re-fit.")
      .def_property_readonly("auto_condition_threshold", &P::condition_threshold,
                             "The threshold on cond(V_bar) above which method 'auto' uses the square-root update: the\n"
                             "option auto_condition_threshold, or 0.01 / machine epsilon when it is 0 (the default).")
      .def_property_readonly("recoveries", &P::recoveries, "Sherman-Morrison breakdowns repaired by a re-fit.")
      .def_property_readonly("rounding_error_bound", [](const Bound& p) { return double(p.rounding_error_bound()); },
                             "First-order bound on the fit's relative rounding error: sqrt(cond(V_bar)) eps in the\n"
                             "square-root form, cond(V_bar) eps in the Sherman-Morrison form (condition_estimate of the\n"
                             "last re-fit); 0 in the warm-up.")
      .def_property_readonly("precision_exhausted", [](const Bound& p) { return p.precision_exhausted(); },
                             "Whether rounding_error_bound exceeds 0.01: the working precision no longer supports the\n"
                             "fit.  A status, not an error: update() keeps working, and the first update after which it\n"
                             "holds emits one RuntimeWarning per object.  Refreshed at each re-fit (epoch start).")
      .def("reserve", [](Bound& p, py::handle steps) { p.reserve(static_cast<std::size_t>(to_count(steps, "steps"))); },
           py::arg("steps"),
           "For real-time loops: allocate now (and write once) the history and, with refit='spread', every\n"
           "fit that the updates before time `steps` need, so that none of them allocates.  Changes no\n"
           "result and is not saved (call it again after load()).  ValueError if steps is not a\n"
           "non-negative integer or is beyond the largest history.")
      .def("__repr__", [](const Bound& p) {
        std::string extra;
        if constexpr (kStacked) extra = ", horizon=" + std::to_string(p.horizon());
        if constexpr (kInputs) extra = ", q=" + std::to_string(p.q());
        return py::str("{}(m={}{}, beta={}, lam={}, t_init={}, method='{}', n_observed={}, epoch={})")
            .format(Traits::kName, p.m(), extra, p.options().beta, p.options().lambda, p.t_init(),
                    onlinekf::to_string(p.options().method), p.n_observed(), p.epoch());
      });
  const char* doc_of_sequence = sequence_doc(kInputs, returns);
  const char* warns = ".\nRuntimeWarning (once per object) when precision_exhausted first holds.";
  if constexpr (kInputs) {
    cls.def("update", update, py::arg("y"), py::arg("u"),
            docstring({"Consume y_k and the input u_k; ValueError (changing nothing) for a bad one", warns}))
        .def("predict_sequence", sequence, py::arg("Y"), py::arg("U"), py::arg("missing") = "error", doc_of_sequence);
  } else {
    cls.def("update", [update](Bound& p, py::handle y) { update(p, y, {}); }, py::arg("y"),
            docstring({"Consume y_k; ValueError (changing nothing) for a wrong shape or a NaN/Inf", warns}))
        .def("predict_sequence", [sequence](Bound& p, py::handle Y, py::handle missing) {
          return sequence(p, Y, {}, missing);
        }, py::arg("Y"), py::arg("missing") = "error", doc_of_sequence);
  }
  def_gaps_and_persistence(cls, Traits::kName);
  return cls;
}

using Options = onlinekf::OnlinePredictorOptions;
using Online = onlinekf::OnlinePredictor<double>;
using MultiStep = onlinekf::MultiStepPredictor<double>;
using WithInputs = onlinekf::InputPredictor<double>;

Online make_online(const Options& o, Eigen::Index m) { return Online(m, o); }
MultiStep make_multi_step(const Options& o, Eigen::Index m, py::handle f) { return MultiStep(m, to_count(f, "horizon"), o); }
WithInputs make_input(const Options& o, Eigen::Index m, Eigen::Index q) { return WithInputs(m, q, o); }

}  // namespace

void bind_predictors(py::module_& m) {
  bind_predictor(m, R"doc(
Algorithm 1 of Tsiamis & Pappas: online prediction of y_k from y_0 ... y_{k-1} by ridge regression
on the past p outputs (eqs. 7, 10, 11), with doubling epochs T_i = 2^{i-1} T_init and past horizon
p_i = max(1, ceil(beta ln T_i)).  It knows nothing of A, C, Q, R or n.  m: the number of outputs.
)doc", "Returns (N, m) float64: row k predicts y_k; NaN in the warm-up k < t_init.\n", &make_online, py::arg("m"));

  bind_predictor(m, R"doc(
Section VI's f-step-ahead predictor: Y~_k = G~_{k,f,p} Z_k predicts Y_k = [y_k; ...; y_{k+f}]
from Z_k = [y_{k-p}; ...; y_{k-1}] (eq. 7), G~ the ridge regression (eq. 10) of Y_t on Z_t over
t = p ... k - 1 - f.  The epochs and updates of OnlinePredictor, which it is, bit for bit, with
horizon = 0.  Its oracle: SteadyStateKalmanFilter.predict_sequence(Y, horizon=f).  m: the number
of outputs; horizon: f >= 0 (every epoch needs p_i + f < T_i).
)doc", "Returns (N, f + 1, m) float64: [k, j] predicts y_{k+j} from y_0 ... y_{k-1} (beyond row N - 1:\n"
       "forecasts past the end of Y); NaN in the warm-up k < t_init.\n",
                 &make_multi_step, py::arg("m"), py::arg("horizon"))
      .def_property_readonly("horizon", &MultiStep::horizon, "The future horizon f.");

  bind_predictor(m, R"doc(
Section VI's predictor with exogenous inputs: y~_k = [G~_p  G~_p^in] Z^c_k, the ridge regression
(eq. 10) of y_t on Z^c_t = [y_{t-p}; ...; y_{t-1}; u_{t-p}; ...; u_{t-1}] over t = p ... k - 1,
for x_{k+1} = A x_k + B u_k + w_k with B unknown.  The epochs and updates of OnlinePredictor.
The inputs may be open or closed loop (u_k a function of y_0 ... y_{k-1} plus an excitation).
m, q: the numbers of outputs and inputs.
)doc", "Returns (N, m) float64: row k predicts y_k; NaN in the warm-up k < t_init.\n", &make_input, py::arg("m"),
                 py::arg("q"))
      .def_property_readonly("q", &WithInputs::q, "Number of inputs q.")
      .def_property_readonly("G_out", &WithInputs::output_coefficients,
                             "G~_p (m x m p): the coefficients of y_{k-p} ... y_{k-1} (see markov_parameters).")
      .def_property_readonly("G_in", &WithInputs::input_coefficients,
                             "G~_p^in (m x q p): the coefficients of u_{k-p} ... u_{k-1}, oldest first, the estimate of\n"
                             "input_markov_parameters = [C (A-KC)^{p-1} B, ..., C B].");
}

}  // namespace onlinekf_py
