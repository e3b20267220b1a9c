// onlinekf Python bindings: what every binding file shares -- the conversion of Python arguments
// to C++ with ValueErrors that name them, the checked input of a predict_sequence call and its
// loop, and the persistence.  The C++ library checks the rest: its std::invalid_argument /
// std::domain_error surface as ValueError.
#pragma once

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <onlinekf/monte_carlo.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <list>
#include <string>
#include <vector>

namespace onlinekf_py {

namespace py = pybind11;

/// Row-major dynamic double matrix: the layout of a C-ordered numpy array.
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
/// A C-contiguous float64 numpy array.
using CArray = py::array_t<double, py::array::c_style>;
/// The largest std::size_t, as the bound of to_count().
inline constexpr std::uint64_t kMaxSize = std::numeric_limits<std::size_t>::max();

/// Raises ValueError(msg).
[[noreturn]] inline void value_error(const std::string& msg) { throw py::value_error(msg); }

/// np.asarray(obj) as a C-contiguous float64 array; ValueError naming `name`
/// if obj is not a real numeric array-like (None, strings, objects, complex).
inline CArray as_real_array(py::handle obj, const char* name) {
  if (obj.is_none()) value_error(std::string(name) + " must be a real numeric array, got None");
  const py::module_ np = py::module_::import("numpy");
  py::object a;
  try {
    a = np.attr("asarray")(obj);
  } catch (py::error_already_set& e) {
    value_error(std::string(name) + " must be a real numeric array: " + e.what());
  }
  const std::string kind = py::str(a.attr("dtype").attr("kind"));  // b, i, u, f: bool, integers, floats
  if (kind.size() != 1 || !std::strchr("biuf", kind[0]))
    value_error(std::string(name) + " must be a real numeric array, got dtype " + std::string(py::str(a.attr("dtype"))));
  return np.attr("ascontiguousarray")(a, py::arg("dtype") = "float64").cast<CArray>();
}

/// ValueError naming `name` unless the n entries at p are finite.
inline void check_finite(const double* p, py::ssize_t n, const char* name) {
  if (!Eigen::Map<const Eigen::ArrayXd>(p, n).allFinite()) value_error(std::string(name) + " has a NaN or infinite entry");
}

/// A finite matrix: a scalar is 1 x 1, a 1-D array a row (one_d_as_row) or a column.
inline Eigen::MatrixXd to_matrix(py::handle obj, const char* name, bool one_d_as_row = false) {
  const CArray a = as_real_array(obj, name);
  if (a.ndim() > 2) value_error(std::string(name) + " must be 2-D, got " + std::to_string(a.ndim()) + " dimensions");
  const Eigen::Index n = a.ndim() == 0 ? 1 : a.shape(0), row = a.ndim() == 1 && one_d_as_row;
  Eigen::MatrixXd M = Eigen::Map<const RowMatrix>(a.data(), row ? 1 : n, a.ndim() == 2 ? a.shape(1) : row ? n : 1);
  check_finite(M.data(), M.size(), name);
  return M;
}

/// A vector of `size` finite entries (1-D, a column, a row, or a scalar).
inline Eigen::VectorXd to_vector(py::handle obj, const char* name, Eigen::Index size) {
  const CArray a = as_real_array(obj, name);
  if (a.size() != size || a.ndim() > 2 || (a.ndim() == 2 && a.shape(0) != 1 && a.shape(1) != 1))
    value_error(std::string(name) + " must have shape (" + std::to_string(size) + ",), got " + std::string(py::str(a.attr("shape"))));
  check_finite(a.data(), size, name);
  return Eigen::Map<const Eigen::VectorXd>(a.data(), size);
}

/// obj as an array of shape `dims` (-1: any length, N in the message) whose last dimension may be
/// left out when it is 1; ValueError naming `name` (the accepted shapes, then `alternative`) otherwise.
inline CArray shaped(py::handle obj, const char* name, const std::vector<py::ssize_t>& dims, const char* alternative = "") {
  CArray a = as_real_array(obj, name);
  std::vector<py::ssize_t> shape(a.shape(), a.shape() + a.ndim());
  if (dims.back() == 1 && shape.size() + 1 == dims.size()) shape.push_back(1);
  bool fits = shape.size() == dims.size();
  std::string expected;
  for (std::size_t i = 0; i < dims.size(); ++i) {
    fits = fits && (dims[i] < 0 || dims[i] == shape[i]);
    expected += (i > 0 ? ", " : "") + (dims[i] < 0 ? std::string("N") : std::to_string(dims[i]));
  }
  if (!fits)
    value_error(std::string(name) + " must have shape (" + expected + ")" + alternative + ", got " +
                std::string(py::str(a.attr("shape"))));
  return a.reshape(shape).cast<CArray>();
}

/// An (N, m) sequence, one row per time step (1-D when m == 1), finite unless allow_nan.
inline CArray to_sequence(py::handle obj, const char* name, Eigen::Index m, bool allow_nan = false) {
  const CArray a = shaped(obj, name, {-1, py::ssize_t(m)}, m == 1 ? " or (N,)" : "");
  if (!allow_nan) check_finite(a.data(), a.size(), name);
  return a;
}

/// An integer in [0, max] (an int, or a float with an integral value; bool
/// refused); ValueError naming `name` otherwise.
inline std::uint64_t to_count(py::handle obj, const char* name, std::uint64_t max = kMaxSize) {
  const double d = PyFloat_Check(obj.ptr()) ? obj.cast<double>() : 0.5;
  const bool integral = (std::isfinite(d) && d == std::floor(d)) ||
                        (!PyBool_Check(obj.ptr()) && py::isinstance(obj, py::module_::import("numbers").attr("Integral")));
  if (!integral || obj < py::int_(0))
    value_error(std::string(name) + " must be a non-negative integer, got " + std::string(py::repr(obj)));
  if (obj > py::int_(max))
    value_error(std::string(name) + " must be at most " + std::to_string(max) + ", got " + std::string(py::repr(obj)));
  return py::int_(py::reinterpret_borrow<py::object>(obj)).cast<std::uint64_t>();
}

/// A real number (bool refused); ValueError naming `name` otherwise.
inline double to_real(py::handle obj, const char* name) {
  if (PyBool_Check(obj.ptr()) || !py::isinstance(obj, py::module_::import("numbers").attr("Real")))
    value_error(std::string(name) + " must be a real number, got " + std::string(py::repr(obj)));
  return obj.cast<double>();
}

/// What predict_sequence does with a row holding a NaN (a missing observation).
enum class MissingPolicy { Error, Skip };

/// The Python names of an enum's values (`values`), and the argument that takes them (`arg`).
template <class E>
struct Names;
#define ONLINEKF_PY_NAMES(E, ARG, ...)                                                                              \
  template <>                                                                                                       \
  struct Names<E> { static constexpr const char* arg = ARG; static constexpr std::pair<const char*, E> values[] = {__VA_ARGS__}; }
ONLINEKF_PY_NAMES(onlinekf::UpdateMethod, "method", {"auto", onlinekf::UpdateMethod::Auto},
                  {"square_root", onlinekf::UpdateMethod::SquareRoot},
                  {"sherman_morrison", onlinekf::UpdateMethod::ShermanMorrison});
ONLINEKF_PY_NAMES(onlinekf::PredictorKind, "kind", {"one_step", onlinekf::PredictorKind::OneStep},
                  {"multi_step", onlinekf::PredictorKind::MultiStep}, {"input", onlinekf::PredictorKind::Input},
                  {"aggregated", onlinekf::PredictorKind::Aggregated});
ONLINEKF_PY_NAMES(onlinekf::InputMode, "inputs", {"none", onlinekf::InputMode::None},
                  {"open_loop", onlinekf::InputMode::OpenLoop}, {"closed_loop", onlinekf::InputMode::ClosedLoop});
ONLINEKF_PY_NAMES(onlinekf::RefitSchedule, "refit", {"epoch_start", onlinekf::RefitSchedule::AtEpochStart},
                  {"spread", onlinekf::RefitSchedule::Spread});
ONLINEKF_PY_NAMES(MissingPolicy, "missing", {"error", MissingPolicy::Error}, {"skip", MissingPolicy::Skip});
#undef ONLINEKF_PY_NAMES

/// An enum value given by its Python name or as a bound enum member;
/// ValueError listing the names otherwise.
template <class E>
E to_enum(py::handle obj) {
  if (py::isinstance<py::str>(obj)) {
    for (const auto& [name, value] : Names<E>::values)
      if (obj.cast<std::string>() == name) return value;
  } else if (py::detail::make_caster<E> caster; caster.load(obj, false)) {
    return py::detail::cast_op<E>(caster);
  }
  std::string names;  // 'a', 'b' or 'c'
  for (const auto& [name, value] : Names<E>::values)
    names += (names.empty() ? "'" : value == std::end(Names<E>::values)[-1].second ? " or '" : ", '") + std::string(name) + "'";
  value_error(std::string(Names<E>::arg) + " must be " + names + ", got " + std::string(py::repr(obj)));
}

/// Binds E as a Python enum whose members are its Python names.
template <class E>
void bind_enum(py::module_& m, const char* name, const char* doc) {
  py::enum_<E> e(m, name, doc);
  for (const auto& [text, value] : Names<E>::values) e.value(text, value);
}

/// Calls f().  A std::invalid_argument whose message starts with one of the
/// C++ prefixes of `renames` surfaces as a ValueError with the prefix
/// replaced, so that the message starts with the Python argument it is about.
template <class F>
auto renaming_errors(std::initializer_list<std::pair<const char*, const char*>> renames, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    for (const auto& [cpp, python] : renames)
      if (what.rfind(cpp, 0) == 0) value_error(python + what.substr(std::char_traits<char>::length(cpp)));
    throw;
  }
}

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

