#!/usr/bin/env bash
# Short, bounded fuzzing runs (issue 6):
#   * fuzz_state_reader: libFuzzer + AddressSanitizer + UBSan on the state file
#     reader (include/onlinekf/serialization.hpp), built with clang++;
#   * fuzz_csv.py: atheris (libFuzzer for Python) on the CLI's CSV reader
#     onlinekf.cli.read_observations.
#
# Usage:   bash tests/fuzz/run_fuzz.sh [PYTHON]
#   PYTHON: an interpreter in which `import onlinekf` works (e.g. the venv that
#   tests/run_all.sh creates: build/venv/bin/python); atheris is pip-installed
#   into it when missing.  Also ONLINEKF_FUZZ_PYTHON.  Without one, python3 is
#   used if onlinekf imports there, else the CSV fuzzer fails.
#
# Exits non-zero on any finding (crash, sanitizer report, uncaught exception,
# failed check, leak, timeout, out-of-memory) or when a tool is missing.
# Findings are left in $ONLINEKF_FUZZ_DIR/artifacts/ (state-crash-*,
# csv-crash-*, ...; those of the previous run are removed at the start);
# reproduce one with  <fuzzer> <file>  (python tests/fuzz/fuzz_csv.py <file>).
#
# Installs clang (and the libFuzzer runtime) with apt-get when clang++ cannot
# build a libFuzzer binary, as tests/run_all.sh does for its packages.
#
# Environment knobs:
#   ONLINEKF_FUZZ_SECONDS   seconds of fuzzing per fuzzer      (default 45)
#   ONLINEKF_FUZZ_DIR       build + working corpus directory  (default build/fuzz)
#   ONLINEKF_FUZZ_ONLY      "state" or "csv": run only that fuzzer
#   ONLINEKF_FUZZ_PYTHON    interpreter for fuzz_csv.py (the argument wins)
#   ONLINEKF_FUZZ_CXX       clang++ to use                     (default clang++)
#   ONLINEKF_FUZZ_FLAGS     extra libFuzzer flags for both, e.g. "-seed=1"
#   ONLINEKF_FUZZ_STEP      what to do (default "all"):
#                             deps   print the Debian packages the state
#                                    fuzzer's build still needs (nothing if
#                                    none) and exit: tests/run_all.sh installs
#                                    them with its own in one apt-get call;
#                             build  only build fuzz_state_reader (run by
#                                    tests/run_all.sh beside its other builds);
#                             run    only run, with the fuzz_state_reader
#                                    already built in ONLINEKF_FUZZ_DIR;
#                             all    build, then run.
# The two fuzzers run at the same time (each is single-threaded).
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/../.."
ROOT="$(pwd)"

log() { printf '[run_fuzz] %s\n' "$*"; }
have() { "$@" >/dev/null 2>&1; }

SECONDS_EACH="${ONLINEKF_FUZZ_SECONDS:-45}"
if ! [[ "$SECONDS_EACH" =~ ^[0-9]+$ ]] || [[ "$SECONDS_EACH" -lt 1 ]]; then
  log "ONLINEKF_FUZZ_SECONDS must be a positive integer, got '$SECONDS_EACH'"
  exit 2
fi
WORK="${ONLINEKF_FUZZ_DIR:-build/fuzz}"
ONLY="${ONLINEKF_FUZZ_ONLY:-}"
if [[ -n "$ONLY" && "$ONLY" != state && "$ONLY" != csv ]]; then
  log "ONLINEKF_FUZZ_ONLY must be 'state' or 'csv', got '$ONLY'"
  exit 2
fi
STEP="${ONLINEKF_FUZZ_STEP:-all}"
case "$STEP" in
  deps|build|run|all) ;;
  *) log "ONLINEKF_FUZZ_STEP must be deps, build, run or all, got '$STEP'"; exit 2 ;;
esac
CXX_FUZZ="${ONLINEKF_FUZZ_CXX:-clang++}"
PY="${1:-${ONLINEKF_FUZZ_PYTHON:-}}"
# shellcheck disable=SC2206
EXTRA_FLAGS=(${ONLINEKF_FUZZ_FLAGS:-})
mkdir -p "$WORK/artifacts"
WORK="$(cd "$WORK" && pwd)"
if [[ "$STEP" == run || "$STEP" == all ]]; then
  rm -f "$WORK"/artifacts/state-* "$WORK"/artifacts/csv-*  # findings of an earlier run
