#!/usr/bin/env python3
"""Re-derives tier4/nebula's reference clouds in fixtures/lidar/ from the raw packets, in plain Python
(standard library only, float32 where nebula computes in float), to pin down the conventions our
Rust decoders must follow to match them. Not needed to build or test; `tests/integration/lidar_nebula.rs` is the
check that counts. Prints point counts and the largest position difference.

    python3 tools/lidar_nebula_emulation.py

What it established (and the Rust test asserts):
- Helios-16P (nebula at c60082d5, rs_driver-style decoder): distance 2.5 mm/LSB, range [0.2, 180] m,
  lens Rx 34.98 mm, azimuth of record k = block + trunc(step * firing_k / 111.12 us) in 0.01 deg,
  horizontal offset added after (the lens term uses the azimuth before it), angles read from the CSV
  as int(float(deg) * 100) (8.90 -> 889), first revolution = packets from the start to the 0 deg
  crossing.
- VLP-16 dual (nebula at 606ac41): 2 mm/LSB, range (0.3, 300) m, azimuth rounded to 0.01 deg; the odd
  (second-return) block of each pair takes the next pair's azimuth with no interpolation and the last
  pair steps by 0; a second return equal to the first is dropped; its test keeps azimuths within
  [0, 359] deg (block and point); the reference revolution runs from the 0 deg crossing in packet 452
  to the one in packet 602.
"""

import math
import struct
from pathlib import Path

FIX = Path(__file__).resolve().parent.parent / "fixtures" / "lidar"


def f32(x):
    return struct.unpack("f", struct.pack("f", x))[0]


def pcap_payloads(path):
    d = path.read_bytes()
    off, out = 24, []
    while off < len(d):
        _, _, incl, _ = struct.unpack("<IIII", d[off:off + 16])
        off += 16
        out.append(d[off + 42:off + incl])  # Ethernet + IPv4 + UDP headers are 42 bytes here
        off += incl
    return out


def helios():
    pk = [p for p in pcap_payloads(FIX / "helios16p/helios16p_derived.pcap") if p[:4] == bytes.fromhex("55aa055a")]
    rows = [l.split(",") for l in (FIX / "helios16p/RobosenseHelios16P.csv").read_text().splitlines() if l.strip()]
    trunc = lambda s: int(f32(f32(float(s)) * 100.0))
    vert = [trunc(a) for a, _ in rows]
    horiz = [trunc(b) for _, b in rows]
    ring = [sum(1 for w in vert if w < v) for v in vert]
    firing = [0.00, 3.15, 6.30, 9.45, 13.26, 17.08, 20.56, 23.71, 26.53, 27.77, 31.49, 32.73, 36.46, 38.94, 41.42,
              43.91, 55.56, 58.70, 61.85, 65.00, 68.82, 72.64, 76.12, 79.27, 82.08, 83.32, 87.05, 88.29, 92.01, 94.50,
              96.98, 99.46]
    frac = [f32(f32(t) / f32(f32(55.56) * 2)) for t in firing]
    sc = lambda a: f32(math.sin(math.radians(a * 0.01)))
    cc = lambda a: f32(math.cos(math.radians(a * 0.01)))
    rx = f32(0.03498)
    out, prev = [], 0
    for p in pk:
        az = [struct.unpack(">H", p[44 + b * 100:46 + b * 100])[0] for b in range(12)]
        for b in range(12):
            step = 20
            if b < 11:
                step = (az[b + 1] - az[b]) % 36000
                step = 20 if step > 100 else step
            if az[b] < prev:
                prev -= 36000
            crossed, prev = prev < 0 <= az[b], az[b]
            if crossed:
                return out, ring
            for c in range(32):
                o = 46 + b * 100 + c * 3
                dist = f32(struct.unpack(">H", p[o:o + 2])[0] * f32(0.0025))
                if not 0.2 <= dist <= 180.0:
                    continue
                h = az[b] + int(f32(step * frac[c]))
                las = c % 16
                hf, v = h + horiz[las], vert[las]
                out.append((dist * cc(v) * cc(hf) + rx * cc(h), -dist * cc(v) * sc(hf) - rx * sc(h), dist * sc(v), p[o + 2],
                            ring[las]))
    return out, ring


