// onlinekf Python bindings: LinearSystem and its simulation, the paper's systems, solve_dare,
// lqr_gain, SteadyStateKalmanFilter, the Markov parameters and regret.
#include <onlinekf/closed_loop.hpp>
#include <onlinekf/example_systems.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/markov_parameters.hpp>
#include <onlinekf/regret.hpp>
#include <onlinekf/riccati.hpp>
#include <onlinekf/simulator.hpp>

#include <optional>

#include "convert.hpp"

namespace onlinekf_py {

namespace {

using System = onlinekf::LinearSystem<double>;
using Filter = onlinekf::SteadyStateKalmanFilter<double>;
using BoundFilter = WithGaps<Filter>;

System make_system(py::handle A, py::handle C, py::handle Q, py::handle R, py::handle B) {
  const Eigen::MatrixXd a = to_matrix(A, "A"), c = to_matrix(C, "C", true), q = to_matrix(Q, "Q"), r = to_matrix(R, "R");
  return B.is_none() ? System(a, c, q, r) : System(a, to_matrix(B, "B"), c, q, r);
}

// Open loop (u given or zero) or closed loop (u_k = -L x^_k + excitation
// xi_k, ClosedLoopSimulator): Y, (Y, X), (Y, U) or (Y, U, X).
py::object simulate(const System& sys, py::handle n_steps, py::handle seed, py::handle u, bool return_states,
                    py::handle feedback, py::handle excitation) {
  const py::ssize_t N = static_cast<py::ssize_t>(to_count(n_steps, "n_steps"));
  const std::uint64_t s = to_count(seed, "seed", ~std::uint64_t(0));
  const bool closed = !feedback.is_none(), inputs = closed || !u.is_none();
  if (closed && !u.is_none()) value_error("u and feedback cannot both be given: the inputs are open or closed loop");
  if (!closed && !excitation.is_none()) value_error("excitation is only used with feedback (closed loop)");
  if (inputs && sys.q() == 0)
    value_error(std::string(closed ? "feedback" : "u") + " was given but the system has no input matrix B");
  const Eigen::Index n = sys.n(), m = sys.m(), q = sys.q();
  CArray U = closed ? CArray({N, py::ssize_t(q)}) : inputs ? to_sequence(u, "u", q) : CArray(0);
  if (!closed && inputs && U.shape(0) != N)
    value_error("u must have n_steps = " + std::to_string(N) + " rows, got " + std::to_string(U.shape(0)));
  std::optional<onlinekf::Simulator<double>> open;
  std::optional<onlinekf::ClosedLoopSimulator<double>> loop;
  if (closed) {
    const Eigen::MatrixXd L = to_matrix(feedback, "feedback", /*one_d_as_row=*/true);
    if (L.rows() != q || L.cols() != n)
      value_error("feedback must have shape (q, n) = (" + std::to_string(q) + ", " + std::to_string(n) + "), got (" +
                  std::to_string(L.rows()) + ", " + std::to_string(L.cols()) + ")");
    const double sigma = excitation.is_none() ? onlinekf::ClosedLoopOptions{}.excitation : to_real(excitation, "excitation");
    renaming_errors({{"ClosedLoopSimulator: L ", "feedback "}, {"ClosedLoopSimulator: ", ""}},
                    [&] { loop.emplace(sys, L, s, onlinekf::ClosedLoopOptions{sigma}); });
  } else {
    open.emplace(sys, s);
  }
  CArray Y({N, py::ssize_t(m)}), X({return_states ? N : 0, py::ssize_t(n)});
  {
    double *y = Y.mutable_data(), *x = return_states ? X.mutable_data() : nullptr;
    // The closed loop writes U; the open loop only reads it (the caller's array, maybe read-only).
    double* up = closed ? U.mutable_data() : inputs ? const_cast<double*>(U.data()) : nullptr;
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < N; ++k) {
      if (x) Eigen::Map<Eigen::VectorXd>(x + k * n, n) = loop ? loop->plant().state() : open->state();
      Eigen::Map<Eigen::VectorXd> yk(y + k * m, m), uk(up ? up + k * q : nullptr, up ? q : 0);
      if (loop) loop->step_into(yk, uk); else if (up) open->step_into(yk, uk); else open->step_into(yk);
    }
  }
  if (closed) return return_states ? py::object(py::make_tuple(Y, U, X)) : py::object(py::make_tuple(Y, U));
  return return_states ? py::object(py::make_tuple(Y, X)) : py::object(Y);
}

// The oracle over a sequence: (N, m) one-step predictions, with the inputs u
// driving the filter when given, or (N, f + 1, m) with horizon f.
CArray kalman_sequence(BoundFilter& kf, py::handle Y, py::handle u, py::handle horizon, py::handle missing) {
  const System& sys = kf.system();
  std::optional<std::size_t> f;
  if (!horizon.is_none()) f = to_count(horizon, "horizon");
  if (f && !u.is_none()) value_error("horizon and u cannot be combined: the f-step oracle C A^j x^_k assumes no inputs");
  if (!u.is_none() && sys.q() == 0) value_error("u was given but the system has no input matrix B");
  const Rows rows(Y, sys.m(), u, "u", u.is_none() ? 0 : sys.q(), missing, std::numeric_limits<double>::max());
  return predict_rows(kf, rows, f ? Eigen::Index(*f + 1) : 1, f.has_value(), [&](Eigen::Map<Eigen::MatrixXd> block) {
    if (f) kf.predict_ahead(block); else kf.predict(block.col(0));
  }, [&](py::ssize_t k) {
    if (rows.q > 0) kf.update(rows.y(k), rows.u(k)); else kf.update(rows.y(k));
  });
}

// The function (system_or_filter, p) -> f(filter, p) of a SteadyStateKalmanFilter or of the
// filter of a LinearSystem.
template <class F>
auto markov(F f) {
  return [f](py::handle obj, py::handle p) {
    const std::size_t lags = to_count(p, "p");
    return renaming_errors({{"input_markov_parameters: the system", "system_or_filter"}, {"input_markov_parameters: ", ""},
                            {"markov_parameters: ", ""}}, [&]() -> Eigen::MatrixXd {
      if (py::isinstance<BoundFilter>(obj)) return f(obj.cast<const BoundFilter&>(), lags);
      if (py::isinstance<System>(obj)) return f(Filter(obj.cast<const System&>()), lags);
      value_error("system_or_filter must be a LinearSystem or a SteadyStateKalmanFilter");
    });
  };
}

CArray regret(py::handle Y, py::handle online, py::handle kalman, py::handle start) {
  const CArray y0 = as_real_array(Y, "Y");
  const Eigen::Index m = y0.ndim() == 2 ? Eigen::Index(y0.shape(1)) : 1;
  const CArray y = to_sequence(y0, "Y", m, true), o = to_sequence(online, "Y_online", m, true);
  const CArray k = to_sequence(kalman, "Y_kalman", m, true);
  auto map = [m](const CArray& a) { return Eigen::Map<const RowMatrix>(a.data(), a.shape(0), m); };
  const std::vector<double> r = renaming_errors({{"regret: ", ""}}, [&] {
    return onlinekf::cumulative_regret(map(y), map(o), map(k), to_count(start, "start"));
  });
  return CArray(py::ssize_t(r.size()), r.data());
}

}  // namespace