fi

# Common libFuzzer flags: bounded time, inputs up to 4 KiB, a 10 s hang is a
# finding, and (state reader) any single allocation above 64 MiB is one too:
# a 4 KiB input has no business allocating that.
COMMON_FLAGS=(-max_total_time="$SECONDS_EACH" -max_len=4096 -timeout=10 -rss_limit_mb=2048
              -print_final_stats=1 "${EXTRA_FLAGS[@]}")

SUMMARY=()
FAILED=0

# Prints "runs exec/s" from a libFuzzer log (its -print_final_stats lines).
stats_of() {
  local runs rate
  runs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$1" | tail -n1)"
  rate="$(sed -n 's/^stat::average_exec_per_sec: *//p' "$1" | tail -n1)"
  echo "${runs:-?} runs, ${rate:-?} exec/s"
}

# ---------------------------------------------------------------------------
# Prerequisites: clang++ able to link -fsanitize=fuzzer
# ---------------------------------------------------------------------------
SUDO=()
apt_install() {
  if ! have apt-get --version; then
    log "apt-get is not available; please install: $*"
    return 1
  fi
  if [[ "$(id -u)" -ne 0 ]]; then
    if have sudo --version; then SUDO=(sudo); else
      log "not root and sudo is missing; please install: $*"
      return 1
    fi
  fi
  local start=$SECONDS
  log "installing with apt-get: $*"
  "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q >/dev/null
  "${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -q --no-install-recommends "$@" >/dev/null
  log "apt-get install took $((SECONDS - start))s"
}

# Whether $CXX_FUZZ links a trivial libFuzzer + ASan + UBSan program.
can_build_fuzzer() {
  have "$CXX_FUZZ" --version || return 1
  local probe="$WORK/probe"
  printf '%s\n' '#include <cstddef>' '#include <cstdint>' \
    'extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t*, std::size_t) { return 0; }' > "$probe.cpp"
  "$CXX_FUZZ" -fsanitize=fuzzer,address,undefined "$probe.cpp" -o "$probe" >/dev/null 2>&1
}

# The Debian packages still missing for the state fuzzer's build: clang and
# (Debian 12 / Ubuntu ship libFuzzer and the sanitizer runtimes apart) the
# runtime package, libclang-rt-N-dev for clang N, or libclang-rt-dev, which
# depends on the one of the default clang, when clang is not there yet.
missing_packages() {
  can_build_fuzzer && return 0
  if ! have "$CXX_FUZZ" --version; then
    [[ "$CXX_FUZZ" == clang++ ]] && echo "clang libclang-rt-dev"
    return 0
  fi
  local major
  major="$("$CXX_FUZZ" --version | sed -n 's/.*clang version \([0-9][0-9]*\).*/\1/p' | head -n1)"
  [[ -n "$major" ]] && echo "libclang-rt-$major-dev"
  return 0
}

if [[ "$STEP" == deps ]]; then
  [[ "$ONLY" == csv ]] || missing_packages
  exit 0
fi

if [[ "$STEP" != run && "$ONLY" != csv ]] && ! can_build_fuzzer; then
  if ! have "$CXX_FUZZ" --version && [[ "$CXX_FUZZ" != clang++ ]]; then
    log "$CXX_FUZZ (ONLINEKF_FUZZ_CXX) not found"
    exit 1
  fi
  pkgs="$(missing_packages)"
  # shellcheck disable=SC2086
  [[ -z "$pkgs" ]] || apt_install $pkgs || exit 1
  if ! can_build_fuzzer; then
    log "$CXX_FUZZ cannot build -fsanitize=fuzzer,address,undefined programs (libFuzzer runtime missing?)"
    exit 1
  fi
fi

# ---------------------------------------------------------------------------
# Build fuzz_state_reader (C++, libFuzzer + ASan + UBSan)
# ---------------------------------------------------------------------------
if [[ "$STEP" != run && "$ONLY" != csv ]]; then
  log "$("$CXX_FUZZ" --version | head -n1)"
  build_start=$SECONDS
  log "building fuzz_state_reader"
  "$CXX_FUZZ" -std=c++17 -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
    -Wall -Wextra -Wpedantic -Werror \
    -I"$ROOT/include" -isystem /usr/include/eigen3 \
    "$ROOT/tests/fuzz/fuzz_state_reader.cpp" -o "$WORK/fuzz_state_reader.tmp"
  mv -f "$WORK/fuzz_state_reader.tmp" "$WORK/fuzz_state_reader"
  log "build of fuzz_state_reader took $((SECONDS - build_start))s"
