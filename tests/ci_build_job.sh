#!/usr/bin/env bash
# One of the builds of tests/run_all.sh:   bash tests/ci_build_job.sh NAME
#
#   release   the Release build in ${ONLINEKF_BUILD_DIR:-build/ci} (all targets)
#   sanitize  onlinekf_tests + onlinekf_nomalloc_tests of the ASan + UBSan
#             build in ${ONLINEKF_SANITIZE_BUILD_DIR:-build/ci-sanitize}
#   fuzz      fuzz_state_reader in ${ONLINEKF_FUZZ_DIR:-build/fuzz}
#   python    a fresh venv ${ONLINEKF_VENV:-build/venv} and pip install .[test]
#
# The build directories must be configured already (tests/run_all.sh does
# it).  With ONLINEKF_BUILD_WITH_MAKE=1 -- set by the recipes of the makefile
# that tests/run_all.sh generates only when every build directory is a
# Makefile build -- a build runs make directly, without -j, so that it takes
# its compiler slots from that makefile's jobserver; otherwise it runs
# `cmake --build --parallel ${ONLINEKF_JOBS:-2}`.  The pip build knows no
# jobserver: it compiles ${ONLINEKF_PYTHON_BUILD_JOBS:-$ONLINEKF_JOBS} files at
# a time, one more than its slot while the other builds still run (it is
# usually the last build to finish, and then it has the machine to itself).
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT="$(pwd)"
NAME="${1:-}"
JOBS="${ONLINEKF_JOBS:-2}"
start=$SECONDS
log() { printf '[run_all] %s\n' "$*"; }

# Builds targets "$@" of build directory $dir (see ONLINEKF_BUILD_WITH_MAKE).
build_dir() {
  local dir="$1"
  shift
  if [[ "${ONLINEKF_BUILD_WITH_MAKE:-0}" == 1 ]]; then
    "${MAKE:-make}" --no-print-directory -C "$dir" "$@"
  else
    cmake --build "$dir" --parallel "$JOBS" --target "$@"
  fi
}

case "$NAME" in
  release)
    build_dir "${ONLINEKF_BUILD_DIR:-build/ci}" all
    ;;
  sanitize)
    build_dir "${ONLINEKF_SANITIZE_BUILD_DIR:-build/ci-sanitize}" onlinekf_tests onlinekf_nomalloc_tests
    ;;
  fuzz)
    ONLINEKF_FUZZ_STEP=build bash "$ROOT/tests/fuzz/run_fuzz.sh"
    ;;
  python)
    venv="${ONLINEKF_VENV:-build/venv}"
    python="${PYTHON:-python3}"
    log "creating a fresh virtual environment in $venv"
    rm -rf "$venv"
    "$python" -m venv "$venv"
    log "pip install .[test]"
    CMAKE_BUILD_PARALLEL_LEVEL="${ONLINEKF_PYTHON_BUILD_JOBS:-$JOBS}" "$venv/bin/python" -m pip install \
      --quiet --disable-pip-version-check "$ROOT[test]"
    ;;
  *)
    log "ci_build_job.sh: unknown build '$NAME' (release, sanitize, fuzz or python)"
    exit 2
    ;;
esac
log "build '$NAME' took $((SECONDS - start))s"
