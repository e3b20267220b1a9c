// onlinekf Python bindings: AggregatedPredictor, one OnlinePredictor per beta combined by
// AdaHedge-weighted averaging.  Not a Predictor<P> (it has no single epoch, horizon or G), so it
// is bound here with the shared pieces of convert.hpp: predict_sequence and the persistence.
#include <pybind11/stl.h>

#include <onlinekf/aggregated_predictor.hpp>

#include "convert.hpp"

namespace onlinekf_py {

void bind_aggregated(py::module_& mod) {
  using Agg = onlinekf::AggregatedPredictor<double>;
  using Bound = WithGaps<Agg>;
  py::class_<Bound> cls(mod, Agg::kName, docstring({R"doc(
A predictor with no beta to choose: one OnlinePredictor (Algorithm 1) per beta of `betas`, all fed
the same observations, combined online by exponentially weighted averaging of their predictions,
y~_k = sum_j w_j y~_k^j with w_j proportional to exp(-eta L_j), L_j member j's cumulative square
loss.  The learning rate eta = ln K / Delta adapts to the loss scale (AdaHedge, de Rooij et al.
2014; Delta is the cumulative mixability gap), so no bound on the outputs is needed.  Predictions
start once every member is past its warm-up (t_init = the largest member T_init).

m : int
    Number of outputs.
betas : sequence of float, default (0.5, 1, 2, 4)
    The members' beta values.
lam, t_init, method, max_past_horizon, refit
    Shared by every member, as for OnlinePredictor.
)doc"}));
  cls.def(py::init([](Eigen::Index m, const std::vector<double>& betas, py::handle lam, py::handle t_init,
                      py::handle method, py::handle max_past_horizon, py::handle refit) {
            onlinekf::AggregationOptions o;
            o.betas = betas;
            o.member = make_options(py::float_(2.0), lam, t_init, py::none(), method, max_past_horizon, refit);
            return Bound(Agg(m, o));
          }),
          py::arg("m"), py::arg("betas") = std::vector<double>{0.5, 1.0, 2.0, 4.0}, py::arg("lam") = 1.0,
          py::arg("t_init") = py::none(), py::arg("method") = "auto", py::arg("max_past_horizon") = py::none(),
          py::arg("refit") = "epoch_start")
      .def("predict", [](const Bound& p) -> py::object {
        CArray out(py::ssize_t(p.m()));
        if (!p.predict(Eigen::Map<Eigen::VectorXd>(out.mutable_data(), p.m()))) return py::none();
        return std::move(out);
      }, "The mixture prediction of the next observation, shape (m,), or None before t_init.")
      .def("update", [](Bound& p, py::handle y) { p.update(to_vector(y, "y", p.m())); }, py::arg("y"),
           "Consume y_k: score the members, update the weights and every member; ValueError (changing\n"
           "nothing) for a wrong shape or a NaN/Inf.")
      .def("reserve", [](Bound& p, py::handle steps) { p.reserve(static_cast<std::size_t>(to_count(steps, "steps"))); },
           py::arg("steps"),
           "For real-time loops: reserve(steps) of every member, so that the updates before time `steps`\n"
           "allocate nothing beyond the members' batch re-fits (with refit='spread' nothing at all, epoch\n"
           "starts included).  Changes no result and is not saved (call it again after load()).  ValueError\n"
           "(changing nothing) if steps is not a non-negative integer or is beyond the largest history.")
      .def("predict_sequence", [](Bound& p, py::handle Y, py::handle missing) {
        return predictor_sequence(p, Y, {}, missing, Agg::Member::max_observation());
      }, py::arg("Y"), py::arg("missing") = "error",
         sequence_doc(false, "Returns (N, m) float64: row k predicts y_k; NaN before t_init.\n"))
      .def_property_readonly("weights", [](const Bound& p) { return Eigen::VectorXd(p.weights()); },
                             "The mixture (K,) the next prediction uses (sums to 1).")
      .def_property_readonly("losses", [](const Bound& p) { return Eigen::VectorXd(p.cumulative_losses()); },
                             "Cumulative square losses of the members since t_init, (K,).")
      .def_property_readonly("aggregate_loss", &Agg::aggregate_loss, "Cumulative square loss of the mixture.")
      .def_property_readonly("learning_rate", &Agg::learning_rate, "ln K / Delta (inf while following the leader).")
      .def_property_readonly("betas", [](const Bound& p) { return p.options().betas; }, "The members' beta values.")
      .def_property_readonly("m", &Agg::m, "Number of outputs.")
      .def_property_readonly("t_init", &Agg::t_init, "The first step with a prediction (the largest member T_init).")
      .def_property_readonly("n_observed", &Agg::n_observed, "Observations consumed so far.")
      .def_property_readonly("history_owner", &Agg::history_owner,
                             "Index of the member that stores the observations for all (the one whose history is\n"
                             "released last under max_past_horizon; 0 when none is released).")
      .def_property_readonly("past_horizons", [](const Bound& p) {
        std::vector<std::size_t> out;
        for (std::size_t j = 0; j < p.size(); ++j) out.push_back(p.member(j).past_horizon());
        return out;
      }, "The members' current past horizons p_i.")
      .def("__repr__", [](const Bound& p) {
        return py::str("AggregatedPredictor(m={}, betas={}, n_observed={})")
            .format(p.m(), py::cast(p.options().betas), p.n_observed());
      });
  def_gaps_and_persistence(cls, Agg::kName);
}

}  // namespace onlinekf_py
