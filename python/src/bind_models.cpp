// onlinekf Python bindings: LinearSystem (open- and closed-loop simulation),
// solve_dare, SteadyStateKalmanFilter, markov_parameters,
// input_markov_parameters, paper_system, regret.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <onlinekf/onlinekf.hpp>

#include <cmath>
#include <limits>
#include <optional>
#include <sstream>

#include "bindings.hpp"
#include "convert.hpp"
#include "predictor_bindings.hpp"

namespace onlinekf_py {

namespace {

using System = onlinekf::LinearSystem<double>;
using Filter = onlinekf::SteadyStateKalmanFilter<double>;
using BoundFilter = BoundKalmanFilter;

CArray new_array(py::ssize_t rows, py::ssize_t cols) { return CArray({rows, cols}); }

System make_system(py::handle A, py::handle C, py::handle Q, py::handle R, py::handle B) {
  const Eigen::MatrixXd a = to_matrix(A, "A");
  const Eigen::MatrixXd c = to_matrix(C, "C", /*one_d_as_row=*/true);
  const Eigen::MatrixXd q = to_matrix(Q, "Q");
  const Eigen::MatrixXd r = to_matrix(R, "R");
  if (B.is_none()) return System(a, c, q, r);
  const Eigen::MatrixXd b = to_matrix(B, "B", /*one_d_as_row=*/false);
  return System(a, b, c, q, r);
}

// Closed loop (Section VI): u_k = -L x^_k + excitation xi_k through
// ClosedLoopSimulator; returns (Y, U) or (Y, U, X).
py::object simulate_closed_loop(const System& sys, py::ssize_t N, std::uint64_t seed, py::handle feedback,
                                py::handle excitation, bool return_states) {
  if (sys.q() == 0) value_error("feedback was given but the system has no input matrix B");
  const Eigen::MatrixXd L = to_matrix(feedback, "feedback", /*one_d_as_row=*/true);
  if (L.rows() != sys.q() || L.cols() != sys.n())
    value_error("feedback must have shape (q, n) = (" + std::to_string(sys.q()) + ", " + std::to_string(sys.n()) +
                "), got (" + std::to_string(L.rows()) + ", " + std::to_string(L.cols()) + ")");
  onlinekf::ClosedLoopOptions options;  // excitation 1 by default
  if (!excitation.is_none()) {
    try {
      options.excitation = excitation.cast<double>();
    } catch (const py::cast_error&) {
      value_error("excitation must be a real number, got " + std::string(py::repr(excitation)));
    }
    if (!(options.excitation >= 0.0) || !std::isfinite(options.excitation))
      value_error("excitation must be >= 0 and finite, got " + std::string(py::repr(excitation)));
  }
  std::optional<onlinekf::ClosedLoopSimulator<double>> loop;
  try {
    loop.emplace(sys, L, seed, options);
  } catch (const std::invalid_argument& e) {
    value_error(std::string("feedback: ") + e.what());
  }
  CArray Y = new_array(N, sys.m());
  CArray U = new_array(N, sys.q());
  std::optional<CArray> X;
  if (return_states) X = new_array(N, sys.n());
  {
    double* y = Y.mutable_data();
    double* u = U.mutable_data();
    double* x = X ? X->mutable_data() : nullptr;
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < N; ++k) {
      if (x) Eigen::Map<Eigen::VectorXd>(x + k * sys.n(), sys.n()) = loop->plant().state();
      Eigen::Map<Eigen::VectorXd> yk(y + k * sys.m(), sys.m()), uk(u + k * sys.q(), sys.q());
      loop->step_into(yk, uk);
    }
  }
  if (X) return py::make_tuple(Y, U, *X);
  return py::make_tuple(Y, U);
}

py::object simulate(const System& sys, long long n_steps, py::handle seed, py::handle u, bool return_states,
                    py::handle feedback, py::handle excitation) {
  if (n_steps < 0) value_error("n_steps must be >= 0, got " + std::to_string(n_steps));
  const py::ssize_t N = static_cast<py::ssize_t>(n_steps);
  if (!feedback.is_none()) {
    if (!u.is_none()) value_error("u and feedback cannot both be given: the inputs are open or closed loop");
    return simulate_closed_loop(sys, N, to_seed(seed), feedback, excitation, return_states);
  }
  if (!excitation.is_none()) value_error("excitation is only used with feedback (closed loop)");
  std::optional<CArray> U;
  if (!u.is_none()) {
    if (sys.q() == 0) value_error("u was given but the system has no input matrix B");
    U = to_sequence(u, "u", sys.q());
    if (U->shape(0) != N)
      value_error("u must have n_steps = " + std::to_string(N) + " rows, got " + std::to_string(U->shape(0)));
  }
  onlinekf::Simulator<double> sim(sys, to_seed(seed));
  CArray Y = new_array(N, sys.m());
  std::optional<CArray> X;
  if (return_states) X = new_array(N, sys.n());
  {
    double* y = Y.mutable_data();
    double* x = X ? X->mutable_data() : nullptr;
    const double* up = U ? U->data() : nullptr;
    py::gil_scoped_release release;
    Eigen::VectorXd yk(sys.m());
    for (py::ssize_t k = 0; k < N; ++k) {
      if (x) Eigen::Map<Eigen::VectorXd>(x + k * sys.n(), sys.n()) = sim.state();
      if (up)
        sim.step_into(yk, Eigen::Map<const Eigen::VectorXd>(up + k * sys.q(), sys.q()));
      else
        sim.step_into(yk);
      Eigen::Map<Eigen::VectorXd>(y + k * sys.m(), sys.m()) = yk;
    }
  }
  if (X) return py::make_tuple(Y, *X);
  return std::move(Y);
}

// The oracle over a whole sequence: (N, m) one-step predictions, with the
// inputs u driving the filter when given, or (N, f + 1, m) with horizon f.
py::array kalman_predict_sequence(BoundFilter& kf, py::handle Yobj, py::handle uobj, std::optional<long long> horizon,
                                  const std::string& missing) {
  const MissingPolicy policy = parse_missing(missing);
  const System& sys = kf.system();
  const Eigen::Index m = sys.m(), q = sys.q();
  if (horizon && *horizon < 0) value_error("horizon must be a non-negative integer, got " + std::to_string(*horizon));
  if (horizon && !uobj.is_none())
    value_error("horizon and u cannot be combined: the f-step oracle C A^j x^_k assumes no inputs");
  const CArray Y = to_sequence(Yobj, "Y", m, /*allow_nan=*/true);
  std::optional<CArray> U;
  if (!uobj.is_none()) {
    if (q == 0) value_error("u was given but the system has no input matrix B");
    U = to_sequence(uobj, "u", q, /*allow_nan=*/true);
    check_same_rows(Y, "Y", *U, "u");
  }
  constexpr double no_bound = std::numeric_limits<double>::max();
  std::vector<unsigned char> skip;
  scan_rows(Y, "Y", policy, no_bound, skip);
  if (U) scan_rows(*U, "u", policy, no_bound, skip);
  const py::ssize_t N = Y.shape(0);
  const Eigen::Index w = horizon ? static_cast<Eigen::Index>(*horizon) + 1 : 1;
  CArray out = horizon ? CArray({N, static_cast<py::ssize_t>(w), static_cast<py::ssize_t>(m)}) : new_array(N, m);
  const double* y = Y.data();
  const double* u = U ? U->data() : nullptr;
  double* o = out.mutable_data();
  run_rows(
      N, skip, "Y",
      [&](py::ssize_t k) {
        // C A^j x^_k is column j of an m x (f + 1) column-major block: row j of (f + 1, m).
        Eigen::Map<Eigen::MatrixXd> block(o + k * w * m, m, w);
        if (horizon)
          kf.predict_ahead(block);
        else
          kf.predict(block.col(0));
      },
      [&](py::ssize_t k) {
        const Eigen::Map<const Eigen::VectorXd> yk(y + k * m, m);
        if (u)
          kf.update(yk, Eigen::Map<const Eigen::VectorXd>(u + k * q, q));
        else
          kf.update(yk);
      });
  kf.gaps = skipped_rows(skip);
  return std::move(out);
}

Eigen::MatrixXd markov(py::handle obj, long long p) {
  if (p < 1) value_error("p must be >= 1, got " + std::to_string(p));
  if (py::isinstance<BoundFilter>(obj)) return onlinekf::markov_parameters(obj.cast<const BoundFilter&>(), std::size_t(p));
  if (py::isinstance<System>(obj)) return onlinekf::markov_parameters(Filter(obj.cast<const System&>()), std::size_t(p));
  value_error("system_or_filter must be a LinearSystem or a SteadyStateKalmanFilter");
}

Eigen::MatrixXd input_markov(py::handle obj, long long p) {
  if (p < 1) value_error("p must be >= 1, got " + std::to_string(p));
  const System* sys = nullptr;
  if (py::isinstance<BoundFilter>(obj))
    sys = &obj.cast<const BoundFilter&>().system();
  else if (py::isinstance<System>(obj))
    sys = &obj.cast<const System&>();
  else
    value_error("system_or_filter must be a LinearSystem or a SteadyStateKalmanFilter");
  if (sys->q() == 0) value_error("system_or_filter has no inputs (B is n x 0)");
  if (py::isinstance<BoundFilter>(obj))
    return onlinekf::input_markov_parameters(obj.cast<const BoundFilter&>(), std::size_t(p));
  return onlinekf::input_markov_parameters(Filter(*sys), std::size_t(p));
}

CArray regret(py::handle Yobj, py::handle Yo, py::handle Yk, long long start) {
  const CArray Y0 = as_real_array(Yobj, "Y");
  const CArray Y = to_sequence(Y0, "Y", Y0.ndim() == 2 ? Eigen::Index(Y0.shape(1)) : Eigen::Index(1));
  const Eigen::Index m = Y.shape(1);
  const py::ssize_t N = Y.shape(0);
  const CArray O = to_sequence(Yo, "Y_online", m, /*allow_nan=*/true);
  const CArray K = to_sequence(Yk, "Y_kalman", m);
  if (O.shape(0) != N) value_error("Y_online must have " + std::to_string(N) + " rows like Y, got " + std::to_string(O.shape(0)));
  if (K.shape(0) != N) value_error("Y_kalman must have " + std::to_string(N) + " rows like Y, got " + std::to_string(K.shape(0)));
  if (start < 0 || start > N) value_error("start must be in [0, N] = [0, " + std::to_string(N) + "], got " + std::to_string(start));
  CArray out(std::vector<py::ssize_t>{N - static_cast<py::ssize_t>(start)});
  double* r = out.mutable_data();
  double acc = 0;
  for (py::ssize_t k = start; k < N; ++k) {
    double e_o = 0, e_k = 0;
    for (Eigen::Index i = 0; i < m; ++i) {
      const double yo = O.data()[k * m + i];
      if (!std::isfinite(yo))
        value_error("Y_online has a NaN or infinite entry at row " + std::to_string(k) + " >= start");
      const double y = Y.data()[k * m + i];
      e_o += (y - yo) * (y - yo);
      e_k += (y - K.data()[k * m + i]) * (y - K.data()[k * m + i]);
    }
    acc += e_o - e_k;  // eq. (4)
    r[k - start] = acc;
  }
  return out;
}

}  // namespace

