#!/usr/bin/env bash
# The runs behind docs/results.md's figures for the calibrated navigator: every scenario and
# seed, with the install errors on and with perfect knowledge beside them, each run reported on its
# own. About four hours on two cores (a set at a time, its runs on JOBS threads).
#
#   tools/goal_runs.sh OUT [JOBS]
#
# The binary is target/release/orchard-nav unless ORCHARD_NAV_BIN names another. Each set goes into
# OUT/<set>/ (report.md, report.json and a folder per run); a set already there is skipped, so an
# interrupted sweep goes on where it stopped.
set -euo pipefail
out=${1:?usage: tools/goal_runs.sh OUT [JOBS]}
jobs=${2:-2}
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${ORCHARD_NAV_BIN:-$here/target/release/orchard-nav}
scen=$here/fixtures/scenarios
cfg=$here/fixtures/configs
[ -x "$bin" ] || { echo "no binary at $bin: cargo build --release first" >&2; exit 2; }
mkdir -p "$out"

# run SET [experiment arguments...]
run() {
    local set=$1; shift
    if [ -f "$out/$set/report.json" ]; then echo "$set: done before, skipped"; return; fi
    echo "$set: $*"
    local t0=$SECONDS
    "$bin" "$@" --jobs "$jobs" --out "$out/$set.partial" > "$out/$set.log" 2>&1 \
        || { echo "$set: FAILED (see $out/$set.log)"; return; }
    rm -rf "${out:?}/$set"; mv "$out/$set.partial" "$out/$set"
    echo "$set: $((SECONDS - t0)) s"
}

paper=(--scenario "$scen/paper.toml" --seed 1,2,3)
others=()
for s in open-sky many-nets wrong-fixes chc-receiver trellis young-orchard terraced harsh; do
    others+=(--scenario "$scen/$s.toml")
done
# the goal set: install errors (and two other draws of that size), the default configuration
run paper-install experiment "${paper[@]}" --methods fused --calibration-error install,draw1,draw2
# the same without the gyro
run paper-install-no-imu --config "$cfg/no-imu.toml" experiment "${paper[@]}" --methods fused --calibration-error install
# perfect knowledge, told so by a surveyed configuration
run paper-surveyed --config "$cfg/surveyed.toml" experiment "${paper[@]}" --methods fused
# every other scenario on its own seed, with the install errors
run scenarios-install experiment "${others[@]}" --methods fused --calibration-error install
# the paper's method (its odometer resets keep their deskew)
run paper-method experiment "${paper[@]}" --methods paper
# the README's main command (the paper's orchard, seed 1, every method: docs/experiment/)
run default experiment
# every other scenario with perfect knowledge, and the paper's without the gyro
run scenarios-surveyed --config "$cfg/surveyed.toml" experiment "${others[@]}" --methods fused
run paper-surveyed-no-imu --config "$cfg/surveyed-no-imu.toml" experiment "${paper[@]}" --methods fused
