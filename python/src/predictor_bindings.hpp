// onlinekf Python bindings: bind_predictor<P>(), the one binding of onlinekf::Predictor<P>'s API
// (init, predict, update, predict_sequence, coefficients, schedule, repr, persistence) for the
// three predictors; the Kalman filter shares its sequence loop and persistence.
#pragma once

#include <onlinekf/predictor.hpp>

#include <array>
#include <cstdio>
#include <list>
#include <string>

#include "convert.hpp"

namespace onlinekf_py {

/// A C++ predictor (or filter) plus the rows its last predict_sequence call skipped.
template <class Base_>
struct WithGaps : Base_ {
  using Base = Base_;  ///< the C++ class
  explicit WithGaps(Base_&& base) : Base_(std::move(base)) {}
  std::vector<std::int64_t> gaps;  ///< rows of the last predict_sequence input skipped (missing="skip")
  bool precision_warned = false;   ///< whether the exhausted-precision RuntimeWarning was emitted (predictors)
};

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

/// A docstring joined from parts, kept alive for the module's lifetime.
inline const char* docstring(std::initializer_list<const char*> parts) {
  static std::list<std::string> store;
  std::string text;
  for (const char* part : parts) text += part;
  return store.emplace_back(std::move(text)).c_str();
}

/// The data of obj if it is a C-contiguous float64 ndarray (writeable, when asked) with `nd`
/// dimensions of sizes `dims`, else nullptr: the allocation-free paths of update() and predict(out).
inline double* array_data(py::handle obj, int nd, std::array<py::ssize_t, 2> dims, bool writeable = false) {
  if (!py::isinstance<CArray>(obj)) return nullptr;
  const auto* a = py::detail::array_proxy(obj.ptr());
  if (a->nd != nd || (writeable && !(a->flags & py::detail::npy_api::NPY_ARRAY_WRITEABLE_))) return nullptr;
  for (int i = 0; i < nd; ++i) {
    if (a->dimensions[i] != dims[std::size_t(i)]) return nullptr;
  }
  return reinterpret_cast<double*>(a->data);
}

/// A vector argument of `size` finite entries (update()'s y and u).  The streaming fast path
/// copies and allocates nothing: a Python float (size 1) or a C-contiguous float64 ndarray of
/// shape (size,) is read in place; anything else goes through to_vector(), whose ValueErrors
/// name the argument.  The same check_finite() runs on both paths, so the messages agree.
class VectorArg {
 public:
  VectorArg(py::handle obj, const char* name, Eigen::Index size) : size_(size) {
    if (size == 1 && PyFloat_Check(obj.ptr())) {
      scalar_ = PyFloat_AS_DOUBLE(obj.ptr());
      data_ = &scalar_;
    } else if (const double* in_place = array_data(obj, 1, {size, 0})) {
      data_ = in_place;
    } else {
      copy_ = to_vector(obj, name, size);  // the general path: any array_like, checked
      data_ = copy_.data();
      return;
    }
    check_finite(data_, size, name);
  }
  VectorArg(const VectorArg&) = delete;
  VectorArg& operator=(const VectorArg&) = delete;
  /// The entries, valid while the argument is alive (the call).
  Eigen::Map<const Eigen::VectorXd> map() const { return {data_, size_}; }

 private:
  Eigen::Index size_;
  double scalar_ = 0.0;
  Eigen::VectorXd copy_;  // empty (no allocation) on the fast path
  const double* data_ = nullptr;
};

/// The options of the three predictors, converted from Python (the C++ constructors check them).
inline onlinekf::OnlinePredictorOptions make_options(py::handle beta, py::handle lam, py::handle t_init,
                                                     py::handle past_horizon, py::handle method,
                                                     py::handle max_past_horizon = py::none(),
                                                     py::handle refit = py::none()) {
  onlinekf::OnlinePredictorOptions o;
  o.beta = to_real(beta, "beta");
  o.lambda = to_real(lam, "lam");
  if (!t_init.is_none()) o.t_init = to_count(t_init, "t_init");
  if (!past_horizon.is_none()) o.past_horizon = to_count(past_horizon, "past_horizon");
  o.method = to_enum<onlinekf::UpdateMethod>(method);
  if (!max_past_horizon.is_none()) o.max_past_horizon = to_count(max_past_horizon, "max_past_horizon");
  if (!refit.is_none()) o.refit = to_enum<onlinekf::RefitSchedule>(refit);
  return o;
}

/// Docstring of the options every predictor shares (after beta, lam, t_init, past_horizon, method).
inline constexpr const char* kScheduleOptionsDoc = R"doc(max_past_horizon : int, optional
    Cap P on the schedule, p_i = min(ceil(beta ln T_i), P).  Once p is final (P reached, or a
    constant past_horizon) no epoch start re-fits and the history the regressors no longer need
    is released: memory O(d^2 + p m) instead of O(N m).
refit : {"epoch_start", "spread"}, default "epoch_start"
    "spread" builds the next epoch's re-fit during the current epoch, a bounded amount of work
    per step, instead of all at once in the update that starts the epoch.
)doc";

