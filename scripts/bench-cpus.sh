#!/usr/bin/env bash
# Where the lockstep processes run (`muv run --cpus LIST`): µs per sample of the helix (4
# followers, one process each, `--pack 1`) and of 64 generated followers (one process each),
# with no pinning, every process on one CPU (`--cpus 0`, then `--cpus 1`), and `muv sim` beside
# them for the ratio; on a quiet machine, then on a loaded one (two busy loops, `yes >
# /dev/null`, started here and ended by their pids). Every placement alternates within a round,
# ROUNDS rounds per machine state. Prints, per machine state and case, `muv report --runtime
# --markdown --baseline sim` of its runs: each run, the median of each placement, × muv sim.
#
#   scripts/bench-cpus.sh                       # MUV=target/release/muv (built if missing)
#   ROUNDS=1 HELIX_S=30 N64_S=5 scripts/bench-cpus.sh   # shorter
#
# Every run writes into a temporary directory, removed at the end; every command runs under
# `timeout`.
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${ROUNDS:-3}
HELIX_S=${HELIX_S:-150}
N64_S=${N64_S:-10}
TIMEOUT=${TIMEOUT:-300}
if [[ -z "${MUV:-}" ]]; then
  cargo build --release --quiet --bin muv
  MUV=$PWD/target/release/muv
fi
WORK=$(mktemp -d /tmp/muv-bench-cpus.XXXXXX)
LOAD_PIDS=()
stop_load() {
  local pid
  for pid in "${LOAD_PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${LOAD_PIDS[@]}"; do wait "$pid" 2>/dev/null || true; done
  LOAD_PIDS=()
}
trap 'stop_load; rm -rf "$WORK"' EXIT

echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), kernel $(uname -r)"
echo "muv: $MUV; load at start: $(cut -d' ' -f1-3 /proc/loadavg)"
echo

# run STATE CASE LABEL REP [--cpus LIST]: one run, into $WORK/STATE-CASE/LABEL-REP.
run() {
  local state=$1 case=$2 label=$3 rep=$4 args=()
  shift 4
  case $case in
    helix) args=(topology/helix.toml --set "scenario.duration=$HELIX_S") ;;
    n64) args=(--followers 64 --set "scenario.duration=$N64_S") ;;
  esac
  case $label in
    sim) args=(sim "${args[@]}") ;;
    *) args=(run "${args[@]}" --pack 1 "$@") ;;
  esac
  timeout "$TIMEOUT" "$MUV" "${args[@]}" --quiet --no-plot --csv none --out "$WORK/$state-$case/$label-$rep" >/dev/null
}

for state in quiet loaded; do
  if [[ $state == loaded ]]; then
    for _ in 1 2; do
      yes >/dev/null &
      LOAD_PIDS+=($!)
    done
  fi
  for rep in $(seq 1 "$ROUNDS"); do
    for case in helix n64; do
      run "$state" "$case" sim "$rep"
      run "$state" "$case" unpinned "$rep" --cpus all
      run "$state" "$case" cpus0 "$rep" --cpus 0
      run "$state" "$case" cpus1 "$rep" --cpus 1
    done
  done
  echo "$state: load at the end $(cut -d' ' -f1-3 /proc/loadavg)"
  stop_load
done

for state in quiet loaded; do
  for case in helix n64; do
    echo
    echo "#### $state, $case (unpinned: --cpus all; cpus0: --cpus 0; cpus1: --cpus 1)"
    echo
    "$MUV" report --runtime --markdown --baseline sim "$WORK/$state-$case"/*
  done
done
