// The allocation detectors of the no-malloc tests, included first (before
// Eigen and Catch) by each tests/cpp/nomalloc/test_*.cpp -- each its own
// executable, built with EIGEN_RUNTIME_NO_MALLOC:
//   * Eigen heap allocations: with EIGEN_RUNTIME_NO_MALLOC, Eigen checks
//     every aligned_malloc with eigen_assert(is_malloc_allowed() && "heap
//     allocation is forbidden ...").  eigen_assert is compiled out by NDEBUG
//     (the Release build), so this header supplies its own eigen_assert
//     (Eigen's documented override point): a forbidden-malloc assertion is
//     counted, any other failed Eigen assertion aborts.
//   * everything else on the heap (std::vector growth, std::string, ...):
//     the global operator new / delete are replaced by counting versions.
// Read the counters only outside the hot loops (Catch itself allocates).
#pragma once

#ifndef EIGEN_RUNTIME_NO_MALLOC
#error "the no-malloc tests must be compiled with -DEIGEN_RUNTIME_NO_MALLOC"
#endif

#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>

namespace onlinekf_nomalloc_test {
// Number of heap allocations Eigen attempted while forbidden.
inline std::size_t eigen_forbidden_allocations = 0;
// Number of calls of any global operator new.
inline std::size_t operator_new_calls = 0;

inline void eigen_assert_failed(const char* expr, const char* file, int line) {
  if (std::strstr(expr, "heap allocation is forbidden") != nullptr) {
    ++eigen_forbidden_allocations;  // counted, reported by the test; the allocation proceeds
    return;
  }
  std::fprintf(stderr, "Eigen assertion failed: %s (%s:%d)\n", expr, file, line);
  std::abort();
}
}  // namespace onlinekf_nomalloc_test

#define eigen_assert(x)                                                               \
  do {                                                                                \
    if (!static_cast<bool>(x)) ::onlinekf_nomalloc_test::eigen_assert_failed(#x, __FILE__, __LINE__); \
  } while (false)

// --- counting replacements of the global allocation functions -------------
namespace onlinekf_nomalloc_test {
inline void* counted_malloc(std::size_t n) {
  ++operator_new_calls;
  return std::malloc(n == 0 ? 1 : n);
}
inline void* counted_aligned_malloc(std::size_t n, std::align_val_t al) {
  ++operator_new_calls;
  const std::size_t a = static_cast<std::size_t>(al);
  const std::size_t size = ((n == 0 ? 1 : n) + a - 1) / a * a;  // aligned_alloc wants a multiple of a
  return std::aligned_alloc(a, size);
}
}  // namespace onlinekf_nomalloc_test

void* operator new(std::size_t n) {
  if (void* p = onlinekf_nomalloc_test::counted_malloc(n)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  if (void* p = onlinekf_nomalloc_test::counted_malloc(n)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, const std::nothrow_t&) noexcept { return onlinekf_nomalloc_test::counted_malloc(n); }
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  return onlinekf_nomalloc_test::counted_malloc(n);
}
void* operator new(std::size_t n, std::align_val_t al) {
  if (void* p = onlinekf_nomalloc_test::counted_aligned_malloc(n, al)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n, std::align_val_t al) {
  if (void* p = onlinekf_nomalloc_test::counted_aligned_malloc(n, al)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, std::align_val_t al, const std::nothrow_t&) noexcept {
  return onlinekf_nomalloc_test::counted_aligned_malloc(n, al);
}
void* operator new[](std::size_t n, std::align_val_t al, const std::nothrow_t&) noexcept {
  return onlinekf_nomalloc_test::counted_aligned_malloc(n, al);
}
// GCC inlines these into callers of the (replaced) operator new and then
// reports free() of memory from operator new (-Wmismatched-new-delete): a
// false positive here, where both sides are the replacements above.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
