// onlinekf Python bindings: conversion of array-likes to Eigen with clear
// ValueErrors that name the argument.
#pragma once

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <Eigen/Dense>

#include <cstdint>
#include <string>
#include <vector>

namespace onlinekf_py {

namespace py = pybind11;

/// Row-major dynamic double matrix: the layout of a C-ordered numpy array.
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
/// A C-contiguous float64 numpy array.
using CArray = py::array_t<double, py::array::c_style>;

/// np.asarray(obj) as a C-contiguous float64 array; ValueError naming `name`
/// if obj is not a real numeric array-like (strings, objects, complex).
CArray as_real_array(py::handle obj, const char* name);

/// A 2-D array-like as an Eigen matrix.  Scalars become 1 x 1 and 1-D arrays
/// become a row (as_row) or a column (!as_row).  Checks finiteness.
Eigen::MatrixXd to_matrix(py::handle obj, const char* name, bool one_d_as_row = false);

/// A 1-D array-like (or a scalar when size 1 is expected) of `size` finite
/// entries.
Eigen::VectorXd to_vector(py::handle obj, const char* name, Eigen::Index size);

/// An (N, m) observation array (1-D accepted when m == 1), C-ordered float64
/// with finite entries unless allow_nan; the returned array owns or
/// references the data.
CArray to_sequence(py::handle obj, const char* name, Eigen::Index m, bool allow_nan = false);

/// What a whole-sequence method does with a row that holds a NaN (a missing
/// observation): raise (the default) or leave the row out.  Inf is always an
/// error.
enum class MissingPolicy { Error, Skip };

/// Parses the `missing` argument: "error" or "skip"; ValueError otherwise.
MissingPolicy parse_missing(const std::string& text);

/// Checks every row of the (N, width) C-ordered sequence `a` before any of
/// it is consumed, so that a rejected sequence changes nothing.  Raises
/// ValueError naming `name`, the row and the column for an infinite entry, an
/// entry above `max_abs` in magnitude, or (policy Error) a NaN; with policy
/// Skip a row holding a NaN is marked in `skip` (resized to N on first use,
/// so several arrays of the same rows can share one mask).
void scan_rows(const CArray& a, const char* name, MissingPolicy policy, double max_abs,
               std::vector<unsigned char>& skip);

/// Raises ValueError unless `other` has as many rows as `first` (named
/// `first_name`).
void check_same_rows(const CArray& first, const char* first_name, const CArray& other, const char* other_name);

/// A seed: any Python integer in [0, 2^64); ValueError otherwise.
std::uint64_t to_seed(py::handle obj);

/// Raises ValueError(msg).
[[noreturn]] void value_error(const std::string& msg);

}  // namespace onlinekf_py
