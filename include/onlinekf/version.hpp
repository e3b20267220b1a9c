// onlinekf: library version (the single source; CMake and Python read it).
#pragma once

#define ONLINEKF_VERSION_MAJOR 0
#define ONLINEKF_VERSION_MINOR 1
#define ONLINEKF_VERSION_PATCH 0
/// The version as a string literal.
#define ONLINEKF_VERSION_STRING "0.1.0"
