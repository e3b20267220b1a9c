#!/usr/bin/env bash
# Every test of onlinekf:   bash tests/run_all.sh
#
# The steps, in order.  The C++ builds are the presets of CMakePresets.json,
# so each step can be re-run by hand with the commands below.
#   prerequisites  apt-get installs what is missing (cmake, g++, ninja,
#                  Eigen, Catch2; clang and libFuzzer when fuzzing is on)
#   release        Release build and ctest: unit tests (one executable per
#                  test file), no-malloc tests, README example, consumers
#   asan           the tests of the machinery (tests/cpp/detail), the
#                  predictors and the state files under AddressSanitizer +
#                  UBSan (the asan preset says which files)
#   wheel          one wheel; build/venv with .[test,all] (river, sktime,
#                  pandas, dask, tqdm), installed while the wheel compiles
#   pytest         the whole pytest suite, a real Dask LocalCluster
#                  included; build/venv-system from /usr/bin/python3 (the
#                  PEP 668 install path of the README)
#   fuzz           tests/fuzz/run_fuzz.sh: libFuzzer on the state-file
#                  reader, atheris on the CLI's CSV reader, bounded in time.
#                  It starts in the background when pytest starts (pytest
#                  keeps about one core busy), its output in build/fuzz.log,
#                  printed when it ends; its seconds are those it outlasts
#                  pytest by.
# It stops at the first failure with a non-zero exit status.  The last line
# is a SUMMARY with the total seconds and those of each step.
# Needs CMake 3.21 or newer (presets).
#
# Environment knobs:
#   ONLINEKF_SANITIZERS=0    skip the asan step
#   ONLINEKF_SANITIZE_TESTS  regular expression of the test files (path below
#                            tests/cpp) of the asan step; '' runs all of them
#   ONLINEKF_FUZZ=0          skip the fuzz step (and its clang packages)
#   ONLINEKF_FUZZ_SECONDS    seconds each of the two fuzzers runs (default 20)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

JOBS="$(nproc)"
SANITIZE="${ONLINEKF_SANITIZERS:-1}"
FUZZ="${ONLINEKF_FUZZ:-1}"
VENV=build/venv
SYSTEM_VENV=build/venv-system
WHEELS=build/wheelhouse
PIP=(-m pip --quiet --disable-pip-version-check)
TIMES=""
CURRENT="start"

log() { printf '[run_all] %s\n' "$*"; }
have() { "$@" >/dev/null 2>&1; }
FUZZ_PID=""
on_exit() {
  local status=$?
  # A step failed while the fuzzers ran in the background: stop them.
  [[ -z "$FUZZ_PID" ]] || kill "$FUZZ_PID" 2>/dev/null || true
  [[ $status == 0 ]] || log "SUMMARY: FAILED in step $CURRENT after ${SECONDS}s (${TIMES#, })"
}
trap on_exit EXIT

# step NAME COMMAND...: runs COMMAND as the step NAME and records its seconds.
step() {
  local start=$SECONDS
  CURRENT="$1"
  log "=== $1"
  "${@:2}"
  TIMES="$TIMES, $1 $((SECONDS - start))s"
}

