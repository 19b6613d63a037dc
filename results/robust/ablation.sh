#!/bin/bash
# The robust variant with each rule set back to the thesis's reading in turn, on the
# issue-27 grid (results/robust/grid.py); prints the "all" line of each.
#   results/robust/ablation.sh BIN OUT SEED RUNS
set -eu
bin=$1 out=$2 seed=$3 runs=$4
here=$(dirname "$0")
for rule in "-" range_estimate=raw range_sharing=own vanished=drop avoid_closing=range \
    avoid_contact=ignore avoid_until=turn avoid_until=clear avoid_until=apart avoid_again=any \
    regain_turn=random avoid_broadcast=turned annulus=fixed broadcast_gap=drop \
    mutual_follow=rank start=move; do
  if [ "$rule" = - ]; then set_=(); label=robust; else set_=(--set "$rule"); label=${rule/=/-}; fi
  # One folder: the reference sweep (noise-free thesis) is run once for all labels.
  line=$("$here/grid.py" --bin "$bin" --out "$out" --label "$label" --variant robust \
    --seed "$seed" --runs "$runs" "${set_[@]}" 2>/dev/null | tail -1)
  echo "| $rule ${line#| all }"
done
