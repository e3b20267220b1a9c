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
  target_link_libraries(${_name} PRIVATE
    benchmark::benchmark_main onlinekf::onlinekf onlinekf_warnings)
  if(ONLINEKF_BENCH_NATIVE)
    target_compile_options(${_name} PRIVATE -march=native)
  endif()
endforeach()

# paper_regret_table is normally defined by the top-level CMakeLists.txt
# (it needs no google benchmark); define it here only if that did not happen.
if(NOT TARGET paper_regret_table AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/paper_regret_table.cpp")
  add_executable(paper_regret_table "${CMAKE_CURRENT_SOURCE_DIR}/paper_regret_table.cpp")
  target_link_libraries(paper_regret_table PRIVATE onlinekf::onlinekf onlinekf_warnings)
endif()

# Likewise long_run_accuracy.
if(NOT TARGET long_run_accuracy AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/long_run_accuracy.cpp")
  add_executable(long_run_accuracy "${CMAKE_CURRENT_SOURCE_DIR}/long_run_accuracy.cpp")
  target_link_libraries(long_run_accuracy PRIVATE onlinekf::onlinekf onlinekf_warnings)
endif()
