#!/usr/bin/env python3
"""PROJ (pyproj) reference for a forced Gauss-Krueger 6-degree zone, with meridian convergence and point scale.

stdin: CSV lat,lon,zone. stdout: CSV lat,lon,zone,northing,easting,convergence_deg,scale
(central meridian 6*zone-3, scale 1 on it, false easting 500000 m, no zone prefix, false northing 0).
convergence_deg is PROJ's meridian_convergence; scale is PROJ's meridional_scale (conformal: equals the
parallel scale). Run with the peers' virtualenv: ../shared/peers/setup.sh installs pyproj.
"""
import csv
import sys
from pyproj import Proj

cache = {}
w = csv.writer(sys.stdout)
w.writerow(['lat', 'lon', 'zone', 'northing', 'easting', 'convergence_deg', 'scale'])
for row in csv.DictReader(sys.stdin):
    lat, lon, zone = float(row['lat']), float(row['lon']), int(row['zone'])
    if zone not in cache:
        cache[zone] = Proj(f'+proj=tmerc +lat_0=0 +lon_0={6*zone-3} +k=1 +x_0=500000 +y_0=0 +ellps=WGS84 +units=m')
    p = cache[zone]
    e, n = p(lon, lat)
    f = p.get_factors(lon, lat)
    w.writerow([row['lat'], row['lon'], zone, f'{n:.6f}', f'{e:.6f}', f'{f.meridian_convergence:.12f}',
                f'{f.meridional_scale:.15f}'])
