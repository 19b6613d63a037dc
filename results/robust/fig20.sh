#!/bin/bash
# Fig 20 under each reading of the thesis's noise model (§6.5): improved, 20 robots,
# α 1, 5, 10, 1000 ticks, inproc. Prints means.csv's sub-swarms and connected per α.
#   results/robust/fig20.sh BIN OUT VARIANT SEED RUNS
set -eu
bin=$1 out=$2 variant=$3 seed=$4 runs=$5
mkdir -p "$out"
printf 'variant = "%s"\n' "$variant" > "$out/$variant.toml"
for noise in thesis:25 uniform:25 thesis-pair:25 uniform-pair:25; do
  d="$out/$variant-${noise/:/}"
  [ -f "$d/means.csv" ] || "$bin/supervisor" sweep --config "$out/$variant.toml" --algorithms improved \
    --sizes 20 --alphas 1,5,10 --placements "$runs" --repetitions 1 --seed "$seed" --steps 1000 \
    --noise "$noise" --transport inproc --jobs 2 --no-plots --out "$d" >/dev/null
  python3 - "$d" "$noise" <<'PY'
import csv, sys
rows = [r for r in csv.DictReader(open(sys.argv[1] + "/sweep.csv")) if r["reason"] == "completed"]
out = []
for a in sorted({int(r["alpha"]) for r in rows}):
    c = [r for r in rows if int(r["alpha"]) == a]
    sub = sum(int(r["final_subswarms"]) for r in c) / len(c)
    ones = sum(r["final_subswarms"] == "1" for r in c)
    con = sum(int(r["final_connected"]) for r in c) / len(c)
    out.append(f"α {a}: {sub:.2f} sub-swarms ({ones}/{len(c)} one), {con:.1f} connected")
print(sys.argv[2], "; ".join(out))
PY
done