/// The whole input of a predict_sequence call -- Y (N x m) and, for objects
/// driven by inputs, U (N x q, q > 0) -- checked before any row is consumed,
/// so that a rejected call changes nothing: ValueError naming the array, the
/// row and the column for an infinite entry, one above `max_abs`, or (policy
/// Error) a NaN.  With policy Skip a row holding a NaN is marked in `skip`.
struct Rows {
  Rows(py::handle Yobj, Eigen::Index m_, py::handle Uobj, const char* u_name, Eigen::Index q_, py::handle missing,
       double max_abs)
      : m(m_), q(q_), Y(to_sequence(Yobj, "Y", m, true)), skip(static_cast<std::size_t>(Y.shape(0))) {
    const bool skip_nan = to_enum<MissingPolicy>(missing) == MissingPolicy::Skip;
    if (q > 0) U = to_sequence(Uobj, u_name, q, true);
    if (q > 0 && U.shape(0) != Y.shape(0))
      value_error(std::string(u_name) + " must have " + std::to_string(Y.shape(0)) + " rows like Y, got " +
                  std::to_string(U.shape(0)));
    check(Y, "Y", skip_nan, max_abs);
    if (q > 0) check(U, u_name, skip_nan, max_abs);
  }
  /// Row k of Y (and of U).
  Eigen::Map<const Eigen::VectorXd> y(py::ssize_t k) const { return {Y.data() + k * m, m}; }
  Eigen::Map<const Eigen::VectorXd> u(py::ssize_t k) const { return {U.data() + k * q, q}; }

