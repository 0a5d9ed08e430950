#!/usr/bin/env python3
"""Writes the lat,lon test points of fixtures/geo/ as CSV on stdout (standard library only).

usage: geo_points.py grid      China's 6-degree zones 13-23 and a southern-hemisphere band on a regular grid,
                               with every zone's edges, its central meridian and high latitudes
       geo_points.py random    a seeded random set the implementation was never tuned on
       geo_points.py forced    lat,lon,zone: points up to 4 degrees from the central meridian of a forced zone
"""
import random
import sys

def grid():
    rows = []
    lats = [-80.0, -79.99, -60.0, -45.5, -33.9, -20.0, -10.0, -1e-7, 0.0, 1e-7, 10.0, 18.2, 23.5, 30.0,
            35.0, 40.0, 45.0, 50.0, 53.5, 60.0, 70.0, 79.99, 80.0]
    for zone in range(13, 24):
        cm = 6 * zone - 3
        # the west edge belongs to this zone (n = floor(L/6) + 1), the east edge to the next one
        lons = [cm - 3.0, cm - 2.999999, cm - 2.5, cm - 1.5, cm - 0.5, cm - 1e-9, cm, cm + 1e-9, cm + 0.5,
                cm + 1.5, cm + 2.5, cm + 2.999999]
        for lat in lats:
            if lat < -1 and not (19 <= zone <= 23):
                continue  # southern band: zones 19-23 (Australia, New Zealand), keeps the file small
            for lon in lons:
                rows.append((lat, lon))
    return rows

def random_points():
    rng = random.Random(20241213)
    rows = []
    for _ in range(2000):
        zone = rng.randint(13, 23)
        lon = 6 * zone - 3 + rng.uniform(-3.0, 3.0)
        lat = rng.uniform(-80.0, 80.0)
        rows.append((lat, lon))
    return rows

def forced():
    rng = random.Random(7)
    rows = []
    for _ in range(600):
        zone = rng.randint(13, 23)
        dlon = rng.choice([-1, 1]) * rng.uniform(2.9, 4.0)
        rows.append((rng.uniform(-80.0, 80.0), 6 * zone - 3 + dlon, zone))
    return rows

if __name__ == '__main__':
    kind = sys.argv[1] if len(sys.argv) > 1 else ''
    if kind == 'grid':
        print('lat,lon')
        for lat, lon in grid():
            print(f'{lat:.10f},{lon:.10f}')
    elif kind == 'random':
        print('lat,lon')
        for lat, lon in random_points():
            print(f'{lat:.10f},{lon:.10f}')
    elif kind == 'forced':
        print('lat,lon,zone')
        for lat, lon, zone in forced():
            print(f'{lat:.10f},{lon:.10f},{zone}')
    else:
        sys.exit(__doc__)
