#!/usr/bin/env bash
# Two "hosts" on one machine: network namespaces joined by a veth pair, each with its own
# address, the run's host in one (physics, monitor, followers 1 and 2, the bridge) and an agent
# in the other (followers 3 and 4), every link mutual TLS with certificates of `muv certs`.
# Checks that
#   0. an agent on the namespace's address without credentials refuses to start (and starts
#      with --insecure, saying so), and a launcher without credentials is refused by a TLS agent;
#   1. the lockstep helix across the two equals `muv sim` byte for byte, and
#   2. a connection lost in the middle of a real-time run (the veth pair taken down) is the
#      death of the remote followers, the run finishing with exit 0.
# Traffic goes only between the two namespaces this script makes. Needs root and `ip`;
# skipped (exit 0, with a message) otherwise. Uses $MUV (default target/debug/muv), which must
# be built with the `hosts` feature (`cargo build --features hosts`; the README's test command
# builds it).
set -euo pipefail
cd "$(dirname "$0")/.."
MUV=${MUV:-target/debug/muv}
DURATION=${DURATION:-20}

if [ "$(id -u)" != 0 ] || ! command -v ip >/dev/null 2>&1; then
  echo "two-hosts-netns: skipped (needs root and ip)"
  exit 0
fi
[ -x "$MUV" ] || { echo "two-hosts-netns: no $MUV (cargo build --features hosts)"; exit 1; }
if "$MUV" agent --name probe --listen tcp/0.0.0.0:1 2>&1 | grep -q 'without the `hosts` feature'; then
  echo "two-hosts-netns: $MUV was built without the hosts feature (cargo build --features hosts)"
  exit 1
fi

. scripts/netns.sh
tmp=$(mktemp -d)
agent_pid=
plain_pid=
cleanup() {
  [ -n "$agent_pid" ] && kill -INT "$agent_pid" 2>/dev/null && wait "$agent_pid" 2>/dev/null || true
  [ -n "$plain_pid" ] && kill -INT "$plain_pid" 2>/dev/null && wait "$plain_pid" 2>/dev/null || true
  netns_down
  rm -rf "$tmp"
}
trap cleanup EXIT
netns_up || { echo "two-hosts-netns: skipped (cannot create a network namespace here)"; exit 0; }
PORT=7447

"$MUV" certs "$tmp/pki" --name launcher --name b > /dev/null

start_agent() {
  ip netns exec "$B" "$MUV" agent --quiet --name b --tls "$tmp/pki/b" --listen "tls/$ADDR_B:$PORT" \
    --work "$tmp/agent" > "$tmp/agent.out" &
  agent_pid=$!
  for _ in $(seq 100); do grep -q 'listening on' "$tmp/agent.out" 2>/dev/null && return 0; sleep 0.05; done
  echo "two-hosts-netns: the agent did not start"; exit 1
}

shm() { ls /dev/shm /tmp/iceoryx2 2>/dev/null | grep '^muv' | sort || true; }
before=$(shm)

# 0. Plain TCP off loopback: refused without --insecure; a TLS agent refuses a peer without
#    credentials (exit 2, nothing started).
if ip netns exec "$B" "$MUV" agent --name plain --listen "tcp/$ADDR_B:$PORT" > "$tmp/plain.out" 2>&1; then
  echo "two-hosts-netns: an agent without credentials started on $ADDR_B"; exit 1
fi
grep -q 'not a loopback address' "$tmp/plain.out" || { echo "two-hosts-netns: unclear refusal:"; cat "$tmp/plain.out"; exit 1; }
echo "two-hosts-netns: an agent without credentials on $ADDR_B refuses to start"
start_agent
set +e
ip netns exec "$A" "$MUV" run topology/helix.toml --connect "tcp/$ADDR_B:$PORT" --place 3,4@b --insecure \
  --out "$tmp/forged" --quiet --no-plot 2> "$tmp/forged.err"
code=$?
set -e
[ "$code" = 2 ] && [ ! -e "$tmp/forged" ] || { echo "two-hosts-netns: a peer without credentials got in:"; cat "$tmp/forged.err"; exit 1; }
echo "two-hosts-netns: a launcher without credentials is refused (exit 2, no run directory)"

# 1. Lockstep across the namespaces equals muv sim.
set_ops=(--set "scenario.duration=$DURATION")
ip netns exec "$A" "$MUV" run topology/helix.toml --tls "$tmp/pki/launcher" --connect "tls/$ADDR_B:$PORT" --place 3,4@b \
  "${set_ops[@]}" --out "$tmp/run" --quiet --no-plot
"$MUV" sim topology/helix.toml "${set_ops[@]}" --out "$tmp/sim" --quiet --no-plot
for f in states.csv events.csv follower-1.csv follower-2.csv follower-3.csv follower-4.csv; do
  cmp -s "$tmp/run/$f" "$tmp/sim/$f" || { echo "two-hosts-netns: $f differs from muv sim"; exit 1; }
done
echo "two-hosts-netns: lockstep across two namespaces equals muv sim ($DURATION s of helix)"
# What crossed between the two: the hosts' table of `muv report`, after the communication's.
"$MUV" report "$tmp/run"

# 2. The connection lost in the middle of a real-time run, over plain TCP (--insecure, between
#    two namespaces of this machine): Zenoh 1.10's TLS link closes only once its pending write
#    ends, which on a cut cable can take until TCP gives up (docs/runtime.md §7, Deaths).
start_plain_agent() {
  ip netns exec "$B" "$MUV" agent --quiet --name p --insecure --listen "tcp/$ADDR_B:$((PORT + 1))" \
    --work "$tmp/agent-p" > "$tmp/agent-p.out" 2> "$tmp/agent-p.err" &
  plain_pid=$!
  for _ in $(seq 100); do grep -q 'listening on' "$tmp/agent-p.out" 2>/dev/null && return 0; sleep 0.05; done
  echo "two-hosts-netns: the plain agent did not start"; exit 1
}
start_plain_agent
ip netns exec "$A" "$MUV" run topology/helix.toml --insecure --connect "tcp/$ADDR_B:$((PORT + 1))" --place 3,4@p \
  --set scenario.duration=10 --realtime 2 --out "$tmp/cut" --quiet --no-plot &
run_pid=$!
sleep 2
ip -n "$A" link set "$VA" down
wait "$run_pid" || { echo "two-hosts-netns: the run with a lost connection failed"; exit 1; }
deaths=$(grep -c '"kind": "death"' "$tmp/cut/report.json" || true)
[ "$deaths" = 2 ] || { echo "two-hosts-netns: expected 2 deaths, the report has $deaths"; exit 1; }
echo "two-hosts-netns: a lost connection is the death of followers 3 and 4; the run finished"
# The agent ends the run whose launcher it lost (after Zenoh's lease) and removes its domain.
for _ in $(seq 50); do [ "$(shm)" = "$before" ] && break; sleep 0.1; done
[ "$(shm)" = "$before" ] || { echo "two-hosts-netns: left in shared memory:"; shm; exit 1; }
echo "two-hosts-netns: nothing left in shared memory in either namespace"
