#!/usr/bin/env bash
# What a Foxglove viewer costs a lockstep run: µs per sample of the helix with no viewer, with a
# viewer reading everything, with a viewer that subscribed and never reads (BENCHMARKS.md §8),
# one after the other in one invocation, ROUNDS times each, interleaved.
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
