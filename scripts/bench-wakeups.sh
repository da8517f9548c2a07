#!/usr/bin/env bash
# The wake-up mechanisms (BENCHMARKS.md §4), measured side by side: every `muv run` below runs once
# with each wake-up mechanism (--wakeup sockets, then futex), alternating within a repetition, so
# that a drift of the machine's speed (20 % on the shared 2-vCPU VM) hits both alike. Prints
# Markdown.
#
#   scripts/bench-wakeups.sh
#   REPS=5 RT_SECONDS=60 scripts/bench-wakeups.sh
#   MECHANISMS="sockets futex" SPIN_US=0 scripts/bench-wakeups.sh
#
# 1. helix, 4 followers, lockstep (150 s, 15 000 samples): `muv sim` against `muv run`; per
#    sample = report.json's wall_s / steps (the simulation loop, start-up excluded);
#    round_trip_us p50/p99 (publishing a sample's states → the last step-done).
# 2. system calls per sample at N = 4, lockstep, with `strace -c -f` if strace is installed
#    (this script never installs anything): the run at 10 s and at 20 s, and the difference
#    of the total calls over the difference of the samples (start-up and shutdown cancel out);
#    the top calls of the 20 s run. strace slows every call down: its counts are what to read.
# 3. 64 followers (`--followers 64`, a generated chain), lockstep, 60 s: real-time factor.
# 4. 64 followers, real time at factor 2, RT_SECONDS s: deadline misses, jitter p99.
# 5. 16 followers, real time at factor 1, RT_SECONDS s: jitter p50/p99/max.
# Context switches and CPU per sample of each process are the transport bench's
# (`cargo bench --bench transport`, getrusage in every process).
#
# Builds release once. Every command runs under `timeout`; the run directories are temporary.
set -euo pipefail

cd "$(dirname "$0")/.."
REPS=${REPS:-3}
RT_SECONDS=${RT_SECONDS:-60}
TIMEOUT=${TIMEOUT:-600}
MECHANISMS=${MECHANISMS:-"sockets futex"}
SPIN_US=${SPIN_US:-0}
SCENARIO=topology/helix.toml

command -v jq >/dev/null || { echo "jq is needed to read report.json" >&2; exit 1; }

echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), kernel $(uname -r)"
echo "load at start: $(cut -d' ' -f1-3 /proc/loadavg); mechanisms: $MECHANISMS; --spin-us $SPIN_US (futex)"
cargo build --release --quiet --bin muv
MUV=$PWD/target/release/muv

WORK=$(mktemp -d /tmp/muv-bench-wakeups.XXXXXX)
trap 'rm -rf "$WORK"' EXIT

