#!/usr/bin/env bash
# Benchmark (BENCHMARKS.md §4.6): several followers per process (`muv run --pack K`) against
# one process per follower, side by side, the variants alternating within each repetition:
#   1. the helix (4 followers), lockstep: µs per sample, against the `muv sim` loop;
#   2. 64 followers, lockstep: times real time;
#   3. 64 followers, real time at factor 2 for RT_SECONDS simulated seconds: deadline misses.
# Prints Markdown tables: `muv report --runtime --markdown` of each part's runs, a line per run
# and the median of each variant's REPS (the label `packK`: K followers per process, ⌈N/K⌉
# follower processes). REPS=3 RT_SECONDS=60 scripts/bench-pack.sh
# Uses $MUV (default target/release/muv).
set -euo pipefail
cd "$(dirname "$0")/.."
MUV=${MUV:-target/release/muv}
REPS=${REPS:-3}
RT_SECONDS=${RT_SECONDS:-60}
[ -x "$MUV" ] || { echo "bench-pack: no $MUV (cargo build --release)"; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

q=(--quiet --no-plot --csv none)
# one ARGS… DIR: one run into DIR, of which only report.json (what `muv report` reads) is kept:
# 64 followers' recordings would fill the disk over the repetitions.
one() {
  local dir=${*: -1}
  "$MUV" "${@:1:$#-1}" --out "$dir" "${q[@]}"
  find "$dir" -mindepth 1 ! -name report.json -delete
}
# dirs PREFIX K…: the run directories of each variant K, its repetitions together and in order.
dirs() { local p=$1; shift; for k; do for rep in $(seq "$REPS"); do echo "$tmp/$p$k-$rep"; done; done; }

echo "### Helix, 4 followers, lockstep, 30 s (µs per sample, median of $REPS; × muv sim: over the sims' median)"
echo
sims=()
for rep in $(seq "$REPS"); do
  one sim topology/helix.toml --set scenario.duration=30 "$tmp/sim-$rep"
  sims+=("$tmp/sim-$rep")
  for k in 1 2 4; do
    one run topology/helix.toml --pack "$k" --set scenario.duration=30 "$tmp/pack$k-$rep"
  done
done
mapfile -t helix < <(dirs pack 1 2 4)
"$MUV" report --runtime --markdown --baseline sim "${sims[@]}" "${helix[@]}"

echo
echo "### 64 followers, lockstep, 30 s (× real time, median of $REPS)"
echo
for rep in $(seq "$REPS"); do
  for k in 1 8 16 32; do
    one run --followers 64 --pack "$k" --set scenario.duration=30 "$tmp/lockstep-pack$k-$rep"
  done
done
mapfile -t lockstep < <(dirs lockstep-pack 1 8 16 32)
"$MUV" report --runtime --markdown "${lockstep[@]}"

echo
echo "### 64 followers, real time ×2, $RT_SECONDS s simulated (deadline misses, each run)"
echo
for rep in $(seq "$REPS"); do
  for k in 1 16; do
    one run --followers 64 --pack "$k" --realtime 2 --set "scenario.duration=$RT_SECONDS" "$tmp/realtime-pack$k-$rep"
  done
done
mapfile -t realtime < <(dirs realtime-pack 1 16)
"$MUV" report --runtime --markdown "${realtime[@]}"