fi
[[ "$STEP" == build ]] && exit 0

# ---------------------------------------------------------------------------
# Run: fuzz_state_reader (libFuzzer) and fuzz_csv.py (atheris) at the same
# time, each for SECONDS_EACH, logs in $WORK/state.log and $WORK/csv.log.
# ---------------------------------------------------------------------------
state_pid=""
csv_pid=""
if [[ "$ONLY" != csv ]]; then
  if [[ ! -x "$WORK/fuzz_state_reader" ]]; then
    log "$WORK/fuzz_state_reader is not built (ONLINEKF_FUZZ_STEP=build first)"
    exit 1
  fi
  mkdir -p "$WORK/corpus_state"
  log "fuzzing the state reader for ${SECONDS_EACH}s"
  ASAN_OPTIONS="detect_leaks=1:strict_string_checks=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}" \
  UBSAN_OPTIONS="print_stacktrace=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}" \
    "$WORK/fuzz_state_reader" "${COMMON_FLAGS[@]}" -malloc_limit_mb=64 \
      -artifact_prefix="$WORK/artifacts/state-" \
      "$WORK/corpus_state" "$ROOT/tests/fuzz/corpus_state" > "$WORK/state.log" 2>&1 &
  state_pid=$!
fi

if [[ "$ONLY" != state ]]; then
  csv_ready=1
  if [[ -z "$PY" ]]; then
    if have python3 -c 'import onlinekf'; then
      PY=python3
    else
      log "no Python with onlinekf: pass one, e.g. bash tests/fuzz/run_fuzz.sh build/venv/bin/python"
      csv_ready=0
    fi
  fi
  if [[ $csv_ready == 1 ]] && ! have "$PY" -c 'import onlinekf.cli'; then
    log "$PY cannot import onlinekf.cli (install the package into it first: $PY -m pip install .)"
    csv_ready=0
  fi
  if [[ $csv_ready == 1 ]] && ! have "$PY" -c 'import atheris'; then
    pip_start=$SECONDS
    log "installing atheris into $PY"
    if "$PY" -m pip install --quiet --disable-pip-version-check atheris; then
      log "pip install atheris took $((SECONDS - pip_start))s"
    else
      log "pip install atheris failed (without a wheel for this Python it needs clang and libFuzzer)"
      csv_ready=0
    fi
  fi
  if [[ $csv_ready == 1 ]]; then
    mkdir -p "$WORK/corpus_csv"
    log "fuzzing read_observations for ${SECONDS_EACH}s ($("$PY" --version 2>&1))"
    "$PY" "$ROOT/tests/fuzz/fuzz_csv.py" "${COMMON_FLAGS[@]}" -dict="$ROOT/tests/fuzz/csv.dict" \
      -artifact_prefix="$WORK/artifacts/csv-" \
      "$WORK/corpus_csv" "$ROOT/tests/fuzz/corpus_csv" > "$WORK/csv.log" 2>&1 &
    csv_pid=$!
  else
    SUMMARY+=("CSV reader: NOT RUN (see above)")
    FAILED=1
  fi
fi

# Waits for one fuzzer; on a finding prints the end of its log.
collect() {
  local what="$1" pid="$2" logfile="$3" rc=0
  wait "$pid" || rc=$?
  if [[ $rc -ne 0 ]]; then
    log "$what FOUND A PROBLEM (exit $rc); last lines of $logfile:"
    tail -n 60 "$logfile"
    SUMMARY+=("$what: FINDING (exit $rc)")
    FAILED=1
  else
    SUMMARY+=("$what: $(stats_of "$logfile"), no finding")
  fi
}
[[ -z "$state_pid" ]] || collect "state reader" "$state_pid" "$WORK/state.log"
[[ -z "$csv_pid" ]] || collect "CSV reader" "$csv_pid" "$WORK/csv.log"

for line in "${SUMMARY[@]}"; do log "$line"; done
if [[ $FAILED -ne 0 ]]; then
  log "SUMMARY: FAILED after ${SECONDS}s; findings in $WORK/artifacts/:"
  ls -l "$WORK/artifacts/" || true
  exit 1
fi
log "SUMMARY: OK, no finding in ${SECONDS}s"
