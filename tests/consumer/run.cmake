# Driver of the ctests installed_package_consumer / subdirectory_consumer.
# Run as: cmake -D<var>=<value>... -P run.cmake
#
#   ONLINEKF_CONSUMER_MODE        install | subdirectory
#   ONLINEKF_CONSUMER_SOURCE_DIR  tests/consumer
#   ONLINEKF_WORK_DIR             scratch directory (wiped first)
#   ONLINEKF_BINARY_DIR           build tree of onlinekf       (install mode)
#   ONLINEKF_SOURCE_DIR           source tree of onlinekf      (subdirectory mode)
#   ONLINEKF_CMAKE_GENERATOR, ONLINEKF_CXX_COMPILER, ONLINEKF_CONFIG,
#   ONLINEKF_EIGEN3_DIR           optional, forwarded to the consumer build
cmake_minimum_required(VERSION 3.16...3.31)

foreach(_var ONLINEKF_CONSUMER_MODE ONLINEKF_CONSUMER_SOURCE_DIR ONLINEKF_WORK_DIR)
  if(NOT ${_var})
    message(FATAL_ERROR "run.cmake: ${_var} is not set")
  endif()
endforeach()

function(run_step what)
  string(REPLACE ";" " " _pretty "${ARGN}")
  message(STATUS "[${what}] ${_pretty}")
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE _rc)
  if(NOT _rc EQUAL 0)
    message(FATAL_ERROR "run.cmake: ${what} failed (${_rc})")
  endif()
endfunction()

file(REMOVE_RECURSE "${ONLINEKF_WORK_DIR}")
file(MAKE_DIRECTORY "${ONLINEKF_WORK_DIR}")
set(_build "${ONLINEKF_WORK_DIR}/consumer-build")

set(_configure "${CMAKE_COMMAND}" -S "${ONLINEKF_CONSUMER_SOURCE_DIR}" -B "${_build}"
    -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF)
if(ONLINEKF_CMAKE_GENERATOR)
  list(APPEND _configure -G "${ONLINEKF_CMAKE_GENERATOR}")
endif()
if(ONLINEKF_CXX_COMPILER)
  list(APPEND _configure "-DCMAKE_CXX_COMPILER=${ONLINEKF_CXX_COMPILER}")
endif()
if(ONLINEKF_CONFIG)
  list(APPEND _configure "-DCMAKE_BUILD_TYPE=${ONLINEKF_CONFIG}")
  set(_config_args --config "${ONLINEKF_CONFIG}")
else()
  set(_config_args "")
endif()
if(ONLINEKF_EIGEN3_DIR)
  list(APPEND _configure "-DEigen3_DIR=${ONLINEKF_EIGEN3_DIR}")
endif()

if(ONLINEKF_CONSUMER_MODE STREQUAL "install")
  if(NOT ONLINEKF_BINARY_DIR)
    message(FATAL_ERROR "run.cmake: ONLINEKF_BINARY_DIR is not set")
  endif()
  set(_prefix "${ONLINEKF_WORK_DIR}/prefix")
  run_step(install "${CMAKE_COMMAND}" --install "${ONLINEKF_BINARY_DIR}"
           --prefix "${_prefix}" ${_config_args})
  foreach(_f include/onlinekf/onlinekf.hpp
             share/cmake/onlinekf/onlinekfConfig.cmake
             share/cmake/onlinekf/onlinekfConfigVersion.cmake
             share/cmake/onlinekf/onlinekfTargets.cmake)
    if(NOT EXISTS "${_prefix}/${_f}")
      message(FATAL_ERROR "run.cmake: ${_f} was not installed into ${_prefix}")
    endif()
  endforeach()
  list(APPEND _configure "-DCMAKE_PREFIX_PATH=${_prefix}")
  # The installed package is used with its precompiled library (checks that
  # the export works); the subdirectory consumer uses the headers alone.
  if(ONLINEKF_CONSUMER_PRECOMPILED)
    list(APPEND _configure "-DONLINEKF_CONSUMER_PRECOMPILED=ON")
  endif()
elseif(ONLINEKF_CONSUMER_MODE STREQUAL "subdirectory")
  if(NOT ONLINEKF_SOURCE_DIR)
    message(FATAL_ERROR "run.cmake: ONLINEKF_SOURCE_DIR is not set")
  endif()
  list(APPEND _configure "-DONLINEKF_SOURCE_DIR=${ONLINEKF_SOURCE_DIR}")
else()
  message(FATAL_ERROR "run.cmake: unknown ONLINEKF_CONSUMER_MODE '${ONLINEKF_CONSUMER_MODE}'")
endif()

run_step(configure ${_configure})

if(ONLINEKF_CONSUMER_MODE STREQUAL "install")
  # Make sure the package came from our fresh install, not from elsewhere.
  file(STRINGS "${_build}/CMakeCache.txt" _dir_line REGEX "^onlinekf_DIR:")
  string(REGEX REPLACE "^onlinekf_DIR:[A-Z]+=" "" _found_dir "${_dir_line}")
  get_filename_component(_real_prefix "${_prefix}" REALPATH)
  get_filename_component(_real_found "${_found_dir}" REALPATH)
  string(FIND "${_real_found}" "${_real_prefix}/" _pos)
  if(NOT _pos EQUAL 0)
    message(FATAL_ERROR "run.cmake: onlinekf was found at '${_found_dir}', "
                        "not in the fresh install prefix '${_prefix}'")
  endif()
endif()

run_step(build "${CMAKE_COMMAND}" --build "${_build}" ${_config_args})
run_step(run "${_build}/bin/onlinekf_consumer")
