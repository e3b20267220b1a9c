// onlinekf Python bindings: OnlinePredictorBank, S one-step predictors
// (Algorithm 1) with one schedule, computed side by side.  Arguments are
// parsed here; every check of the values is the C++ bank's.
#include <pybind11/stl.h>

#include <onlinekf/predictor_bank.hpp>
#include <onlinekf/simd.hpp>

#include <string>

#include "convert.hpp"

namespace onlinekf_py {

using Bank = onlinekf::OnlinePredictorBank<double>;
using ColMatrix = Eigen::MatrixXd;

void bind_bank(py::module_& m) {
  py::class_<Bank>(m, "OnlinePredictorBank", R"doc(
S independent one-step predictors (Algorithm 1) with the same settings and one schedule.
Stream s is exactly an OnlinePredictor fed its own outputs: the same epochs, past horizons,
batch re-fits (eq. 10) and rank-one updates; with method "auto" each stream chooses its
update form as the single predictor would.  The streams are computed side by side in
SIMD lanes, which makes many streams much cheaper than as many predictors.
streams: the number of streams S >= 1; m: the outputs per stream; beta, lam, t_init,
past_horizon, method: as for OnlinePredictor.  ValueError for a bad setting, a wrong shape,
or a NaN, infinite or too large entry (the message names the stream); the bank is then unchanged.
)doc")
      .def(py::init([](py::handle streams, py::handle m_, py::handle beta, py::handle lam, py::handle t_init,
                       py::handle past_horizon, py::handle method) {
             const auto S = static_cast<Eigen::Index>(to_count(streams, "streams", std::uint64_t(1) << 40));
             const auto mm = static_cast<Eigen::Index>(to_count(m_, "m", std::uint64_t(1) << 40));
             return Bank(S, mm, make_options(beta, lam, t_init, past_horizon, method));
           }),
           py::arg("streams"), py::arg("m"), py::arg("beta") = 2.0, py::arg("lam") = 1.0, py::arg("t_init") = py::none(),
           py::arg("past_horizon") = py::none(), py::arg("method") = "auto")
      .def("update", [](Bank& b, py::handle Y) {
             const CArray a = shaped(Y, "Y_k", {b.streams(), b.m()});
             // (S, m) C order is the m x S column-major matrix of the bank: no copy.
             b.update(Eigen::Map<const ColMatrix>(a.data(), b.m(), b.streams()));
           }, py::arg("Y_k"), "Consumes y_k of every stream: Y_k has shape (S, m) (row s for stream s; (S,) when m = 1).")
      .def("predict", [](const Bank& b) -> py::object {
             if (!b.ready()) return py::none();
             py::array_t<double> out({static_cast<py::ssize_t>(b.streams()), static_cast<py::ssize_t>(b.m())});
             b.predict(Eigen::Map<ColMatrix>(out.mutable_data(), b.m(), b.streams()));
             return std::move(out);
           }, "The predictions of y_k (eq. 11), shape (S, m), or None during the warm-up.")
      .def("predict_sequence", [](Bank& b, py::handle Y, py::handle threads) {
             const py::ssize_t S = b.streams(), mm = b.m();
             const CArray a = shaped(Y, "Y", {S, -1, mm});
             const unsigned nt = static_cast<unsigned>(to_count(threads, "threads", 1024));
             const py::ssize_t N = a.shape(1);
             py::array_t<double> out({S, N, mm});
             {
               py::gil_scoped_release release;
               // (S, N, m) C order: column s of an (m N) x S column-major matrix is stream s.
               const Eigen::Map<const ColMatrix> Ym(a.data(), mm * N, S);
               Eigen::Map<ColMatrix> Om(out.mutable_data(), mm * N, S);
               b.predict_sequence(Ym, Om, nt);
             }
             return out;
           }, py::arg("Y"), py::arg("threads") = 1, R"doc(
For each step k: the predictions of y_k, then y_k is consumed.  Y has shape (S, N, m)
((S, N) when m = 1); returns (S, N, m) with NaN during the warm-up.  threads workers take
disjoint blocks of streams (0: all cores); the result does not depend on it.  The GIL is
released.)doc")
      .def_property_readonly("streams", &Bank::streams, "Number of streams S.")
      .def_property_readonly("m", &Bank::m, "Outputs per stream.")
      .def_property_readonly("t_init", &Bank::t_init, "Warm-up length T_init.")
      .def_property_readonly("n_observed", &Bank::n_observed, "Observations consumed per stream.")
      .def_property_readonly("epoch", &Bank::epoch, "Current epoch (0 during the warm-up).")
      .def_property_readonly("past_horizon", &Bank::past_horizon, "Past horizon p_i (0 during the warm-up).")
      .def_property_readonly("ready", &Bank::ready, "Whether predictions are available.")
      .def("active_method", [](const Bank& b, Eigen::Index s) { return onlinekf::to_string(b.active_method(s)); },
           py::arg("s"), "The update form of stream s in the current epoch.")
      .def("to_bytes", [](const Bank& b) { return py::bytes(b.serialize()); }, "The exact state as bytes.")
      .def_static("from_bytes", [](const py::bytes& data) { return Bank::deserialize(std::string(data)); },
                  py::arg("data"), "The bank saved by to_bytes().")
      .def("__repr__", [](const Bank& b) {
        return py::str("OnlinePredictorBank(streams={}, m={}, beta={}, method='{}', n_observed={}, epoch={})")
            .format(b.streams(), b.m(), b.options().beta, onlinekf::to_string(b.options().method), b.n_observed(),
                    b.epoch());
      });

  // The vector instruction set of the bank's kernels and of the scalar
  // predictors' dynamic-size kernels (onlinekf/simd.hpp).
  m.def("simd_level", &onlinekf::simd_level, R"doc(
The vector instruction set OnlinePredictorBank's kernels, and the scalar predictors' rank-one
kernels at a regressor dimension past_horizon * m above 16, run at now: one of "sse2", "avx2",
"avx512" (x86; "generic" elsewhere).  By default the widest the CPU supports; the environment
variable ONLINEKF_SIMD (read at the first use) or set_simd_level() choose another.  Every level
gives the same predictions bit for bit.  ValueError if ONLINEKF_SIMD names an unknown level or
one this CPU lacks (the scalar predictors then run at the default level).
)doc");
  m.def("simd_levels", []() { return py::list(py::cast(onlinekf::simd_levels())); },
        "\nThe levels this build can run on this CPU, narrowest first (the last is the default).\n");
  m.def("set_simd_level", [](const std::string& level) { onlinekf::set_simd_level(level); }, py::arg("level"),
        R"doc(
Runs the kernels of every bank and scalar predictor at `level` from now on ("auto": the widest
available).  Process-wide;
the predictions do not depend on it (only the speed does).  ValueError for an unknown level or
one not in simd_levels(); the level is unchanged.
)doc");
}

}  // namespace onlinekf_py
