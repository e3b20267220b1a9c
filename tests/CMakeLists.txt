# C++ tests of onlinekf.  Added by the top-level CMakeLists.txt when
# ONLINEKF_BUILD_TESTS is ON.

find_package(Catch2 2 REQUIRED)
include(Catch)

# ---------------------------------------------------------------------------
# Main unit tests: every tests/cpp/test_*.cpp goes into one executable.
# ---------------------------------------------------------------------------
file(GLOB ONLINEKF_TEST_SOURCES CONFIGURE_DEPENDS
     "${CMAKE_CURRENT_SOURCE_DIR}/cpp/test_*.cpp")
list(SORT ONLINEKF_TEST_SOURCES)
# ONLINEKF_TEST_FILTER (a regular expression on the file names) builds only
# the matching test files, e.g. the focused set of the sanitizer run in
# tests/run_all.sh.  Empty (the default): every file.
if(ONLINEKF_TEST_FILTER)
  list(FILTER ONLINEKF_TEST_SOURCES INCLUDE REGEX "${ONLINEKF_TEST_FILTER}")
  message(STATUS "onlinekf: test files matching '${ONLINEKF_TEST_FILTER}': ${ONLINEKF_TEST_SOURCES}")
endif()

if(ONLINEKF_TEST_SOURCES)
  add_executable(onlinekf_tests ${ONLINEKF_TEST_SOURCES})
  # Most of the compile time is instantiating Eigen's decompositions (DARE,
  # eigen-solvers, SVDs, QR in float, double and long double) and the
  # predictors once per translation unit, so the test files are compiled as
  # a unity build: each group of files is one translation unit.  Test files
  # therefore keep their helpers in tests/cpp/support.hpp or give them
  # file-specific names.
  #
  # Two groups by default, one per core of a 2-core CI machine, balanced by
  # measured compile time (g++ 12 -O3, CPU seconds of each file on its own):
  #   models     instantiation 152, kalman_filter 110, riccati 81,
  #              simulator 51, markov_parameters 51, linear_system 43,
  #              regret_tracker 2
  #   predictors properties 142, persistence 89, online_predictor 82,
  #              section6 73, monte_carlo 56, paper_regret 49,
  #              rls_kernels 28, serialization 7
  # A new test file goes to "predictors" unless it is listed in
  # ONLINEKF_TEST_MODEL_FILES.  ONLINEKF_TEST_UNITY_BATCH_SIZE (a number;
  # 0: everything in one translation unit) replaces the two groups by
  # batches of that many files in name order, e.g. one translation unit for
  # the focused sanitizer build of tests/run_all.sh.
  set(ONLINEKF_TEST_MODEL_FILES
      test_instantiation test_kalman_filter test_riccati test_simulator
      test_markov_parameters test_linear_system test_regret_tracker)
  if(DEFINED ONLINEKF_TEST_UNITY_BATCH_SIZE AND NOT ONLINEKF_TEST_UNITY_BATCH_SIZE STREQUAL "")
    set(_onlinekf_batch "${ONLINEKF_TEST_UNITY_BATCH_SIZE}")
  elseif(CMAKE_VERSION VERSION_LESS 3.18)
    set(_onlinekf_batch 8)  # UNITY_BUILD_MODE GROUP needs CMake 3.18: two batches in name order
  endif()
  if(DEFINED _onlinekf_batch)
    if(NOT _onlinekf_batch MATCHES "^[0-9]+$")
      message(FATAL_ERROR "ONLINEKF_TEST_UNITY_BATCH_SIZE must be a non-negative integer, "
                          "got '${_onlinekf_batch}'")
    endif()
    set_target_properties(onlinekf_tests PROPERTIES
      UNITY_BUILD ON UNITY_BUILD_MODE BATCH UNITY_BUILD_BATCH_SIZE ${_onlinekf_batch})
  else()
    foreach(_onlinekf_src IN LISTS ONLINEKF_TEST_SOURCES)
      get_filename_component(_onlinekf_name "${_onlinekf_src}" NAME_WE)
      if(_onlinekf_name IN_LIST ONLINEKF_TEST_MODEL_FILES)
        set_source_files_properties("${_onlinekf_src}" PROPERTIES UNITY_GROUP models)
      else()
        set_source_files_properties("${_onlinekf_src}" PROPERTIES UNITY_GROUP predictors)
      endif()
    endforeach()
    set_target_properties(onlinekf_tests PROPERTIES UNITY_BUILD ON UNITY_BUILD_MODE GROUP)
  endif()
  target_link_libraries(onlinekf_tests PRIVATE
    Catch2::Catch2WithMain onlinekf::onlinekf onlinekf_warnings)
  # A Catch2 2.x test whose name cannot be passed back as a filter (e.g. it
  # contains ';') would silently run nothing and pass; make that a failure.
  # ONLINEKF_TEST_SPEC (a Catch2 test spec) can leave test cases out of ctest,
  # e.g. the slow statistical ones in the sanitizer build of tests/run_all.sh.
  # The label "unit" selects the Catch2 tests (ctest -L unit).
  set(_onlinekf_spec_args "")
  if(ONLINEKF_TEST_SPEC)
    set(_onlinekf_spec_args TEST_SPEC "${ONLINEKF_TEST_SPEC}")
  endif()
  catch_discover_tests(onlinekf_tests ${_onlinekf_spec_args}
    PROPERTIES FAIL_REGULAR_EXPRESSION "No test cases matched" LABELS unit)
