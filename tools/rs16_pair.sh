#!/usr/bin/env bash
# The simulated RS-LiDAR-16 pair of the GICP comparison: two consecutive scans in a lane of the
# paper orchard (the built-in scenario, seed 1: scans 59 and 60 of the recording, 0-based, in time
# order), written as `x y z` text, which small_gicp and `orchard-nav align` read alike (small_gicp's
# PLY reader misreads the scans' binary PLY, which has more than four vertex properties).
#
# Usage: tools/rs16_pair.sh OUT_DIR
#   then: tools/compare_gicp.sh OUT_DIR/target.xyz OUT_DIR/source.xyz
#   BIN  the orchard-nav binary (default: the release build of this checkout)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:?usage: tools/rs16_pair.sh OUT_DIR}"
bin="${BIN:-${CARGO_TARGET_DIR:-$here/target}/release/orchard-nav}"
[ -x "$bin" ] || (cd "$here" && cargo build --release)
mkdir -p "$out"
"$bin" simulate --seed 1 --duration 8 --out "$out/recording" >/dev/null
"$bin" odometry --pcap "$out/recording/lidar.pcap" --out "$out/poses.tum" --max-scans 61 \
  --scans-out "$out/scans" >/dev/null
python3 - "$out" <<'PY'
import os, struct, sys
out = sys.argv[1]
scans = sorted(f for f in os.listdir(os.path.join(out, 'scans')) if f.endswith('.ply'))
def to_xyz(name, dest):
    data = open(os.path.join(out, 'scans', name), 'rb').read()
    end = data.index(b'end_header\n') + len(b'end_header\n')
    header = data[:end].decode().splitlines()
    n = int(next(l.split()[2] for l in header if l.startswith('element vertex')))
    props = [l.split() for l in header if l.startswith('property')]
    assert all(p[1] == 'float' for p in props) and 'binary_little_endian' in header[1], header
    stride = 4 * len(props)
    with open(os.path.join(out, dest), 'w') as f:
        for i in range(n):
            x, y, z = struct.unpack_from('<3f', data, end + i * stride)
            f.write(f'{x:.6f} {y:.6f} {z:.6f}\n')
    print(f'{dest}: {name}, {n} points')
to_xyz(scans[59], 'target.xyz')
to_xyz(scans[60], 'source.xyz')
PY
