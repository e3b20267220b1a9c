// onlinekf Python bindings: the onlinekf._core extension module.
#include <pybind11/pybind11.h>

#include <onlinekf/version.hpp>

#include <stdexcept>

namespace onlinekf_py {
void bind_models(pybind11::module_& m);       // bind_models.cpp
void bind_predictors(pybind11::module_& m);   // bind_predictors.cpp
void bind_monte_carlo(pybind11::module_& m);  // bind_monte_carlo.cpp
void bind_bank(pybind11::module_& m);         // bind_bank.cpp
void bind_aggregated(pybind11::module_& m);   // bind_aggregated.cpp
}  // namespace onlinekf_py

PYBIND11_MODULE(_core, m) {
  m.doc() = "Compiled core of onlinekf (Tsiamis & Pappas, Online Learning of the Kalman Filter).";
  m.attr("__version__") = ONLINEKF_VERSION_STRING;
  // std::runtime_error (a state file that cannot be read or written) is an OSError.
  pybind11::register_exception_translator([](std::exception_ptr e) {
    try {
      std::rethrow_exception(e);
    } catch (const pybind11::builtin_exception&) {
      throw;
    } catch (const std::runtime_error& error) {
      PyErr_SetString(PyExc_OSError, error.what());
    }
  });
  onlinekf_py::bind_models(m);
  onlinekf_py::bind_predictors(m);
  onlinekf_py::bind_aggregated(m);
  onlinekf_py::bind_monte_carlo(m);
  onlinekf_py::bind_bank(m);
}
