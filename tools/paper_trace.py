#!/usr/bin/env python3
"""Where the `paper` method's error under the net comes from, from a run's own outputs.

    tools/paper_trace.py RUN_DIR...      (an `experiment` run folder of the `paper` method)

The paper's method re-anchors the odometer at every row end: its pose is then the odometer's map,
started afresh from the scan taken at the reset. For every stretch between two resets on which the
pose came from the LiDAR, this splits the error (estimate − truth, in the truth's heading) into its
along-track part (the pose's age: the method uses the odometer's pose as it comes) and its
cross-track part, and fits the cross-track part's growth with the distance driven since the reset:
the slope is the yaw error of the map made at the reset (°), the intercept its offset there.
"""
import json
import math
import sys


def tum(path, t0):
    """TUM poses by their time since `t0` (the run's first tick)."""
    rows, base = {}, None
    for line in open(path):
        if line.startswith("#") or not line.strip():
            continue
        t, x, y, z, qx, qy, qz, qw = map(float, line.split()[:8])
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        base = t - t0 if base is None else base
        rows[round(t - base, 3)] = (x, y, yaw)
    return rows


def fit(d, e):
    n = len(d)
    md, me = sum(d) / n, sum(e) / n
    sdd = sum((a - md) ** 2 for a in d)
    slope = sum((a - md) * (b - me) for a, b in zip(d, e)) / sdd if sdd > 0 else 0.0
    return slope, me - slope * md


def trace(run):
    ticks = [json.loads(l) for l in open(f"{run}/timeline.jsonl")]
    est, truth = tum(f"{run}/estimate.tum", ticks[0]["t_s"]), tum(f"{run}/truth.tum", ticks[0]["t_s"])
    resets = [e["t_s"] for e in map(json.loads, open(f"{run}/events.jsonl")) if e.get("event") == "odometer_reset"]
    print(f"{run}")
    print("  reset at (s) | LiDAR ticks | under the net | driven (m) | along-track mean (m) | map yaw error (°) | offset at reset (m) | error at the end (m)")
    yaws = []
    for k, t0 in enumerate(resets):
        t1 = resets[k + 1] if k + 1 < len(resets) else math.inf
        rows, driven, last = [], 0.0, None
        for tick in ticks:
            t = round(tick["t_s"], 3)
            if not (t0 < t < t1) or t not in est or t not in truth:
                continue
            tx, ty, tyaw = truth[t]
            if last is not None:
                driven += math.hypot(tx - last[0], ty - last[1])
            last = (tx, ty)
            if tick.get("source") != "lidar":
                continue
            ex, ey = est[t][0] - tx, est[t][1] - ty
            along = ex * math.cos(tyaw) + ey * math.sin(tyaw)
            cross = -ex * math.sin(tyaw) + ey * math.cos(tyaw)
            rows.append((driven, along, cross, tick.get("under_net", False)))
        if len(rows) < 20:
            continue
        slope, offset = fit([r[0] for r in rows], [r[2] for r in rows])
        yaw = math.degrees(math.atan(slope))
        yaws.append(yaw)
        net = sum(r[3] for r in rows)
        along = sum(r[1] for r in rows) / len(rows)
        end = math.hypot(rows[-1][1], rows[-1][2])
        print(f"  {t0:12.2f} | {len(rows):11d} | {net:13d} | {rows[-1][0]:10.1f} | {along:20.3f} | {yaw:17.3f} | {offset:19.3f} | {end:.3f}")
    if yaws:
        m = sum(yaws) / len(yaws)
        s = math.sqrt(sum((y - m) ** 2 for y in yaws) / max(1, len(yaws) - 1))
        print(f"  map yaw error over {len(yaws)} stretches: mean {m:+.3f}°, sd {s:.3f}°")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for run in sys.argv[1:]:
        trace(run)