else()
  message(WARNING "onlinekf: no tests/cpp/test_*.cpp found; onlinekf_tests not built")
endif()

# ---------------------------------------------------------------------------
# Tests that check Eigen does not allocate (EIGEN_RUNTIME_NO_MALLOC lets them
# call Eigen::internal::set_is_malloc_allowed(false)).
# ---------------------------------------------------------------------------
file(GLOB ONLINEKF_NOMALLOC_TEST_SOURCES CONFIGURE_DEPENDS
     "${CMAKE_CURRENT_SOURCE_DIR}/cpp/nomalloc/test_*.cpp")
list(SORT ONLINEKF_NOMALLOC_TEST_SOURCES)

if(ONLINEKF_NOMALLOC_TEST_SOURCES)
  add_executable(onlinekf_nomalloc_tests ${ONLINEKF_NOMALLOC_TEST_SOURCES})
  target_compile_definitions(onlinekf_nomalloc_tests PRIVATE EIGEN_RUNTIME_NO_MALLOC)
  target_link_libraries(onlinekf_nomalloc_tests PRIVATE
    Catch2::Catch2WithMain onlinekf::onlinekf onlinekf_warnings)
  # Prefix so that test names cannot clash with those of onlinekf_tests.
  catch_discover_tests(onlinekf_nomalloc_tests TEST_PREFIX "nomalloc/"
    PROPERTIES FAIL_REGULAR_EXPRESSION "No test cases matched" LABELS unit)
endif()

# ---------------------------------------------------------------------------
# README example: the ```cpp block between
#   <!-- readme-example:begin -->  and  <!-- readme-example:end -->
# in README.md is extracted (at configure time; README.md is a configure
# dependency) into readme_example.cpp, compiled and run.
# ---------------------------------------------------------------------------
set(_onlinekf_readme "${PROJECT_SOURCE_DIR}/README.md")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${_onlinekf_readme}")

set(_onlinekf_begin_marker "<!-- readme-example:begin -->")
set(_onlinekf_end_marker "<!-- readme-example:end -->")
string(CONCAT _onlinekf_marker_help
    "README.md must contain a line '${_onlinekf_begin_marker}', then a ```cpp fenced "
    "code block, then a line '${_onlinekf_end_marker}' (the block is compiled and run "
    "as the 'readme_example' test).")

if(NOT EXISTS "${_onlinekf_readme}")
  message(FATAL_ERROR "onlinekf: ${_onlinekf_readme} not found. ${_onlinekf_marker_help}")
endif()

file(READ "${_onlinekf_readme}" _onlinekf_text)
string(REPLACE "\r\n" "\n" _onlinekf_text "${_onlinekf_text}")
string(FIND "${_onlinekf_text}" "${_onlinekf_begin_marker}" _onlinekf_begin)
string(FIND "${_onlinekf_text}" "${_onlinekf_end_marker}" _onlinekf_end)
if(_onlinekf_begin EQUAL -1 OR _onlinekf_end EQUAL -1 OR _onlinekf_end LESS _onlinekf_begin)
  message(FATAL_ERROR "onlinekf: README example markers not found in ${_onlinekf_readme}. "
                      ${_onlinekf_marker_help})
endif()
string(LENGTH "${_onlinekf_begin_marker}" _onlinekf_len)
math(EXPR _onlinekf_start "${_onlinekf_begin} + ${_onlinekf_len}")
math(EXPR _onlinekf_len "${_onlinekf_end} - ${_onlinekf_start}")
string(SUBSTRING "${_onlinekf_text}" ${_onlinekf_start} ${_onlinekf_len} _onlinekf_block)

