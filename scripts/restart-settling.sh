#!/usr/bin/env bash
# How long a restarted follower takes to settle, against the velocity-loop gains K12 = K22 and
# the dead vehicle's thruster policy: `--kill 2@30 --restart 2@60` on the helix, in one process
# (`muv sim`; the restart has no start-up delay; `muv run` adds 0.8–1.1 s).
#
#   scripts/restart-settling.sh [SCENARIO] [KILL] [RESTART]
#   scripts/restart-settling.sh topology/helix.toml 2@30 2@60
#
# Per gain K12 = K22, three runs: without the fault, and with it under `--on-death zero` and
# `--on-death hold`; prints `muv report --markdown` of the three. Its results table gives each
# follower's settling time from t = 0 (‖η̃‖ < 0.1 from then on) and savings, run by run in that
# order; its faults table the restarted follower's settling after the restart, named by run
# (k<gain>-zero, k<gain>-hold).
#
# Environment (all optional):
#   GAINS  the values of K12 = K22, comma-separated (default 5,10,15,20,30,40)
#   MUV    a muv executable (default: `cargo build --release`, then target/release/muv)
set -euo pipefail
cd "$(dirname "$0")/.."
scenario=${1:-topology/helix.toml}
kill=${2:-2@30}
restart=${3:-2@60}
IFS=, read -r -a gains <<<"${GAINS:-5,10,15,20,30,40}"
if [[ -z "${MUV:-}" ]]; then
  cargo build --release --quiet --bin muv
  MUV=target/release/muv
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

for g in "${gains[@]}"; do
  k=(--set "controller.k12=$g" --set "controller.k22=$g")
  "$MUV" sim "$scenario" "${k[@]}" --quiet --no-plot --out "$out/k$g-no-fault"
  for policy in zero hold; do
    "$MUV" sim "$scenario" "${k[@]}" --kill "$kill" --restart "$restart" --on-death "$policy" \
      --quiet --no-plot --out "$out/k$g-$policy"
  done
  echo "### K12 = K22 = $g: no fault, then --kill $kill --restart $restart with --on-death zero and hold"
  echo
  "$MUV" report --markdown "$out/k$g-no-fault" "$out/k$g-zero" "$out/k$g-hold"
  echo
done
