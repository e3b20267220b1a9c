#!/usr/bin/env bash
# The test command of onlinekf:   bash tests/run_all.sh
#
# Installs missing build tools (Debian/apt), configures a Release build in
# ${ONLINEKF_BUILD_DIR:-build/ci}, builds it and runs every ctest (Catch2 unit
# tests, no-malloc tests, README example, install/add_subdirectory consumers).
#
# Environment knobs:
#   ONLINEKF_BUILD_DIR       build directory of the main run   (default build/ci)
#   ONLINEKF_SANITIZERS=1    also run an address,undefined Debug build
#                            in ${ONLINEKF_SANITIZE_BUILD_DIR:-build/ci-sanitize}
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT="$(pwd)"

log() { printf '[run_all] %s\n' "$*"; }

STEP="start"
on_exit() {
  local rc=$?
  if [[ $rc -ne 0 ]]; then
    printf '[run_all] SUMMARY: FAILED during "%s" (exit %d) after %ds\n' "$STEP" "$rc" "$SECONDS"
  fi
}
trap on_exit EXIT

if command -v nproc >/dev/null 2>&1; then
  JOBS="$(nproc)"
else
  JOBS="$(getconf _NPROCESSORS_ONLN 2>/dev/null || echo 2)"
fi

# ---------------------------------------------------------------------------
# Prerequisites: cmake, a C++ compiler, make or ninja, Eigen 3.4, Catch2 2.x
# ---------------------------------------------------------------------------
STEP="prerequisites"
have() { "$@" >/dev/null 2>&1; }

missing=()
have cmake --version || missing+=(cmake)
if ! have c++ --version && ! have g++ --version && ! have clang++ --version \
   && [[ -z "${CXX:-}" ]]; then
  missing+=(g++)
fi
have make --version || have ninja --version || missing+=(make)
[[ -f /usr/include/eigen3/Eigen/Core ]] || missing+=(libeigen3-dev)
[[ -f /usr/include/catch2/catch.hpp ]] || missing+=(catch2)

if [[ ${#missing[@]} -gt 0 ]]; then
  log "installing missing packages: ${missing[*]}"
  if ! have apt-get --version; then
    log "apt-get is not available; please install: ${missing[*]}"
    exit 1
  fi
  SUDO=()
  if [[ "$(id -u)" -ne 0 ]]; then
    if have sudo --version; then
      SUDO=(sudo)
    else
      log "not root and sudo is missing; please install: ${missing[*]}"
      exit 1
    fi
  fi
  export DEBIAN_FRONTEND=noninteractive
  "${SUDO[@]}" apt-get update
  "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y --no-install-recommends "${missing[@]}"
fi

# Use Ninja only when make is not there (and the build dir is new).
generator_args_for() {
  local dir="$1"
  if [[ ! -f "$dir/CMakeCache.txt" && -z "${CMAKE_GENERATOR:-}" ]] \
     && ! have make --version && have ninja --version; then
    echo "-GNinja"
  fi
}

log "cmake: $(cmake --version | head -n1)"

# ---------------------------------------------------------------------------
# C++ build + tests (Release)
# ---------------------------------------------------------------------------
BUILD_DIR="${ONLINEKF_BUILD_DIR:-build/ci}"

STEP="configure ($BUILD_DIR)"
log "configuring $BUILD_DIR"
# shellcheck disable=SC2046
cmake -S "$ROOT" -B "$BUILD_DIR" $(generator_args_for "$BUILD_DIR") \
  -DCMAKE_BUILD_TYPE=Release \
  -DONLINEKF_BUILD_TESTS=ON

STEP="build ($BUILD_DIR)"
log "building $BUILD_DIR with $JOBS jobs"
cmake --build "$BUILD_DIR" --parallel "$JOBS"

STEP="ctest ($BUILD_DIR)"
log "running ctest in $BUILD_DIR"
ctest_status=0
(cd "$BUILD_DIR" && ctest --output-on-failure -j2) || ctest_status=$?
if [[ $ctest_status -ne 0 ]]; then
  log "ctest failed in $BUILD_DIR (exit $ctest_status)"
  exit "$ctest_status"
fi
SUMMARY="C++ tests passed ($BUILD_DIR)"

# ---------------------------------------------------------------------------
# Sanitizer build (opt-in, too slow for the default run):
#   ONLINEKF_SANITIZERS=1 bash tests/run_all.sh
# ---------------------------------------------------------------------------
if [[ "${ONLINEKF_SANITIZERS:-0}" == 1 ]]; then
  SAN_DIR="${ONLINEKF_SANITIZE_BUILD_DIR:-build/ci-sanitize}"
  STEP="configure ($SAN_DIR)"
  log "configuring sanitizer build $SAN_DIR"
  # shellcheck disable=SC2046
  cmake -S "$ROOT" -B "$SAN_DIR" $(generator_args_for "$SAN_DIR") \
    -DCMAKE_BUILD_TYPE=Debug \
    -DONLINEKF_BUILD_TESTS=ON \
    -DONLINEKF_SANITIZE=address,undefined
  STEP="build ($SAN_DIR)"
  cmake --build "$SAN_DIR" --parallel "$JOBS"
  STEP="ctest ($SAN_DIR)"
  san_status=0
  # The consumer tests do not use the sanitizer flags; skip them here.
  (cd "$SAN_DIR" \
    && ASAN_OPTIONS="${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}" \
       UBSAN_OPTIONS="${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}" \
       ctest --output-on-failure -j2 -E '_consumer$') || san_status=$?
  if [[ $san_status -ne 0 ]]; then
    log "sanitizer ctest failed in $SAN_DIR (exit $san_status)"
    exit "$san_status"
  fi
  SUMMARY="$SUMMARY; sanitizer tests passed ($SAN_DIR)"
fi

# ---------------------------------------------------------------------------
# Python: build and install the package into a fresh virtual environment
# (`pip install .[test]`, Eigen from cmeel-eigen if no system Eigen), then
# run pytest against the installed package.
# ---------------------------------------------------------------------------
STEP="python package"
PYTHON="${PYTHON:-python3}"
have "$PYTHON" --version || { log "python3 is missing"; exit 1; }
VENV="${ONLINEKF_VENV:-build/venv}"
log "creating a fresh virtual environment in $VENV"
rm -rf "$VENV"
"$PYTHON" -m venv "$VENV"
log "pip install .[test]"
CMAKE_BUILD_PARALLEL_LEVEL="$JOBS" "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "$ROOT[test]"

STEP="pytest"
log "running pytest"
(cd "$ROOT" && MPLBACKEND=Agg "$VENV/bin/python" -m pytest -q -p no:cacheprovider tests/python)
SUMMARY="$SUMMARY; Python tests passed"

STEP="done"
log "SUMMARY: OK - $SUMMARY in ${SECONDS}s"
