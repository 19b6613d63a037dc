#!/usr/bin/env python3
"""Compares two sweep folders run by run: every metrics.csv column of every run, and
prints the columns that differ anywhere (the timing ones are expected to).

  results/transport-check/compare.py runs/ch6-iceoryx2 runs/ch6-inproc
"""
import csv
import os
import sys

a, b = sys.argv[1], sys.argv[2]
differ, runs, rows = set(), 0, 0
for r in sorted(os.listdir(os.path.join(a, "runs"))):
    A = list(csv.DictReader(open(os.path.join(a, "runs", r, "metrics.csv"))))
    B = list(csv.DictReader(open(os.path.join(b, "runs", r, "metrics.csv"))))
    if len(A) != len(B):
        sys.exit(f"{r}: {len(A)} rows against {len(B)}")
    runs, rows = runs + 1, rows + len(A)
    for x, y in zip(A, B):
        differ |= {k for k in x if x[k] != y.get(k)}
misses = sum(int(r["deadline_misses"]) for r in csv.DictReader(open(os.path.join(a, "sweep.csv"))))
print(f"{runs} runs, {rows} metrics rows; columns that differ: {sorted(differ) or 'none'}; deadline misses in {a}: {misses}")
