cmake_minimum_required(VERSION 3.16...3.31)

# The version has one source: include/onlinekf/version.hpp (pyproject.toml
# reads it too).
file(STRINGS "${CMAKE_CURRENT_LIST_DIR}/include/onlinekf/version.hpp" _onlinekf_version_line
     REGEX "#define ONLINEKF_VERSION_STRING \"[0-9.]+\"")
string(REGEX MATCH "[0-9]+\\.[0-9]+\\.[0-9]+" _onlinekf_version "${_onlinekf_version_line}")
project(onlinekf VERSION ${_onlinekf_version} LANGUAGES CXX)

# ---------------------------------------------------------------------------
# Are we the top-level project (vs. pulled in with add_subdirectory /
# FetchContent)?  PROJECT_IS_TOP_LEVEL only exists from CMake 3.21 on.
# ---------------------------------------------------------------------------
if(DEFINED PROJECT_IS_TOP_LEVEL)
  set(ONLINEKF_IS_TOP_LEVEL ${PROJECT_IS_TOP_LEVEL})
elseif(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(ONLINEKF_IS_TOP_LEVEL ON)
else()
  set(ONLINEKF_IS_TOP_LEVEL OFF)
endif()

if(ONLINEKF_IS_TOP_LEVEL)
  set(CMAKE_CXX_STANDARD 17)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
  set(CMAKE_CXX_EXTENSIONS OFF)
  if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
    set_property(CACHE CMAKE_BUILD_TYPE PROPERTY STRINGS Debug Release RelWithDebInfo MinSizeRel)
  endif()
endif()

option(ONLINEKF_BUILD_TESTS "Build the C++ tests (needs Catch2 2.x)" ${ONLINEKF_IS_TOP_LEVEL})
option(ONLINEKF_BUILD_BENCHMARKS "Build the benchmarks in bench/ (needs google benchmark)" OFF)
option(ONLINEKF_BUILD_EXAMPLES "Build example programs (bench/paper_regret_table)" ${ONLINEKF_IS_TOP_LEVEL})
option(ONLINEKF_BUILD_PYTHON "Build the Python extension in python/ (turned on by scikit-build)" OFF)
option(ONLINEKF_INSTALL "Generate install rules and the onlinekf CMake package" ${ONLINEKF_IS_TOP_LEVEL})
option(ONLINEKF_BUILD_PRECOMPILED
       "Define onlinekf::precompiled, the optional library of the double (and float) instantiations (see src/)" ON)
# The Python extension uses double only: its build leaves float out.
if(SKBUILD)
  set(_onlinekf_float_default OFF)
else()
  set(_onlinekf_float_default ON)
endif()
option(ONLINEKF_PRECOMPILE_FLOAT
       "Put the float instantiations into onlinekf::precompiled too (defines ONLINEKF_PRECOMPILED_FLOAT)"
       ${_onlinekf_float_default})
unset(_onlinekf_float_default)
set(ONLINEKF_SANITIZE "" CACHE STRING
    "Comma separated sanitizers for tests/bench, e.g. address,undefined (empty = none)")
set(ONLINEKF_TEST_FILTER "" CACHE STRING
    "Regular expression: build only the tests/cpp/test_*.cpp files whose path matches (empty = all)")
set(ONLINEKF_TEST_SPEC "" CACHE STRING
    "Catch2 test spec that selects the test cases registered with ctest, e.g. '~[slow]' (empty = all)")

include(GNUInstallDirs)

# ---------------------------------------------------------------------------
# Eigen 3.4.  Searched for only if the parent project did not provide it.
# Besides the normal search we also look inside the layout of the PyPI
# package cmeel-eigen: <site-packages>/cmeel.prefix/share/eigen3/cmake.
# ---------------------------------------------------------------------------
if(NOT TARGET Eigen3::Eigen)
  set(_onlinekf_eigen_hints "")
  set(_onlinekf_prefixes ${CMAKE_PREFIX_PATH})
  if(DEFINED ENV{CMAKE_PREFIX_PATH})
    if(CMAKE_HOST_WIN32)
      set(_onlinekf_env_prefixes "$ENV{CMAKE_PREFIX_PATH}")
    else()
      string(REPLACE ":" ";" _onlinekf_env_prefixes "$ENV{CMAKE_PREFIX_PATH}")
    endif()
    list(APPEND _onlinekf_prefixes ${_onlinekf_env_prefixes})
  endif()
  foreach(_onlinekf_prefix IN LISTS _onlinekf_prefixes)
    if(_onlinekf_prefix AND EXISTS "${_onlinekf_prefix}/cmeel.prefix")
      list(APPEND _onlinekf_eigen_hints "${_onlinekf_prefix}/cmeel.prefix")
    endif()
  endforeach()
  # A system or conda Eigen is preferred; cmeel-eigen (pip's isolated build
  # environment) is the fallback.
  find_package(Eigen3 3.4 CONFIG QUIET)
  if(NOT Eigen3_FOUND)
    find_package(Eigen3 3.4 CONFIG REQUIRED HINTS ${_onlinekf_eigen_hints})
  endif()
  unset(_onlinekf_eigen_hints)
  unset(_onlinekf_prefixes)
  unset(_onlinekf_env_prefixes)
endif()

# ---------------------------------------------------------------------------
# The header-only library.
# ---------------------------------------------------------------------------
add_library(onlinekf INTERFACE)
add_library(onlinekf::onlinekf ALIAS onlinekf)
target_compile_features(onlinekf INTERFACE cxx_std_17)
target_include_directories(onlinekf INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
find_package(Threads REQUIRED)  # monte_carlo.hpp runs on std::thread
target_link_libraries(onlinekf INTERFACE Eigen3::Eigen Threads::Threads)

# ---------------------------------------------------------------------------
# Warning (and optional sanitizer) flags for our own tests and benchmarks.
# Never installed or exported.
# ---------------------------------------------------------------------------
add_library(onlinekf_warnings INTERFACE)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(onlinekf_warnings INTERFACE -Wall -Wextra -Wpedantic -Werror)
  if(ONLINEKF_SANITIZE)
    # -fno-sanitize-recover=all: every UBSan report aborts the test (by
    # default GCC and Clang print it and carry on, and the test passes).
    target_compile_options(onlinekf_warnings INTERFACE
      -fsanitize=${ONLINEKF_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
    target_link_options(onlinekf_warnings INTERFACE
      -fsanitize=${ONLINEKF_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  endif()
elseif(MSVC)
  target_compile_options(onlinekf_warnings INTERFACE /W4 /WX /permissive-)
endif()

# ---------------------------------------------------------------------------
# onlinekf::precompiled (optional; the headers stay usable alone): a static
# library of the explicit instantiations of the double classes (and, with
# ONLINEKF_PRECOMPILE_FLOAT, of the float ones).  Linking it defines
# ONLINEKF_PRECOMPILED (ONLINEKF_PRECOMPILED_FLOAT), under which the headers
# declare those instantiations `extern template`, so a program's translation
# units do not compile them again.  Built with `all` when it is installed (top level);
# otherwise only when something links it.
# ---------------------------------------------------------------------------
if(ONLINEKF_BUILD_PRECOMPILED)
  add_subdirectory(src)
endif()

# ---------------------------------------------------------------------------
# Install / package.
# ---------------------------------------------------------------------------
if(ONLINEKF_INSTALL)
  include(CMakePackageConfigHelpers)
  set(ONLINEKF_INSTALL_CMAKEDIR "${CMAKE_INSTALL_DATADIR}/cmake/onlinekf"
      CACHE STRING "Where onlinekfConfig.cmake is installed (relative to the prefix)")

  install(DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}/include/onlinekf"
          DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}")
  install(TARGETS onlinekf EXPORT onlinekfTargets)
  if(TARGET onlinekf_precompiled)
    install(TARGETS onlinekf_precompiled EXPORT onlinekfTargets
            ARCHIVE DESTINATION "${CMAKE_INSTALL_LIBDIR}")
  endif()
  install(EXPORT onlinekfTargets
          NAMESPACE onlinekf::
          DESTINATION "${ONLINEKF_INSTALL_CMAKEDIR}")

  configure_package_config_file(
    "${CMAKE_CURRENT_SOURCE_DIR}/cmake/onlinekfConfig.cmake.in"
    "${CMAKE_CURRENT_BINARY_DIR}/onlinekfConfig.cmake"
    INSTALL_DESTINATION "${ONLINEKF_INSTALL_CMAKEDIR}")
  # Architecture-independent unless the package holds the compiled library.
  if(TARGET onlinekf_precompiled)
    set(_onlinekf_arch "")
  else()
    set(_onlinekf_arch ARCH_INDEPENDENT)
  endif()
  write_basic_package_version_file(
    "${CMAKE_CURRENT_BINARY_DIR}/onlinekfConfigVersion.cmake"
    VERSION ${PROJECT_VERSION}
    COMPATIBILITY SameMajorVersion
    ${_onlinekf_arch})
  unset(_onlinekf_arch)
  install(FILES
            "${CMAKE_CURRENT_BINARY_DIR}/onlinekfConfig.cmake"
            "${CMAKE_CURRENT_BINARY_DIR}/onlinekfConfigVersion.cmake"
          DESTINATION "${ONLINEKF_INSTALL_CMAKEDIR}")
endif()

# ---------------------------------------------------------------------------
# Sub-projects.
# ---------------------------------------------------------------------------
if(ONLINEKF_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# paper_regret_table is a plain program (no google benchmark needed), so it is
# defined here: built with the examples or with the benchmarks.
if((ONLINEKF_BUILD_EXAMPLES OR ONLINEKF_BUILD_BENCHMARKS)
   AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/bench/paper_regret_table.cpp")
  add_executable(paper_regret_table bench/paper_regret_table.cpp)
  if(TARGET onlinekf::precompiled)
    target_link_libraries(paper_regret_table PRIVATE onlinekf::precompiled onlinekf_warnings)
  else()
    target_link_libraries(paper_regret_table PRIVATE onlinekf::onlinekf onlinekf_warnings)
  endif()
endif()
# long_run_accuracy : accuracy of the update methods up to N = 1e6
# against a long double reference; a plain program like paper_regret_table.
# Not part of `all` (its long double Eigen code takes minutes to compile):
# `cmake --build <dir> --target long_run_accuracy`.
if((ONLINEKF_BUILD_EXAMPLES OR ONLINEKF_BUILD_BENCHMARKS)
   AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/bench/long_run_accuracy.cpp")
  add_executable(long_run_accuracy EXCLUDE_FROM_ALL bench/long_run_accuracy.cpp)
  target_link_libraries(long_run_accuracy PRIVATE onlinekf::onlinekf onlinekf_warnings)
endif()
# soak (long runs against an exact ridge solve kept from lag sums),
# refit_latency (per-step latency of the two re-fit schedules) and
# memory_bound (state image and peak RSS with max_past_horizon): plain
# programs, not part of `all`: `cmake --build <dir> --target soak`.
foreach(_onlinekf_program IN ITEMS soak refit_latency memory_bound)
  if((ONLINEKF_BUILD_EXAMPLES OR ONLINEKF_BUILD_BENCHMARKS)
     AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/bench/${_onlinekf_program}.cpp")
    add_executable(${_onlinekf_program} EXCLUDE_FROM_ALL bench/${_onlinekf_program}.cpp)
    target_link_libraries(${_onlinekf_program} PRIVATE onlinekf::onlinekf onlinekf_warnings)
  endif()
endforeach()

if(ONLINEKF_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()

if(ONLINEKF_BUILD_PYTHON)
  add_subdirectory(python)
endif()
