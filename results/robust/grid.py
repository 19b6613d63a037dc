#!/usr/bin/env python3
"""Runs the issue-27 target grid with `supervisor sweep` and prints its table.

One sweep per noise model: improved, sizes × α, K layouts (placements K × repetitions 1,
seeds S..S+K-1), inproc, two runs at a time. A cell reads
`ones/K  dist%  conn  nc`: runs with one sub-swarm at the last tick, mean final distance
as a percentage of the reference (the noise-free `thesis` variant on the same seeds),
mean connected robots at the last tick, and near contacts per robot-tick
(×10⁻³; pairs truly closer than r_a/4, from metrics.csv). The reference sweep is run
too, into OUT/reference, unless it is there already.

  results/robust/grid.py --bin target/release --out runs/grid [--variant robust]
      [--seed 1001] [--runs 10] [--set key=value ...] [--noises none,thesis:25,...]

Every sweep folder is kept (sweep.csv, means.csv, sweep.json and the runs), so a table
can be printed again from the folders alone with --table-only.
"""

import argparse
import csv
import os
import subprocess
import sys

NOISES = "none,thesis:25,uniform:25,gaussian:0.1"


def sweep(args, label, noise, variant, settings):
    out = os.path.join(args.out, f"{label}-{noise.replace(':', '')}")
    if os.path.exists(os.path.join(out, "sweep.csv")):
        return out
    os.makedirs(args.out, exist_ok=True)
    config = os.path.join(args.out, f"{label}.toml")
    with open(config, "w") as f:
        f.write(f'variant = "{variant}"\n')
        for kv in settings:
            k, v = kv.split("=", 1)
            f.write(f"{k} = {v if v.replace('.', '').isdigit() or v in ('true', 'false') else repr(v).replace(chr(39), chr(34))}\n")
    cmd = [
        os.path.join(args.bin, "supervisor"), "sweep", "--config", config,
        "--algorithms", "improved", "--sizes", args.sizes, "--alphas", args.alphas,
        "--placements", str(args.runs), "--repetitions", "1", "--seed", str(args.seed),
        "--steps", str(args.steps), "--noise", noise, "--jobs", str(args.jobs),
        "--no-plots", "--out", out,
    ]
    if args.transport:
        cmd += ["--transport", args.transport]
    print("+", " ".join(cmd), file=sys.stderr, flush=True)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return out


def rows(folder):
    with open(os.path.join(folder, "sweep.csv")) as f:
        return [r for r in csv.DictReader(f) if r["reason"] == "completed"]


def cells(folder):
    out = {}
    for r in rows(folder):
        out.setdefault((int(r["robots"]), int(r["alpha"])), []).append(r)
    return out


def near_rate(r):
    return int(r["near_contacts"]) / (int(r["robots"]) * max(1, int(r["ticks_recorded"])))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--bin", default="target/release")
    p.add_argument("--out", required=True)
    p.add_argument("--variant", default="robust")
    p.add_argument("--label", default=None)
    p.add_argument("--seed", type=int, default=1001)
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--sizes", default="12,30,50,100")
    p.add_argument("--alphas", default="1,3")
    p.add_argument("--noises", default=NOISES)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--transport", default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--table-only", action="store_true")
    args = p.parse_args()
    label = args.label or args.variant
    noises = args.noises.split(",")
    if not args.table_only:
        ref = sweep(args, "reference", "none", "thesis", [])
        folders = {n: sweep(args, label, n, args.variant, args.set) for n in noises}
    else:
        ref = os.path.join(args.out, "reference-none")
        folders = {n: os.path.join(args.out, f"{label}-{n.replace(':', '')}") for n in noises}
    refc = cells(ref)
    table = {n: cells(f) for n, f in folders.items()}
    print(f"variant {args.variant} ({label}); {' '.join(args.set) or 'no overrides'}; seeds {args.seed}..{args.seed + args.runs - 1}, {args.steps} ticks")
    print("cell: one sub-swarm at the end / runs · mean distance % of noise-free thesis · mean connected · near contacts per robot-tick ×1e-3")
    print("| robots | α | reference (thesis, none) | " + " | ".join(noises) + " |")
    print("|---:|---:|---|" + "---|" * len(noises))
    totals = {n: [0, 0] for n in noises}
    for key in sorted(refc):
        rr = refc[key]
        rd = sum(float(r["final_distance"]) for r in rr) / len(rr)
        rnear = sum(near_rate(r) for r in rr) / len(rr)
        ones = sum(r["final_subswarms"] == "1" for r in rr)
        line = f"| {key[0]} | {key[1]} | {ones}/{len(rr)} · {rd:.1f} u · {sum(int(r['final_connected']) for r in rr) / len(rr):.1f} · {1e3 * rnear:.2f} |"
        for n in noises:
            c = table[n].get(key, [])
            if not c:
                line += " – |"
                continue
            ones = sum(r["final_subswarms"] == "1" for r in c)
            totals[n][0] += ones
            totals[n][1] += len(c)
            d = sum(float(r["final_distance"]) for r in c) / len(c)
            conn = sum(int(r["final_connected"]) for r in c) / len(c)
            near = sum(near_rate(r) for r in c) / len(c)
            line += f" {ones}/{len(c)} · {100 * d / rd if rd else 0:.0f} % · {conn:.1f} · {1e3 * near:.2f} |"
        print(line)
    print("| all | | | " + " | ".join(f"{t[0]}/{t[1]}" for t in totals.values()) + " |")


if __name__ == "__main__":
    main()
