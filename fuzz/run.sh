#!/usr/bin/env bash
# Runs every fuzz target (or the ones named) for SECONDS each and prints executions and crashes.
# usage: fuzz/run.sh [SECONDS] [TARGET ...]        (default 60 s, all targets)
# Needs cargo-fuzz (cargo install cargo-fuzz); on a stable toolchain RUSTC_BOOTSTRAP=1 lets it build.
set -uo pipefail
cd "$(dirname "$0")"
seconds=${1:-60}
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo fuzz list 2>/dev/null)
fi
export RUSTC_BOOTSTRAP=${RUSTC_BOOTSTRAP:-1}
printf '%-22s %14s %8s\n' target executions crashes
status=0
for t in "${targets[@]}"; do
  log=$(mktemp)
  cargo fuzz run "$t" -- -max_total_time="$seconds" -print_final_stats=1 >"$log" 2>&1
  rc=$?
  runs=$(grep -oE '^Done [0-9]+ runs' "$log" | grep -oE '[0-9]+' | tail -1)
  [ -z "$runs" ] && runs=$(grep -oE 'stat::number_of_executed_units: *[0-9]+' "$log" | grep -oE '[0-9]+$' | tail -1)
  crashes=$(ls artifacts/"$t"/crash-* artifacts/"$t"/oom-* artifacts/"$t"/timeout-* 2>/dev/null | wc -l)
  printf '%-22s %14s %8s\n' "$t" "${runs:-?}" "$crashes"
  if [ "$rc" -ne 0 ] || [ "$crashes" -ne 0 ]; then
    status=1
    tail -20 "$log" >&2
  fi
  rm -f "$log"
done
exit $status
