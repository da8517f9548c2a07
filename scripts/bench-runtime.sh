#!/usr/bin/env bash
# The default helix (topology/helix.toml, 4 followers, 150 s) side by side: `muv sim` (one
# process), `muv run` (lockstep, a process per follower on iceoryx2) and a 10 s `muv run
# --realtime 1`; then a 16-follower real-time run (the fleet of `muv run --followers 16`,
# generated with `muv gen --followers 16`; 60 s by default). Prints Markdown tables.
#
#   scripts/bench-runtime.sh
#   REPS=5 RT16_SECONDS=60 RT16_REPS=1 scripts/bench-runtime.sh   # RT16_REPS=0 skips the last part
#
# From each report.json: wall_s (the simulation loop), realtime_factor, runtime.round_trip_us
# [p50, p99, max] (lockstep: publishing a sample's states → last step-done), deadline_misses
# and runtime.jitter_us [p50, p99, max] (real time: lateness of a sample's start against the
# wall-clock schedule); from the shell the total time of each command (process start-up,
# spawning the followers, writing the CSVs and the report included). Builds release once, unless
# MUV names a muv executable. Ends by itself: every command runs under `timeout`; the run
# directories are temporary.
set -euo pipefail

cd "$(dirname "$0")/.."
REPS=${REPS:-3}
RT_SECONDS=${RT_SECONDS:-10}
RT16_SECONDS=${RT16_SECONDS:-60}
RT16_REPS=${RT16_REPS:-1}
TIMEOUT=${TIMEOUT:-600}
SCENARIO=topology/helix.toml

command -v jq >/dev/null || { echo "jq is needed to read report.json" >&2; exit 1; }

echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), kernel $(uname -r)"
echo "load at start: $(cut -d' ' -f1-3 /proc/loadavg)"
if [[ -z "${MUV:-}" ]]; then
    cargo build --release --quiet
    MUV=$PWD/target/release/muv
fi

WORK=$(mktemp -d /tmp/muv-bench-runtime.XXXXXX)
trap 'rm -rf "$WORK"' EXIT

