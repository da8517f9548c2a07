#!/usr/bin/env bash
# The wake-up mechanisms (BENCHMARKS.md §4), measured side by side: every `muv run` below runs once
# with each wake-up mechanism (--wakeup sockets, then futex), alternating within a repetition, so
# that a drift of the machine's speed (20 % on the shared 2-vCPU VM) hits both alike. Prints
# Markdown: the tables of parts 1 and 3–5 are `muv report --runtime --markdown` of the runs (part
# 1: a line per run, the median per mechanism, µs per sample over the sims' median).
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

echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), kernel $(uname -r)"
echo "load at start: $(cut -d' ' -f1-3 /proc/loadavg); mechanisms: $MECHANISMS; --spin-us $SPIN_US (futex)"
cargo build --release --quiet --bin muv
MUV=$PWD/target/release/muv

WORK=$(mktemp -d /tmp/muv-bench-wakeups.XXXXXX)
trap 'rm -rf "$WORK"' EXIT

# run MECH OUT ARGS...: one `muv run` with mechanism MECH into OUT, of which only report.json
# (what `muv report` reads) is kept.
run() {
    local mech=$1 out=$2
    shift 2
    local spin=()
    [ "$mech" = futex ] && spin=(--spin-us "$SPIN_US")
    timeout "$TIMEOUT" "$MUV" run "$@" --wakeup "$mech" "${spin[@]}" --quiet --no-plot --out "$out" >/dev/null
    find "$out" -mindepth 1 ! -name report.json -delete
}

echo
echo "### 1. helix, 4 followers, lockstep, 150 s (15 000 samples); $REPS repetitions, alternating"
echo
SIMS=()
declare -A RUNS
LOADS=()
for rep in $(seq 1 "$REPS"); do
    LOADS+=("$(cut -d' ' -f1 /proc/loadavg)")
    out=$WORK/sim-$rep
    timeout "$TIMEOUT" "$MUV" sim "$SCENARIO" --quiet --no-plot --out "$out" >/dev/null
    find "$out" -mindepth 1 ! -name report.json -delete
    SIMS+=("$out")
    for m in $MECHANISMS; do
        run "$m" "$WORK/$m-$rep" "$SCENARIO"
        RUNS[$m]+="$WORK/$m-$rep "
    done
done
# A line per run and the median of each mechanism's (its label), µs per sample over the sims'.
# shellcheck disable=SC2046
"$MUV" report --runtime --markdown --baseline sim "${SIMS[@]}" $(for m in $MECHANISMS; do echo "${RUNS[$m]}"; done)
echo
echo "load average (1 min) at each repetition: ${LOADS[*]}"

echo
echo "### 2. system calls per sample, helix, 4 followers, lockstep"
echo
if command -v strace >/dev/null; then
    # strace's counts are no number of muv's: the shell reads them. calls FILE NAME: the calls of
    # NAME (or `total`) in an `strace -c` summary ("% time  seconds  usecs/call  calls  [errors]
    # syscall": calls is field 4, the name the last).
    calls() {
        local f
        while read -r -a f; do
            if ((${#f[@]} >= 5)) && [[ ${f[-1]} == "$2" ]]; then echo "${f[3]}" && return; fi
        done <"$1"
        echo 0
    }
    # hundredths N: N / 100 with two decimals, in the shell's integer arithmetic.
    hundredths() { local n=$1 s=; ((n < 0)) && s=- && n=$((-n)); printf '%s%d.%02d' "$s" $((n / 100)) $((n % 100)); }
    echo "| mechanism | calls at 10 s | calls at 20 s | per sample (difference / 1000) | futex | sendto | recvfrom | fcntl | setsockopt | other |"
    echo "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    for m in $MECHANISMS; do
        for d in 10 20; do
            out=$WORK/strace-$m-$d
            spin=()
            [ "$m" = futex ] && spin=(--spin-us "$SPIN_US")
            timeout "$TIMEOUT" strace -f -c -o "$WORK/strace-$m-$d.txt" "$MUV" run "$SCENARIO" --set "scenario.duration=$d" \
                --wakeup "$m" "${spin[@]}" --quiet --no-plot --out "$out" >/dev/null 2>&1
            rm -rf "$out"
        done
        # calls of one syscall (or the total) in the 20 s run minus the 10 s run, in hundredths per
        # sample (1000 more samples)
        per() { echo $((($(calls "$WORK/strace-$m-20.txt" "$1") - $(calls "$WORK/strace-$m-10.txt" "$1")) / 10)); }
        total=$(per total)
        other=$total
        row=()
        for c in futex sendto recvfrom fcntl setsockopt; do
            n=$(per "$c")
            other=$((other - n))
            row+=("$(hundredths "$n")")
        done
        printf '| %s | %s | %s | **%s** | %s | %s | %s | %s | %s | %s |\n' "$m" "$(calls "$WORK/strace-$m-10.txt" total)" \
            "$(calls "$WORK/strace-$m-20.txt" total)" "$(hundredths "$total")" "${row[@]}" "$(hundredths "$other")"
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
echo "### 3.–5. many followers (lockstep 60 s; real time ×2 and ×1, $RT_SECONDS s)"
echo
"$MUV" gen --followers 64 >"$WORK/fleet-64.toml"
"$MUV" gen --followers 16 >"$WORK/fleet-16.toml"
# The runs' names say the fleet, the pacing and the mechanism; a line each.
many=()
for m in $MECHANISMS; do
    run "$m" "$WORK/64-lockstep-$m" "$WORK/fleet-64.toml" --set scenario.duration=60
    many+=("$WORK/64-lockstep-$m")
done
for m in $MECHANISMS; do
    run "$m" "$WORK/64-realtime2-$m" "$WORK/fleet-64.toml" --set "scenario.duration=$RT_SECONDS" --realtime 2
    many+=("$WORK/64-realtime2-$m")
done
for m in $MECHANISMS; do
    run "$m" "$WORK/16-realtime1-$m" "$WORK/fleet-16.toml" --set "scenario.duration=$RT_SECONDS" --realtime 1
    many+=("$WORK/16-realtime1-$m")
done
"$MUV" report --runtime --markdown "${many[@]}"
echo
echo "load at end: $(cut -d' ' -f1-3 /proc/loadavg)"
