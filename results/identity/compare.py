"""Compares the folders check.sh wrote: before vs before-again (what a rerun of one
build changes: measurement) and before vs after (what the change changes). Paths are
compared with the side's folder and the build's folder taken out. Exit 0 when every difference between
before and after is also one between before and before-again."""

import csv
import io
import json
import os
import sys

work = sys.argv[1]
# The two builds' folders appear in each batch's recorded command line.
bins = [os.path.realpath(b).encode() for b in sys.argv[2:]]


def files(root):
    out = {}
    for d, _, names in os.walk(root):
        for n in names:
            p = os.path.join(d, n)
            out[os.path.relpath(p, root)] = p
    return out


def normal(data, side):
    data = data.replace(os.path.join(work, side).encode(), os.path.join(work, "SIDE").encode())
    for b in bins:
        data = data.replace(b, b"BIN")
    return data


def leaves(v, at=""):
    if isinstance(v, dict):
        for k, x in v.items():
            yield from leaves(x, f"{at}.{k}" if at else k)
    elif isinstance(v, list):
        for i, x in enumerate(v):
            yield from leaves(x, f"{at}[{i}]")
    else:
        yield at, v


def what_differs(name, a, b):
    """The parts of a file that differ: CSV columns, JSON keys, or the whole file."""
    if name.endswith(".csv"):
        ra = list(csv.reader(io.StringIO(a.decode())))
        rb = list(csv.reader(io.StringIO(b.decode())))
        if not ra or not rb or ra[0] != rb[0]:
            return {"<header>"}
        if len(ra) != len(rb):
            return {"<row count>"}
        cols = set()
        for x, y in zip(ra[1:], rb[1:]):
            for i, h in enumerate(ra[0]):
                if (x[i] if i < len(x) else None) != (y[i] if i < len(y) else None):
                    cols.add(h)
        return cols or {"<quoting or line ends>"}
    if name.endswith(".json"):
        try:
            ja, jb = dict(leaves(json.loads(a))), dict(leaves(json.loads(b)))
        except ValueError:
            return {"<not json>"}
        keys = {k for k in ja.keys() | jb.keys() if ja.get(k, "<absent>") != jb.get(k, "<absent>")}
        return keys or {"<layout>"}
    return {"<bytes>"}


def compare(x, y):
    fx, fy = files(os.path.join(work, x)), files(os.path.join(work, y))
    diff = {}
    for name in sorted(fx.keys() | fy.keys()):
        if name not in fx or name not in fy:
            diff[name] = {f"<only in {x if name in fx else y}>"}
            continue
        a = normal(open(fx[name], "rb").read(), x)
        b = normal(open(fy[name], "rb").read(), y)
        if a != b:
            diff[name] = what_differs(name, a, b)
    return len(fx | fy), diff


def generic(name):
    # Run folders are named by their parameters; one line per kind of file.
    parts = name.split(os.sep)
    return os.sep.join("*" if p.startswith(("alpha", "improved", "jitter")) and i > 0 else p
                       for i, p in enumerate(parts))


def report(title, total, diff):
    print(f"== {title}: {total} files, {len(diff)} differ")
    kinds = {}
    for name, parts in diff.items():
        kinds.setdefault(generic(name), [0, set()])
        kinds[generic(name)][0] += 1
        kinds[generic(name)][1] |= parts
    for k, (n, parts) in sorted(kinds.items()):
        print(f"   {k} ({n}): {', '.join(sorted(parts))}")


n0, noise = compare("before", "before-again")
n1, change = compare("before", "after")
report("before vs before-again (the same build twice)", n0, noise)
report("before vs after", n1, change)
ok = True
for run, replayed in [("run", "replay"), ("faults", "faults-replay")]:
    cross = os.path.join(work, "cross", run)
    if not os.path.exists(os.path.join(cross, "metrics.csv")):
        print(f"== the after build did not replay the before build's {run}.swarm")
        ok = False
        continue
    for f in ["metrics.csv", "events.csv", "poses.csv", "summary.json", "scenario.toml"]:
        p, q = os.path.join(work, "before", replayed, f), os.path.join(cross, f)
        if os.path.exists(p) or os.path.exists(q):
            same = os.path.exists(p) and os.path.exists(q) and \
                normal(open(p, "rb").read(), "before/" + replayed) == \
                normal(open(q, "rb").read(), "cross/" + run)
            print(f"== before's {run}.swarm replayed by both builds: {f} "
                  f"{'identical' if same else 'DIFFERS'}")
            ok &= same
# Measurement is judged by kind of file: a rerun need not move every file's clock columns.
noisy = {}
for name, parts in noise.items():
    noisy.setdefault(generic(name), set()).update(parts)
# An async study's runs are real time: where the robots end up moves with the machine's
# load from one run to the next, even when one rerun happened to match.
ASYNC_OUTCOME = {"distance", "final.distance", "final_distance", "speed", "subswarms",
                 "final.subswarms", "final_subswarms", "connected", "final.connected",
                 "final_connected", "<bytes>"}
for name in change:
    if name.split(os.sep)[0] in ("study", "restudy"):
        noisy.setdefault(generic(name), set()).update(ASYNC_OUTCOME)
# Wall-clock times are measurement in every file, whether or not the rerun moved them;
# so is `cpu` (and `cpus`), the CPU the scheduler had the supervisor on when a
# single-CPU run was pinned (sched_getcpu in fleet/affinity.rs).
WALL = {"wall_seconds", "wall_seconds_longest_part", "step_wall_us", "ticks_per_second",
        "startup_seconds", "cpu", "cpus"}


def measured(name, part):
    return part in noisy.get(generic(name), set()) or part.split(".")[-1].split("[")[0] in WALL


extra = {name: {p for p in parts if not measured(name, p)} for name, parts in change.items()}
extra = {k: v for k, v in extra.items() if v}
if extra:
    report("differences of the change beyond a rerun's (NOT identical)", n1, extra)
    ok = False
else:
    print("== every before/after difference is one a rerun of the before build also shows")
sys.exit(0 if ok else 1)
