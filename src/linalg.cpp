// onlinekf::precompiled: the dynamic-size numerical cores -- the
// decompositions of detail/linalg.hpp and the DARE solver -- compiled once,
// for ONLINEKF_SCALAR (double here; linalg_float.cpp sets float).
// The headers declare these instantiations `extern template` when
// ONLINEKF_PRECOMPILED (ONLINEKF_PRECOMPILED_FLOAT) is defined (a definition
// that follows such a declaration is allowed, so this file sees them too).
#include "onlinekf/detail/linalg.hpp"
#include "onlinekf/riccati.hpp"

#ifndef ONLINEKF_SCALAR
#define ONLINEKF_SCALAR double
#endif

namespace onlinekf {
namespace detail {

ONLINEKF_LINALG_INSTANTIATIONS(template, ONLINEKF_SCALAR)

template DareSolution<ONLINEKF_SCALAR> solve_dare_dynamic<ONLINEKF_SCALAR>(
    const Matrix<ONLINEKF_SCALAR>&, const Matrix<ONLINEKF_SCALAR>&, const Matrix<ONLINEKF_SCALAR>&,
    const Matrix<ONLINEKF_SCALAR>&, const DareOptions&);

}  // namespace detail
}  // namespace onlinekf
