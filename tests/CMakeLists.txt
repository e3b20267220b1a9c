# C++ tests of onlinekf.  Added by the top-level CMakeLists.txt when
# ONLINEKF_BUILD_TESTS is ON.
#
#   cpp/test_*.cpp, cpp/detail/test_*.cpp, cpp/nomalloc/test_*.cpp
#       one Catch2 executable per file, named after the file; the target
#       onlinekf_tests builds them all, ctest -L unit runs them
#   readme_example                       the C++ example of README.md, run
#   installed_package_consumer,
#   subdirectory_consumer                the library used by another project
#   fuzz_state_reader                    libFuzzer harness (ONLINEKF_BUILD_FUZZERS)

find_package(Catch2 2 REQUIRED)
include(Catch)

# ---------------------------------------------------------------------------
# Unit tests.  ONLINEKF_TEST_FILTER (a regular expression on the path below
# tests/cpp, e.g. "detail/|predictor") builds only the matching files;
# ONLINEKF_TEST_SPEC (a Catch2 test spec, e.g. "~[slow]") registers only the
# matching test cases.  Both serve the sanitizer preset (CMakePresets.json).
# ---------------------------------------------------------------------------
file(GLOB ONLINEKF_TEST_SOURCES CONFIGURE_DEPENDS RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}/cpp"
     "${CMAKE_CURRENT_SOURCE_DIR}/cpp/test_*.cpp"
     "${CMAKE_CURRENT_SOURCE_DIR}/cpp/detail/test_*.cpp"
     "${CMAKE_CURRENT_SOURCE_DIR}/cpp/nomalloc/test_*.cpp")
list(SORT ONLINEKF_TEST_SOURCES)
if(ONLINEKF_TEST_FILTER)
  list(FILTER ONLINEKF_TEST_SOURCES INCLUDE REGEX "${ONLINEKF_TEST_FILTER}")
  message(STATUS "onlinekf: test files matching '${ONLINEKF_TEST_FILTER}': ${ONLINEKF_TEST_SOURCES}")
endif()
if(NOT ONLINEKF_TEST_SOURCES)
  message(WARNING "onlinekf: no test file in tests/cpp matches '${ONLINEKF_TEST_FILTER}'")
endif()

set(_onlinekf_spec_args "")
if(ONLINEKF_TEST_SPEC)
  set(_onlinekf_spec_args TEST_SPEC "${ONLINEKF_TEST_SPEC}")
endif()

# ONLINEKF_TEST_PRECOMPILED (ON by default): the test executables link
# onlinekf::precompiled, so the double instantiations of the models and the
# predictors are compiled once (src/) instead of once per test file (with the
# same flags, sanitizers included).  OFF tests the header-only library alone;
# the no-malloc tests, the README example and the consumers always use the
# headers alone.
option(ONLINEKF_TEST_PRECOMPILED "Link the C++ tests against onlinekf::precompiled" ON)
if(ONLINEKF_TEST_PRECOMPILED AND TARGET onlinekf::precompiled)
  set(ONLINEKF_TEST_LIBRARY onlinekf::precompiled)
else()
  set(ONLINEKF_TEST_LIBRARY onlinekf::onlinekf)
endif()

# The tests' references that use Eigen's heaviest decompositions
# (cpp/reference.hpp), compiled once for all the test files (with the same
# flags: under AddressSanitizer Eigen's aligned_malloc changes, so every
# file of an executable must be compiled with it).
add_library(onlinekf_test_reference STATIC EXCLUDE_FROM_ALL cpp/reference.cpp)
target_link_libraries(onlinekf_test_reference PUBLIC onlinekf::onlinekf PRIVATE onlinekf_warnings)

# The unit tests and their references compile at -O2 in a Release build:
# their own speed does not need -O3, and -O2 compiles about 13 % faster
# (g++ 12, user CPU: test_kalman_filter.cpp 37.0 -> 32.2 s, nomalloc 37.1 ->
# 32.4 s).  What users compile stays at the build type's -O3: the library
# onlinekf::precompiled, the README example and the install and
# add_subdirectory consumers (the headers under -O3 -Werror).
set(_onlinekf_test_opt $<$<AND:$<CONFIG:Release>,$<CXX_COMPILER_ID:GNU,Clang>>:-O2>)
target_compile_options(onlinekf_test_reference PRIVATE ${_onlinekf_test_opt})

