// onlinekf::precompiled: the predictor bank for double (its kernels are
// templates on the scalar type, instantiated with it).
#include "onlinekf/predictor_bank.hpp"

namespace onlinekf {

template class OnlinePredictorBank<double>;

}  // namespace onlinekf
