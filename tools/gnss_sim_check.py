#!/usr/bin/env python3
"""Independent check of the receiver twin's recordings in fixtures/gnss/sim/ (written by the test
`record_gnss_recording`), with none of our Rust code: the raw-bytes container read with `struct`,
NMEA through pynmea2 (checksums included), NovAtel CRC-32 through zlib, $GPFPD by field splitting with
its XOR checksum, geodesy from the WGS-84 radii of curvature written out here.

What it checks, per file and across the three formats (the same seed gives the same errors):
  - the container: magic, header, stamps never decreasing, each record one whole epoch;
  - every sentence's checksum, field count and time (UTC = start_unix_s + epoch, GPS = UTC + 18 s);
  - receive stamp = epoch + 15..20 ms latency + 10 bits a byte at the header's baud;
  - GGA quality, RMC/VTG mode, BESTPOS/INSPVAX position type and $GPFPD status agree with each other
    and with the twin's solution in truth.csv;
  - the decoded position minus the true antenna position (truth.csv) equals the twin's stated error,
    to the format's resolution, and the three formats give the same position;
  - realism: open-sky RTK fixed error σ, loss of fixed within 1 s under the net, decimetres to
    metres under it, fixed again only >= 8 s after leaving, σ reported small when fixed and large
    otherwise.
Prints a summary; exits 1 on the first failed check.

usage: ~/.cache/orchard-peers/bin/python tools/gnss_sim_check.py [> fixtures/gnss/sim/CHECK.txt]
"""
import csv
import json
import math
import struct
import sys
import zlib
from pathlib import Path

import pynmea2

ROOT = Path(__file__).resolve().parent.parent / 'fixtures' / 'gnss' / 'sim'
A = 6378137.0
F = 1 / 298.257223563
E2 = F * (2 - F)
GPS_EPOCH_UNIX = 315964800
LEAP = 18

failures = []


def check(ok, what):
    if not ok:
        failures.append(what)
        print('FAIL:', what)


def read_raw(path):
    data = path.read_bytes()
    magic, rest = data.split(b'\n', 1)
    check(magic == b'ORCHARD-RAW 1', f'{path.name}: magic {magic!r}')
    header_line, body = rest.split(b'\n', 1)
    header = json.loads(header_line)
    records, offset, last = [], 0, -1
    while offset < len(body):
        stamp_ns, length = struct.unpack_from('<QI', body, offset)
        offset += 12
        chunk = body[offset:offset + length]
        check(len(chunk) == length, f'{path.name}: record cut short')
        offset += length
        check(stamp_ns >= last, f'{path.name}: stamp went back at {stamp_ns}')
        last = stamp_ns
        records.append((stamp_ns, chunk))
    return header, records


def radii(lat_deg):
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1 - E2 * s * s)
    return A * (1 - E2) / w ** 3, A / w  # meridian, prime vertical


def error_en(lat, lon, true_lat, true_lon):
    m, n = radii(true_lat)
    north = math.radians(lat - true_lat) * m
    east = math.radians(lon - true_lon) * n * math.cos(math.radians(true_lat))
    return east, north


def utc_of(header, epoch_s):
    return header['start_unix_s'] + epoch_s


def tod_ms(unix_s):
    return round(unix_s * 1000) % 86_400_000


