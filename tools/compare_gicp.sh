#!/usr/bin/env bash
# Side by side, in one run: small_gicp (through the peer script gicp_pair.py) and `orchard-nav align`
# on the same pair, same settings, at 1 and 2 threads, interleaved ROUNDS times; prints the median
# over rounds of each tool's own medians, the ratios, and the transform difference.
#
# Usage: tools/compare_gicp.sh [TARGET SOURCE] [ROUNDS]
#   PEER_PYTHON  python with small_gicp (default: python3)
#   PEER_SCRIPT  path of gicp_pair.py   (default: ../shared/peers/gicp_pair.py beside the checkout)
#   BIN          the orchard-nav binary (default: the release build of this checkout)
#   BASE_BIN     optional: a second orchard-nav binary (e.g. an earlier commit's), run interleaved
#                with the others and reported as "before"
#
# Both tools must read the same points: small_gicp's read_ply misreads binary PLY files with more
# than four vertex properties (such as the scans `orchard-nav odometry --scans-out` writes: x y z
# intensity ring time_us) — convert those to `x y z` text first, which both read alike. The script
# warns when the two point counts after the voxel grid differ by more than 5 %.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
target="${1:-$here/fixtures/hdl32-small-gicp/target.ply}"
source="${2:-$here/fixtures/hdl32-small-gicp/source.ply}"
rounds="${3:-2}"
py="${PEER_PYTHON:-python3}"
script="${PEER_SCRIPT:-$here/../shared/peers/gicp_pair.py}"
bin="${BIN:-${CARGO_TARGET_DIR:-$here/target}/release/orchard-nav}"
base="${BASE_BIN:-}"
[ -x "$bin" ] || (cd "$here" && cargo build --release)
common=(--voxel 0.25 --neighbors 20 --max-corr 1.0 --runs 7)
out="$(mktemp)"
trap 'rm -f "$out"' EXIT
for r in $(seq "$rounds"); do
  for t in 1 2; do
    "$py" "$script" "$target" "$source" "${common[@]}" --threads "$t" >>"$out"
    "$bin" align "$target" "$source" "${common[@]}" --threads "$t" --json >>"$out"
    if [ -n "$base" ]; then
      "$base" align "$target" "$source" "${common[@]}" --threads "$t" --json | sed 's/"peer": "orchard-nav"/"peer": "before"/' >>"$out"
    fi
  done
done
python3 - "$out" <<'PY'
import json, sys, statistics as st, math
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip().startswith('{')]
peers = [p for p in ('orchard-nav', 'before') if any(r['peer'] == p for r in rows)]
def med(peer, t, key):
    return st.median(r[key] for r in rows if r['peer'] == peer and r['threads'] == t)
def last(peer, t):
    return [r for r in rows if r['peer'] == peer and r['threads'] == t][-1]
def diff(A, B):
    tr = math.dist([A[i][3] for i in range(3)], [B[i][3] for i in range(3)]) * 1e3
    tr_ab = sum(A[i][j] * B[i][j] for i in range(3) for j in range(3))  # trace of A^T B
    return math.degrees(math.acos(max(-1.0, min(1.0, (tr_ab - 1) / 2)))), tr
n = sum(1 for r in rows if r['peer'] == 'small_gicp') // 2
print(f"rounds: {n}  (median over rounds of each run's median of 7)")
for peer in peers:
    label = 'ours' if peer == 'orchard-nav' else 'before'
    print(f"| threads | small_gicp full ms | {label} full ms | ratio | small_gicp align ms | {label} align ms | ratio | rotation diff deg | translation diff mm |")
    print("|---|---|---|---|---|---|---|---|---|")
    for t in (1, 2):
        sf, of = med('small_gicp', t, 'full_ms'), med(peer, t, 'full_ms')
        sa, oa = med('small_gicp', t, 'align_ms'), med(peer, t, 'align_ms')
        ang, tr = diff(last('small_gicp', t)['T_target_source'], last(peer, t)['T_target_source'])
        print(f"| {t} | {sf:.2f} | {of:.2f} | {of / sf:.2f} | {sa:.2f} | {oa:.2f} | {oa / sa:.2f} | {ang:.4f} | {tr:.3f} |")
its = {p: last(p, 1)['iterations'] for p in ['small_gicp'] + peers}
pts = {p: (last(p, 1)['points_target'], last(p, 1)['points_source']) for p in ['small_gicp'] + peers}
print(f"iterations: {its}; points after the voxel grid (target, source): {pts}")
a, b = pts['small_gicp'], pts['orchard-nav']
if any(abs(x - y) > 0.05 * max(x, y) for x, y in zip(a, b)):
    print("WARNING: the point counts differ by more than 5 %: the two tools did not read the same clouds")
PY
