#!/bin/bash
# The issue's async check: one process per robot over iceoryx2, async timing with jitter
# 0.2 and 10 % radio loss, 20 and 50 robots; prints the last metrics row of each run.
#   results/robust/async.sh BIN OUT VARIANT SEED... (e.g. target/release runs/async robust 9001 9002 9003)
set -eu
bin=$1 out=$2 variant=$3; shift 3
mkdir -p "$out"
for n in 20 50; do
  for seed in "$@"; do
    d="$out/$variant-n$n-s$seed"
    [ -f "$d/metrics.csv" ] || "$bin/supervisor" run --robots "$n" --steps 1000 --seed "$seed" \
      --timing async --jitter 0.2 --radio-loss 0.1 --variant "$variant" --out "$d" >/dev/null 2>&1 || true
    last=$(tail -1 "$d/metrics.csv")
    echo "$variant robots=$n seed=$seed tick,alive,connected,subswarms,distance=$(echo "$last" | cut -d, -f1-5)"
  done
done
