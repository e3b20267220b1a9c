# onlinekf::precompiled: the explicit instantiations, for double (and, with
# ONLINEKF_PRECOMPILE_FLOAT, for float: the *_float.cpp files), of the model
# classes, the DARE and decomposition cores (linalg.cpp, models.cpp) and the
# three predictors with their engine (predictors.cpp), and for double of the
# bank (predictor_bank.cpp) and monte_carlo() for dynamic-size systems
# (monte_carlo.cpp), and the run-time choice of the vector instruction set
# of the bank's kernels and of the scalar predictors' dynamic-size rank-one
# kernels (simd_dispatch.cpp, onlinekf/simd.hpp).  PUBLIC
# ONLINEKF_PRECOMPILED=1 (ONLINEKF_PRECOMPILED_FLOAT=1): the headers then
# declare these instantiations extern, in the consumers and in this library's
# own files alike (so each is compiled in exactly one of them).
if(ONLINEKF_INSTALL)
  set(_onlinekf_exclude "")
else()
  set(_onlinekf_exclude EXCLUDE_FROM_ALL)
endif()
add_library(onlinekf_precompiled STATIC ${_onlinekf_exclude} linalg.cpp models.cpp predictors.cpp predictor_bank.cpp
            simd_dispatch.cpp monte_carlo.cpp)
# The float instantiations (the same three files with ONLINEKF_SCALAR float)
# and the matching extern declarations in the headers.
if(ONLINEKF_PRECOMPILE_FLOAT)
  target_sources(onlinekf_precompiled PRIVATE linalg_float.cpp models_float.cpp predictors_float.cpp)
  target_compile_definitions(onlinekf_precompiled PUBLIC ONLINEKF_PRECOMPILED_FLOAT=1)
endif()
# The bank's streams must equal scalar predictors bit for bit at every
# vector level (bank_kernels.hpp), and the scalar predictors' dynamic-size
# kernels must give the same bits at every level (rank_one.hpp): no
# a * b + c contracted into an FMA in the AVX2 / AVX-512 copies of the
# kernels, nor in the rest of the bank.
# The kernels' file also assumes that floating-point operations do not trap
# and that sqrt need not set errno: neither changes a value (no
# reassociation, signed zeros and NaN kept), both let GCC vectorise the
# square-root step's selects and its sqrt.
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set_source_files_properties(predictor_bank.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
  set_source_files_properties(simd_dispatch.cpp PROPERTIES COMPILE_OPTIONS
                              "-ffp-contract=off;-fno-trapping-math;-fno-math-errno")
endif()
unset(_onlinekf_exclude)
add_library(onlinekf::precompiled ALIAS onlinekf_precompiled)
set_target_properties(onlinekf_precompiled PROPERTIES
  EXPORT_NAME precompiled
  POSITION_INDEPENDENT_CODE ON)
target_link_libraries(onlinekf_precompiled PUBLIC onlinekf)
target_compile_definitions(onlinekf_precompiled PUBLIC ONLINEKF_PRECOMPILED=1)
if(ONLINEKF_IS_TOP_LEVEL AND NOT SKBUILD)
  # Our own warning (and sanitizer) compile flags; not part of the export, nor
  # of a pip install (-Werror on a user's compiler would only break it).
  target_compile_options(onlinekf_precompiled PRIVATE $<TARGET_PROPERTY:onlinekf_warnings,INTERFACE_COMPILE_OPTIONS>)
endif()
