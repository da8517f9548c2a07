#!/usr/bin/env bash
# Cost per sample against the number of followers, for `muv sim` (one process) and `muv run`
# (lockstep, one process per follower on iceoryx2), on the same generated scenario
# (`muv gen --followers N`, a chain on the helix).
#
#   scripts/bench-scale.sh                      # N = 4 8 16 32 64; run 3x 10 s, sim 5x 50 s
#   NS="4 16" REPS=1 SIM_REPS=1 D=20 SIM_D=20 scripts/bench-scale.sh   # fewer
#   CSV=docs/bench-scale.csv FIG=docs/figures/bench-scale.png scripts/bench-scale.sh
#
# Builds the release binary once (or takes MUV, a muv executable), then per N and mode runs
# REPS (sim: SIM_REPS) times with `--quiet --no-plot --out <tmp>` and records from report.json
# the wall time of the run (`wall_s`: the simulation loop, start-up and output excluded), µs
# per sample, µs per sample per follower, the real-time factor and (run) the round trip
# p50/p99; from /usr/bin/time (or perf stat, if GNU time is missing) the context switches of
# the whole process tree (the command and every child it waited for) and its total time.
# Context switches per sample are given raw (start-up included) and marginal: each (mode, N)
# also runs once with a 0.1 s scenario, and (cs - cs_0.1s) / (steps - steps_0.1s) is the cost
# of one more sample. Writes CSV (default docs/bench-scale.csv), then draws FIG with
# examples/plot_scale.rs, which also prints the least-squares fit of cost per sample vs N. Ends
# by itself: every command runs under `timeout`; the run directories live in a temporary
# directory removed at the end.
#
# Needs, installed beforehand (the script installs nothing): cargo, jq (reads report.json), awk,
# coreutils `timeout`; for the context-switch columns GNU time at /usr/bin/time (Debian/Ubuntu
# package `time`) or `perf`, without either they are NA.
set -euo pipefail

cd "$(dirname "$0")/.."
ROOT=$PWD
NS=${NS:-"4 8 16 32 64"}
REPS=${REPS:-3}
CSV=${CSV:-docs/bench-scale.csv}
FIG=${FIG:-docs/figures/bench-scale.png}
TIMEOUT=${TIMEOUT:-300}

# Simulated seconds (override with D=… and SIM_D=…). `muv run` is measured over the first 10 s
# for every N (64 followers: ~1.5 s of loop + ~4 s of start-up). `muv sim` costs ~10x less per
# sample, so 10 s would be 10–150 ms of loop, where one preemption by another process is a
# large error: it runs the first 50 s instead, 5 times. The cost of a sample hardly depends on
# the phase (64 followers, sim: 88–125 µs for any duration from 1 s to 150 s, no trend).
D=${D:-10}
SIM_D=${SIM_D:-50}
SIM_REPS=${SIM_REPS:-5}
duration_for() { if [[ $1 == sim ]]; then echo "$SIM_D"; else echo "$D"; fi; }
reps_for() { if [[ $1 == sim ]]; then echo "$SIM_REPS"; else echo "$REPS"; fi; }

echo "== machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), kernel $(uname -r)"
echo "== load at start: $(cut -d' ' -f1-3 /proc/loadavg)"

command -v jq >/dev/null || { echo "jq is needed to read report.json (install it first)" >&2; exit 1; }

if [[ -z "${MUV:-}" ]]; then
    echo "== building release once"
    cargo build --release --quiet
    MUV=$ROOT/target/release/muv
fi

# How to count context switches of a process tree.
COUNTER=none
if [[ -x /usr/bin/time ]] && /usr/bin/time -f %c true 2>/dev/null; then
    COUNTER=time
elif command -v perf >/dev/null && perf stat -x, -e context-switches true >/dev/null 2>&1; then
    COUNTER=perf
fi
echo "== context switches counted with: $COUNTER"

WORK=$(mktemp -d /tmp/muv-bench-scale.XXXXXX)
trap 'rm -rf "$WORK"' EXIT

