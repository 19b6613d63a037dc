#!/bin/sh
# Ablation of the three Follow fixes of issue 15 (and the lone turn): every combination
# of follow_heading (exact|bom), follow_timing (sensed|signal), follow_priority
# (chain|pair) with lone_turn = keep, then the new default with lone_turn = uturn and the
# first reading (bom, signal, pair, uturn). Improved only, 8 and 20 robots, α 1-6, noise
# none and thesis:25, the sweep's 3 placements × 3 repetitions, 1000 steps.
# Usage: results/ablation/run.sh [SUPERVISOR] (from the repository root).
set -eu
S=${1:-target/release/supervisor}
here=results/ablation
mkdir -p runs/ablation
for h in exact bom; do for t in sensed signal; do for p in chain pair; do for l in keep; do
  name="$h-$t-$p-$l"
  printf 'follow_heading = "%s"\nfollow_timing = "%s"\nfollow_priority = "%s"\nlone_turn = "%s"\n' \
    "$h" "$t" "$p" "$l" > "$here/$name.toml"
done; done; done; done
printf 'follow_heading = "exact"\nfollow_timing = "sensed"\nfollow_priority = "chain"\nlone_turn = "uturn"\n' > "$here/exact-sensed-chain-uturn.toml"
printf 'follow_heading = "bom"\nfollow_timing = "signal"\nfollow_priority = "pair"\nlone_turn = "uturn"\n' > "$here/bom-signal-pair-uturn.toml"
for cfg in "$here"/*.toml; do
  name=$(basename "$cfg" .toml)
  for noise in none thesis:25; do
    tag=$( [ "$noise" = none ] && echo n0 || echo n25 )
    out="runs/ablation/$name-$tag"
    [ -e "$out/means.csv" ] && continue
    "$S" sweep --config "$cfg" --algorithms improved --sizes 8,20 --alphas 1-6 \
      --noise "$noise" --jobs 1 --no-plots --out "$out" > /dev/null
    mkdir -p "$here/$name-$tag"
    cp "$out/sweep.csv" "$out/means.csv" "$out/sweep.json" "$here/$name-$tag/"
  done
done
