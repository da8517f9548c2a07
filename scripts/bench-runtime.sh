#!/usr/bin/env bash
# The default helix (topology/helix.toml, 4 followers, 150 s) side by side: `muv sim` (one
# process), `muv run` (lockstep, a process per follower on iceoryx2) and a 10 s `muv run
# --realtime 1`; then a 16-follower real-time run (the fleet of `muv run --followers 16`,
# generated with `muv gen --followers 16`; 60 s by default). Prints Markdown tables.
#
#   scripts/bench-runtime.sh
#   REPS=5 RT16_SECONDS=60 RT16_REPS=1 scripts/bench-runtime.sh   # RT16_REPS=0 skips the last part
#
# The tables are `muv report --runtime --markdown` of the runs: a line per run, the median of
# each kind's REPS (sim, run, rt), µs per sample against the sims' median (`--baseline sim`),
# the loop's wall_s, × real time, the round trip p50/p99/max (lockstep: publishing a sample's
# states → last step-done), and in real time the deadline misses, late commands and the jitter
# p50/p99/max (lateness of a sample's start against the wall-clock schedule); `launcher s` is the
# whole `muv run` (process start-up, spawning the followers, writing the CSVs and the report
# included). Builds release once, unless MUV names a muv executable. Ends by itself: every
# command runs under `timeout`; the run directories are temporary.
set -euo pipefail

cd "$(dirname "$0")/.."
REPS=${REPS:-3}
RT_SECONDS=${RT_SECONDS:-10}
RT16_SECONDS=${RT16_SECONDS:-60}
RT16_REPS=${RT16_REPS:-1}
TIMEOUT=${TIMEOUT:-600}
SCENARIO=topology/helix.toml

echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), kernel $(uname -r)"
echo "load at start: $(cut -d' ' -f1-3 /proc/loadavg)"
if [[ -z "${MUV:-}" ]]; then
    cargo build --release --quiet
    MUV=$PWD/target/release/muv
fi

WORK=$(mktemp -d /tmp/muv-bench-runtime.XXXXXX)
trap 'rm -rf "$WORK"' EXIT

# timed OUT CMD...: runs CMD under timeout into OUT; sets T_S to its whole wall time, s. The
# shell's clock, as muv's report has no such time of a `muv sim`; of OUT only report.json (what
# `muv report` reads) is kept, the recordings and CSVs go.
timed() {
    local out=$1 t0 ns
    shift
    t0=$(date +%s%N)
    timeout "$TIMEOUT" "$@" --quiet --no-plot --out "$out" >/dev/null
    ns=$(($(date +%s%N) - t0))
    printf -v T_S '%d.%02d' $((ns / 1000000000)) $((ns % 1000000000 / 10000000))
    find "$out" -mindepth 1 ! -name report.json -delete
}

SIMS=() RUNS=() RTS=() LOADS=() CMD_S=()
for rep in $(seq 1 "$REPS"); do
    LOADS+=("$(cut -d' ' -f1 /proc/loadavg)")
    timed "$WORK/sim-$rep" "$MUV" sim "$SCENARIO"
    SIMS+=("$WORK/sim-$rep") && cmd=$T_S
    timed "$WORK/run-$rep" "$MUV" run "$SCENARIO"
    RUNS+=("$WORK/run-$rep") && cmd+=" / $T_S"
    timed "$WORK/rt-$rep" "$MUV" run "$SCENARIO" --realtime 1 --set scenario.duration="$RT_SECONDS"
    RTS+=("$WORK/rt-$rep") && CMD_S+=("$cmd / $T_S")
    echo "repetition $rep of $REPS done (load $(cut -d' ' -f1 /proc/loadavg))" >&2
done

echo
echo "### helix, 4 followers: sim vs lockstep run (150 s, 15 000 samples) and a ${RT_SECONDS} s real-time run at factor 1"
echo
"$MUV" report --runtime --markdown --baseline sim "${SIMS[@]}" "${RUNS[@]}" "${RTS[@]}"
echo
echo "load average (1 min) before each repetition: ${LOADS[*]}"
printf -v cmd '%s; ' "${CMD_S[@]}"
echo "whole command s (the shell's clock), sim / run / rt of each repetition: ${cmd%; }"

if ((RT16_REPS > 0)); then
    echo
    echo "### 16 followers (generated chain), real time at factor 1, ${RT16_SECONDS} s"
    echo
    # The fleet `muv run --followers 16` flies (a chain on the helix), generated here so that no
    # temporary scenario is left behind.
    "$MUV" gen --followers 16 >"$WORK/fleet-16.toml"
    RT16=() LOADS=() CMD_S=()
    for rep in $(seq 1 "$RT16_REPS"); do
        LOADS+=("$(cut -d' ' -f1 /proc/loadavg)")
        timed "$WORK/rt16-$rep" "$MUV" run "$WORK/fleet-16.toml" --realtime 1 --set scenario.duration="$RT16_SECONDS"
        RT16+=("$WORK/rt16-$rep") && CMD_S+=("$T_S")
    done
    "$MUV" report --runtime --markdown "${RT16[@]}"
    echo
    echo "load average (1 min) before each repetition: ${LOADS[*]}; whole command s: ${CMD_S[*]}"
fi
echo
echo "load at end: $(cut -d' ' -f1-3 /proc/loadavg)"
