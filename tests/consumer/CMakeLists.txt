# A minimal downstream project, used by the ctests installed_package_consumer
# and subdirectory_consumer (see tests/CMakeLists.txt and run.cmake).
#
#   cmake -S tests/consumer -B b -DCMAKE_PREFIX_PATH=<onlinekf install prefix>
#   cmake -S tests/consumer -B b -DONLINEKF_SOURCE_DIR=<onlinekf source tree>
#   (add -DONLINEKF_CONSUMER_PRECOMPILED=ON to link onlinekf::precompiled)
cmake_minimum_required(VERSION 3.16...3.31)
project(onlinekf_consumer LANGUAGES CXX)

set(ONLINEKF_SOURCE_DIR "" CACHE PATH
    "If set, use add_subdirectory() on this onlinekf source tree instead of find_package()")

if(ONLINEKF_SOURCE_DIR)
  add_subdirectory("${ONLINEKF_SOURCE_DIR}" "${CMAKE_CURRENT_BINARY_DIR}/onlinekf")
  message(STATUS "onlinekf_consumer: using add_subdirectory(${ONLINEKF_SOURCE_DIR})")
else()
  find_package(onlinekf 0.1 CONFIG REQUIRED)
  message(STATUS "onlinekf_consumer: using find_package, onlinekf_DIR=${onlinekf_DIR}")
endif()

if(NOT TARGET onlinekf::onlinekf)
  message(FATAL_ERROR "onlinekf_consumer: target onlinekf::onlinekf is missing")
endif()

# ONLINEKF_CONSUMER_PRECOMPILED: link the installed onlinekf::precompiled
# (the double instantiations, compiled once) instead of the headers alone.
option(ONLINEKF_CONSUMER_PRECOMPILED "Link onlinekf::precompiled" OFF)
add_executable(onlinekf_consumer main.cpp)
if(ONLINEKF_CONSUMER_PRECOMPILED)
  if(NOT TARGET onlinekf::precompiled)
    message(FATAL_ERROR "onlinekf_consumer: target onlinekf::precompiled is missing")
  endif()
  target_link_libraries(onlinekf_consumer PRIVATE onlinekf::precompiled)
else()
  target_link_libraries(onlinekf_consumer PRIVATE onlinekf::onlinekf)
endif()
# $<1:...> keeps multi-config generators from adding a per-config subdirectory.
set_target_properties(onlinekf_consumer PROPERTIES
  RUNTIME_OUTPUT_DIRECTORY "$<1:${CMAKE_CURRENT_BINARY_DIR}/bin>")
