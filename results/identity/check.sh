#!/usr/bin/env bash
# Byte identity of a change (issue 28, item 8): the same small sweep (with its plots, a
# redraw and a 2-part merge), a timing study (with its redraw) and a recorded run with
# its replay, once with each build, every file compared.
#
#   results/identity/check.sh BEFORE_BIN_DIR AFTER_BIN_DIR [WORK_DIR]
#
# A file that differs is listed with the CSV columns or JSON keys that differ. The
# study is async (real time), so it runs twice with the BEFORE build as well: what
# differs between two runs of one build is measurement, and the change is clean when
# BEFORE vs AFTER differs in nothing more. Exit 0 when that holds.
set -u
before=$(realpath "$1") after=$(realpath "$2")
work=${3:-$(mktemp -d /tmp/identity.XXXXXX)}
mkdir -p "$work"
here=$(dirname "$(realpath "$0")")

produce() { # BIN_DIR OUT
    local bin=$1 out=$2 s="$1/supervisor"
    mkdir -p "$out"
    local grid=(--algorithms alpha,improved --sizes 10,20 --alphas 1,3 --placements 1
        --repetitions 2 --steps 100 --seed 7 --noise thesis:10 --transport inproc --jobs 1)
    "$s" sweep "${grid[@]}" --out "$out/sweep" >/dev/null 2>&1 || echo "sweep failed in $out"
    # The plots again from the files (the sweep.csv reader), into a copy.
    cp -r "$out/sweep" "$out/replot" && rm -rf "$out/replot/plots"
    "$s" plot "$out/replot" >/dev/null 2>&1 || echo "plot failed in $out"
    # The grid in two parts, merged (the reader of a part's sweep.csv, the writer again).
    for i in 1 2; do
        "$s" sweep "${grid[@]}" --shard "$i/2" --out "$out/part$i" >/dev/null 2>&1 ||
            echo "shard $i failed in $out"
    done
    "$s" sweep merge "$out/part1" "$out/part2" --out "$out/merged" >/dev/null 2>&1 ||
        echo "merge failed in $out"
    "$s" study timing --parameter jitter --values 0,0.25 --robots 5 --steps 40 \
        --repetitions 1 --seed 3 --bin-dir "$bin" --out "$out/study" >/dev/null 2>&1 ||
        echo "study failed in $out"
    cp -r "$out/study" "$out/restudy" && rm -rf "$out/restudy/plots"
    "$s" study plot "$out/restudy" >/dev/null 2>&1 || echo "study plot failed in $out"
    "$s" run --robots 8 --steps 60 --seed 4 --transport inproc --poses --out "$out/run" \
        --record "$out/run.swarm" >/dev/null 2>&1 || echo "run failed in $out"
    "$s" replay "$out/run.swarm" --out "$out/replay" >/dev/null 2>&1 ||
        echo "replay failed in $out"
    # Robot processes with a kill: events.csv has rows.
    "$s" run --robots 8 --steps 60 --seed 4 --transport iceoryx2 --kill 2@30 --bin-dir "$bin" \
        --out "$out/faults" --record "$out/faults.swarm" >/dev/null 2>&1 ||
        echo "faults run failed in $out"
    "$s" replay "$out/faults.swarm" --out "$out/faults-replay" >/dev/null 2>&1 ||
        echo "faults replay failed in $out"
}

produce "$before" "$work/before"
produce "$before" "$work/before-again"
produce "$after" "$work/after"
# The after build replays the before build's recording too.
mkdir -p "$work/cross"
for r in run faults; do
    "$after/supervisor" replay "$work/before/$r.swarm" --out "$work/cross/$r" \
        >/dev/null 2>&1 || echo "replay of the before recording $r.swarm failed"
done

python3 "$here/compare.py" "$work" "$before" "$after"
