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
command -v python3 >/dev/null || { echo "bench-pack: needs python3 (to read report.json)"; exit 1; }
[ -x "$MUV" ] || { echo "bench-pack: no $MUV (cargo build --release)"; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

q=(--quiet --no-plot --csv none)
med() { python3 -c 'import statistics,sys; print(f"{statistics.median(float(x) for x in sys.argv[1:]):.1f}")' "$@"; }
field() { python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))' "$1/report.json" "$2"; }

echo "### Helix, 4 followers, lockstep, 30 s (µs per sample, median of $REPS)"
echo
echo "| variant | µs per sample | × muv sim |"
echo "| --- | ---: | ---: |"
declare -A per
for rep in $(seq "$REPS"); do
  "$MUV" sim topology/helix.toml --set scenario.duration=30 --out "$tmp/sim-$rep" "${q[@]}"
  per[sim]+=" $(field "$tmp/sim-$rep" 'r["wall_s"]/r["steps"]*1e6')"
  for k in 1 2 4; do
    "$MUV" run topology/helix.toml --pack "$k" --set scenario.duration=30 --out "$tmp/h$k-$rep" "${q[@]}"
    per[$k]+=" $(field "$tmp/h$k-$rep" 'r["wall_s"]/r["steps"]*1e6')"
  done
done
sim=$(med ${per[sim]})
echo "| muv sim (one process) | $sim | 1.0 |"
for k in 1 2 4; do
  m=$(med ${per[$k]})
  echo "| muv run --pack $k ($(( (4 + k - 1) / k )) follower processes) | $m | $(python3 -c "print(f'{$m/$sim:.1f}')") |"
done

echo
echo "### 64 followers, lockstep, 30 s (× real time, median of $REPS)"
echo
echo "| --pack | follower processes | × real time |"
echo "| ---: | ---: | ---: |"
declare -A rt
for rep in $(seq "$REPS"); do
  for k in 1 8 16 32; do
    "$MUV" run --followers 64 --pack "$k" --set scenario.duration=30 --out "$tmp/g$k-$rep" "${q[@]}"
    rt[$k]+=" $(field "$tmp/g$k-$rep" 'r["realtime_factor"]')"
  done
done
for k in 1 8 16 32; do echo "| $k | $(( (64 + k - 1) / k )) | $(med ${rt[$k]}) |"; done

echo
echo "### 64 followers, real time ×2, $RT_SECONDS s simulated (deadline misses, each run)"
echo
echo "| --pack | deadline misses | round trip p50 / p99 µs |"
echo "| ---: | --- | ---: |"
declare -A miss rtt
for rep in $(seq "$REPS"); do
  for k in 1 16; do
    "$MUV" run --followers 64 --pack "$k" --realtime 2 --set "scenario.duration=$RT_SECONDS" --out "$tmp/t$k-$rep" "${q[@]}"
    miss[$k]+=" $(field "$tmp/t$k-$rep" 'r["deadline_misses"]')"
    rtt[$k]+=" $(field "$tmp/t$k-$rep" '"%.0f/%.0f" % tuple(r["runtime"]["round_trip_us"][:2])')"
  done
done
for k in 1 16; do echo "| $k |${miss[$k]} |${rtt[$k]} |"; done
