// onlinekf Python bindings: what the bound predictors (OnlinePredictor,
// MultiStepPredictor, InputPredictor) and the Kalman filter share -- the
// record of the rows that predict_sequence left out (missing="skip"), the
// row loop with the GIL released, the options and the read-only properties
// of the epoch schedule.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <onlinekf/input_predictor.hpp>
#include <onlinekf/kalman_filter.hpp>
#include <onlinekf/multi_step_predictor.hpp>
#include <onlinekf/online_predictor.hpp>

#include <cstdint>
#include <initializer_list>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "convert.hpp"

namespace onlinekf_py {

/// A C++ predictor (or filter) as Python sees it: the object itself plus the
/// row indices that its last predict_sequence call left out (`gaps`).
template <class Base_>
struct WithGaps : Base_ {
  /// The C++ class.
  using Base = Base_;
  using Base_::Base_;
  /// Takes over a constructed object (for the py::init factories).
  explicit WithGaps(Base_&& base) : Base_(std::move(base)) {}
  /// Rows of the last predict_sequence input that were skipped (missing="skip").
  std::vector<std::int64_t> gaps;
};

/// The bound classes.
using BoundOnlinePredictor = WithGaps<onlinekf::OnlinePredictor<double>>;
using BoundMultiStepPredictor = WithGaps<onlinekf::MultiStepPredictor<double>>;
using BoundInputPredictor = WithGaps<onlinekf::InputPredictor<double>>;
using BoundKalmanFilter = WithGaps<onlinekf::SteadyStateKalmanFilter<double>>;

/// Parses `method` ("auto", "square_root", "sherman_morrison"); ValueError otherwise.
onlinekf::UpdateMethod parse_method(const std::string& text);

/// `value` as a count >= 1; ValueError naming `name` otherwise.
std::size_t positive_count(const char* name, long long value);

/// The options shared by the three predictors (ValueError naming the bad one).
onlinekf::OnlinePredictorOptions make_options(double beta, double lam, std::optional<long long> t_init,
                                              std::optional<long long> past_horizon, const std::string& method);

/// The row indices marked in `skip`.
std::vector<std::int64_t> skipped_rows(const std::vector<unsigned char>& skip);

/// `rows` as a fresh 1-D int64 array.
py::array_t<std::int64_t> as_index_array(const std::vector<std::int64_t>& rows);

/// The loop of every predict_sequence, run with the GIL released: for each
/// row k, `predict(k)` writes output row k from the data before it, then
/// `consume(k)` feeds row k unless `skip` marks it.  The rows were validated
/// beforehand, so only a failed re-fit (std::domain_error: overflow) can
/// throw here; its message then names the row (the rows before it have been
/// consumed).
template <class Predict, class Consume>
void run_rows(py::ssize_t rows, const std::vector<unsigned char>& skip, const char* name, Predict&& predict,
              Consume&& consume) {
  py::gil_scoped_release release;
  for (py::ssize_t k = 0; k < rows; ++k) {
    predict(k);
    if (skip[static_cast<std::size_t>(k)]) continue;
    try {
      consume(k);
    } catch (const std::domain_error& e) {
      throw std::domain_error(std::string(name) + " row " + std::to_string(k) + ": " + e.what() + " (rows 0 ... " +
                              std::to_string(k - 1) + " were consumed)");
    }
  }
}

/// A docstring joined from parts and kept alive for the module's lifetime.
const char* docstring(std::initializer_list<const char*> parts);

/// Docstring fragment of the `missing` parameter, shared by every predict_sequence.
inline constexpr const char* kMissingDoc = R"doc(missing : {"error", "skip"}, default "error"
    What a row holding a NaN (a missing observation) means.  "error": raise
    ValueError naming the row; the whole input is checked before any row is
    consumed, so the object is exactly as it was before the call.  "skip": the
    row is not consumed -- its output row is still the prediction made from the
    rows before it, time (n_observed) does not advance, and its index is
    recorded in `gaps`.  An infinite entry is always an error.)doc";

/// Defines the read-only `gaps` property.
template <class Class>
void def_gaps(Class& cls) {
  using T = typename Class::type;
  cls.def_property_readonly(
      "gaps", [](const T& p) { return as_index_array(p.gaps); },
      "Row indices (int64, ascending) of the input of the last predict_sequence call that were\n"
      "skipped because they hold a NaN (missing='skip'); empty after a call that skipped none or\n"
      "before any call.  A call that raises leaves it unchanged.");
}

