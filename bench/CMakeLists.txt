# Benchmarks (google benchmark).  Added by the top-level CMakeLists.txt when
# ONLINEKF_BUILD_BENCHMARKS is ON.

find_package(benchmark REQUIRED)

# Portable flags by default; ON adds -march=native (report both).
option(ONLINEKF_BENCH_NATIVE "Compile the benchmarks with -march=native" OFF)

# One executable per bench/bench_*.cpp, named after the file.
file(GLOB ONLINEKF_BENCH_SOURCES CONFIGURE_DEPENDS
     "${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp")
list(SORT ONLINEKF_BENCH_SOURCES)

foreach(_src IN LISTS ONLINEKF_BENCH_SOURCES)
  get_filename_component(_name "${_src}" NAME_WE)
  add_executable(${_name} "${_src}")
  # onlinekf::precompiled where it exists: the bank's kernels then run at
  # the run-time SIMD levels (onlinekf/simd.hpp), as in a pip install.  With
  # -march=native the bench keeps the headers alone (no mixed flags).
  if(TARGET onlinekf::precompiled AND NOT ONLINEKF_BENCH_NATIVE)
    target_link_libraries(${_name} PRIVATE
      benchmark::benchmark_main onlinekf::precompiled onlinekf_warnings)
  else()
    target_link_libraries(${_name} PRIVATE
      benchmark::benchmark_main onlinekf::onlinekf onlinekf_warnings)
  endif()
  if(ONLINEKF_BENCH_NATIVE)
    # GCC 12 reports -W(maybe-)uninitialized inside its own AVX-512 intrinsic
    # headers (reached through Eigen's packet math); keep it a warning there.
    target_compile_options(${_name} PRIVATE -march=native
      $<$<CXX_COMPILER_ID:GNU>:-Wno-error=maybe-uninitialized>
      $<$<CXX_COMPILER_ID:GNU>:-Wno-error=uninitialized>)
  endif()
endforeach()

# paper_regret_table is normally defined by the top-level CMakeLists.txt
# (it needs no google benchmark); define it here only if that did not happen.
if(NOT TARGET paper_regret_table AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/paper_regret_table.cpp")
  add_executable(paper_regret_table "${CMAKE_CURRENT_SOURCE_DIR}/paper_regret_table.cpp")
  target_link_libraries(paper_regret_table PRIVATE onlinekf::onlinekf onlinekf_warnings)
endif()

