#!/usr/bin/env python3
"""fleet_cpu.py BIN_DIR N STEPS [supervisor run flags...]

Starts `BIN_DIR/supervisor run --robots N --steps STEPS --bin-dir BIN_DIR`, waits for 8
rows of metrics.csv, then over WINDOW seconds (env, default 8) counts the rows written
(the running ticks/s) and the CPU time (/proc/<pid>/schedstat, ns) of the medium, its
port workers, the robots, the supervisor and the kernel's kdamond, per tick. Used to
compare kept release builds in alternating runs (BENCHMARKS.md, round five).
"""
import os, sys, time, subprocess, glob
set_, n, steps = sys.argv[1], sys.argv[2], sys.argv[3]
assert os.path.isfile(f"{set_}/supervisor"), f"no supervisor in {set_}"
out = f"/tmp/cpu-{os.path.basename(set_)}-{n}"
subprocess.run(["rm", "-rf", out])
p = subprocess.Popen([f"{set_}/supervisor", "run", "--robots", n, "--steps", steps, "--bin-dir", set_, "--out", out] + sys.argv[4:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
def rows():
    m = glob.glob(out + "/**/metrics.csv", recursive=True)
    if not m: return 0
    return sum(1 for _ in open(m[0])) - 1
def sample():
    acc = {}
    for d in os.listdir("/proc"):
        if not d.isdigit(): continue
        try:
            st = open(f"/proc/{d}/stat").read()
            cmd = open(f"/proc/{d}/cmdline").read()
        except OSError: continue
        comm = st[st.index("(")+1:st.rindex(")")]
        try: t = int(open(f"/proc/{d}/schedstat").read().split()[0]) / 1e9
        except OSError: continue
        if "port-worker" in cmd: k = "worker"
        elif comm.startswith("radio-medium"): k = "medium"
        elif comm.startswith("robot-agent"): k = "robot"
        elif comm.startswith("supervisor"): k = "supervisor"
        elif comm.startswith("kdamond"): k = "kdamond"
        else: continue
        acc[k] = acc.get(k, 0) + t
    return acc
while rows() < 8 and p.poll() is None: time.sleep(0.5)
r0, a, t0 = rows(), sample(), time.time()
time.sleep(float(os.environ.get("WINDOW", "8")))
r1, b, t1 = rows(), sample(), time.time()
ticks = r1 - r0
print(f"ticks {ticks} in {t1-t0:.1f}s = {ticks/(t1-t0):.2f}/s; CPU ms per tick:", {k: round(1000*(b.get(k,0)-a.get(k,0))/max(ticks,1), 1) for k in b})
p.wait()