def gps_time(unix_s):
    g = unix_s - GPS_EPOCH_UNIX + LEAP
    week = int(g // 604800)
    return week, round(g - week * 604800, 3)


def xor_ok(line):
    body, cs = line[1:].rsplit('*', 1)
    x = 0
    for c in body.encode():
        x ^= c
    return x == int(cs, 16)


def novatel_crc_ok(line):
    body, crc = line[1:].rsplit('*', 1)
    return (zlib.crc32(body.encode(), 0xFFFFFFFF) ^ 0xFFFFFFFF) == int(crc, 16)


def lines(chunk):
    text = chunk.decode('ascii')
    check(text.endswith('\r\n'), 'a record does not end in CRLF')
    return text.split('\r\n')[:-1]


def check_timing(name, header, records, truth):
    delays = []
    for (stamp_ns, chunk), t in zip(records, truth):
        on_line_ms = len(chunk) * 10 / header['baud'] * 1000
        delay_ms = stamp_ns / 1e6 - float(t['epoch_s']) * 1000
        delays.append(delay_ms - on_line_ms)
        check(15 - 1e-3 <= delay_ms - on_line_ms <= 20 + 1e-3, f'{name}: latency {delay_ms - on_line_ms} ms')
    return min(delays), max(delays)


def nmea_file(header, records, truth):
    out = []
    modes = {'4': 'R', '5': 'F', '2': 'D', '1': 'A'}
    quality_of = {'RtkFixed': 4, 'RtkFloat': 5, 'Dgps': 2, 'Single': 1}
    for (stamp_ns, chunk), t in zip(records, truth):
        msgs = [pynmea2.parse(line, check=True) for line in lines(chunk)]
        kinds = [m.sentence_type for m in msgs]
        check(kinds == ['GGA', 'RMC', 'HDT', 'GST', 'VTG'], f'NMEA: sentences {kinds}')
        gga, rmc, hdt, gst, vtg = msgs
        utc = utc_of(header, float(t['epoch_s']))
        for m in (gga, rmc, gst):
            ts = m.timestamp
            ms = ((ts.hour * 60 + ts.minute) * 60 + ts.second) * 1000 + round(ts.microsecond / 1000)
            check(ms == tod_ms(utc), f'NMEA {m.sentence_type}: time {ms} vs {tod_ms(utc)}')
        check(int(gga.gps_qual) == quality_of[t['solution']], f"NMEA: GGA quality {gga.gps_qual} for {t['solution']}")
        check(rmc.mode_indicator == modes[str(gga.gps_qual)], 'NMEA: RMC mode vs GGA quality')
        check(vtg.faa_mode == rmc.mode_indicator, 'NMEA: VTG mode vs RMC mode')
        check((gga.latitude, gga.longitude) == (rmc.latitude, rmc.longitude), 'NMEA: GGA and RMC positions differ')
        height = float(gga.altitude) + float(gga.geo_sep)
        out.append(dict(lat=gga.latitude, lon=gga.longitude, height=height, heading=float(hdt.heading),
                        sigma_h=math.hypot(float(gst.std_dev_latitude), float(gst.std_dev_longitude)),
                        sats=int(gga.num_sats)))
    return out


def novatel_file(header, records, truth):
    out = []
    types = {'RtkFixed': ('NARROW_INT', 'INS_RTKFIXED'), 'RtkFloat': ('NARROW_FLOAT', 'INS_RTKFLOAT'),
             'Dgps': ('PSRDIFF', 'INS_PSRDIFF'), 'Single': ('SINGLE', 'INS_PSRSP')}
    for (stamp_ns, chunk), t in zip(records, truth):
        logs = lines(chunk)
        check(len(logs) == 2, 'NovAtel: two logs an epoch')
        for log in logs:
            check(novatel_crc_ok(log), f'NovAtel: CRC of {log[:20]}')
        head_b, body_b = logs[0][1:].rsplit('*', 1)[0].split(';')
        head_x, body_x = logs[1][1:].rsplit('*', 1)[0].split(';')
        hb, b, x = head_b.split(','), body_b.split(','), body_x.split(',')
        check(hb[0] == 'BESTPOSA' and head_x.split(',')[0] == 'INSPVAXA', 'NovAtel: log names')
        check((len(hb), len(b), len(x)) == (10, 21, 23), f'NovAtel: field counts {len(hb)} {len(b)} {len(x)}')
        week, sow = gps_time(utc_of(header, float(t['epoch_s'])))
        check((int(hb[5]), float(hb[6])) == (week, sow), f'NovAtel: GPS time {hb[5]} {hb[6]} vs {week} {sow}')
        check((b[1], x[1]) == types[t['solution']], f"NovAtel: types {b[1]} {x[1]} for {t['solution']}")
        check((b[2], b[3]) == (x[2], x[3]), 'NovAtel: BESTPOS and INSPVAX positions differ')
        out.append(dict(lat=float(b[2]), lon=float(b[3]), height=float(b[4]) + float(b[5]),
                        heading=float(x[11]), sigma_h=math.hypot(float(b[7]), float(b[8]))))
    return out


def fpd_file(header, records, truth):
    out = []
    status = {'RtkFixed': '4B', 'RtkFloat': '5B', 'Dgps': '04', 'Single': '04'}
    for (stamp_ns, chunk), t in zip(records, truth):
        (line,) = lines(chunk)
        check(xor_ok(line), 'FPD: checksum')
        f = line[1:].rsplit('*', 1)[0].split(',')
        check(f[0] == 'GPFPD' and len(f) == 16, f'FPD: {len(f)} fields')
        week, sow = gps_time(utc_of(header, float(t['epoch_s'])))
        check((int(f[1]), float(f[2])) == (week, sow), 'FPD: GPS time')
        check(f[15] == status[t['solution']], f"FPD: status {f[15]} for {t['solution']}")
        out.append(dict(lat=float(f[6]), lon=float(f[7]), height=float(f[8]), heading=float(f[3])))
    return out


def rms(v):
    return math.sqrt(sum(x * x for x in v) / len(v)) if v else float('nan')


def main():
    truth = list(csv.DictReader((ROOT / 'truth.csv').open()))
    decoded, summary = {}, []
    # (name, reader, position resolution in metres, height resolution)
    for name, reader, res, hres in [('nmea', nmea_file, 0.001, 1e-4), ('novatel', novatel_file, 0.001, 1e-4),
                                     ('fpd', fpd_file, 0.008, 0.006)]:
        path = ROOT / f'{name}.raw'
        header, records = read_raw(path)
        check(len(records) == len(truth), f'{name}: {len(records)} records for {len(truth)} epochs')
        lo, hi = check_timing(name, header, records, truth)
        d = reader(header, records, truth)
        worst = 0.0
        for p, t in zip(d, truth):
            e, n = error_en(p['lat'], p['lon'], float(t['true_lat_deg']), float(t['true_lon_deg']))
            # truth.csv's true position has 1e-10 degrees (1 cm / 1000): compare to resolution
            de, dn = e - float(t['error_east_m']), n - float(t['error_north_m'])
            worst = max(worst, math.hypot(de, dn))
            check(math.hypot(de, dn) < res, f"{name}: stated error off by {math.hypot(de, dn)} m at {t['epoch_s']} s")
            dh = p['height'] - float(t['true_height_m']) - float(t['error_up_m'])
            check(abs(dh) < hres + 1e-4, f"{name}: height off by {dh} m at {t['epoch_s']} s")
            dhead = (p['heading'] - float(t['reported_heading_deg']) + 540) % 360 - 180
            check(abs(dhead) < 0.002, f'{name}: heading off by {dhead}°')
            p['e'], p['n'] = e, n
        decoded[name] = d
        size = path.stat().st_size
        seconds = float(truth[-1]['epoch_s']) - float(truth[0]['epoch_s'])
        summary.append(f'{name}: {len(records)} epochs, {size} bytes ({size / seconds * 60 / 1000:.0f} kB/min), '
                       f'latency after the line {lo:.1f}-{hi:.1f} ms, stated error reproduced to {worst * 1000:.2f} mm')

    # the three formats carry the same positions (same seed, same errors)
    for a, b, tol in [('nmea', 'novatel', 0.001), ('nmea', 'fpd', 0.008)]:
        worst = max(math.hypot(p['e'] - q['e'], p['n'] - q['n']) for p, q in zip(decoded[a], decoded[b]))
        check(worst < tol, f'{a} vs {b}: positions differ by {worst} m')
        summary.append(f'{a} and {b} positions agree to {worst * 1000:.2f} mm')

    # realism, from the decoded NMEA and the sky in truth.csv
    nmea = decoded['nmea']
    sky = [t['sky'] for t in truth]
    times = [float(t['epoch_s']) for t in truth]
    sol = [t['solution'] for t in truth]
    herr = [math.hypot(p['e'], p['n']) for p in nmea]
    under = [i for i, s in enumerate(sky) if s == 'under_net']
    entered, left = times[under[0]], times[under[-1]]
    fixed_open = [herr[i] for i in range(len(truth)) if sky[i] == 'open' and sol[i] == 'RtkFixed']
    sigma_open = rms(fixed_open)
    check(0.007 <= sigma_open <= 0.018, f'open-sky fixed horizontal sigma {sigma_open} m')
    last_fixed_under = max((times[i] for i in under if sol[i] == 'RtkFixed'), default=None)
    check(last_fixed_under is not None and last_fixed_under < entered + 1.0, f'fixed under the net until {last_fixed_under}')
    lost = [herr[i] for i in under if sol[i] != 'RtkFixed']
    check(max(lost) > 0.3 and max(lost) < 8.0, f'under-net error max {max(lost)} m')
    refix = min(times[i] for i in range(len(truth)) if times[i] > left and sol[i] == 'RtkFixed')
    check(refix - (left + 0.1) >= 8.0 - 1e-6, f'refixed {refix - left - 0.1} s after leaving')
    fixed_sigma = [p['sigma_h'] for p, s in zip(nmea, sol) if s == 'RtkFixed']
    other_sigma = [p['sigma_h'] for p, s in zip(nmea, sol) if s != 'RtkFixed']
    check(max(fixed_sigma) < 0.02 and min(other_sigma) > 0.1, 'reported sigma vs solution')
    order = []
    for s in sol:
        if not order or order[-1] != s:
            order.append(s)
    summary += [
        f'solutions in order: {" > ".join(order)}',
        f'open-sky RTK fixed: {len(fixed_open)} epochs, horizontal error RMS {sigma_open * 100:.2f} cm',
        f'under the net from {entered:.1f} s to {left:.1f} s: last fixed at {last_fixed_under:.1f} s, '
        f'horizontal error RMS {rms(lost):.2f} m, max {max(lost):.2f} m',
        f'fixed again {refix - left - 0.1:.1f} s after leaving the net',
        f'reported horizontal sigma: fixed <= {max(fixed_sigma) * 100:.1f} cm, otherwise {min(other_sigma):.2f}-'
        f'{max(other_sigma):.2f} m',
    ]
    print(f'pynmea2 {pynmea2.version}; fixtures/gnss/sim, {len(truth)} epochs at 10 Hz')
    for line in summary:
        print('  ' + line)
    if failures:
        print(f'{len(failures)} checks FAILED')
        sys.exit(1)
    print('all checks passed')


if __name__ == '__main__':
    main()
