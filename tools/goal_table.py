#!/usr/bin/env python3
"""The per-run table of a goal_runs.sh sweep: every run of every set, each on its own.

    tools/goal_table.py OUT [SET...]

For each run: outcome, position error under the nets (mean / max), the true chassis' lateral
deviation from the route (max / mean), the share of ticks whose 95 % ellipse holds the truth, over
all ticks and under the nets (with the 95 % Wilson interval where the ticks under the nets are few),
and the LiDAR yaw on the chassis the navigator learnt against the truth's.
"""
import json
import math
import os
import sys


def wilson(p, n, z=1.96):
    if not n:
        return None
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


def pct(x):
    return "—" if x is None else f"{100 * x:.1f} %"


def stats(s, a="mean_abs", b="max_abs"):
    return "—" if not s else f"{s[a]:.3f} / {s[b]:.3f}"


def main():
    out = sys.argv[1]
    sets = sys.argv[2:] or sorted(d for d in os.listdir(out) if os.path.isfile(os.path.join(out, d, "report.json")))
    print("| set | run | outcome | under the nets: mean / max (m) | lateral: max / mean (m) | ellipse: all / under the nets | LiDAR yaw: truth / learnt ± σ (°) |")
    print("|---|---|---|---|---|---|---|")
    for name in sets:
        path = os.path.join(out, name, "report.json")
        if not os.path.isfile(path):
            print(f"| {name} | not run | | | | | |")
            continue
        for r in json.load(open(path)):
            cov = r["coverage"]
            net = r.get("under_net")
            net_cov = pct(cov.get("under_net"))
            if net and cov.get("under_net") is not None and net["count"] < 400:
                lo, hi = wilson(cov["under_net"], net["count"])
                net_cov += f" (n {net['count']}: {100 * lo:.1f}–{100 * hi:.1f} %)"
            yaw = r["install"]["lidar_rotation_deg"][2]
            learnt = r.get("learnt")
            yl = f"{yaw:+.2f} / {learnt['lidar_yaw_deg'][0]:+.2f} ± {learnt['lidar_yaw_deg'][1]:.2f}" if learnt else f"{yaw:+.2f} / —"
            run = f"{r['label']} seed {r['seed']} {r['method']}"
            outcome = r["outcome"] if isinstance(r["outcome"], str) else json.dumps(r["outcome"])
            if outcome.lower() != "arrived":
                outcome += f" at {r['progress_m']:.1f} of {r['route_length_m']:.1f} m"
            lat = stats(r.get("lateral"), "max_abs", "mean_abs")
            print(f"| {name} | {run} | {outcome} | {stats(net)} | {lat} | {pct(cov.get('all'))} / {net_cov} | {yl} |")


if __name__ == "__main__":
    main()
