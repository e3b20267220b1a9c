// onlinekf Python bindings: array conversion helpers.
#include "convert.hpp"

#include <cmath>
#include <cstdio>

namespace onlinekf_py {

void value_error(const std::string& msg) { throw py::value_error(msg); }

std::uint64_t to_seed(py::handle obj) {
  py::object index;
  try {
    index = py::module_::import("operator").attr("index")(obj);
  } catch (py::error_already_set&) {
    value_error("seed must be an integer in [0, 2**64), got " + std::string(py::repr(obj)));
  }
  const py::int_ v = py::reinterpret_borrow<py::int_>(index);
  if (v < py::int_(0) || v >= py::int_(py::module_::import("builtins").attr("pow")(2, 64)))
    value_error("seed must be an integer in [0, 2**64), got " + std::string(py::repr(obj)));
  return v.cast<std::uint64_t>();
}

CArray as_real_array(py::handle obj, const char* name) {
  if (obj.is_none()) value_error(std::string(name) + " must be a real numeric array, got None");
  py::module_ np = py::module_::import("numpy");
  py::object arr;
  try {
    arr = np.attr("asarray")(obj);
  } catch (py::error_already_set& e) {
    value_error(std::string(name) + " must be a real numeric array: " + e.what());
  }
  const std::string kind = py::str(arr.attr("dtype").attr("kind"));
  // b: bool, i/u: integers, f: floating.  Complex, strings, objects refused.
  if (kind != "b" && kind != "i" && kind != "u" && kind != "f")
    value_error(std::string(name) + " must be a real numeric array, got dtype " +
                std::string(py::str(arr.attr("dtype"))));
  try {
    return np.attr("ascontiguousarray")(arr, py::arg("dtype") = "float64").cast<CArray>();
  } catch (py::error_already_set& e) {
    value_error(std::string(name) + " could not be converted to float64: " + e.what());
  }
}

namespace {
void check_finite(const double* p, py::ssize_t n, const char* name) {
  for (py::ssize_t i = 0; i < n; ++i)
    if (!std::isfinite(p[i])) value_error(std::string(name) + " has a NaN or infinite entry");
}
}  // namespace

Eigen::MatrixXd to_matrix(py::handle obj, const char* name, bool one_d_as_row) {
  const CArray a = as_real_array(obj, name);
  Eigen::MatrixXd M;
  if (a.ndim() == 0) {
    M.resize(1, 1);
    M(0, 0) = *a.data();
  } else if (a.ndim() == 1) {
    const Eigen::Index n = a.shape(0);
    Eigen::Map<const Eigen::VectorXd> v(a.data(), n);
    if (one_d_as_row)
      M = v.transpose();
    else
      M = v;
  } else if (a.ndim() == 2) {
    M = Eigen::Map<const RowMatrix>(a.data(), a.shape(0), a.shape(1));
  } else {
    value_error(std::string(name) + " must be 2-D, got " + std::to_string(a.ndim()) + " dimensions");
  }
  check_finite(M.data(), M.size(), name);
  return M;
}

Eigen::VectorXd to_vector(py::handle obj, const char* name, Eigen::Index size) {
  const CArray a = as_real_array(obj, name);
  const bool ok = (a.ndim() == 1 && a.shape(0) == size) || (a.ndim() == 0 && size == 1) ||
                  (a.ndim() == 2 && ((a.shape(0) == size && a.shape(1) == 1) || (a.shape(0) == 1 && a.shape(1) == size)));
  if (!ok) {
    std::string shape = "(";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) shape += std::to_string(a.shape(i)) + (i + 1 < a.ndim() ? ", " : "");
    shape += a.ndim() == 1 ? ",)" : ")";
    value_error(std::string(name) + " must have shape (" + std::to_string(size) + ",), got " + shape);
  }
  Eigen::VectorXd v = Eigen::Map<const Eigen::VectorXd>(a.data(), size);
  check_finite(v.data(), v.size(), name);
  return v;
}

CArray to_sequence(py::handle obj, const char* name, Eigen::Index m, bool allow_nan) {
  CArray a = as_real_array(obj, name);
  if (a.ndim() == 1 && m == 1) {
    a = a.reshape({a.shape(0), py::ssize_t(1)}).cast<CArray>();
  } else if (a.ndim() != 2 || a.shape(1) != m) {
    std::string shape = "(";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) shape += std::to_string(a.shape(i)) + (i + 1 < a.ndim() ? ", " : "");
    shape += a.ndim() == 1 ? ",)" : ")";
    value_error(std::string(name) + " must have shape (N, " + std::to_string(m) + ")" +
                (m == 1 ? " or (N,)" : "") + ", got " + shape);
  }
  if (!allow_nan) check_finite(a.data(), a.size(), name);
  return a;
}

MissingPolicy parse_missing(const std::string& text) {
  if (text == "error") return MissingPolicy::Error;
  if (text == "skip") return MissingPolicy::Skip;
  value_error("missing must be 'error' or 'skip', got '" + text + "'");
}

void scan_rows(const CArray& a, const char* name, MissingPolicy policy, double max_abs,
               std::vector<unsigned char>& skip) {
  const py::ssize_t rows = a.shape(0), cols = a.ndim() > 1 ? a.shape(1) : 1;
  if (skip.size() != static_cast<std::size_t>(rows)) skip.assign(static_cast<std::size_t>(rows), 0);
  const double* p = a.data();
  auto where = [&](py::ssize_t k, py::ssize_t i) {
    return " at row " + std::to_string(k) + (cols > 1 ? ", column " + std::to_string(i) : std::string());
  };
  for (py::ssize_t k = 0; k < rows; ++k) {
    for (py::ssize_t i = 0; i < cols; ++i) {
      const double v = p[k * cols + i];
      if (std::isnan(v)) {
        if (policy == MissingPolicy::Error)
          value_error(std::string(name) + " has a NaN" + where(k, i) +
                      " (a missing observation); pass missing='skip' to leave such rows out");
        skip[static_cast<std::size_t>(k)] = 1;
      } else if (std::isinf(v)) {
        value_error(std::string(name) + " has an infinite entry" + where(k, i));
      } else if (!(std::fabs(v) <= max_abs)) {
        char bound[32];
        std::snprintf(bound, sizeof bound, "%.3g", max_abs);
        value_error(std::string(name) + " has an entry larger than " + bound + " in magnitude" + where(k, i) +
                    "; rescale the data");
      }
    }
  }
}

void check_same_rows(const CArray& first, const char* first_name, const CArray& other, const char* other_name) {
  if (other.shape(0) != first.shape(0))
    value_error(std::string(other_name) + " must have " + std::to_string(first.shape(0)) + " rows like " +
                first_name + ", got " + std::to_string(other.shape(0)));
}

}  // namespace onlinekf_py
