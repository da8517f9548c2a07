#!/usr/bin/env bash
# Benchmark (BENCHMARKS.md §6): the per-sample cost of a lockstep helix with 0, 1, 2 and 4 of
# its followers on an agent, over loopback and (as root) over a veth pair between two network
# namespaces; and what the bridge carried per second. The placements alternate within each
# repetition, so the machine's drift hits them alike. Prints a Markdown table.
#
#   REPS=3 DURATION=30 scripts/bench-hosts.sh
#
# Uses $MUV (default target/release/muv), built with `cargo build --release --features hosts`.
set -euo pipefail
cd "$(dirname "$0")/.."
MUV=${MUV:-target/release/muv}
REPS=${REPS:-3}
DURATION=${DURATION:-30}
command -v python3 >/dev/null || { echo "bench-hosts: needs python3 (to read report.json)"; exit 1; }
[ -x "$MUV" ] || { echo "bench-hosts: no $MUV (cargo build --release --features hosts)"; exit 1; }

tmp=$(mktemp -d)
agents=()
use_netns=0
cleanup() {
  for p in "${agents[@]}"; do kill -INT "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  [ "$use_netns" = 1 ] && netns_down
  rm -rf "$tmp"
}
trap cleanup EXIT

start_agent() { # ns-prefix-command endpoint [flags…]
  local out="$tmp/agent-$RANDOM.out" prefix=$1 endpoint=$2
  shift 2
  $prefix "$MUV" agent --quiet --name bench --listen "$endpoint" --work "$tmp/agent-$RANDOM" "$@" > "$out" &
  agents+=($!)
  for _ in $(seq 100); do grep -q 'listening on' "$out" 2>/dev/null && return 0; sleep 0.05; done
  echo "bench-hosts: the agent did not start"; exit 1
}

port=$((20000 + $$ % 20000))
start_agent "" "tcp/127.0.0.1:$port"
links=("loopback|tcp/127.0.0.1:$port|")
if [ "$(id -u)" = 0 ] && command -v ip >/dev/null 2>&1; then
  . scripts/netns.sh
  if netns_up; then
    use_netns=1
    # Plain TCP off loopback, as the loopback case (the cost of TLS: scripts/bench-host-auth.sh).
    start_agent "ip netns exec $B" "tcp/$ADDR_B:7447" --insecure
    links+=("veth|tcp/$ADDR_B:7447|ip netns exec $A")
  fi
fi

placements=("" "4" "3,4" "1,2,3,4")
echo "| link | remote followers | µs per sample (median of $REPS) | agent round trip p50 / p99 µs | messages/s | kB/s |"
echo "| --- | ---: | ---: | ---: | ---: | ---: |"
for entry in "${links[@]}"; do
  IFS='|' read -r name endpoint prefix <<< "$entry"
  for rep in $(seq "$REPS"); do
    for p in "${placements[@]}"; do
      out="$tmp/$name-${p:-none}-$rep"
      args=(run topology/helix.toml --set "scenario.duration=$DURATION" --out "$out" --quiet --no-plot --csv none)
      [ -n "$p" ] && args+=(--connect "$endpoint" --place "$p@bench")
      [ -n "$p" ] && [ "$name" = veth ] && args+=(--insecure)
      $prefix "$MUV" "${args[@]}"
    done
  done
  for p in "${placements[@]}"; do
    python3 - "$tmp" "$name" "${p:-none}" "$REPS" <<'EOF'
import json, statistics, sys
tmp, name, p, reps = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
per, rt50, rt99, mps, kbps = [], [], [], [], []
for rep in range(1, reps + 1):
    r = json.load(open(f"{tmp}/{name}-{p}-{rep}/report.json"))
    per.append(r["wall_s"] / r["steps"] * 1e6)
    for h in r["runtime"].get("hosts", []):
        rt50.append(h["round_trip_us"][0]); rt99.append(h["round_trip_us"][1])
        mps.append((h["messages_to"] + h["messages_from"]) / r["wall_s"])
        kbps.append((h["bytes_to"] + h["bytes_from"]) / r["wall_s"] / 1e3)
n = 0 if p == "none" else len(p.split(","))
med = lambda v: statistics.median(v) if v else float("nan")
rt = f"{med(rt50):.0f} / {med(rt99):.0f}" if rt50 else "–"
extra = f"{med(mps):.0f} | {med(kbps):.0f}" if mps else "– | –"
print(f"| {name} | {n} | {med(per):.0f} | {rt} | {extra} |")
EOF
  done
done
