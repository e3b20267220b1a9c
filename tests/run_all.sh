#!/usr/bin/env bash
# The test command of onlinekf:   bash tests/run_all.sh
#
# Installs missing build tools (Debian/apt), then builds, side by side on the
# machine's cores (see "Builds" below):
#   * a Release build in ${ONLINEKF_BUILD_DIR:-build/ci}: Catch2 unit tests,
#     no-malloc tests, README example, paper_regret_table;
#   * the unit tests of the kernels, predictors and state files under
#     AddressSanitizer + UBSan;
#   * the libFuzzer harness of the state-file reader;
#   * the Python package, pip-installed into a fresh venv;
# then runs every Release ctest (with the install/add_subdirectory
# consumers), the sanitizer tests, pytest, and a short bounded fuzzing run.
#
# Environment knobs:
#   ONLINEKF_BUILD_DIR       build directory of the main run   (default build/ci)
#   ONLINEKF_SANITIZERS=0    skip the run of the C++ unit tests under
#                            AddressSanitizer + UBSan (on by default), built in
#                            ${ONLINEKF_SANITIZE_BUILD_DIR:-build/ci-sanitize}
#   ONLINEKF_SANITIZE_TESTS  regular expression of the test files of that run
#                            (default: the files that exercise raw-pointer
#                            kernels, untrusted input and the state files; ''
#                            for all of them -- about 3x the build time)
#   ONLINEKF_SANITIZE_TEST_SPEC  Catch2 test spec of that run
#                            (default '~[slow]': all but the slow ones)
#   ONLINEKF_FUZZ=0          skip the bounded fuzzing run (tests/fuzz/run_fuzz.sh,
#                            ONLINEKF_FUZZ_SECONDS per fuzzer, default 20 here)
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
# clang and libFuzzer for the fuzzing run, in the same apt-get call.
if [[ "${ONLINEKF_FUZZ:-1}" != 0 ]]; then
  # shellcheck disable=SC2207
  missing+=($(ONLINEKF_FUZZ_STEP=deps bash "$ROOT/tests/fuzz/run_fuzz.sh"))
fi