calc() { awk "BEGIN { printf \"%.9g\", $1 }"; }
j() { jq -r "$1" "$2"; }
median() { printf '%s\n' "$@" | sort -g | awk '{ v[NR] = $1 } END { if (NR % 2) print v[(NR + 1) / 2]; else print (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }
# run MECH OUT ARGS...: one `muv run` with mechanism MECH into OUT.
run() {
    local mech=$1 out=$2
    shift 2
    local spin=()
    [ "$mech" = futex ] && spin=(--spin-us "$SPIN_US")
    timeout "$TIMEOUT" "$MUV" run "$@" --wakeup "$mech" "${spin[@]}" --quiet --no-plot --out "$out" >/dev/null
}

echo
echo "### 1. helix, 4 followers, lockstep, 150 s (15 000 samples); $REPS repetitions, alternating"
echo
declare -A PER RT50 RT99
SIM=()
LOADS=()
for rep in $(seq 1 "$REPS"); do
    LOADS+=("$(cut -d' ' -f1 /proc/loadavg)")
    out=$WORK/sim-$rep
    timeout "$TIMEOUT" "$MUV" sim "$SCENARIO" --quiet --no-plot --out "$out" >/dev/null
    SIM+=("$(calc "$(j .wall_s "$out/report.json") / $(j .steps "$out/report.json") * 1e6")")
    rm -rf "$out"
    for m in $MECHANISMS; do
        out=$WORK/run-$m-$rep
        run "$m" "$out" "$SCENARIO"
        PER[$m]+="$(calc "$(j .wall_s "$out/report.json") / $(j .steps "$out/report.json") * 1e6") "
        RT50[$m]+="$(j '.runtime.round_trip_us[0]' "$out/report.json") "
        RT99[$m]+="$(j '.runtime.round_trip_us[1]' "$out/report.json") "
        rm -rf "$out"
    done
done
sim=$(median "${SIM[@]}")
echo "| runtime | µs per sample (median) | × muv sim | round trip p50 µs | p99 µs | per rep |"
echo "| --- | ---: | ---: | ---: | ---: | --- |"
printf '| muv sim | %.1f | 1 | – | – | %s |\n' "$sim" "${SIM[*]}"
for m in $MECHANISMS; do
    # shellcheck disable=SC2086
    p=$(median ${PER[$m]})
    # shellcheck disable=SC2086
    printf '| muv run --wakeup %s | %.1f | %.1f | %.1f | %.1f | %s |\n' "$m" "$p" "$(calc "$p / $sim")" \
        "$(median ${RT50[$m]})" "$(median ${RT99[$m]})" "${PER[$m]}"
done
echo
echo "load average (1 min) at each repetition: ${LOADS[*]}"

echo
echo "### 2. system calls per sample, helix, 4 followers, lockstep"
echo
if command -v strace >/dev/null; then
    echo "| mechanism | calls at 10 s | calls at 20 s | per sample (difference / 1000) | futex | sendto | recvfrom | fcntl | setsockopt | other |"
    echo "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    for m in $MECHANISMS; do
        declare -A TOTAL=()
        for d in 10 20; do
            out=$WORK/strace-$m-$d
            spin=()
            [ "$m" = futex ] && spin=(--spin-us "$SPIN_US")
            timeout "$TIMEOUT" strace -f -c -o "$WORK/strace-$m-$d.txt" "$MUV" run "$SCENARIO" --set "scenario.duration=$d" \
                --wakeup "$m" "${spin[@]}" --quiet --no-plot --out "$out" >/dev/null 2>&1
            # strace -c: "% time  seconds  usecs/call  calls  [errors]  syscall"; calls is field 4
            TOTAL[$d]=$(awk '$NF == "total" { print $4 }' "$WORK/strace-$m-$d.txt")
            rm -rf "$out"
        done
        # calls of one syscall in the 20 s run minus the 10 s run, per sample
        per() { awk -v c="$1" 'FNR == 1 { f++ } $NF == c { n[f] = $4 } END { printf "%.2f", (n[2] - n[1]) / 1000 }' \
            "$WORK/strace-$m-10.txt" "$WORK/strace-$m-20.txt"; }
        total=$(calc "(${TOTAL[20]} - ${TOTAL[10]}) / 1000")
        known=$(calc "$(per futex) + $(per sendto) + $(per recvfrom) + $(per fcntl) + $(per setsockopt)")
        printf '| %s | %s | %s | **%.1f** | %s | %s | %s | %s | %s | %.2f |\n' "$m" "${TOTAL[10]}" "${TOTAL[20]}" "$total" \
            "$(per futex)" "$(per sendto)" "$(per recvfrom)" "$(per fcntl)" "$(per setsockopt)" "$(calc "$total - $known")"
        echo
        echo "<details><summary>strace -c -f, $m, 20 s run: the ten most frequent calls</summary>"
        echo
        echo '```'
        sed -n '1,2p' "$WORK/strace-$m-20.txt"
        tail -n +3 "$WORK/strace-$m-20.txt" | grep -v -- '----' | grep -v total | sort -k4 -n -r | head -10
        echo '```'
        echo "</details>"
        echo
    done
else
    echo "strace is not installed: skipped (apt-get install strace, then run this again)."
fi

echo
echo "### 3.–5. many followers"
echo
"$MUV" gen --followers 64 >"$WORK/fleet-64.toml"
"$MUV" gen --followers 16 >"$WORK/fleet-16.toml"
echo "| fleet, pacing | mechanism | real-time factor | deadline misses | jitter p50 / p99 / max µs | round trip p50 / p99 µs |"
echo "| --- | --- | ---: | ---: | --- | --- |"
row() {
    local label=$1 m=$2 r=$3/report.json
    printf '| %s | %s | %.2f | %s | %s | %s |\n' "$label" "$m" "$(j .realtime_factor "$r")" "$(j .deadline_misses "$r")" \
        "$(j '.runtime.jitter_us | map(floor) | join(" / ")' "$r")" "$(j '.runtime.round_trip_us[0:2] | map(floor) | join(" / ")' "$r")"
}
for m in $MECHANISMS; do
    out=$WORK/l64-$m
    run "$m" "$out" "$WORK/fleet-64.toml" --set scenario.duration=60
    row "64 followers, lockstep, 60 s" "$m" "$out"
    rm -rf "$out"
done
for m in $MECHANISMS; do
    out=$WORK/r64-$m
    run "$m" "$out" "$WORK/fleet-64.toml" --set "scenario.duration=$RT_SECONDS" --realtime 2
    row "64 followers, real time ×2, $RT_SECONDS s" "$m" "$out"
    rm -rf "$out"
done
for m in $MECHANISMS; do
    out=$WORK/r16-$m
    run "$m" "$out" "$WORK/fleet-16.toml" --set "scenario.duration=$RT_SECONDS" --realtime 1
    row "16 followers, real time ×1, $RT_SECONDS s" "$m" "$out"
    rm -rf "$out"
done
echo
echo "load at end: $(cut -d' ' -f1-3 /proc/loadavg)"
