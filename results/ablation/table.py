#!/usr/bin/env python3
"""Prints the ablation table (Markdown) from results/ablation/*-n{0,25}/means.csv.

Cells: mean final sub-swarms at tick 1000 over 9 runs, then in brackets the mean final
connected robots. Usage: python3 results/ablation/table.py (from the repository root).
"""
import csv
import glob
import os

HERE = os.path.dirname(os.path.abspath(__file__))
ORDER = [
    "exact-sensed-chain-keep",
    "bom-sensed-chain-keep",
    "exact-signal-chain-keep",
    "exact-sensed-pair-keep",
    "bom-signal-chain-keep",
    "bom-sensed-pair-keep",
    "exact-signal-pair-keep",
    "bom-signal-pair-keep",
    "exact-sensed-chain-uturn",
    "bom-signal-pair-uturn",
]


def load(name, tag):
    path = os.path.join(HERE, f"{name}-{tag}", "means.csv")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return {(int(r["robots"]), int(r["alpha"])): r for r in csv.DictReader(f)}


for tag, label in [("n0", "noise none"), ("n25", "noise thesis:25")]:
    print(f"\n{label}: mean sub-swarms [mean connected] at tick 1000, 9 runs per cell\n")
    head = "| heading, timing, priority, lone turn |"
    for n in (8, 20):
        head += "".join(f" {n}r α{a} |" for a in range(1, 7))
    print(head)
    print("|---" * 13 + "|")
    for name in ORDER:
        rows = load(name, tag)
        if rows is None:
            continue
        line = "| " + name.replace("-", ", ") + " |"
        for n in (8, 20):
            for a in range(1, 7):
                r = rows.get((n, a))
                if r is None:
                    line += " - |"
                else:
                    s = float(r["final_subswarms_mean"])
                    c = float(r["final_connected_mean"])
                    line += f" {s:.2f} [{c:.1f}] |"
        print(line)
