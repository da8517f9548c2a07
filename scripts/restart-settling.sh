#!/usr/bin/env bash
# How long a restarted follower takes to settle, against the velocity-loop gains K12 = K22 and
# the dead vehicle's thruster policy: `--kill 2@30 --restart 2@60` on the helix, in one process
# (`muv sweep` over K12 × K22, of which the diagonal is printed; the restart has no start-up delay; `muv run` adds 0.8–1.1 s).
#
#   scripts/restart-settling.sh [SCENARIO] [KILL] [RESTART]
#   scripts/restart-settling.sh topology/helix.toml 2@30 2@60
#
# Prints a Markdown table: gains, policy, the follower's settling time after the restart
# (‖η̃‖ < 0.1 from then on) and after t = 0 in the fault-free run, and the fleet's
# transmission savings. GAINS=5,10,20 picks the values.
set -euo pipefail
cd "$(dirname "$0")/.."
scenario=${1:-topology/helix.toml}
kill=${2:-2@30}
restart=${3:-2@60}
id=${kill%@*}
t_restart=${restart#*@}
gains=${GAINS:-5,10,15,20,30,40}
cargo build --release --quiet --bin muv
muv=target/release/muv
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

sweep() { # name, extra args…
  local name=$1
  shift
  "$muv" sweep "$scenario" --quiet --grid "controller.k12=$gains" --grid "controller.k22=$gains" --out "$out/$name" "$@" >/dev/null
}
sweep clean
sweep zero --kill "$kill" --restart "$restart" --on-death zero
sweep hold --kill "$kill" --restart "$restart" --on-death hold

# Column of a sweep.csv by header name.
column() { awk -F, -v name="$2" 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == name) c = i; next } { print $c }' "$1"; }

echo "| K12 = K22 | on death | F$id settles after the restart (s) | F$id settles from t = 0, no fault (s) | fleet savings % |"
echo "|---:|---|---:|---:|---:|"
for policy in zero hold; do
  paste -d, \
    <(column "$out/$policy/sweep.csv" controller.k12) \
    <(column "$out/$policy/sweep.csv" controller.k22) \
    <(column "$out/$policy/sweep.csv" "settling_s_$id") \
    <(column "$out/clean/sweep.csv" "settling_s_$id") \
    <(column "$out/$policy/sweep.csv" savings_pct_mean) |
    awk -F, -v policy="$policy" -v tr="$t_restart" '$1 == $2 {
      after = ($3 == "") ? "not settled" : sprintf("%.1f", $3 - tr)
      printf "| %s | %s | %s | %.1f | %.1f |\n", $1, policy, after, $4, $5
    }'
done
