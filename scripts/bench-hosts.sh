#!/usr/bin/env bash
# Benchmark (BENCHMARKS.md §6): the per-sample cost of a lockstep helix with 0, 1, 2 and 4 of
# its followers on an agent, over loopback and (as root) over a veth pair between two network
# namespaces; and what the bridge carried per second. The placements alternate within each
# repetition, so the machine's drift hits them alike. Prints Markdown: `muv report --runtime
# --markdown` of the runs (a line per run, the median of each link and placement: the label
# LINK-remoteN, N followers on the agent), then its agents' lines (round trip, messages/s and kB/s
# over the run's loop, and their medians).
#
#   REPS=3 DURATION=30 scripts/bench-hosts.sh
#
# Uses $MUV (default target/release/muv), built with `cargo build --release --features hosts`.
set -euo pipefail
cd "$(dirname "$0")/.."
MUV=${MUV:-target/release/muv}
REPS=${REPS:-3}
DURATION=${DURATION:-30}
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

start_agent() { # ns-prefix-command endpoint [flags]
  local out="$tmp/agent-$RANDOM.out"
  # shellcheck disable=SC2086
  $1 "$MUV" agent --quiet --name bench --listen "$2" --work "$tmp/agent-$RANDOM" ${3:-} > "$out" &
  agents+=($!)
  for _ in $(seq 100); do grep -q 'listening on' "$out" 2>/dev/null && return 0; sleep 0.05; done
  echo "bench-hosts: the agent did not start"; exit 1
}

port=$((20000 + $$ % 20000))
start_agent "" "tcp/127.0.0.1:$port"
# name|endpoint|prefix of the run's command|the run's flags
links=("loopback|tcp/127.0.0.1:$port||")
if [ "$(id -u)" = 0 ] && command -v ip >/dev/null 2>&1; then
  . scripts/netns.sh
  if netns_up; then
    use_netns=1
    # Plain TCP off loopback, as §6 measures it: the veth joins two namespaces of this machine,
    # so --insecure (which the agent and the report say) exposes nothing.
    start_agent "ip netns exec $B" "tcp/$ADDR_B:7447" --insecure
    links+=("veth|tcp/$ADDR_B:7447|ip netns exec $A|--insecure")
  fi
fi

placements=("" "4" "3,4" "1,2,3,4")
# remote P: how many followers the placement P puts on the agent.
remote() { local ids=(); [ -n "$1" ] && IFS=, read -r -a ids <<< "$1"; echo "${#ids[@]}"; }
dirs=()
for entry in "${links[@]}"; do
  IFS='|' read -r name endpoint prefix flags <<< "$entry"
  for rep in $(seq "$REPS"); do
    for p in "${placements[@]}"; do
      out="$tmp/$name-remote$(remote "$p")-$rep"
      args=(run topology/helix.toml --set "scenario.duration=$DURATION" --out "$out" --quiet --no-plot --csv none)
      [ -n "$p" ] && args+=(--connect "$endpoint" --place "$p@bench" $flags)
      $prefix "$MUV" "${args[@]}"
    done
  done
  # Each placement's runs together, in repetition order.
  for p in "${placements[@]}"; do
    for rep in $(seq "$REPS"); do dirs+=("$tmp/$name-remote$(remote "$p")-$rep"); done
  done
done
"$MUV" report --runtime --markdown "${dirs[@]}"
