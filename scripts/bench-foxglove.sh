#!/usr/bin/env bash
# What a Foxglove viewer costs a run (BENCHMARKS.md §8), the cases one after the other in one
# invocation, ROUNDS times each, interleaved:
# - MODE=lockstep (default): µs per sample of the helix with no viewer, with a viewer reading
#   everything, with a viewer that subscribed and never reads;
# - MODE=realtime: deadline misses of a real-time ×1 run of N followers (default 64, `muv gen`),
#   one process each, DURATION s (default 60), with and without a viewer reading everything
#   (RT_PRIORITY=1 adds `--rt-priority ${RT_PRIORITY_VALUE:-10}`).
#
# Uses $MUV (default target/release/muv) and $VIEWER (default target/release/examples/
# foxglove_viewer), built with `cargo build --release --features foxglove --example foxglove_viewer`.
set -euo pipefail
cd "$(dirname "$0")/.."
MUV=${MUV:-target/release/muv}
VIEWER=${VIEWER:-target/release/examples/foxglove_viewer}
ROUNDS=${ROUNDS:-3}
DURATION=${DURATION:-150}
[ -x "$MUV" ] && [ -x "$VIEWER" ] || { echo "bench-foxglove: build $MUV and $VIEWER first (--features foxglove)"; exit 1; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
us_per_sample() { python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print("%.2f" % (1e6 * r["wall_s"] / r["steps"]))' "$1/report.json"; }
if [ "${MODE:-lockstep}" = realtime ]; then
  N=${N:-64}
  DURATION=${DURATION:-60}
  "$MUV" gen --followers "$N" >"$out/fleet.toml"
  rt=()
  [ "${RT_PRIORITY:-0}" = 1 ] && rt=(--rt-priority "${RT_PRIORITY_VALUE:-10}")
  misses() { python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print(r["deadline_misses"], r["steps"])' "$1/report.json"; }
  echo "case,round,deadline_misses,samples,frames_read"
  for round in $(seq 1 "$ROUNDS"); do
    for case in none read; do
      dir="$out/$case-$round"
      fox=()
      if [ "$case" = read ]; then
        port=$(free_port)
        "$VIEWER" "$port" read 2>"$out/viewer-$case-$round" &
        viewer=$!
        fox=(--foxglove "127.0.0.1:$port")
      fi
      timeout $((DURATION * 3 + 60)) "$MUV" run "$out/fleet.toml" --realtime 1 --set scenario.duration="$DURATION" \
        "${rt[@]}" --quiet --no-plot --out "$dir" "${fox[@]}" 2>/dev/null
      if [ "$case" = read ]; then
        kill "$viewer" 2>/dev/null || true
        wait "$viewer" 2>/dev/null || true
      fi
      frames=$(grep -o '[0-9]* frames' "$out/viewer-$case-$round" 2>/dev/null | cut -d' ' -f1 || true)
      read -r m k < <(misses "$dir")
      echo "$case,$round,$m,$k,${frames:-}"
    done
  done
  exit 0
fi
echo "case,round,us_per_sample,frames_read"
for round in $(seq 1 "$ROUNDS"); do
  for case in none read stall; do
    dir="$out/$case-$round"
    if [ "$case" = none ]; then
      "$MUV" run topology/helix.toml --set scenario.duration="$DURATION" --quiet --no-plot --out "$dir"
    else
      port=$(free_port)
      "$VIEWER" "$port" "$case" 2>"$out/viewer-$case-$round" &
      viewer=$!
      "$MUV" run topology/helix.toml --set scenario.duration="$DURATION" --quiet --no-plot --out "$dir" \
        --foxglove "127.0.0.1:$port" 2>/dev/null
      kill "$viewer" 2>/dev/null || true
      wait "$viewer" 2>/dev/null || true
    fi
    frames=$(grep -o '[0-9]* frames' "$out/viewer-$case-$round" 2>/dev/null | cut -d' ' -f1 || true)
    echo "$case,$round,$(us_per_sample "$dir"),${frames:-}"
  done
done