calc() { awk "BEGIN { printf \"%.9g\", $1 }"; }
# timed CMD...: runs CMD under timeout, sets T_S to its total wall time in seconds.
timed() {
    local t0 ns
    t0=$(date +%s%N)
    timeout "$TIMEOUT" "$@" >/dev/null
    ns=$(($(date +%s%N) - t0))
    printf -v T_S '%d.%09d' $((ns / 1000000000)) $((ns % 1000000000))
}
j() { jq -r "$1" "$2"; }
# median of the arguments
median() { printf '%s\n' "$@" | sort -g | awk '{ v[NR] = $1 } END { if (NR % 2) print v[(NR + 1) / 2]; else print (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }

declare -a S_WALL S_CMD R_WALL R_CMD R_RATIO R_P50 R_P99 R_RTF S_RTF T_MISS T_J50 T_J99 T_LATE T_RTP99 LOADS
for rep in $(seq 1 "$REPS"); do
    LOADS+=("$(cut -d' ' -f1 /proc/loadavg)")
    out=$WORK/sim-$rep
    timed "$MUV" sim "$SCENARIO" --quiet --no-plot --out "$out"
    S_WALL+=("$(j .wall_s "$out/report.json")")
    S_RTF+=("$(j .realtime_factor "$out/report.json")")
    S_CMD+=("$T_S")
    rm -rf "$out"

    out=$WORK/run-$rep
    timed "$MUV" run "$SCENARIO" --quiet --no-plot --out "$out"
    R_WALL+=("$(j .wall_s "$out/report.json")")
    R_RTF+=("$(j .realtime_factor "$out/report.json")")
    R_CMD+=("$T_S")
    R_P50+=("$(j '.runtime.round_trip_us[0]' "$out/report.json")")
    R_P99+=("$(j '.runtime.round_trip_us[1]' "$out/report.json")")
    R_RATIO+=("$(calc "${R_WALL[-1]} / ${S_WALL[-1]}")")
    rm -rf "$out"

    out=$WORK/rt-$rep
    timed "$MUV" run "$SCENARIO" --realtime 1 --set scenario.duration="$RT_SECONDS" --quiet --no-plot --out "$out"
    T_MISS+=("$(j .deadline_misses "$out/report.json")")
    T_LATE+=("$(j .runtime.late_commands "$out/report.json")")
    T_J50+=("$(j '.runtime.jitter_us[0]' "$out/report.json")")
    T_J99+=("$(j '.runtime.jitter_us[1]' "$out/report.json")")
    T_RTP99+=("$(j '.runtime.round_trip_us[1]' "$out/report.json")")
    rm -rf "$out"
    echo "repetition $rep of $REPS done (load $(cut -d' ' -f1 /proc/loadavg))" >&2
done

echo
echo "### helix, 4 followers: sim vs lockstep run (150 s, 15 000 samples) and a ${RT_SECONDS} s real-time run at factor 1"
echo
echo "| rep | load1 | sim wall_s | sim cmd s | sim × RT | run wall_s | run cmd s | run × RT | run/sim wall | round trip p50 µs | p99 µs | RT misses | RT late cmds | RT jitter p50 µs | RT jitter p99 µs | RT round trip p99 µs |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for i in $(seq 0 $((REPS - 1))); do
    printf '| %d | %s | %.3f | %.2f | %.0f | %.3f | %.2f | %.0f | %.1f | %.1f | %.1f | %s | %s | %.1f | %.1f | %.1f |\n' \
        $((i + 1)) "${LOADS[i]}" "${S_WALL[i]}" "${S_CMD[i]}" "${S_RTF[i]}" "${R_WALL[i]}" "${R_CMD[i]}" "${R_RTF[i]}" \
        "${R_RATIO[i]}" "${R_P50[i]}" "${R_P99[i]}" "${T_MISS[i]}" "${T_LATE[i]}" "${T_J50[i]}" "${T_J99[i]}" "${T_RTP99[i]}"
done
printf '| **median** | | %.3f | %.2f | %.0f | %.3f | %.2f | %.0f | %.1f | %.1f | %.1f | %s | %s | %.1f | %.1f | %.1f |\n' \
    "$(median "${S_WALL[@]}")" "$(median "${S_CMD[@]}")" "$(median "${S_RTF[@]}")" "$(median "${R_WALL[@]}")" \
    "$(median "${R_CMD[@]}")" "$(median "${R_RTF[@]}")" "$(median "${R_RATIO[@]}")" "$(median "${R_P50[@]}")" \
    "$(median "${R_P99[@]}")" "$(median "${T_MISS[@]}")" "$(median "${T_LATE[@]}")" "$(median "${T_J50[@]}")" \
    "$(median "${T_J99[@]}")" "$(median "${T_RTP99[@]}")"

if ((RT16_REPS > 0)); then
    echo
    echo "### 16 followers (generated chain), real time at factor 1, ${RT16_SECONDS} s"
    echo
    echo "| rep | load1 | samples | deadline misses | late cmds | jitter p50 µs | jitter p99 µs | jitter max µs | round trip p50 µs | p99 µs | max µs | cmd s |"
    echo "|---|---|---|---|---|---|---|---|---|---|---|---|"
    # The fleet `muv run --followers 16` flies (a chain on the helix), generated here so that no
    # temporary scenario is left behind.
    "$MUV" gen --followers 16 >"$WORK/fleet-16.toml"
    for rep in $(seq 1 "$RT16_REPS"); do
        load1=$(cut -d' ' -f1 /proc/loadavg)
        out=$WORK/rt16-$rep
        timed "$MUV" run "$WORK/fleet-16.toml" --realtime 1 --set scenario.duration="$RT16_SECONDS" --quiet --no-plot --out "$out"
        r=$out/report.json
        printf '| %d | %s | %s | %s | %s | %.1f | %.1f | %.1f | %.1f | %.1f | %.1f | %.1f |\n' "$rep" "$load1" \
            "$(j .steps "$r")" "$(j .deadline_misses "$r")" "$(j .runtime.late_commands "$r")" \
            "$(j '.runtime.jitter_us[0]' "$r")" "$(j '.runtime.jitter_us[1]' "$r")" "$(j '.runtime.jitter_us[2]' "$r")" \
            "$(j '.runtime.round_trip_us[0]' "$r")" "$(j '.runtime.round_trip_us[1]' "$r")" \
            "$(j '.runtime.round_trip_us[2]' "$r")" "$T_S"
        rm -rf "$out"
    done
fi
echo
echo "load at end: $(cut -d' ' -f1-3 /proc/loadavg)"
