// onlinekf::precompiled: the dynamic-size numerical cores for double -- the
// decompositions of detail/linalg.hpp and the DARE solver -- compiled once.
// The headers declare these instantiations `extern template` when
// ONLINEKF_PRECOMPILED is defined (a definition that follows such a
// declaration is allowed, so this file sees them too).
#include "onlinekf/detail/linalg.hpp"
#include "onlinekf/riccati.hpp"

namespace onlinekf {
namespace detail {

ONLINEKF_LINALG_INSTANTIATIONS(template)

template DareSolution<double> solve_dare_dynamic<double>(const Matrix<double>&, const Matrix<double>&,
                                                         const Matrix<double>&, const Matrix<double>&,
                                                         const DareOptions&);

}  // namespace detail
}  // namespace onlinekf