prerequisites() {
  local missing=()
  have cmake --version || missing+=(cmake)
  have c++ --version || have g++ --version || missing+=(g++)
  have ninja --version || missing+=(ninja-build)
  [[ -f /usr/include/eigen3/Eigen/Core ]] || missing+=(libeigen3-dev)
  [[ -f /usr/include/catch2/catch.hpp ]] || missing+=(catch2)
  if [[ "$FUZZ" != 0 ]]; then
    have clang++ --version || missing+=(clang)
    # Debian ships libFuzzer and the sanitizer runtimes apart from clang.
    [[ -f "$(clang++ -print-file-name="libclang_rt.fuzzer-$(uname -m).a" 2>/dev/null)" ]] \
      || missing+=(libclang-rt-14-dev)
  fi
  [[ ${#missing[@]} -gt 0 ]] || return 0
  log "installing ${missing[*]}"
  local sudo=()
  [[ "$(id -u)" == 0 ]] || sudo=(sudo)
  "${sudo[@]}" apt-get update -q
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -q --no-install-recommends "${missing[@]}"
}

release() {
  cmake --preset release
  cmake --build --preset release -j"$JOBS"
  ctest --preset release -j"$JOBS"
}

asan() {
  # ${VAR+...}: pass the knob on whenever it is set, even to ''.
  cmake --preset asan ${ONLINEKF_SANITIZE_TESTS+"-DONLINEKF_TEST_FILTER=$ONLINEKF_SANITIZE_TESTS"}
  cmake --build --preset asan -j"$JOBS"
  ctest --preset asan -j"$JOBS"
}

wheel() {
  # One wheel, compiled once, installed into two fresh virtual environments:
  #  * $VENV, from the python3 first on PATH, with the test and adapter extras
  #    (.[test,all]: river, sktime, pandas, dask): the whole pytest suite;
  #  * build/venv-system, from the distribution's /usr/bin/python3 (where pip
  #    refuses to install system-wide, PEP 668): the README's install path,
  #    python3 -m venv + pip install, then the installed command line.
  rm -rf "$VENV" "$WHEELS" "$SYSTEM_VENV"
  python3 -m venv "$VENV"
  # The dependencies and extras install while the wheel compiles (pip keeps
  # about one core busy, mostly unpacking): their list is read from
  # pyproject.toml, which needs Python >= 3.11 (tomllib); with an older
  # interpreter they install with the wheel afterwards.
  local deps=""
  if "$VENV/bin/python" -c '
import tomllib
project = tomllib.load(open("pyproject.toml", "rb"))["project"]
extras = project["optional-dependencies"]
print("\n".join(project["dependencies"] + extras["test"] + extras["all"]))' > build/requirements.txt 2>/dev/null; then
    "$VENV/bin/python" "${PIP[@]}" install -r build/requirements.txt &
    deps=$!
  fi
  CMAKE_BUILD_PARALLEL_LEVEL="$JOBS" "$VENV/bin/python" "${PIP[@]}" wheel --no-deps --wheel-dir "$WHEELS" .
  [[ -z "$deps" ]] || wait "$deps"
  "$VENV/bin/python" "${PIP[@]}" install "$(echo "$WHEELS"/onlinekf-*.whl)[test,all]"
}

python_tests() {
  local system=/usr/bin/python3 wheel
  wheel="$(echo "$WHEELS"/onlinekf-*.whl)"
  MPLBACKEND=Agg "$VENV/bin/python" -m pytest -q -p no:cacheprovider tests/python

  if [[ ! -x "$system" ]]; then
    log "no $system: the install check with the system interpreter is skipped"
    return 0
  fi
  if ! "$system" -c 'import ensurepip' 2>/dev/null; then
    log "$system has no ensurepip: installing python3-venv, as the README says"
    local sudo=()
    [[ "$(id -u)" == 0 ]] || sudo=(sudo)
    "${sudo[@]}" apt-get update -q
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends python3-venv
  fi
  "$system" -m venv "$SYSTEM_VENV"
  # The wheel fits when both interpreters are the same minor version; else compile again.
  if [[ "$("$system" -c 'import sys; print(sys.version_info[:2])')" == \
        "$("$VENV/bin/python" -c 'import sys; print(sys.version_info[:2])')" ]]; then
    "$SYSTEM_VENV/bin/python" "${PIP[@]}" install "$wheel"
  else
    CMAKE_BUILD_PARALLEL_LEVEL="$JOBS" "$SYSTEM_VENV/bin/python" "${PIP[@]}" install .
  fi
  "$SYSTEM_VENV/bin/onlinekf" --version
  local rows
  rows="$(seq 1 60 | awk '{ print sin($1) }' | "$SYSTEM_VENV/bin/onlinekf" predict - | wc -l)"
  [[ "$rows" == 60 ]] || { log "onlinekf predict in $SYSTEM_VENV wrote $rows rows, expected 60"; return 1; }
  log "system interpreter $("$system" --version 2>&1): venv, pip install and onlinekf predict OK"
}

start_fuzz() {
  log "=== fuzz starts in the background (output: build/fuzz.log)"
  ONLINEKF_FUZZ_SECONDS="${ONLINEKF_FUZZ_SECONDS:-20}" bash tests/fuzz/run_fuzz.sh "$VENV/bin/python" \
    > build/fuzz.log 2>&1 &
  FUZZ_PID=$!
}

finish_fuzz() {
  local status=0
  wait "$FUZZ_PID" || status=$?
  FUZZ_PID=""
  cat build/fuzz.log
  return "$status"
}

step prerequisites prerequisites
step release release
if [[ "$SANITIZE" != 0 ]]; then step asan asan; fi
step wheel wheel
if [[ "$FUZZ" != 0 ]]; then start_fuzz; fi
step pytest python_tests
if [[ "$FUZZ" != 0 ]]; then step fuzz finish_fuzz; fi
log "SUMMARY: OK in ${SECONDS}s (${TIMES#, })"