/// Docstring parts of every predict_sequence.
inline constexpr const char* kMissingDoc = R"doc(missing : {"error", "skip"}, default "error"
    A row holding a NaN (a missing observation): "error" raises ValueError naming the row (the
    whole input is checked first, so nothing changes); "skip" does not consume it -- its output
    row is the prediction from the rows before it, n_observed does not advance, and its index is
    recorded in `gaps`.  An infinite entry is always an error.
)doc";
inline constexpr const char* kRaisesDoc = "ValueError for wrong shapes or lengths, an infinite or too large entry, "
                                          "or a NaN (\"error\"),\nnaming the array and the row; nothing is consumed then.";

/// The docstring of a predictor's predict_sequence: with U when it has `inputs`; `returns` its result.
inline const char* sequence_doc(bool inputs, const char* returns) {
  return docstring({"Predict each row of Y from the rows before it, consuming them (predict(), then update() per row).\n\n"
                    "Y : array_like, (N, m); (N,) when m = 1\n    Observations y_k, one row per time step, any real dtype.\n",
                    inputs ? "U : array_like, (N, q); (N,) when q = 1\n    Inputs u_k, row k applied at time k; a row is "
                             "missing when Y or U has a NaN in it.\n" : "",
                    kMissingDoc, returns, kRaisesDoc});
}

/// The loop of every predict_sequence, with the GIL released: for each row k
/// `predict(block)` writes the m x w output block k from the rows before it,
/// then `consume(k)` feeds row k unless it is skipped.  The rows were checked,
/// so only a failed re-fit (std::domain_error: overflow) can throw; its
/// message then names the row.  Returns (N, m), or (N, w, m) when `stacked`.
template <class Bound, class Predict, class Consume>
CArray predict_rows(Bound& obj, const Rows& rows, Eigen::Index w, bool stacked, Predict&& predict, Consume&& consume) {
  const py::ssize_t N = rows.Y.shape(0), m = rows.m;
  CArray out = stacked ? CArray({N, py::ssize_t(w), m}) : CArray({N, m});
  double* o = out.mutable_data();
  {
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < N; ++k) {
      predict(Eigen::Map<Eigen::MatrixXd>(o + k * w * m, m, w));
      try {
        if (!rows.skip[static_cast<std::size_t>(k)]) consume(k);
      } catch (const std::domain_error& e) {
        throw std::domain_error("Y row " + std::to_string(k) + ": " + e.what() + " (rows 0 ... " +
                                std::to_string(k - 1) + " were consumed)");
      }
    }
  }
  obj.gaps.clear();
  for (py::ssize_t k = 0; k < N; ++k)
    if (rows.skip[static_cast<std::size_t>(k)]) obj.gaps.push_back(k);
  return out;
}

/// Defines the read-only `gaps` and the persistence: to_bytes()/from_bytes(),
/// save(path)/load(path) and pickling of the exact state (not `gaps`), so a
/// restored object continues bit for bit.  A corrupted, truncated or foreign
/// image raises ValueError; a file that cannot be read or written OSError.
template <class Class>
void def_gaps_and_persistence(Class& cls, const char* name) {
  using T = typename Class::type;
  auto from = [](const py::bytes& data) { return T(T::Base::deserialize(std::string(data))); };
  auto path = [](py::handle p) { return py::module_::import("os").attr("fspath")(p).cast<std::string>(); };
  cls.def_property_readonly("gaps", [](const T& p) { return py::array_t<std::int64_t>(p.gaps.size(), p.gaps.data()); },
                            "Row indices (int64) of the input of the last predict_sequence call that were skipped\n"
                            "(missing='skip'); empty before any call.  A call that raises leaves it unchanged.")
      .def("to_bytes", [](const T& p) { return py::bytes(p.serialize()); },
           docstring({"The exact state as a versioned binary image; ", name, ".from_bytes() of it continues bit for bit."}))
      .def_static("from_bytes", from, py::arg("data"), docstring({"The ", name, " saved by to_bytes()."}))
      .def("save", [path](const T& p, py::handle file) { p.save(path(file)); }, py::arg("path"),
           "Write to_bytes() to the file `path` (a temporary file, then a rename).")
      .def_static("load", [path](py::handle file) { return T(T::Base::load(path(file))); }, py::arg("path"),
                  docstring({"The ", name, " saved to `path` by save()."}))
      .def(py::pickle([](const T& p) { return py::make_tuple(py::bytes(p.serialize())); },
                      [from](const py::tuple& t) { return from(t[0].cast<py::bytes>()); }));
}

