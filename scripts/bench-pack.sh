#!/usr/bin/env bash
# Benchmark (BENCHMARKS.md §4.6): several followers per process (`muv run --pack K`) against
# one process per follower, side by side, the variants alternating within each repetition:
#   1. the helix (4 followers), lockstep: µs per sample, against the `muv sim` loop;
#   2. 64 followers, lockstep: times real time;
#   3. 64 followers, real time at factor 2 for RT_SECONDS simulated seconds: deadline misses.
# Prints Markdown tables. REPS=3 RT_SECONDS=60 scripts/bench-pack.sh
# Uses $MUV (default target/release/muv).
set -euo pipefail
cd "$(dirname "$0")/.."
MUV=${MUV:-target/release/muv}
REPS=${REPS:-3}
RT_SECONDS=${RT_SECONDS:-60}
command -v jq >/dev/null || { echo "bench-pack: needs jq (to read report.json)"; exit 1; }
[ -x "$MUV" ] || { echo "bench-pack: no $MUV (cargo build --release)"; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

q=(--quiet --no-plot --csv none)
# What muv's report.json gives but no table of muv prints: its loop's µs per sample, and the
# median of several runs (the mean of the middle two of an even count).
per_sample() { jq -r '.wall_s / .steps * 1e6' "$1/report.json"; }
med() { jq -rn '[$ARGS.positional[] | tonumber] | sort | (.[(length - 1) / 2 | floor] + .[length / 2 | floor]) / 2' --args "$@"; }

echo "### Helix, 4 followers, lockstep, 30 s (µs per sample, median of $REPS)"
echo
echo "| variant | µs per sample | × muv sim |"
echo "| --- | ---: | ---: |"
per_sim=() per_1=() per_2=() per_4=()
for rep in $(seq "$REPS"); do
  "$MUV" sim topology/helix.toml --set scenario.duration=30 --out "$tmp/sim-$rep" "${q[@]}"
  per_sim+=("$(per_sample "$tmp/sim-$rep")")
  for k in 1 2 4; do
    "$MUV" run topology/helix.toml --pack "$k" --set scenario.duration=30 --out "$tmp/h$k-$rep" "${q[@]}"
    declare -n per=per_$k
    per+=("$(per_sample "$tmp/h$k-$rep")")
  done
done
unset -n per
sim=$(med "${per_sim[@]}")
printf '| muv sim (one process) | %.1f | 1.0 |\n' "$sim"
for k in 1 2 4; do
  declare -n per=per_$k
  m=$(med "${per[@]}")
  printf '| muv run --pack %d (%d follower processes) | %.1f | %.1f |\n' "$k" $(((4 + k - 1) / k)) "$m" \
    "$(jq -n "$m / $sim")"
done
unset -n per

echo
echo "### 64 followers, lockstep, 30 s (× real time, median of $REPS)"
echo
echo "| --pack | follower processes | × real time |"
echo "| ---: | ---: | ---: |"
rt_1=() rt_8=() rt_16=() rt_32=()
for rep in $(seq "$REPS"); do
  for k in 1 8 16 32; do
    "$MUV" run --followers 64 --pack "$k" --set scenario.duration=30 --out "$tmp/g$k-$rep" "${q[@]}"
    declare -n rt=rt_$k
    rt+=("$(jq -r .realtime_factor "$tmp/g$k-$rep/report.json")")
  done
done
for k in 1 8 16 32; do
  declare -n rt=rt_$k
  printf '| %d | %d | %.1f |\n' "$k" $(((64 + k - 1) / k)) "$(med "${rt[@]}")"
done
unset -n rt

echo
echo "### 64 followers, real time ×2, $RT_SECONDS s simulated (deadline misses, each run)"
echo
echo "| --pack | deadline misses | round trip p50 / p99 µs |"
echo "| ---: | --- | ---: |"
declare -A miss rtt
for rep in $(seq "$REPS"); do
  for k in 1 16; do
    "$MUV" run --followers 64 --pack "$k" --realtime 2 --set "scenario.duration=$RT_SECONDS" --out "$tmp/t$k-$rep" "${q[@]}"
    r=$tmp/t$k-$rep/report.json
    miss[$k]+=" $(jq -r .deadline_misses "$r")"
    rtt[$k]+=" $(printf '%.0f/%.0f' "$(jq -r '.runtime.round_trip_us[0]' "$r")" "$(jq -r '.runtime.round_trip_us[1]' "$r")")"
  done
done
for k in 1 16; do echo "| $k |${miss[$k]} |${rtt[$k]} |"; done
