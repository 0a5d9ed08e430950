#!/usr/bin/env python3
"""Expected decoded values of the real GNSS logs in fixtures/gnss/, computed independently of our Rust
parsers: NMEA through pynmea2, NovAtel/INS sentences by plain field splitting with the CRC-32 / XOR
checks done here (zlib's CRC-32 with NovAtel's init/xorout). Writes JSON lines on stdout, one per sentence:
{"file", "line", "name", ...fields} or {"file", "line", "error": "bad_checksum"}.

usage: ~/.cache/orchard-peers/bin/python tools/gnss_golden.py > fixtures/gnss/golden.jsonl
"""
import json
import zlib
from pathlib import Path

import pynmea2

ROOT = Path(__file__).resolve().parent.parent / 'fixtures' / 'gnss'
FILES = ['nmea.log', 'gpgga-gprmc-bestpos.tcp-payload.txt', 'ins_ascii_vectors.txt']


def novatel_crc_ok(line):
    body, crc = line[1:].rsplit('*', 1)
    return (zlib.crc32(body.encode(), 0xFFFFFFFF) ^ 0xFFFFFFFF) == int(crc, 16)


def nmea_xor_ok(line):
    body, cs = line[1:].rsplit('*', 1)
    x = 0
    for c in body.encode():
        x ^= c
    return x == int(cs, 16)


def ms_of_day(t):
    return ((t.hour * 60 + t.minute) * 60 + t.second) * 1000 + round(t.microsecond / 1000)


def nmea(line):
    msg = pynmea2.parse(line, check=True)
    kind = msg.sentence_type
    out = {'name': kind, 'talker': msg.talker}
    if kind == 'GGA':
        out.update(time_of_day_ms=ms_of_day(msg.timestamp), lat_deg=msg.latitude, lon_deg=msg.longitude,
                   quality=int(msg.gps_qual), satellites=int(msg.num_sats), hdop=float(msg.horizontal_dil),
                   altitude_msl_m=float(msg.altitude), geoid_separation_m=float(msg.geo_sep))
    elif kind == 'RMC':
        out.update(time_of_day_ms=ms_of_day(msg.timestamp), valid=msg.status == 'A', lat_deg=msg.latitude,
                   lon_deg=msg.longitude, speed_knots=float(msg.spd_over_grnd),
                   date=[msg.datestamp.day, msg.datestamp.month, msg.datestamp.year % 100])
        if msg.true_course not in (None, ''):
            out['course_true_deg'] = float(msg.true_course)
    return out


def split_fields(line):
    """Fields after the address (NMEA-framed INS sentences)."""
    body = line[1:].rsplit('*', 1)[0]
    return body.split(',')[1:]


def ins(line):
    name = line[1:6]
    f = split_fields(line)
    if name.endswith('FPD'):
        return {'name': 'GPFPD', 'gps_week': int(f[0]), 'gps_seconds': float(f[1]), 'heading_deg': float(f[2]),
                'lat_deg': float(f[5]), 'lon_deg': float(f[6]), 'altitude_m': float(f[7]),
                'satellites_1': int(f[12]), 'status': f[14].upper()}
    if name == 'GTIMU':
        return {'name': 'GTIMU', 'gps_week': int(f[0]), 'gyro_dps': [float(x) for x in f[2:5]],
                'accel_g': [float(x) for x in f[5:8]], 'temperature_c': float(f[8])}
    if name.endswith('CHC'):
        return {'name': 'GPCHC', 'gps_week': int(f[0]), 'gps_seconds': float(f[1]), 'heading_deg': float(f[2]),
                'lat_deg': float(f[11]), 'lon_deg': float(f[12]), 'altitude_m': float(f[13]),
                'status': f[20], 'warning': int(f[22], 16)}
    return {'name': name[2:]}


def novatel(line):
    header, body = line[1:].rsplit('*', 1)[0].split(';', 1)
    h = header.split(',')
    b = body.split(',')
    name = h[0]
    week, seconds = (int(h[1]), float(h[2])) if line[0] == '%' else (int(h[5]), float(h[6]))
    out = {'name': name, 'gps_week': week, 'gps_seconds': seconds}
    if name == 'BESTPOSA':
        out.update(position_type=b[1], lat_deg=float(b[2]), lon_deg=float(b[3]), height_msl_m=float(b[4]),
                   lat_sigma_m=float(b[7]), lon_sigma_m=float(b[8]), satellites_used=int(b[14]))
    elif name in ('INSPVAA', 'INSPVASA'):
        out.update(lat_deg=float(b[2]), lon_deg=float(b[3]), height_m=float(b[4]), azimuth_deg=float(b[10]),
                   ins_status=b[11])
    elif name == 'INSPVAXA':
        out.update(ins_status=b[0], position_type=b[1], lat_deg=float(b[2]), lon_deg=float(b[3]),
                   azimuth_deg=float(b[11]), lat_sigma_m=float(b[12]), lon_sigma_m=float(b[13]))
    return out


def is_comment(line):
    return line.startswith('#') and (len(line) == 1 or not line[1].isupper())


for file in FILES:
    for n, raw in enumerate((ROOT / file).read_text().splitlines(), start=1):
        line = raw.strip()
        if not line or is_comment(line):
            continue
        rec = {'file': file, 'line': n}
        if line[0] in '#%':
            if not novatel_crc_ok(line):
                rec['error'] = 'bad_checksum'
            else:
                rec.update(novatel(line))
        elif line[0] == '$':
            if not nmea_xor_ok(line):
                rec['error'] = 'bad_checksum'
            elif line[3:6] in ('GGA', 'RMC', 'VTG', 'HDT', 'GST', 'GSA'):
                rec.update(nmea(line))
            else:
                rec.update(ins(line))
        print(json.dumps(rec, sort_keys=True))
