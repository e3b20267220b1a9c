// onlinekf Python bindings: OnlinePredictor (Algorithm 1), MultiStepPredictor
// and InputPredictor (Section VI): bind_predictor<P>() plus each one's extras.
#include <onlinekf/input_predictor.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>

#include "predictor_bindings.hpp"

namespace onlinekf_py {

namespace {

using Options = onlinekf::OnlinePredictorOptions;
using Online = onlinekf::OnlinePredictor<double>;
using MultiStep = onlinekf::MultiStepPredictor<double>;
using WithInputs = onlinekf::InputPredictor<double>;

Online make_online(const Options& o, Eigen::Index m) { return Online(m, o); }
MultiStep make_multi_step(const Options& o, Eigen::Index m, py::handle f) { return MultiStep(m, to_count(f, "horizon"), o); }
WithInputs make_input(const Options& o, Eigen::Index m, Eigen::Index q) { return WithInputs(m, q, o); }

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
)doc";

}  // namespace

void bind_predictors(py::module_& m) {
  bind_predictor(m, docstring({R"doc(
Algorithm 1 of Tsiamis & Pappas: online prediction of y_k from y_0 ... y_{k-1} by ridge regression
on the past p outputs (eqs. 7, 10, 11), with doubling epochs T_i = 2^{i-1} T_init and past horizon
p_i = max(1, ceil(beta ln T_i)).  It knows nothing of A, C, Q, R or n.  m: the number of outputs.
)doc", kOptionsDoc, kScheduleOptionsDoc}), "Returns (N, m) float64: row k predicts y_k; NaN in the warm-up k < t_init.\n",
                 &make_online, py::arg("m"));

  bind_predictor(m, docstring({R"doc(
Section VI's f-step-ahead predictor: Y~_k = G~_{k,f,p} Z_k predicts Y_k = [y_k; ...; y_{k+f}]
from Z_k = [y_{k-p}; ...; y_{k-1}] (eq. 7), G~ the ridge regression (eq. 10) of Y_t on Z_t over
t = p ... k - 1 - f.  The epochs and updates of OnlinePredictor, which it is, bit for bit, with
horizon = 0.  Its oracle: SteadyStateKalmanFilter.predict_sequence(Y, horizon=f).  m: the number
of outputs; horizon: f >= 0 (every epoch needs p_i + f < T_i).
)doc", kOptionsDoc, kScheduleOptionsDoc}),
                 "Returns (N, f + 1, m) float64: [k, j] predicts y_{k+j} from y_0 ... y_{k-1} (beyond row N - 1:\n"
                 "forecasts past the end of Y); NaN in the warm-up k < t_init.\n",
                 &make_multi_step, py::arg("m"), py::arg("horizon"))
      .def_property_readonly("horizon", &MultiStep::horizon, "The future horizon f.");

  bind_predictor(m, docstring({R"doc(
Section VI's predictor with exogenous inputs: y~_k = [G~_p  G~_p^in] Z^c_k, the ridge regression
(eq. 10) of y_t on Z^c_t = [y_{t-p}; ...; y_{t-1}; u_{t-p}; ...; u_{t-1}] over t = p ... k - 1,
for x_{k+1} = A x_k + B u_k + w_k with B unknown.  The epochs and updates of OnlinePredictor.
The inputs may be open or closed loop (u_k a function of y_0 ... y_{k-1} plus an excitation).
m, q: the numbers of outputs and inputs.
)doc", kOptionsDoc, kScheduleOptionsDoc}), "Returns (N, m) float64: row k predicts y_k; NaN in the warm-up k < t_init.\n",
                 &make_input, py::arg("m"), py::arg("q"))
      .def_property_readonly("q", &WithInputs::q, "Number of inputs q.")
      .def_property_readonly("G_out", &WithInputs::output_coefficients,
                             "G~_p (m x m p): the coefficients of y_{k-p} ... y_{k-1} (see markov_parameters).")
      .def_property_readonly("G_in", &WithInputs::input_coefficients,
                             "G~_p^in (m x q p): the coefficients of u_{k-p} ... u_{k-1}, oldest first, the estimate of\n"
                             "input_markov_parameters = [C (A-KC)^{p-1} B, ..., C B].");
}

}  // namespace onlinekf_py