  Eigen::Index m, q;
  CArray Y, U;
  std::vector<bool> skip;  ///< the rows to skip

 private:
  void check(const CArray& a, const char* name, bool skip_nan, double max_abs) {
    for (py::ssize_t j = 0, cols = a.shape(1); j < a.size(); ++j) {
      const double v = a.data()[j];
      if (std::isfinite(v) && std::fabs(v) <= max_abs) continue;
      if (std::isnan(v) && skip_nan) {
        skip[static_cast<std::size_t>(j / cols)] = true;
        continue;
      }
      char what[96];  // the problem, then where it is
      std::snprintf(what, sizeof what, std::isnan(v) ? " has a NaN" : std::isinf(v) ? " has an infinite entry"
                                                                     : " has an entry larger than %.3g in magnitude",
                    max_abs);
      value_error(name + std::string(what) + " at row " + std::to_string(j / cols) +
                  (cols > 1 ? ", column " + std::to_string(j % cols) : "") +
                  (std::isnan(v)   ? " (a missing observation); pass missing='skip' to leave such rows out"
                   : std::isinf(v) ? ""
                                   : "; rescale the data"));
    }
  }
};

/// A C++ predictor (or filter) plus the rows its last predict_sequence call skipped.
template <class Base_>
struct WithGaps : Base_ {
  using Base = Base_;  ///< the C++ class
  explicit WithGaps(Base_&& base) : Base_(std::move(base)) {}
  std::vector<std::int64_t> gaps;  ///< rows of the last predict_sequence input skipped (missing="skip")
  bool precision_warned = false;   ///< whether the exhausted-precision RuntimeWarning was emitted (predictors)
};