System paper_system() {
  Eigen::Matrix3d A;
  A << 1, 1, 0, 0, 1, 1, 0, 0, 0.9;
  const Eigen::RowVector3d C(1, 0, 0);
  return System(A, C, Eigen::Matrix3d::Identity(), Eigen::Matrix<double, 1, 1>::Identity());
}

void bind_models(py::module_& m) {
  py::class_<System>(m, "LinearSystem", R"doc(
Linear Gaussian state-space system (eq. 1 of Tsiamis & Pappas, with inputs as in Section VI):

    x_{k+1} = A x_k + B u_k + w_k,  w_k ~ N(0, Q)
    y_k     = C x_k + v_k,          v_k ~ N(0, R)

Parameters
----------
A : array_like, (n, n)
C : array_like, (m, n); a 1-D array is one output row
Q : array_like, (n, n), symmetric positive semidefinite
R : array_like, (m, m), symmetric positive definite
B : array_like, (n, q), optional

Raises
------
ValueError
    Inconsistent shapes, non-finite entries, Q not PSD or R not PD. Nothing is fixed silently.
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
Simulate n_steps observations, x_0 ~ N(0, P) with P the steady-state Kalman covariance (Assumption 3).

Without inputs, or with open-loop inputs u (Section VI: bounded inputs given in advance),
it returns Y.  With a feedback gain L it simulates the closed loop of Section VI,

    u_k = -L x^_k + excitation * xi_k,   xi_k ~ N(0, I_q) white,

where x^_k is the steady-state Kalman filter's prediction of x_k from y_0 ... y_{k-1} and
u_0 ... u_{k-1} (so u_k depends only on the past), and returns (Y, U).  The plant noise is
the same as without feedback for the same seed; the excitation has its own stream.

Parameters
----------
n_steps : int
seed : int, default 0
    The same seed gives the same sequence (std::mt19937_64, platform independent).
u : array_like, (n_steps, q), optional
    Open-loop inputs u_k; zero when omitted.  Not with feedback.
return_states : bool
    Also return the states x_k.
feedback : array_like, (q, n), optional
    Feedback gain L; it must stabilise the loop, rho(A - B L) < 1 (e.g. the LQR gain
    L = (R_c + B^T X B)^{-1} B^T X A from X = solve_dare(A, B, Q_c, R_c)).
excitation : float, optional
    Standard deviation of the white excitation added to -L x^_k; default 1.0.  It keeps the
    input coefficients G_p^in identifiable (without it u_k is a linear function of the past
    outputs).  Only with feedback.

Returns
-------
Y : ndarray, (n_steps, m) float64, or (Y, X) with X (n_steps, n) the states.
With feedback: (Y, U), or (Y, U, X); U (n_steps, q) holds the applied inputs u_k.

Raises
------
ValueError
    Bad shapes or values, naming the argument; a feedback that does not stabilise the loop;
    u and feedback together; excitation without feedback.
)doc")
      .def("__repr__", [](const System& s) {
        std::ostringstream os;
        os << "LinearSystem(n=" << s.n() << ", m=" << s.m() << ", q=" << s.q() << ", spectral_radius=" << s.spectral_radius() << ")";
        return os.str();
      });

  m.def("paper_system", &paper_system,
        "The Section V example: A = [[1,1,0],[0,1,1],[0,0,0.9]], C = [1,0,0], Q = I, R = 1.");

  m.def(
      "solve_dare",
      [](py::handle A, py::handle B, py::handle Q, py::handle R) -> Eigen::MatrixXd {
        return onlinekf::solve_dare(to_matrix(A, "A"), to_matrix(B, "B"), to_matrix(Q, "Q"), to_matrix(R, "R"));
      },
      py::arg("A"), py::arg("B"), py::arg("Q"), py::arg("R"), R"doc(
Stabilizing solution X of X = A^T X A - A^T X B (R + B^T X B)^{-1} B^T X A + Q.

Same convention as scipy.linalg.solve_discrete_are; structure-preserving doubling algorithm.
Raises ValueError naming the failed precondition (R not PD, Q not PSD, not stabilizable,
not detectable, no stabilizing solution).
)doc");

  py::class_<BoundFilter> filter(m, "SteadyStateKalmanFilter", R"doc(
Steady-state Kalman filter in predictor form (eq. 3): the oracle that knows the model.

    x^_{k+1} = A x^_k + B u_k + K (y_k - C x^_k),  x^_0 = 0,  y^_k = C x^_k

With inputs it is the oracle of Section VI's prediction with inputs; C A^j x^_k is the
oracle of the f-step-ahead predictor.
)doc");
  def_persistence(filter, "SteadyStateKalmanFilter");
  filter.def(py::init<const System&>(), py::arg("system"))
      .def_property_readonly("P", [](const BoundFilter& f) { return Eigen::MatrixXd(f.error_covariance()); },
                             "Steady-state error covariance P (eq. 6).")
      .def_property_readonly("K", [](const BoundFilter& f) { return Eigen::MatrixXd(f.gain()); },
                             "Kalman gain K = A P C^T (C P C^T + R)^{-1}.")
      .def_property_readonly("innovation_covariance", [](const BoundFilter& f) { return Eigen::MatrixXd(f.innovation_covariance()); },
                             "R_bar = C P C^T + R (eq. 23).")
      .def_property_readonly("closed_loop_spectral_radius", &Filter::closed_loop_spectral_radius,
                             "rho(A - K C) < 1 (Proposition 1).")
      .def_property_readonly("n_observed", &Filter::n_observed, "Observations consumed so far.")
      .def_property_readonly("system", &Filter::system, "The model.")
      .def("predict", [](const BoundFilter& f) { return Eigen::VectorXd(f.predict()); }, "y^_k = C x^_k, shape (m,).")
      .def(
          "update",
          [](BoundFilter& f, py::handle y, py::handle u) {
            const Eigen::VectorXd yv = to_vector(y, "y", f.system().m());
            if (u.is_none())
              f.update(yv);
            else
              f.update(yv, to_vector(u, "u", f.system().q()));
          },
          py::arg("y"), py::arg("u") = py::none(), "Consume y_k (and u_k): x^_{k+1} = A x^_k + B u_k + K e_k.")
      .def("predict_sequence", &kalman_predict_sequence, py::arg("Y"), py::arg("u") = py::none(),
           py::arg("horizon") = py::none(), py::arg("missing") = "error",
           docstring({R"doc(
Predict each row of Y from the rows before it, consuming Y (as predict() then update(y) per
row, or update(y, u) with inputs).

Parameters
----------
Y : array_like, (N, m); (N,) when m = 1
    Observations y_k.
u : array_like, (N, q), optional
    Inputs u_k (row k applied at time k): the input-driven oracle
    x^_{k+1} = A x^_k + B u_k + K e_k of Section VI.  Without it u_k = 0.
horizon : int, optional
    f >= 0: return the f-step oracle of Section VI, C A^j x^_k for j = 0 ... f (the forecast
    of y_k ... y_{k+f} from y_0 ... y_{k-1}).  Not with u.
)doc",
                      kMissingDoc, R"doc(
    "skip" drops the row as if it were not there, exactly like the online predictors (so
    that their regret can be compared row by row); it is not the filter's time update for a
    missing measurement.

Returns
-------
ndarray
    (N, m): on a fresh filter row k is y^_k = C x^_k computed from y_0 ... y_{k-1}.  With
    horizon: (N, f + 1, m), element [k, j] = C A^j x^_k, the oracle for y_{k+j}.

Raises
------
ValueError
    Wrong shapes or lengths, an infinite entry, or (missing="error") a NaN; the message names
    the array and the row, and nothing has been consumed.
)doc"}))
      .def("reset", &BoundFilter::reset, "Restart from x^_0 = 0.");
  def_gaps(filter);

  m.def("markov_parameters", &markov, py::arg("system_or_filter"), py::arg("p"),
        "G_p = [C (A-KC)^{p-1} K, ..., C K] (eq. 8), oldest lag first, shape (m, m p).");

  m.def("input_markov_parameters", &input_markov, py::arg("system_or_filter"), py::arg("p"),
        "G_p^in = [C (A-KC)^{p-1} B, ..., C B] (Section VI, prediction with inputs), oldest lag first,\n"
        "shape (m, q p): what InputPredictor.G_in estimates.");

  m.def("regret", &regret, py::arg("Y"), py::arg("Y_online"), py::arg("Y_kalman"), py::arg("start") = 0, R"doc(
Cumulative regret R_k = sum_{t=start}^{k} ||y_t - y~_t||^2 - ||y_t - y^_t||^2 (eq. 4) for k = start ... N-1.

Y_online may hold NaN rows before `start` (the warm-up); shape (N - start,).
)doc");
}

}  // namespace onlinekf_py