add_custom_target(onlinekf_tests)
foreach(_onlinekf_src IN LISTS ONLINEKF_TEST_SOURCES)
  get_filename_component(_onlinekf_name "${_onlinekf_src}" NAME_WE)
  add_executable(${_onlinekf_name} "cpp/${_onlinekf_src}")
  # The no-malloc tests call Eigen::internal::set_is_malloc_allowed(false):
  # compiled with EIGEN_RUNTIME_NO_MALLOC (and their own eigen_assert), they
  # use the headers alone -- linking code compiled without those settings
  # would give Eigen's inline functions two definitions (an ODR violation).
  if(_onlinekf_src MATCHES "^nomalloc/")
    target_link_libraries(${_onlinekf_name} PRIVATE Catch2::Catch2WithMain onlinekf::onlinekf onlinekf_warnings)
    target_compile_definitions(${_onlinekf_name} PRIVATE EIGEN_RUNTIME_NO_MALLOC)
  else()
    target_link_libraries(${_onlinekf_name} PRIVATE
      Catch2::Catch2WithMain ${ONLINEKF_TEST_LIBRARY} onlinekf_test_reference onlinekf_warnings)
  endif()
  target_compile_options(${_onlinekf_name} PRIVATE ${_onlinekf_test_opt})
  add_dependencies(onlinekf_tests ${_onlinekf_name})
  # ctest names are "<executable>/<test case>" (ctest -R '^test_regret/'),
  # labelled "unit".  A Catch2 2.x test whose name cannot be passed back as a
  # filter (e.g. it contains ';') would silently run nothing and pass; the
  # FAIL_REGULAR_EXPRESSION makes that a failure.
  catch_discover_tests(${_onlinekf_name} ${_onlinekf_spec_args}
    TEST_PREFIX "${_onlinekf_name}/"
    PROPERTIES FAIL_REGULAR_EXPRESSION "No test cases matched" LABELS unit)
endforeach()

# ---------------------------------------------------------------------------
# libFuzzer harness of the state-file reader (clang only; the fuzz preset of
# CMakePresets.json, run by tests/fuzz/run_fuzz.sh).  The test
# fuzz_state_reader_seeds (label "fuzz") runs it once over the seed corpus.
# ---------------------------------------------------------------------------
option(ONLINEKF_BUILD_FUZZERS "Build the libFuzzer harness tests/fuzz/fuzz_state_reader (needs clang)" OFF)
if(ONLINEKF_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "onlinekf: ONLINEKF_BUILD_FUZZERS needs clang (libFuzzer), not "
                        "${CMAKE_CXX_COMPILER_ID}: configure with -DCMAKE_CXX_COMPILER=clang++ "
                        "or use `cmake --preset fuzz`")
  endif()
  set(_onlinekf_fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
  add_executable(fuzz_state_reader fuzz/fuzz_state_reader.cpp)
  target_compile_options(fuzz_state_reader PRIVATE ${_onlinekf_fuzz_flags})
  target_link_options(fuzz_state_reader PRIVATE ${_onlinekf_fuzz_flags})
  target_link_libraries(fuzz_state_reader PRIVATE onlinekf::onlinekf onlinekf_warnings)
  add_test(NAME fuzz_state_reader_seeds
           COMMAND fuzz_state_reader -runs=0 "${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus_state")
  set_tests_properties(fuzz_state_reader_seeds PROPERTIES LABELS fuzz)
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
# With the precompiled library when there is one (the README's fast path);
# header-only compiles of the umbrella header are the subdirectory consumer's
# and bench/compile_time.sh's.
target_link_libraries(readme_example PRIVATE ${ONLINEKF_TEST_LIBRARY} onlinekf_warnings)
add_test(NAME readme_example COMMAND readme_example)

# ---------------------------------------------------------------------------
# paper_regret_table (bench/, defined by the top-level CMakeLists.txt with the
# examples or the benchmarks): a small run must print the table that the
# Python package's monte_carlo() prints for the same seed
# (tests/bench/paper_regret_table_check.cmake).
# ---------------------------------------------------------------------------
if(ONLINEKF_BUILD_EXAMPLES OR ONLINEKF_BUILD_BENCHMARKS)
  add_test(NAME paper_regret_table_matches_python
    COMMAND "${CMAKE_COMMAND}" "-DPROGRAM=$<TARGET_FILE:paper_regret_table>"
            "-DEXPECTED=${CMAKE_CURRENT_SOURCE_DIR}/bench/paper_regret_table_small.txt"
            -P "${CMAKE_CURRENT_SOURCE_DIR}/bench/paper_regret_table_check.cmake")
endif()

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
            -DONLINEKF_CONSUMER_PRECOMPILED=$<BOOL:$<TARGET_EXISTS:onlinekf_precompiled>>
            -DONLINEKF_WORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer-install
            -P "${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.cmake")
endif()

add_test(NAME subdirectory_consumer
  COMMAND "${CMAKE_COMMAND}" ${_onlinekf_consumer_args}
          -DONLINEKF_CONSUMER_MODE=subdirectory
          -DONLINEKF_SOURCE_DIR=${PROJECT_SOURCE_DIR}
          -DONLINEKF_WORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer-subdirectory
          -P "${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.cmake")
# COST: the subdirectory consumer compiles the headers alone (about 35 s);
# ctest starts the costliest tests first, so it runs beside the unit tests
# instead of last and alone.
set_tests_properties(subdirectory_consumer PROPERTIES TIMEOUT 600 COST 1000)
if(TEST installed_package_consumer)
  set_tests_properties(installed_package_consumer PROPERTIES TIMEOUT 600)
endif()
