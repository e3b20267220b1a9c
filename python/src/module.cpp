// onlinekf Python bindings: the onlinekf._core extension module.
#include <pybind11/pybind11.h>

#include <onlinekf/error.hpp>
#include <onlinekf/version.hpp>

#include "bindings.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "Compiled core of onlinekf (Tsiamis & Pappas, Online Learning of the Kalman Filter).";
  m.attr("__version__") = ONLINEKF_VERSION_STRING;
  onlinekf_py::bind_models(m);
  onlinekf_py::bind_predictors(m);
  onlinekf_py::bind_extensions(m);
}
