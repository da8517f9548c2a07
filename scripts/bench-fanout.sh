#!/usr/bin/env bash
# Two muv binaries side by side on the lockstep runtime, one process per follower (BENCHMARKS.md
# §3.5): µs per sample (report.json's wall_s / steps) of the helix (4 followers, D4 s, default
# 30) and of `muv gen --followers 64` (D64 s, default 10), alternating OLD and NEW, ROUNDS times
# (default 5). Prints CSV: case, round, binary, µs per sample.
#
#   scripts/bench-fanout.sh OLD_MUV NEW_MUV
#
# Every run writes into a temporary directory, removed at the end. Extra flags for both
# binaries' `muv run` in $FLAGS (e.g. FLAGS="--cpus all" where both know it).
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=${1:?usage: scripts/bench-fanout.sh OLD_MUV NEW_MUV}
NEW=${2:?usage: scripts/bench-fanout.sh OLD_MUV NEW_MUV}
ROUNDS=${ROUNDS:-5}
D4=${D4:-30}
D64=${D64:-10}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$NEW" gen --followers 64 >"$tmp/fleet64.toml"
us() { python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print("%.1f" % (1e6 * r["wall_s"] / r["steps"]))' "$1/report.json"; }
echo "# machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'); load at start: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "case,round,binary,us_per_sample"
for round in $(seq 1 "$ROUNDS"); do
  for case in helix fleet64; do
    if [ "$case" = helix ]; then scen=topology/helix.toml; d=$D4; else scen=$tmp/fleet64.toml; d=$D64; fi
    for which in old new; do
      b=$OLD; [ "$which" = new ] && b=$NEW
      rm -rf "$tmp/run"
      # shellcheck disable=SC2086 # FLAGS is a list of flags
      timeout 600 "$b" run "$scen" --set scenario.duration="$d" --pack 1 --quiet --no-plot ${FLAGS:-} --out "$tmp/run" >/dev/null
      echo "$case,$round,$which,$(us "$tmp/run")"
    done
  done
done
echo "# load at end: $(cut -d' ' -f1-3 /proc/loadavg)"
