#!/usr/bin/env python3
"""Follow waves at the start of a run: how a chain's heading floods the swarm.

With chain priority every follower copies its leader's broadcast heading exactly, so a
chain's heading spreads one hop a tick from its root, and the highest root's wave takes
over the lower ones it meets. This reads a run's poses.csv (`supervisor run ... --poses`)
and prints, for each tick up to --ticks: the share of live robots on the most common
heading (the winning wave), how many distinct waves (headings held by at least three
robots) there are, and the flips: followers ("bridge" state) whose heading turned by more
than 90° that tick, each one a hop where the pair across the wave front separates by up to
2·d before the follower copies the turn a tick later.

  results/robust/waves.py RUN_DIR [--ticks 20]
"""

import argparse
import csv
import math
import os
from collections import Counter


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--ticks", type=int, default=20)
    a = ap.parse_args()
    ticks = {}
    with open(os.path.join(a.run, "poses.csv")) as f:
        for row in csv.DictReader(f):
            t = int(row["tick"])
            if t <= a.ticks:
                ticks.setdefault(t, {})[int(row["id"])] = row
    total_flips = 0
    print("tick  top-wave  waves  flips")
    for t in sorted(ticks):
        live = {i: r for i, r in ticks[t].items() if r["alive"] in ("1", "true")}
        counts = Counter(r["heading"] for r in live.values())
        top = counts.most_common(1)[0][1] if counts else 0
        waves = sum(1 for c in counts.values() if c >= 3)
        flips = 0
        if t - 1 in ticks:
            for i, r in live.items():
                before = ticks[t - 1].get(i)
                if before is None or r["state"] != "bridge":
                    continue
                turn = abs(math.remainder(float(r["heading"]) - float(before["heading"]), math.tau))
                flips += turn > math.pi / 2
        total_flips += flips
        print(f"{t:4}  {top / max(len(live), 1):7.0%}  {waves:5}  {flips:5}")
    print(f"flips in ticks 1-{a.ticks}: {total_flips}")


if __name__ == "__main__":
    main()