# Opening fence: the first line starting with ```cpp (or ```c++).  A newline
# is prepended so that a fence on the very first line matches too.
set(_onlinekf_block "\n${_onlinekf_block}")
string(REGEX MATCH "\n[ \t]*```[ \t]*(cpp|c\\+\\+)[^\n]*\n" _onlinekf_fence "${_onlinekf_block}")
if(NOT _onlinekf_fence)
  message(FATAL_ERROR "onlinekf: no ```cpp fence between the README example markers in "
                      "${_onlinekf_readme}. " ${_onlinekf_marker_help})
endif()
string(FIND "${_onlinekf_block}" "${_onlinekf_fence}" _onlinekf_fpos)
string(LENGTH "${_onlinekf_fence}" _onlinekf_flen)
# Keep the newline that ends the fence line, so the code starts with "\n".
math(EXPR _onlinekf_cstart "${_onlinekf_fpos} + ${_onlinekf_flen} - 1")
string(SUBSTRING "${_onlinekf_block}" ${_onlinekf_cstart} -1 _onlinekf_code)
# Closing fence: the next line starting with ```.
string(REGEX MATCH "\n[ \t]*```" _onlinekf_close "${_onlinekf_code}")
if(NOT _onlinekf_close)
  message(FATAL_ERROR "onlinekf: the ```cpp block of the README example is not closed "
                      "before '${_onlinekf_end_marker}'. " ${_onlinekf_marker_help})
endif()
string(FIND "${_onlinekf_code}" "${_onlinekf_close}" _onlinekf_cend)
string(SUBSTRING "${_onlinekf_code}" 1 ${_onlinekf_cend} _onlinekf_code)
string(STRIP "${_onlinekf_code}" _onlinekf_stripped)
if(_onlinekf_stripped STREQUAL "")
  message(FATAL_ERROR "onlinekf: the README example code block is empty. " ${_onlinekf_marker_help})
endif()

# Write through a temporary + COPYONLY so readme_example.cpp is only touched
# (and rebuilt) when the example really changed.
file(WRITE "${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp.tmp"
     "// Extracted from README.md by tests/CMakeLists.txt - do not edit.\n${_onlinekf_code}\n")
configure_file("${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp.tmp"
               "${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp" COPYONLY)

add_executable(readme_example "${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp")
target_link_libraries(readme_example PRIVATE onlinekf::onlinekf onlinekf_warnings)
add_test(NAME readme_example COMMAND readme_example)

# ---------------------------------------------------------------------------
# Downstream consumption of the library (tests/consumer):
#   installed_package_consumer : cmake --install + find_package(onlinekf)
#   subdirectory_consumer      : add_subdirectory(<source dir>)
# Both are driven by tests/consumer/run.cmake (cmake -P).
# ---------------------------------------------------------------------------
set(_onlinekf_consumer_args
  -DONLINEKF_CONSUMER_SOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
  -DONLINEKF_BINARY_DIR=${PROJECT_BINARY_DIR}
  -DONLINEKF_CMAKE_GENERATOR=${CMAKE_GENERATOR}
  -DONLINEKF_CXX_COMPILER=${CMAKE_CXX_COMPILER}
  -DONLINEKF_CONFIG=$<CONFIG>)
if(Eigen3_DIR)
  list(APPEND _onlinekf_consumer_args -DONLINEKF_EIGEN3_DIR=${Eigen3_DIR})
endif()

if(ONLINEKF_INSTALL)
  add_test(NAME installed_package_consumer
    COMMAND "${CMAKE_COMMAND}" ${_onlinekf_consumer_args}
            -DONLINEKF_CONSUMER_MODE=install
            -DONLINEKF_WORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer-install
            -P "${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.cmake")
endif()

add_test(NAME subdirectory_consumer
  COMMAND "${CMAKE_COMMAND}" ${_onlinekf_consumer_args}
          -DONLINEKF_CONSUMER_MODE=subdirectory
          -DONLINEKF_SOURCE_DIR=${PROJECT_SOURCE_DIR}
          -DONLINEKF_WORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer-subdirectory
          -P "${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.cmake")
set_tests_properties(subdirectory_consumer PROPERTIES TIMEOUT 600)
if(TEST installed_package_consumer)
  set_tests_properties(installed_package_consumer PROPERTIES TIMEOUT 600)
endif()
