#!/usr/bin/env bash
# Side by side, in one run: small_gicp (through the peer script gicp_pair.py) and `orchard-nav align`
# on the same pair, same settings, at 1 and 2 threads, interleaved ROUNDS times; prints the median
# over rounds of each tool's own medians, the ratios, and the transform difference.
#
# Usage: tools/compare_gicp.sh [TARGET SOURCE] [ROUNDS]
#   PEER_PYTHON  python with small_gicp (default: python3)
#   PEER_SCRIPT  path of gicp_pair.py   (default: ../shared/peers/gicp_pair.py beside the checkout)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
target="${1:-$here/fixtures/hdl32-small-gicp/target.ply}"
source="${2:-$here/fixtures/hdl32-small-gicp/source.ply}"
rounds="${3:-2}"
py="${PEER_PYTHON:-python3}"
script="${PEER_SCRIPT:-$here/../shared/peers/gicp_pair.py}"
bin="$here/target/release/orchard-nav"
[ -x "$bin" ] || (cd "$here" && cargo build --release)
common=(--voxel 0.25 --neighbors 20 --max-corr 1.0 --runs 7)
out="$(mktemp)"
trap 'rm -f "$out"' EXIT
for r in $(seq "$rounds"); do
  for t in 1 2; do
    "$py" "$script" "$target" "$source" "${common[@]}" --threads "$t" >>"$out"
    "$bin" align "$target" "$source" "${common[@]}" --threads "$t" --json >>"$out"
  done
done
python3 - "$out" <<'PY'
import json, sys, statistics as st, math
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip().startswith('{')]
def med(peer, t, key):
    return st.median(r[key] for r in rows if r['peer'] == peer and r['threads'] == t)
def last(peer, t):
    return [r for r in rows if r['peer'] == peer and r['threads'] == t][-1]
print(f"rounds: {len(rows) // 4}  (median over rounds of each run's median of 7)")
print("| threads | small_gicp full ms | ours full ms | ratio | small_gicp align ms | ours align ms | ratio | rotation diff deg | translation diff mm |")
print("|---|---|---|---|---|---|---|---|---|")
for t in (1, 2):
    sf, of = med('small_gicp', t, 'full_ms'), med('orchard-nav', t, 'full_ms')
    sa, oa = med('small_gicp', t, 'align_ms'), med('orchard-nav', t, 'align_ms')
    A, B = last('small_gicp', t)['T_target_source'], last('orchard-nav', t)['T_target_source']
    tr = math.dist([A[i][3] for i in range(3)], [B[i][3] for i in range(3)]) * 1e3
    # angle of A^T B
    tr_ab = sum(A[i][j] * B[i][j] for i in range(3) for j in range(3))
    ang = math.degrees(math.acos(max(-1.0, min(1.0, (tr_ab - 1) / 2))))
    print(f"| {t} | {sf:.2f} | {of:.2f} | {of / sf:.2f} | {sa:.2f} | {oa:.2f} | {oa / sa:.2f} | {ang:.4f} | {tr:.3f} |")
its = {p: last(p, 1)['iterations'] for p in ('small_gicp', 'orchard-nav')}
pts = {p: (last(p, 1)['points_target'], last(p, 1)['points_source']) for p in ('small_gicp', 'orchard-nav')}
print(f"iterations: {its}; points after the voxel grid (target, source): {pts}")
PY
