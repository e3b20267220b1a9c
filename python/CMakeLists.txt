# The onlinekf._core extension (pybind11), built by scikit-build-core from
# pyproject.toml with -DONLINEKF_BUILD_PYTHON=ON.
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 2.12 CONFIG REQUIRED)

pybind11_add_module(_core MODULE
  src/module.cpp
  src/bind_models.cpp
  src/bind_predictors.cpp
  src/bind_aggregated.cpp
  src/bind_monte_carlo.cpp
  src/bind_bank.cpp)
# The double instantiations of the models and predictors come from
# onlinekf::precompiled (compiled once, its files in parallel) instead of
# being compiled again in each binding file.
if(TARGET onlinekf::precompiled)
  target_link_libraries(_core PRIVATE onlinekf::precompiled)
else()
  target_link_libraries(_core PRIVATE onlinekf::onlinekf)
endif()
if(TARGET onlinekf_warnings AND NOT SKBUILD)
  target_link_libraries(_core PRIVATE onlinekf_warnings)
endif()

install(TARGETS _core LIBRARY DESTINATION onlinekf)