/// Binds P as Python class `PredictorTraits<P>::kName`.  `make(options, lead...)`
/// builds it from the options and the leading constructor arguments `lead_args`
/// (m, and horizon or q); `returns` documents predict_sequence's result.
template <class P, class... Lead, class... LeadArgs>
py::class_<WithGaps<P>> bind_predictor(py::module_& mod, const char* doc, const char* returns,
                                       P (*make)(const onlinekf::OnlinePredictorOptions&, Lead...), LeadArgs... lead_args) {
  using Traits = onlinekf::PredictorTraits<P>;
  using Bound = WithGaps<P>;
  constexpr bool kStacked = Traits::kMatrixPrediction, kInputs = Traits::kInputs;
  // A prediction is an m x w column-major block: row j of a C-ordered (w, m) array.
  auto width = [](const P& p) -> Eigen::Index { if constexpr (kStacked) return p.horizon() + 1; else return 1; };
  auto predict_into = [](const P& p, Eigen::Map<Eigen::MatrixXd> out) {
    if constexpr (kStacked) return p.predict(out); else return p.predict(out.col(0));
  };
  auto sequence = [=](Bound& p, py::handle Y, py::handle U, py::handle missing) {
    Eigen::Index q = 0;
    if constexpr (kInputs) q = p.q();
    const Rows rows(Y, p.m(), U, "U", q, missing, P::max_observation());
    CArray out = predict_rows(p, rows, width(p), kStacked, [&](Eigen::Map<Eigen::MatrixXd> block) {
      if (!predict_into(p, block)) block.setConstant(std::numeric_limits<double>::quiet_NaN());
    }, [&](py::ssize_t k) {
      if constexpr (kInputs) p.update(rows.y(k), rows.u(k)); else p.update(rows.y(k));
    });
    warn_precision_once(p, Traits::kName);
    return out;
  };
  const char* doc_of_sequence = sequence_doc(kInputs, returns);
  py::class_<Bound> cls(mod, Traits::kName, doc);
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
        if (predict_into(p, block)) return result;
        block.setConstant(std::numeric_limits<double>::quiet_NaN());
        return py::none();
      }, py::arg("out") = py::none(),
         kStacked ? "Predictions of y_k ... y_{k+f}, (f + 1, m) (row j predicts y_{k+j}), or None in the warm-up.\n"
                    "out: optional float64 C-contiguous array of that shape, written in place and returned (NaN and\n"
                    "None in the warm-up), so that a streaming loop allocates nothing."
                  : "Prediction y~_k of the next observation (eq. 11), shape (m,), or None in the warm-up.\n"
                    "out: optional float64 C-contiguous array of shape (m,), written in place and returned (NaN and\n"
                    "None in the warm-up), so that a streaming loop allocates nothing.")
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
      .def("__repr__", [](const Bound& p) {
        std::string extra;
        if constexpr (kStacked) extra = ", horizon=" + std::to_string(p.horizon());
        if constexpr (kInputs) extra = ", q=" + std::to_string(p.q());
        return py::str("{}(m={}{}, beta={}, lam={}, t_init={}, method='{}', n_observed={}, epoch={})")
            .format(Traits::kName, p.m(), extra, p.options().beta, p.options().lambda, p.t_init(),
                    onlinekf::to_string(p.options().method), p.n_observed(), p.epoch());
      });
  if constexpr (kInputs) {
    cls.def("update", [](Bound& p, py::handle y, py::handle u) {
      const VectorArg yv(y, "y", p.m());  // y is checked first
      const VectorArg uv(u, "u", p.q());
      p.update(yv.map(), uv.map());
      warn_precision_once(p, Traits::kName);
    }, py::arg("y"), py::arg("u"), "Consume y_k and the input u_k; ValueError (changing nothing) for a bad one.\n"
       "RuntimeWarning (once per object) when precision_exhausted first holds.")
        .def("predict_sequence", sequence, py::arg("Y"), py::arg("U"), py::arg("missing") = "error", doc_of_sequence);
  } else {
    cls.def("update", [](Bound& p, py::handle y) {
      p.update(VectorArg(y, "y", p.m()).map());
      warn_precision_once(p, Traits::kName);
    }, py::arg("y"), "Consume y_k; ValueError (changing nothing) for a wrong shape or a NaN/Inf.\n"
       "RuntimeWarning (once per object) when precision_exhausted first holds.")
        .def("predict_sequence", [sequence](Bound& p, py::handle Y, py::handle missing) {
          return sequence(p, Y, py::none(), missing);
        }, py::arg("Y"), py::arg("missing") = "error", doc_of_sequence);
  }
  def_gaps_and_persistence(cls, Traits::kName);
  return cls;
}

}  // namespace onlinekf_py