/// A docstring joined from parts, kept alive for the module's lifetime.
inline const char* docstring(std::initializer_list<const char*> parts) {
  static std::list<std::string> store;
  std::string text;
  for (const char* part : parts) text += part;
  return store.emplace_back(std::move(text)).c_str();
}

/// Docstring parts of every predict_sequence.
inline constexpr const char* kMissingDoc = R"doc(missing : {"error", "skip"}, default "error"
    A row holding a NaN (a missing observation): "error" raises ValueError naming the row (the
    whole input is checked first, so nothing changes); "skip" does not consume it -- its output
    row is the prediction from the rows before it, n_observed does not advance, and its index is
    recorded in `gaps`.  An infinite entry is always an error.
)doc";
inline constexpr const char* kRaisesDoc = "ValueError for wrong shapes or lengths, an infinite or too large entry, "
                                          "or a NaN (\"error\"),\nnaming the array and the row; nothing is consumed then.";

/// The docstring of a predict_sequence: with U when the predictor has `inputs`; `returns` its result.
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

/// predict_sequence of a predictor (the three of Predictor<P> and AggregatedPredictor): row k (or
/// block k, (f + 1, m), of a multi-step one) predicts from the rows before it, NaN in the warm-up;
/// U holds the inputs of an InputPredictor (ignored otherwise).
template <class P>
CArray predictor_sequence(WithGaps<P>& p, py::handle Y, py::handle U, py::handle missing, double max_abs) {
  using Traits = onlinekf::PredictorTraits<P>;
  Eigen::Index q = 0, w = 1;
  if constexpr (Traits::kInputs) q = p.q();
  if constexpr (Traits::kMatrixPrediction) w = p.horizon() + 1;
  const Rows rows(Y, p.m(), U, "U", q, missing, max_abs);
  return predict_rows(p, rows, w, Traits::kMatrixPrediction, [&](Eigen::Map<Eigen::MatrixXd> block) {
    bool ready;
    if constexpr (Traits::kMatrixPrediction) ready = p.predict(block); else ready = p.predict(block.col(0));
    if (!ready) block.setConstant(std::numeric_limits<double>::quiet_NaN());
  }, [&](py::ssize_t k) {
    if constexpr (Traits::kInputs) p.update(rows.y(k), rows.u(k)); else p.update(rows.y(k));
  });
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

}  // namespace onlinekf_py
