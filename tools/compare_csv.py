#!/usr/bin/env python3
"""Compares two CSV files with the same header column by column (standard library only).

usage: compare_csv.py REFERENCE OURS      prints, per column, the largest absolute difference and its row;
                                          exits 1 if the row counts or headers differ.
"""
import csv
import sys

if len(sys.argv) != 3:
    sys.exit(__doc__)
with open(sys.argv[1]) as a, open(sys.argv[2]) as b:
    ra, rb = list(csv.reader(a)), list(csv.reader(b))
if ra[0] != rb[0] or len(ra) != len(rb):
    sys.exit(f'headers {ra[0]} / {rb[0]}, rows {len(ra)} / {len(rb)}')
for col, name in enumerate(ra[0]):
    worst, row = 0.0, 0
    for i, (x, y) in enumerate(zip(ra[1:], rb[1:]), start=2):
        d = abs(float(x[col]) - float(y[col]))
        if d > worst:
            worst, row = d, i
    print(f'{name}: max |diff| {worst:.3e} (line {row})')
