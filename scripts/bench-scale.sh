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
# REPS (sim: SIM_REPS) times with `--quiet --no-plot --out <tmp>` and records what `muv report
# --runtime` prints of each run: the wall time of the run (`wall_s`: the simulation loop,
# start-up and output excluded), µs per sample, the real-time factor and (run) the round trip
# p50/p99 and the whole command's time; from /usr/bin/time (or perf stat, if GNU time is missing)
# the context switches of the whole process tree (the command and every child it waited for) and
# its total time. Context switches per sample are given raw (start-up included) and marginal:
# each (mode, N) also runs once with a 0.1 s scenario, and (cs - cs_0.1s) / (steps - steps_0.1s)
# is the cost of one more sample. Writes CSV (default docs/bench-scale.csv), prints `muv report
# --runtime --markdown` of the runs (the median of each mode and N), then draws FIG with
# examples/plot_scale.rs, which also prints the least-squares fit of cost per sample vs N. Ends
# by itself: every command runs under `timeout`; the run directories live in a temporary
# directory removed at the end.
#
# Needs, installed beforehand (the script installs nothing): cargo, coreutils `timeout`; for the
# context-switch columns GNU time at /usr/bin/time (Debian/Ubuntu package `time`) or `perf`,
# without either they are NA.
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
        # perf stat -x,: "count,unit,event,…"; the count of the context-switches line.
        local line
        M_CS=NA
        while IFS=, read -r -a line; do
            if [[ ${line[2]:-} == context-switches ]]; then M_CS=${line[0]}; fi
        done <"$meas"
        ;;
    *)
        timeout "$TIMEOUT" "$@"
        M_CS=NA
        ;;
    esac
    ns=$(($(date +%s%N) - t0))
    printf -v M_CMD_S '%d.%03d' $((ns / 1000000000)) $((ns % 1000000000 / 1000000))
}

# cells DIR: the run's `muv report --runtime` line, column by column, in C.
. scripts/report-cells.sh
# na VALUE: muv's `-` (no value) as the CSV's NA.
na() { if [[ $1 == - ]]; then echo NA; else echo "$1"; fi; }
# ratio A B: A / B with two decimals, for the context switches (the shell's counts, no number of
# muv's) per sample, in the shell's integer arithmetic; NA when A is.
ratio() {
    [[ $1 == NA ]] && echo NA && return
    local n=$(($1 * 100 / $2)) s=
    ((n < 0)) && s=- && n=$((-n))
    printf '%s%d.%02d' "$s" $((n / 100)) $((n % 100))
}

echo "mode,followers,rep,duration_s,steps,wall_s,cmd_s,us_per_sample,ctx_switches,ctx_per_sample,ctx_per_sample_marginal,realtime_factor,rt_p50_us,rt_p99_us,launcher_wall_s,load1" >"$CSV"

printf '%-4s %4s %3s %6s %6s %9s %9s\n' mode N rep D steps cs/sample cs_marg
runs=()
for n in $NS; do
    fleet=$WORK/fleet-$n.toml
    "$MUV" gen --followers "$n" >"$fleet"
    for mode in sim run; do
        d=$(duration_for "$mode")
        # Start-up baseline: the same command with 10 samples.
        out=$WORK/$mode-$n-base
        measure "$MUV" "$mode" "$fleet" --set scenario.duration=0.1 --quiet --no-plot --out "$out"
        base_cs=$M_CS
        cells "$out"
        base_steps=${C[steps]}
        rm -rf "$out"
        for rep in $(seq 1 "$(reps_for "$mode")"); do
            out=$WORK/$mode-$n-$rep
            load1=$(cut -d' ' -f1 /proc/loadavg)
            measure "$MUV" "$mode" "$fleet" --set scenario.duration="$d" --quiet --no-plot --out "$out"
            # Only report.json is kept, for the table at the end.
            find "$out" -mindepth 1 ! -name report.json -delete
            runs+=("$out")
            cells "$out"
            steps=${C[steps]}
            csps=$(ratio "$M_CS" "$steps")
            csm=NA
            [[ $M_CS == NA ]] || csm=$(ratio $((M_CS - base_cs)) $((steps - base_steps)))
            echo "$mode,$n,$rep,$d,$steps,${C[wall_s]},$M_CMD_S,${C[us_per_sample]},$M_CS,$csps,$csm,${C[x_realtime]},$(na "${C[rt_p50_us]}"),$(na "${C[rt_p99_us]}"),$(na "${C[launcher_s]}"),$load1" >>"$CSV"
            printf '%-4s %4s %3s %6s %6s %9s %9s\n' "$mode" "$n" "$rep" "$d" "$steps" "$csps" "$csm"
        done
    done
done
echo
"$MUV" report --runtime --markdown "${runs[@]}"
echo
echo "== load at end: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== wrote $CSV"

cargo run --release --quiet --example plot_scale -- "$CSV" "$FIG"