def vlp():
    pk = pcap_payloads(FIX / "vlp16-dual/vlp16_dual_derived.pcap")
    vert = [-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15]
    cv = [f32(math.cos(math.radians(v))) for v in vert]
    sv = [f32(math.sin(math.radians(v))) for v in vert]
    ring = [sorted(vert).index(v) for v in vert]
    out = []
    for n in range(452, 603):
        p = pk[n]
        rot = [struct.unpack("<H", p[b * 100 + 2:b * 100 + 4])[0] for b in range(12)]
        dual = p[1204] == 0x39
        last, nxt = 0.0, 0
        for b in range(12):
            if n == 602 and rot[b] < rot[0]:
                return out  # the 0 deg crossing: the next revolution
            a = rot[0] if b == 0 else nxt
            outside = a > 35900  # nebula's test keeps azimuths in [0, 359] deg
            if b < 12 - (1 + dual):
                nxt = rot[b + 1 + dual]
                last = step = f32((36000 + nxt - a) % 36000)
            else:
                step = 0.0 if b == 12 - dual - 1 else last
            for firing in range(2):
                for dsr in range(16):
                    k = (firing * 16 + dsr) * 3
                    raw = struct.unpack("<H", p[b * 100 + 4 + k:b * 100 + 6 + k])[0]
                    ob = b - 1 if b % 2 else b + 1
                    other = struct.unpack("<H", p[ob * 100 + 4 + k:ob * 100 + 6 + k])[0]
                    if raw == 0 or (dual and b % 2 and other == raw):
                        continue
                    dist = f32(raw * f32(0.002))
                    if not 0.3 < dist < 300:
                        continue
                    t = f32(f32(dsr * f32(2.304)) + f32(firing * f32(55.296)))
                    azc = math.floor(f32(a + f32(f32(step * t) / f32(110.592))) + 0.5) % 36000  # C round(): half away from zero
                    if outside or azc > 35900:
                        continue
                    xy = f32(dist * cv[dsr])
                    ca, sa = f32(math.cos(f32(math.radians(azc * 0.01)))), f32(math.sin(f32(math.radians(azc * 0.01))))
                    out.append((f32(xy * ca), -f32(xy * sa), f32(dist * sv[dsr]), p[b * 100 + 6 + k], ring[dsr]))
    return out


def read_pcd(path):
    d = path.read_bytes()
    if b"DATA binary\n" in d:
        at = d.index(b"DATA binary\n") + 12
        rec = struct.Struct("<fffBBHfffI")
        return [(r[0], r[1], r[2], r[3], r[5]) for r in rec.iter_unpack(d[at:])]
    at = d.index(b"DATA ascii\n") + 11
    rows = [l.split() for l in d[at:].decode().splitlines() if l.strip()]
    return [(float(r[0]), float(r[1]), float(r[2]), int(r[3]), int(r[5])) for r in rows]


def report(name, ours, ref):
    worst = max(math.dist(a[:3], b[:3]) for a, b in zip(ours, ref))
    attrs = sum(1 for a, b in zip(ours, ref) if a[3:] != b[3:])
    print(f"{name}: {len(ours)} points emulated, {len(ref)} in nebula's reference, "
          f"max difference {worst * 1e3:.4f} mm, {attrs} intensity/ring mismatches")


if __name__ == "__main__":
    report("Helios-16P", helios()[0], read_pcd(FIX / "helios16p/1691031766781547066.pcd"))
    report("VLP-16 dual", vlp(), read_pcd(FIX / "vlp16-dual/1673400472138016708.pcd"))