if [[ ${#missing[@]} -gt 0 ]]; then
  log "installing missing packages: ${missing[*]}"
  if ! have apt-get --version; then
    log "apt-get is not available; please install: ${missing[*]} (clang and libclang-rt are only for the fuzzing run, which ONLINEKF_FUZZ=0 skips)"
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
# Configure
# ---------------------------------------------------------------------------
BUILD_DIR="${ONLINEKF_BUILD_DIR:-build/ci}"
SANITIZE="${ONLINEKF_SANITIZERS:-1}"
FUZZ="${ONLINEKF_FUZZ:-1}"
SAN_DIR="${ONLINEKF_SANITIZE_BUILD_DIR:-build/ci-sanitize}"
SAN_SPEC="${ONLINEKF_SANITIZE_TEST_SPEC-~[slow]}"
SAN_TESTS="${ONLINEKF_SANITIZE_TESTS-test_(rls_kernels|online_predictor|section6|serialization|persistence)\.cpp\$}"
PYTHON="${PYTHON:-python3}"
VENV="${ONLINEKF_VENV:-build/venv}"
FUZZ_DIR="${ONLINEKF_FUZZ_DIR:-build/fuzz}"
have "$PYTHON" --version || { log "python3 is missing"; exit 1; }

STEP="configure ($BUILD_DIR)"
log "configuring $BUILD_DIR"
# shellcheck disable=SC2046
cmake -S "$ROOT" -B "$BUILD_DIR" $(generator_args_for "$BUILD_DIR") \
  -DCMAKE_BUILD_TYPE=Release \
  -DONLINEKF_BUILD_TESTS=ON

# Sanitizer build (on by default; ONLINEKF_SANITIZERS=0 skips it): the Catch2
# unit tests and the no-malloc tests built with -fsanitize=address,undefined
# -fno-sanitize-recover=all, so that any report fails the test.
#
# Kept cheap for a 2-core CI machine:
#   * -O1 -g1 rather than -O0: Eigen at -O0 runs many times slower and
#     compiles only ~30 % faster.  No NDEBUG, so Eigen's own asserts (index
#     and size checks) are on, and -D_GLIBCXX_ASSERTIONS checks std::vector
#     indexing;
#   * only the two unit test executables are built: no README example, no
#     consumer projects, no examples, no install rules;
#   * the test files form one translation unit (ONLINEKF_TEST_UNITY_BATCH_SIZE
#     = 0), which instantiates the library once instead of once per group;
#   * test cases tagged [slow] (large statistical runs) are left out;
#   * by default only the test files of the code that handles raw pointers,
#     untrusted input and state files: the rank-one kernels
#     (test_rls_kernels), the predictors' core and all three predictors
#     (test_online_predictor, test_section6), the state files
#     (test_serialization, test_persistence), plus the no-malloc tests.  The
#     whole set triples the build (~20 CPU-minutes at -O1 with ASan), which
#     does not fit CI's 20-minute budget next to the Release build; the
#     randomized property tests and the explicit instantiations run in the
#     Release build only.  ONLINEKF_SANITIZE_TESTS='' runs everything.
if [[ "$SANITIZE" != 0 ]]; then
  STEP="configure ($SAN_DIR)"
  log "configuring sanitizer build $SAN_DIR (test spec '${SAN_SPEC}')"
  # shellcheck disable=SC2046
  cmake -S "$ROOT" -B "$SAN_DIR" $(generator_args_for "$SAN_DIR") \
    -DCMAKE_BUILD_TYPE=Debug \
    "-DCMAKE_CXX_FLAGS_DEBUG=-O1 -g1 -D_GLIBCXX_ASSERTIONS" \
    -DONLINEKF_BUILD_TESTS=ON \
    -DONLINEKF_BUILD_EXAMPLES=OFF \
    -DONLINEKF_INSTALL=OFF \
    -DONLINEKF_SANITIZE=address,undefined \
    -DONLINEKF_TEST_UNITY_BATCH_SIZE=0 \
    "-DONLINEKF_TEST_FILTER=${SAN_TESTS}" \
    "-DONLINEKF_TEST_SPEC=${SAN_SPEC}"
fi

# ---------------------------------------------------------------------------
# Builds.  The four builds are independent, and each of them is mostly one or
# two large translation units (Eigen-heavy unity batches) that take minutes
# apiece, so building them one after the other leaves a core idle for much
# of the time.  With make, they run as the recipes of one generated makefile
# (build/ci-jobs.mk) under a single GNU make jobserver of $JOBS slots: at
# most $JOBS compilers at once (memory: a unity batch takes up to ~5 GB),
# and a slot freed by one build is taken by another.  Each line of output is
# prefixed with the build it belongs to.  Without make (Ninja only, or
# CMAKE_GENERATOR set), they run one after the other.
#
#   release   cmake build of $BUILD_DIR (all targets)
#   sanitize  onlinekf_tests + onlinekf_nomalloc_tests of $SAN_DIR
#   fuzz      fuzz_state_reader (tests/fuzz/run_fuzz.sh, ONLINEKF_FUZZ_STEP=build)
#   python    fresh venv $VENV + pip install .[test] (Eigen from cmeel-eigen
#             if no system Eigen); its build knows no jobserver and runs
#             $JOBS compilers
# ---------------------------------------------------------------------------
STEP="builds"
build_start=$SECONDS
JOB_NAMES=(release)
[[ "$SANITIZE" == 0 ]] || JOB_NAMES+=(sanitize)
[[ "$FUZZ" == 0 ]] || JOB_NAMES+=(fuzz)
JOB_NAMES+=(python)
# What tests/ci_build_job.sh reads.
export ONLINEKF_BUILD_DIR="$BUILD_DIR" ONLINEKF_SANITIZE_BUILD_DIR="$SAN_DIR" ONLINEKF_VENV="$VENV" \
       ONLINEKF_FUZZ_DIR="$FUZZ_DIR" PYTHON ONLINEKF_JOBS="$JOBS"

is_make_dir() { grep -q '^CMAKE_GENERATOR:INTERNAL=Unix Makefiles$' "$1/CMakeCache.txt" 2>/dev/null; }
share_jobserver=1
have make --version || share_jobserver=0
is_make_dir "$BUILD_DIR" || share_jobserver=0
if [[ "$SANITIZE" != 0 ]] && ! is_make_dir "$SAN_DIR"; then share_jobserver=0; fi

if [[ $share_jobserver == 1 ]]; then
  mk="build/ci-jobs.mk"
  mkdir -p build
  {
    echo "# Generated by tests/run_all.sh: its builds under one jobserver."
    echo "SHELL := /bin/bash"
    echo ".SHELLFLAGS := -o pipefail -c"
    echo ".PHONY: all ${JOB_NAMES[*]}"
    echo "all: ${JOB_NAMES[*]}"
    for name in "${JOB_NAMES[@]}"; do
      # "+": the recipe shares the jobserver with the make it runs.
      printf '%s:\n\t+@ONLINEKF_BUILD_WITH_MAKE=1 bash %q %s 2>&1 | sed -u "s/^/[%s] /"\n' \
        "$name" "$ROOT/tests/ci_build_job.sh" "$name" "$name"
    done
  } > "$mk"
  log "building ${JOB_NAMES[*]} side by side ($JOBS jobserver slots, $mk)"
  make --no-print-directory -j"$JOBS" -f "$mk" all
else
  for name in "${JOB_NAMES[@]}"; do
    STEP="build: $name"
    log "building $name"
    bash "$ROOT/tests/ci_build_job.sh" "$name"
  done
fi
log "builds took $((SECONDS - build_start))s"

# ---------------------------------------------------------------------------
# Release ctest: unit tests, no-malloc tests, README example, consumers.
# ---------------------------------------------------------------------------
STEP="ctest ($BUILD_DIR)"
log "running ctest in $BUILD_DIR"
ctest_status=0
(cd "$BUILD_DIR" && ctest --output-on-failure -j"$JOBS") || ctest_status=$?
if [[ $ctest_status -ne 0 ]]; then
  log "ctest failed in $BUILD_DIR (exit $ctest_status)"
  exit "$ctest_status"
fi
SUMMARY="C++ tests passed ($BUILD_DIR)"

# ---------------------------------------------------------------------------
# Sanitizer ctest
# ---------------------------------------------------------------------------
if [[ "$SANITIZE" != 0 ]]; then
  STEP="ctest ($SAN_DIR)"
  log "running the unit tests under AddressSanitizer + UBSan"
  san_status=0
  # halt_on_error / abort_on_error: stop at the first report (with
  # -fno-sanitize-recover=all UBSan aborts anyway); the user's own
  # ASAN_OPTIONS / UBSAN_OPTIONS are kept and come after ours.
  (cd "$SAN_DIR" \
    && ASAN_OPTIONS="halt_on_error=1:abort_on_error=1:detect_leaks=1:detect_stack_use_after_return=1:strict_string_checks=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}" \
       UBSAN_OPTIONS="halt_on_error=1:abort_on_error=1:print_stacktrace=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}" \
       ctest --output-on-failure -j"$JOBS" -L unit) || san_status=$?
  if [[ $san_status -ne 0 ]]; then
    log "sanitizer ctest failed in $SAN_DIR (exit $san_status)"
    exit "$san_status"
  fi
  SUMMARY="$SUMMARY; sanitizer tests passed ($SAN_DIR)"
fi

# ---------------------------------------------------------------------------
# pytest against the package installed in the fresh venv
# ---------------------------------------------------------------------------
STEP="pytest"
log "running pytest"
(cd "$ROOT" && MPLBACKEND=Agg "$VENV/bin/python" -m pytest -q -p no:cacheprovider tests/python)
SUMMARY="$SUMMARY; Python tests passed"

# ---------------------------------------------------------------------------
# Fuzzing (ONLINEKF_FUZZ=0 skips it): libFuzzer on the state-file reader and
# every class's restore, atheris on the CLI's CSV reader, side by side, each
# for ONLINEKF_FUZZ_SECONDS (20 s here) from the committed seeds; any crash,
# sanitizer report or unexpected exception fails the run.
# ---------------------------------------------------------------------------
if [[ "$FUZZ" != 0 ]]; then
  STEP="fuzz"
  fuzz_start=$SECONDS
  ONLINEKF_FUZZ_STEP=run ONLINEKF_FUZZ_SECONDS="${ONLINEKF_FUZZ_SECONDS:-20}" \
    bash "$ROOT/tests/fuzz/run_fuzz.sh" "$VENV/bin/python"
  SUMMARY="$SUMMARY; fuzzers found nothing ($((SECONDS - fuzz_start))s)"
fi

STEP="done"
log "SUMMARY: OK - $SUMMARY in ${SECONDS}s"
