// onlinekf::precompiled: linalg.cpp for float (with ONLINEKF_PRECOMPILED_FLOAT).
#define ONLINEKF_SCALAR float
#include "linalg.cpp"
