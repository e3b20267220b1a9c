// onlinekf: error reporting.
//
// Every check that guards user input is always compiled in (never an assert).
// Failures go through one cold, non-inlined helper per exception type so that
// the hot paths that contain checks stay small.
#pragma once

#include <stdexcept>
#include <string>

namespace onlinekf {

/// Why solve_dare() refused or failed; see DareError::reason().
enum class DareFailure {
  InvalidArgument,     ///< shapes inconsistent, or a non-finite entry
  RNotPositiveDefinite,///< R is not symmetric positive definite
  QNotPositiveSemidefinite, ///< Q is not symmetric positive semidefinite
  NotStabilizable,     ///< (A, B) has an uncontrollable mode with |lambda| >= 1
  NotDetectable,       ///< (A, Q) has an unobservable mode with |lambda| >= 1
  NoStabilizingSolution///< the iteration did not converge to a stabilizing X
};

/// Thrown by solve_dare() when a precondition fails or no stabilizing solution
/// is found.  It is a std::domain_error, so Python sees a ValueError; reason()
/// tells which precondition failed.
class DareError : public std::domain_error {
 public:
  /// Builds the error from its reason and a human-readable message.
  DareError(DareFailure reason, const std::string& what)
      : std::domain_error(what), reason_(reason) {}
  /// Which precondition failed.
  DareFailure reason() const noexcept { return reason_; }

 private:
  DareFailure reason_;
};

namespace detail {

/// Throws std::invalid_argument(what).  Cold and out of line on purpose.
[[noreturn]] [[gnu::cold]] [[gnu::noinline]] inline void throw_invalid_argument(const std::string& what) {
  throw std::invalid_argument(what);
}

/// Throws std::domain_error(what).  Cold and out of line on purpose.
[[noreturn]] [[gnu::cold]] [[gnu::noinline]] inline void throw_domain_error(const std::string& what) {
  throw std::domain_error(what);
}

/// Throws DareError(reason, what).  Cold and out of line on purpose.
[[noreturn]] [[gnu::cold]] [[gnu::noinline]] inline void throw_dare_error(DareFailure reason,
                                                                          const std::string& what) {
  throw DareError(reason, what);
}

/// "rows x cols" for error messages.
inline std::string shape_string(long rows, long cols) {
  return std::to_string(rows) + "x" + std::to_string(cols);
}

}  // namespace detail
}  // namespace onlinekf
