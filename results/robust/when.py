#!/usr/bin/env python3
"""When the runs of a grid that did not end whole first split: for each noise folder
OUT/LABEL-NOISE of results/robust/grid.py, the failing runs' first tick with more than one
sub-swarm, and how many robots were left connected at the end.

  results/robust/when.py OUT [--label robust]
"""

import argparse
import csv
import glob
import os


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--label", default="robust")
    a = ap.parse_args()
    for d in sorted(glob.glob(os.path.join(a.out, f"{a.label}-*"))):
        rows = [r for r in csv.DictReader(open(os.path.join(d, "sweep.csv")))
                if r["reason"] == "completed" and r["final_subswarms"] != "1"]
        firsts = []
        for r in rows:
            with open(os.path.join(d, r["dir"], "metrics.csv")) as f:
                first = next(int(m["tick"]) for m in csv.DictReader(f) if int(m["subswarms"]) > 1)
            firsts.append(first)
        firsts.sort()
        early = sum(1 for t in firsts if t <= 20)
        print(f"{os.path.basename(d)}: {len(rows)} not whole; first split by tick 20 in {early}; "
              f"first-split ticks {firsts}")


if __name__ == "__main__":
    main()
