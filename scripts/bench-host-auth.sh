#!/usr/bin/env bash
# Benchmark (BENCHMARKS.md §6.1): what authenticating the links between hosts costs.
#
#   scripts/bench-host-auth.sh rtt     # per-sample round trip: plain TCP against mutual TLS
#   scripts/bench-host-auth.sh build   # Zenoh's build: TCP only, + TLS, + user/password, + pubkey
#
# rtt: a lockstep helix (DURATION s) with followers 3 and 4 on an agent over loopback, once
# against an agent on plain TCP and once against one on mutual TLS (`muv certs`), alternating
# REPS times so the machine's drift hits both alike; `muv report --runtime` prints µs per sample
# and the bridge's round trip of each run and their medians. Uses $MUV (default
# target/release/muv, built with `--features hosts`).
#
# build: a scratch crate depending on zenoh 1.10 with each set of features (SETS, default
# "tcp tls usrpwd pubkey"), its packages (`cargo tree`) and, with CLEAN=1, a clean dev build of
# each into a target directory of its own (minutes each; the CPU time is the comparable number
# on a shared machine).
set -euo pipefail
cd "$(dirname "$0")/.."
MUV=${MUV:-target/release/muv}
REPS=${REPS:-3}
DURATION=${DURATION:-30}
tmp=$(mktemp -d)
agents=()
cleanup() {
  for p in "${agents[@]}"; do kill -INT "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$tmp"
}
trap cleanup EXIT

rtt() {
  [ -x "$MUV" ] || { echo "bench-host-auth: no $MUV (cargo build --release --features hosts)"; exit 1; }
  "$MUV" certs "$tmp/pki" --name launcher --name plain --name tls > /dev/null
  start_agent() { # name endpoint extra…
    local name=$1 endpoint=$2; shift 2
    "$MUV" agent --quiet --name "$name" --listen "$endpoint" --work "$tmp/work-$name" "$@" > "$tmp/$name.out" &
    agents+=($!)
    for _ in $(seq 100); do grep -q 'listening on' "$tmp/$name.out" 2>/dev/null && return 0; sleep 0.05; done
    echo "bench-host-auth: agent $name did not start"; exit 1
  }
  local port=$((20000 + $$ % 20000))
  start_agent plain "tcp/127.0.0.1:$port"
  start_agent tls "tls/127.0.0.1:$((port + 1))" --tls "$tmp/pki/tls"
  for rep in $(seq "$REPS"); do
    for link in plain tls; do
      args=(run topology/helix.toml --set "scenario.duration=$DURATION" --out "$tmp/$link-$rep" --quiet --no-plot
            --csv none --place "3,4@$link")
      if [ "$link" = plain ]; then
        args+=(--connect "tcp/127.0.0.1:$port")
      else
        args+=(--connect "tls/127.0.0.1:$((port + 1))" --tls "$tmp/pki/launcher")
      fi
      "$MUV" "${args[@]}"
    done
  done
  # One line per run and the median of each link's repetitions (labels `plain`, `tls`), then
  # the agents' round trips: muv prints both.
  local dirs=()
  for link in plain tls; do for rep in $(seq "$REPS"); do dirs+=("$tmp/$link-$rep"); done; done
  "$MUV" report --runtime --markdown "${dirs[@]}"
}

build() {
  echo "| zenoh 1.10 features | packages | clean dev build CPU user / sys s | wall s |"
  echo "| --- | ---: | ---: | ---: |"
  declare -A sets=([tcp]='"transport_tcp"' [tls]='"transport_tcp", "transport_tls"'
                   [usrpwd]='"transport_tcp", "auth_usrpwd"' [pubkey]='"transport_tcp", "auth_pubkey"')
  for set in ${SETS:-tcp tls usrpwd pubkey}; do
    local features=${sets[$set]}
    local dir="$tmp/scratch-$RANDOM"
    mkdir -p "$dir/src"
    printf '[package]\nname = "scratch"\nversion = "0.0.0"\nedition = "2024"\n\n[dependencies]\nzenoh = { version = "1.10", default-features = false, features = [%s] }\n' \
      "$features" > "$dir/Cargo.toml"
    echo 'fn main() { let _ = zenoh::Config::default(); }' > "$dir/src/main.rs"
    local packages cpu=- wall=-
    packages=$(cd "$dir" && cargo tree -e normal --prefix none 2>/dev/null | sort -u | wc -l)
    if [ -n "${CLEAN:-}" ]; then
      # bash's `time`: wall, and the CPU of cargo and every rustc it ran.
      local TIMEFORMAT='%R %U %S' t
      t=$( { time (cd "$dir" && cargo build -q -j 2 >&2); } 2>&1 | tail -1)
      read -r wall user sys <<< "$t"
      cpu="$(printf '%.0f / %.0f' "$user" "$sys")"
      wall=$(printf '%.0f' "$wall")
    fi
    echo "| ${features//\"/} | $packages | $cpu | $wall |"
  done
}

case "${1:-}" in
  rtt) rtt ;;
  build) build ;;
  *) echo "usage: scripts/bench-host-auth.sh rtt|build"; exit 2 ;;
esac
