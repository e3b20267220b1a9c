#!/usr/bin/env bash
# Bounded fuzzing of the two readers of untrusted files:
#   bash tests/fuzz/run_fuzz.sh [PYTHON]
#
#   fuzz_state_reader  libFuzzer + AddressSanitizer + UBSan on the state-file
#                      reader and every class's restore; built with clang++
#                      by the fuzz preset of CMakePresets.json (build/fuzz)
#   fuzz_csv.py        atheris on the CLI's CSV reader, run by PYTHON
#                      (default python3), in which onlinekf must import;
#                      atheris is pip-installed into it when missing
#
# Both run side by side, each for ONLINEKF_FUZZ_SECONDS (default 45), from the
# seeds in tests/fuzz/corpus_state and tests/fuzz/corpus_csv.  Any crash,
# sanitizer report, uncaught exception, failed check, leak, hang (10 s),
# or, for the state reader, an allocation above 64 MiB is a finding: the
# script exits non-zero and leaves the input in build/fuzz/artifacts/.
# Reproduce one with  build/fuzz/tests/fuzz_state_reader FILE  or
# PYTHON tests/fuzz/fuzz_csv.py FILE.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."

PY="${1:-python3}"
WORK=build/fuzz
FLAGS=(-max_total_time="${ONLINEKF_FUZZ_SECONDS:-45}" -max_len=4096 -timeout=10
       -rss_limit_mb=2048 -print_final_stats=1)
log() { printf '[run_fuzz] %s\n' "$*"; }

if ! { cmake --preset fuzz > /dev/null && cmake --build --preset fuzz -j"$(nproc)"; }; then
  log "building the harness needs clang++ and libFuzzer (Debian: apt-get install clang libclang-rt-14-dev)"
  exit 1
fi
"$PY" -c 'import atheris' 2> /dev/null \
  || "$PY" -m pip install --quiet --disable-pip-version-check atheris

rm -rf "$WORK/artifacts"
mkdir -p "$WORK/artifacts" "$WORK/corpus_state" "$WORK/corpus_csv"
log "fuzzing for ${ONLINEKF_FUZZ_SECONDS:-45}s (logs: $WORK/state.log, $WORK/csv.log)"
ASAN_OPTIONS="detect_leaks=1:strict_string_checks=1:${ASAN_OPTIONS:-}" \
  "$WORK/tests/fuzz_state_reader" "${FLAGS[@]}" -malloc_limit_mb=64 \
  -artifact_prefix="$WORK/artifacts/state-" "$WORK/corpus_state" tests/fuzz/corpus_state \
  > "$WORK/state.log" 2>&1 &
state_pid=$!
"$PY" tests/fuzz/fuzz_csv.py "${FLAGS[@]}" -dict=tests/fuzz/csv.dict \
  -artifact_prefix="$WORK/artifacts/csv-" "$WORK/corpus_csv" tests/fuzz/corpus_csv \
  > "$WORK/csv.log" 2>&1 &
csv_pid=$!

# check NAME PID: waits for one fuzzer; on a finding shows the end of its log.
failed=0
check() {
  local runs
  if wait "$2"; then
    runs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$WORK/$1.log" | tail -n 1)"
    log "$1: no finding in ${runs:-?} runs"
  else
    log "$1: FINDING; the end of $WORK/$1.log:"
    tail -n 40 "$WORK/$1.log"
    failed=1
  fi
}
check state "$state_pid"
check csv "$csv_pid"
[[ $failed == 0 ]] || { ls -l "$WORK/artifacts"; exit 1; }
