// onlinekf::precompiled: models.cpp for float (with ONLINEKF_PRECOMPILED_FLOAT).
#define ONLINEKF_SCALAR float
#include "models.cpp"