void bind_models(py::module_& m) {
  py::class_<System>(m, "LinearSystem", R"doc(
Linear Gaussian system (eq. 1, with inputs as in Section VI): x_{k+1} = A x_k + B u_k + w_k,
w_k ~ N(0, Q); y_k = C x_k + v_k, v_k ~ N(0, R).  A (n, n); C (m, n), a 1-D array is one row;
Q (n, n) symmetric PSD; R (m, m) symmetric PD; B (n, q), optional.  ValueError naming the
argument for inconsistent shapes, non-finite entries, Q not PSD or R not PD.
)doc")
      .def(py::init(&make_system), py::arg("A"), py::arg("C"), py::arg("Q"), py::arg("R"), py::arg("B") = py::none())
      .def_property_readonly("n", &System::n, "State dimension n.")
      .def_property_readonly("m", &System::m, "Output dimension m.")
      .def_property_readonly("q", &System::q, "Input dimension q (0 without B).")
      .def_property_readonly("A", [](const System& s) { return Eigen::MatrixXd(s.A()); }, "System matrix A.")
      .def_property_readonly("B", [](const System& s) { return Eigen::MatrixXd(s.B()); }, "Input matrix B (n x q).")
      .def_property_readonly("C", [](const System& s) { return Eigen::MatrixXd(s.C()); }, "Observation matrix C.")
      .def_property_readonly("Q", [](const System& s) { return Eigen::MatrixXd(s.Q()); }, "Process noise covariance Q.")
      .def_property_readonly("R", [](const System& s) { return Eigen::MatrixXd(s.R()); }, "Measurement noise covariance R.")
      .def_property_readonly("spectral_radius", &System::spectral_radius, "rho(A) (Assumption 1 asks rho(A) <= 1).")
      .def("is_observable", &System::is_observable, py::arg("tol") = -1.0,
           "Whether (A, C) is observable (Assumption 2, SVD rank test; tol < 0: numpy's default).")
      .def("is_noise_controllable", &System::is_noise_controllable, py::arg("tol") = -1.0,
           "Whether (A, Q^{1/2}) is controllable (Assumption 2).")
      .def("simulate", &simulate, py::arg("n_steps"), py::arg("seed") = 0, py::arg("u") = py::none(),
           py::arg("return_states") = false, py::arg("feedback") = py::none(), py::arg("excitation") = py::none(),
           R"doc(
Simulate n_steps observations from x_0 ~ N(0, P), P the steady-state Kalman covariance (Assumption 3);
the same seed gives the same sequence.  Open loop (inputs u, (n_steps, q), or none): Y (n_steps, m),
or (Y, X) with return_states.  With a stabilising gain `feedback` L (q, n), e.g. lqr_gain: the closed
loop of Section VI, u_k = -L x^_k + excitation xi_k, xi_k ~ N(0, I) white (excitation 1.0 by default;
it keeps G_p^in identifiable), x^_k the Kalman filter's state: (Y, U), or (Y, U, X).
)doc")
      .def("__repr__", [](const System& s) {
        return "LinearSystem(n=" + std::to_string(s.n()) + ", m=" + std::to_string(s.m()) + ", q=" + std::to_string(s.q()) +
               ", spectral_radius=" + std::string(py::repr(py::float_(s.spectral_radius()))) + ")";
      });

  m.def("paper_system", &onlinekf::paper_system<double>,
        "The Section V example: A = [[1,1,0],[0,1,1],[0,0,0.9]], C = [1,0,0], Q = I, R = 1.");
  m.def("paper_system_with_input", &onlinekf::paper_system_with_input<double>,
        "The Section V system driven through B = [0; 0; 1] (Section VI, prediction with inputs).");
  m.def("stable_two_output_system", &onlinekf::stable_two_output_system<double>,
        "A stable system with two outputs: A = [[0.8,0.3,0],[-0.2,0.7,0.1],[0,0.1,0.5]],\n"
        "C = [[1,0,0],[0,1,1]], Q = 0.5 I, R = 0.3 I.");

  // f(A, B, Q, R) of the matrices converted by name.
  auto of_dare_matrices = [](auto f) {
    return [f](py::handle A, py::handle B, py::handle Q, py::handle R) -> Eigen::MatrixXd {
      return f(to_matrix(A, "A"), to_matrix(B, "B"), to_matrix(Q, "Q"), to_matrix(R, "R"));
    };
  };
  m.def("solve_dare", of_dare_matrices([](const auto&... M) { return onlinekf::solve_dare(M...); }),
        py::arg("A"), py::arg("B"), py::arg("Q"), py::arg("R"),
        "Stabilizing solution X of X = A^T X A - A^T X B (R + B^T X B)^{-1} B^T X A + Q (scipy's convention,\n"
        "structure-preserving doubling); ValueError naming the failed precondition.");
  m.def("lqr_gain", of_dare_matrices([](const auto&... M) { return onlinekf::lqr_gain(M...); }),
        py::arg("A"), py::arg("B"), py::arg("Q"), py::arg("R"),
        "The LQR gain L = (R + B^T X B)^{-1} B^T X A (q x n), X = solve_dare(A, B, Q, R): u_k = -L x_k minimises\n"
        "sum x_k^T Q x_k + u_k^T R u_k and stabilises A - B L.  ValueError as solve_dare.");

  py::class_<BoundFilter> filter(m, "SteadyStateKalmanFilter", R"doc(
Steady-state Kalman filter in predictor form (eq. 3), the oracle that knows the model:
x^_{k+1} = A x^_k + B u_k + K (y_k - C x^_k), x^_0 = 0, y^_k = C x^_k.  C A^j x^_k is the
oracle of the f-step-ahead predictor.
)doc");
  filter.def(py::init([](const System& s) { return BoundFilter(Filter(s)); }), py::arg("system"))
      .def_property_readonly("P", [](const BoundFilter& f) { return Eigen::MatrixXd(f.error_covariance()); }, "P (eq. 6).")
      .def_property_readonly("K", [](const BoundFilter& f) { return Eigen::MatrixXd(f.gain()); }, "K = A P C^T (C P C^T + R)^-1.")
      .def_property_readonly("innovation_covariance", [](const BoundFilter& f) { return Eigen::MatrixXd(f.innovation_covariance()); },
                             "R_bar = C P C^T + R (eq. 23).")
      .def_property_readonly("closed_loop_spectral_radius", &Filter::closed_loop_spectral_radius, "rho(A - K C) < 1.")
      .def_property_readonly("n_observed", &Filter::n_observed, "Observations consumed so far.")
      .def_property_readonly("system", &Filter::system, "The model.")
      .def("predict", [](const BoundFilter& f) { return Eigen::VectorXd(f.predict()); }, "y^_k = C x^_k, shape (m,).")
      .def("update", [](BoundFilter& f, py::handle y, py::handle u) {
        const Eigen::VectorXd yv = to_vector(y, "y", f.system().m());
        if (u.is_none()) f.update(yv); else f.update(yv, to_vector(u, "u", f.system().q()));
      }, py::arg("y"), py::arg("u") = py::none(), "Consume y_k (and u_k): x^_{k+1} = A x^_k + B u_k + K e_k.")
      .def("predict_sequence", &kalman_sequence, py::arg("Y"), py::arg("u") = py::none(), py::arg("horizon") = py::none(),
                py::arg("missing") = "error", docstring({R"doc(
Predict each row of Y ((N, m); (N,) when m = 1) from the rows before it, consuming Y: row k of
the (N, m) result is y^_k = C x^_k.  With inputs u ((N, q), row k applied at time k) the filter is
driven by them; with horizon f (not with u): (N, f + 1, m), [k, j] = C A^j x^_k, the oracle of y_{k+j}.
)doc", kMissingDoc, "    \"skip\" drops the row as the online predictors do (so that their regret compares row by row).\n",
                                                    kRaisesDoc}))
      .def("reset", &Filter::reset, "Restart from x^_0 = 0.");
  def_gaps_and_persistence(filter, "SteadyStateKalmanFilter");

  m.def("markov_parameters", markov([](const Filter& f, std::size_t p) { return onlinekf::markov_parameters(f, p); }),
        py::arg("system_or_filter"), py::arg("p"),
        "G_p = [C (A-KC)^{p-1} K, ..., C K] (eq. 8), oldest lag first, (m, m p).");
  m.def("input_markov_parameters",
        markov([](const Filter& f, std::size_t p) { return onlinekf::input_markov_parameters(f, p); }),
        py::arg("system_or_filter"), py::arg("p"),
        "G_p^in = [C (A-KC)^{p-1} B, ..., C B] (Section VI), oldest lag first, (m, q p): what InputPredictor.G_in estimates.");
  m.def("regret", &regret, py::arg("Y"), py::arg("Y_online"), py::arg("Y_kalman"), py::arg("start") = 0,
        "Cumulative regret R_k = sum_{t=start}^{k} ||y_t - y~_t||^2 - ||y_t - y^_t||^2 (eq. 4), k = start ... N-1,\n"
        "shape (N - start,); Y_online may hold NaN rows before `start` (the warm-up).");
}

}  // namespace onlinekf_py