/// Defines the read-only properties of the epoch schedule (Algorithm 1,
/// Section III) shared by the three predictors, and `gaps`.
template <class Class>
void def_schedule_properties(Class& cls) {
  using T = typename Class::type;
  cls.def_property_readonly("m", [](const T& p) { return p.m(); }, "Number of outputs.")
      .def_property_readonly("t_init", [](const T& p) { return p.t_init(); }, "Warm-up length T_init.")
      .def_property_readonly("epoch", [](const T& p) { return p.epoch(); }, "Current epoch i (0 during the warm-up).")
      .def_property_readonly("epoch_length", [](const T& p) { return p.epoch_length(); },
                             "Length T_i of the current epoch.")
      .def_property_readonly("past_horizon", [](const T& p) { return p.past_horizon(); },
                             "Past horizon p_i (0 during the warm-up).")
      .def_property_readonly("n_observed", [](const T& p) { return p.n_observed(); }, "Observations consumed so far.")
      .def_property_readonly("beta", [](const T& p) { return p.options().beta; }, "beta.")
      .def_property_readonly("lam", [](const T& p) { return p.options().lambda; }, "lambda.")
      .def_property_readonly("method", [](const T& p) { return std::string(onlinekf::to_string(p.options().method)); },
                             "The requested update method.")
      .def_property_readonly("active_method",
                             [](const T& p) { return std::string(onlinekf::to_string(p.active_method())); },
                             "The update method of the current epoch.")
      .def_property_readonly("condition_estimate", [](const T& p) { return p.condition_estimate(); },
                             "Estimated cond(V_bar) at the last re-fit.")
      .def_property_readonly("recoveries", [](const T& p) { return p.recoveries(); },
                             "Sherman-Morrison breakdowns that were repaired by a re-fit.");
  def_gaps(cls);
}

/// A str or os.PathLike as a file system path (TypeError otherwise).
std::string fspath(py::handle path);

/// Defines the state persistence of a bound class (serialization.hpp):
/// to_bytes()/from_bytes(), save(path)/load(path) and pickling.  The image
/// holds the exact state, so a restored object continues bit for bit; the
/// `gaps` of the last predict_sequence call are not part of it.  A corrupted,
/// truncated or foreign image raises ValueError; a file that cannot be read
/// or written raises OSError.
template <class Class>
void def_persistence(Class& cls, const char* name) {
  using T = typename Class::type;
  using Base = typename T::Base;
  auto from = [](const py::bytes& data) { return T(Base::deserialize(std::string(data))); };
  auto io = [](auto&& f) {
    try {
      return f();
    } catch (const onlinekf::StateFormatError&) {
      throw;
    } catch (const std::runtime_error& e) {
      PyErr_SetString(PyExc_OSError, e.what());
      throw py::error_already_set();
    }
  };
  cls.def(
         "to_bytes", [](const T& p) { return py::bytes(p.serialize()); },
         docstring({"The exact state as a versioned binary image (bytes); ", name,
                    ".from_bytes() of it continues bit for bit."}))
      .def_static("from_bytes", from, py::arg("data"),
                  docstring({"The ", name, " saved by to_bytes(); ValueError for a corrupted, truncated or foreign image."}))
      .def(
          "save", [io](const T& p, py::handle path) { io([&] { p.save(fspath(path)); return 0; }); },
          py::arg("path"), "Write to_bytes() to the file `path` (atomically: a temporary file, then a rename).")
      .def_static(
          "load", [io](py::handle path) { return io([&] { return T(Base::load(fspath(path))); }); }, py::arg("path"),
          docstring({"The ", name, " saved to `path` by save(); ValueError for a bad file, OSError if unreadable."}))
      .def(py::pickle([](const T& p) { return py::make_tuple(py::bytes(p.serialize())); },
                      [](const py::tuple& t) {
                        if (t.size() != 1) throw std::invalid_argument("pickled state must be a 1-tuple of bytes");
                        return T(Base::deserialize(std::string(t[0].cast<py::bytes>())));
                      }));
}

}  // namespace onlinekf_py
