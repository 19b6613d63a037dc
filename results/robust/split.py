#!/usr/bin/env python3
"""Where a swarm splits: reads a run's poses.csv (a run with `--poses`) and prints, for
the last tick the live robots went from one sub-swarm to more, the links that broke
(pairs within r at the tick before, beyond r at the split tick, whose loss split the
swarm) and the states, headings and ranges of both robots over the ticks before it.

  results/robust/split.py RUN_DIR [--radius 1.0] [--before 8]
"""

import argparse
import csv
import math
import os


def read(path):
    ticks = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            t = int(row["tick"])
            ticks.setdefault(t, []).append(row)
    return ticks


def components(rows, r):
    live = [i for i, p in enumerate(rows) if p["alive"] in ("1", "true")]
    parent = {i: i for i in live}

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a in live:
        for b in live:
            if a < b and dist(rows[a], rows[b]) <= r:
                parent[find(a)] = find(b)
    groups = {}
    for i in live:
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values(), key=len, reverse=True)


def dist(p, q):
    return math.hypot(float(p["x"]) - float(q["x"]), float(p["y"]) - float(q["y"]))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--radius", type=float, default=1.0)
    ap.add_argument("--before", type=int, default=8)
    a = ap.parse_args()
    ticks = read(os.path.join(a.run, "poses.csv"))
    order = sorted(ticks)
    counts = {t: len(components(ticks[t], a.radius)) for t in order}
    split = None
    for prev, t in zip(order, order[1:]):
        if counts[prev] == 1 and counts[t] > 1:
            split = t
    print(f"sub-swarms at the end: {counts[order[-1]]}; last split at tick {split}")
    if split is None:
        return
    before, at = ticks[split - 1], ticks[split]
    groups = components(at, a.radius)
    side = {i: g for g, members in enumerate(groups) for i in members}
    print("pieces:", [len(g) for g in groups])
    broken = [
        (i, j)
        for i in side
        for j in side
        if i < j and side[i] != side[j] and dist(before[i], before[j]) <= a.radius
    ]
    for i, j in broken:
        print(f"\nlink {i}-{j} (pieces {side[i]} / {side[j]})")
        for t in range(max(order[0], split - a.before), split + 1):
            p, q = ticks[t][i], ticks[t][j]
            print(
                f"  t{t:5d} d={dist(p, q):.3f}  {i}: {p['state']:>10} h={float(p['heading']):+.2f}"
                f"   {j}: {q['state']:>10} h={float(q['heading']):+.2f}"
            )


if __name__ == "__main__":
    main()