# measure CMD...: runs the command, sets M_CS (context switches or NA) and
# M_CMD_S (total seconds of the command).
measure() {
    local meas=$WORK/meas
    rm -f "$meas"
    local t0 ns
    t0=$(date +%s%N)
    case $COUNTER in
    time)
        timeout "$TIMEOUT" /usr/bin/time -o "$meas" -f '%c %w %e' "$@"
        read -r inv vol _ <"$meas"
        M_CS=$((inv + vol))
        ;;
    perf)
        timeout "$TIMEOUT" perf stat -x, -o "$meas" -e context-switches "$@"
        M_CS=$(awk -F, '/context-switches/ {print $1}' "$meas")
        ;;
    *)
        timeout "$TIMEOUT" "$@"
        M_CS=NA
        ;;
    esac
    ns=$(($(date +%s%N) - t0))
    printf -v M_CMD_S '%d.%09d' $((ns / 1000000000)) $((ns % 1000000000))
}

jqr() { jq -r "$1" "$2"; }
# calc EXPR: floating-point arithmetic (awk is everywhere, bc is not).
calc() { awk "BEGIN { printf \"%.9g\", $1 }"; }
# f VALUE DIGITS: a number with DIGITS decimals, NA stays NA.
f() { if [[ $1 == NA ]]; then echo NA; else printf "%.${2}f" "$1"; fi; }

echo "mode,followers,rep,duration_s,steps,wall_s,cmd_s,us_per_sample,us_per_sample_per_follower,ctx_switches,ctx_per_sample,ctx_per_sample_marginal,realtime_factor,rt_p50_us,rt_p99_us,launcher_wall_s,load1" >"$CSV"

printf '%-4s %4s %3s %6s %6s %8s %8s %10s %12s %9s %9s %9s %9s\n' \
    mode N rep D steps wall_s cmd_s us/sample us/sample/N cs/sample cs_marg RTF rt_p99
for n in $NS; do
    fleet=$WORK/fleet-$n.toml
    "$MUV" gen --followers "$n" >"$fleet"
    for mode in sim run; do
        d=$(duration_for "$mode")
        # Start-up baseline: the same command with 10 samples.
        out=$WORK/$mode-$n-base
        measure "$MUV" "$mode" "$fleet" --set scenario.duration=0.1 --quiet --no-plot --out "$out"
        base_cs=$M_CS
        base_steps=$(jqr .steps "$out/report.json")
        rm -rf "$out"
        for rep in $(seq 1 "$(reps_for "$mode")"); do
            out=$WORK/$mode-$n-$rep
            load1=$(cut -d' ' -f1 /proc/loadavg)
            measure "$MUV" "$mode" "$fleet" --set scenario.duration="$d" --quiet --no-plot --out "$out"
            r=$out/report.json
            steps=$(jqr .steps "$r")
            wall=$(jqr .wall_s "$r")
            rtf=$(jqr .realtime_factor "$r")
            p50=$(jqr '.runtime.round_trip_us[0] // "NA"' "$r")
            p99=$(jqr '.runtime.round_trip_us[1] // "NA"' "$r")
            lw=$(jqr '.runtime.launcher_wall_s // "NA"' "$r")
            us=$(calc "$wall * 1000000 / $steps")
            usn=$(calc "$us / $n")
            if [[ $M_CS == NA ]]; then
                csps=NA
                csm=NA
            else
                csps=$(calc "$M_CS / $steps")
                csm=$(calc "($M_CS - $base_cs) / ($steps - $base_steps)")
            fi
            echo "$mode,$n,$rep,$d,$steps,$(f "$wall" 4),$(f "$M_CMD_S" 3),$(f "$us" 2),$(f "$usn" 3),$M_CS,$(f "$csps" 2),$(f "$csm" 2),$(f "$rtf" 2),$(f "$p50" 1),$(f "$p99" 1),$(f "$lw" 3),$load1" >>"$CSV"
            printf '%-4s %4s %3s %6s %6s %8.3f %8.2f %10.1f %12.2f %9s %9s %9.1f %9s\n' \
                "$mode" "$n" "$rep" "$d" "$steps" "$wall" "$M_CMD_S" "$us" "$usn" "$(f "$csps" 1)" "$(f "$csm" 1)" "$rtf" "$(f "$p99" 1)"
            rm -rf "$out"
        done
    done
done
echo "== load at end: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== wrote $CSV"

cargo run --release --quiet --example plot_scale -- "$CSV" "$FIG"
