// onlinekf Python bindings: LinearSystem, solve_dare, SteadyStateKalmanFilter,
// markov_parameters, paper_system, regret.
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

namespace onlinekf_py {

namespace {

using System = onlinekf::LinearSystem<double>;
using Filter = onlinekf::SteadyStateKalmanFilter<double>;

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

py::object simulate(const System& sys, long long n_steps, py::handle seed, py::handle u, bool return_states) {
  if (n_steps < 0) value_error("n_steps must be >= 0, got " + std::to_string(n_steps));
  const py::ssize_t N = static_cast<py::ssize_t>(n_steps);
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

CArray kalman_predict_sequence(Filter& kf, py::handle Yobj) {
  const Eigen::Index m = kf.system().m();
  const CArray Y = to_sequence(Yobj, "Y", m);
  const py::ssize_t N = Y.shape(0);
  CArray out = new_array(N, m);
  const double* y = Y.data();
  double* o = out.mutable_data();
  py::gil_scoped_release release;
  Eigen::VectorXd yhat(m);
  for (py::ssize_t k = 0; k < N; ++k) {
    kf.predict(yhat);
    Eigen::Map<Eigen::VectorXd>(o + k * m, m) = yhat;
    kf.update(Eigen::Map<const Eigen::VectorXd>(y + k * m, m));
  }
  return out;
}

Eigen::MatrixXd markov(py::handle obj, long long p) {
  if (p < 1) value_error("p must be >= 1, got " + std::to_string(p));
  if (py::isinstance<Filter>(obj)) return onlinekf::markov_parameters(obj.cast<const Filter&>(), std::size_t(p));
  if (py::isinstance<System>(obj)) return onlinekf::markov_parameters(Filter(obj.cast<const System&>()), std::size_t(p));
  value_error("system_or_filter must be a LinearSystem or a SteadyStateKalmanFilter");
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
           py::arg("return_states") = false, R"doc(
Simulate n_steps observations, x_0 ~ N(0, P) with P the steady-state Kalman covariance (Assumption 3).

Parameters
----------
n_steps : int
seed : int, default 0
    The same seed gives the same sequence (std::mt19937_64, platform independent).
u : array_like, (n_steps, q), optional
    Open-loop inputs u_k; zero when omitted.
return_states : bool
    Also return the states x_k.

Returns
-------
Y : ndarray, (n_steps, m) float64, or (Y, X) with X (n_steps, n)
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

  py::class_<Filter>(m, "SteadyStateKalmanFilter", R"doc(
Steady-state Kalman filter in predictor form (eq. 3): the oracle that knows the model.

    x^_{k+1} = A x^_k + B u_k + K (y_k - C x^_k),  x^_0 = 0,  y^_k = C x^_k
)doc")
      .def(py::init<const System&>(), py::arg("system"))
      .def_property_readonly("P", [](const Filter& f) { return Eigen::MatrixXd(f.error_covariance()); },
                             "Steady-state error covariance P (eq. 6).")
      .def_property_readonly("K", [](const Filter& f) { return Eigen::MatrixXd(f.gain()); },
                             "Kalman gain K = A P C^T (C P C^T + R)^{-1}.")
      .def_property_readonly("innovation_covariance", [](const Filter& f) { return Eigen::MatrixXd(f.innovation_covariance()); },
                             "R_bar = C P C^T + R (eq. 23).")
      .def_property_readonly("closed_loop_spectral_radius", &Filter::closed_loop_spectral_radius,
                             "rho(A - K C) < 1 (Proposition 1).")
      .def_property_readonly("n_observed", &Filter::n_observed, "Observations consumed so far.")
      .def_property_readonly("system", &Filter::system, "The model.")
      .def("predict", [](const Filter& f) { return Eigen::VectorXd(f.predict()); }, "y^_k = C x^_k, shape (m,).")
      .def(
          "update",
          [](Filter& f, py::handle y, py::handle u) {
            const Eigen::VectorXd yv = to_vector(y, "y", f.system().m());
            if (u.is_none())
              f.update(yv);
            else
              f.update(yv, to_vector(u, "u", f.system().q()));
          },
          py::arg("y"), py::arg("u") = py::none(), "Consume y_k (and u_k): x^_{k+1} = A x^_k + B u_k + K e_k.")
      .def("predict_sequence", &kalman_predict_sequence, py::arg("Y"), R"doc(
Predict each row of Y from the rows before it, consuming Y (as predict() then update(y) per row).

Returns (N, m): on a fresh filter, row k is y^_k computed from y_0 ... y_{k-1}.
)doc")
      .def("reset", &Filter::reset, "Restart from x^_0 = 0.");

  m.def("markov_parameters", &markov, py::arg("system_or_filter"), py::arg("p"),
        "G_p = [C (A-KC)^{p-1} K, ..., C K] (eq. 8), oldest lag first, shape (m, m p).");

  m.def("regret", &regret, py::arg("Y"), py::arg("Y_online"), py::arg("Y_kalman"), py::arg("start") = 0, R"doc(
Cumulative regret R_k = sum_{t=start}^{k} ||y_t - y~_t||^2 - ||y_t - y^_t||^2 (eq. 4) for k = start ... N-1.

Y_online may hold NaN rows before `start` (the warm-up); shape (N - start,).
)doc");
}

}  // namespace onlinekf_py
