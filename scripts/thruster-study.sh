#!/usr/bin/env bash
# Thruster faults and wrapped angles on the helix (docs/results.md), in one process (`muv sim`; a
# lockstep `muv run` gives the same bytes, tests/processes/thrusters.rs):
#
#   1, 2 and 3 failed thrusters of F2 at 40 s (T1 off; T1 and T5 off; T1, T2 and T5 off),
#   each with the paper's allocation (controller.fault_aware = false) and with the fault-aware
#   one (true; told controller.diagnosis_delay_s = 1 s after the fault);
#   the restart case --kill 2@30 --restart 2@60 with controller.wrap_angles = false and true.
#
# Prints `muv report --markdown` of the eight runs: the per-follower results table, then the
# faults table (per follower with a thruster fault or a restart: the allocation, and after the
# fault: RMS ‖η̃‖, settling, saturated samples, largest applied thrust; the run's savings).
#
# Usage: scripts/thruster-study.sh
#
# Environment (all optional):
#   MUV        a muv executable (default: `cargo build --release`, then target/release/muv)
#   STUDY_OUT  where the run directories go (default: runs/thruster-study-<UTC date>-<time>)
set -euo pipefail
cd "$(dirname "$0")/.."

if [[ -z "${MUV:-}" ]]; then
    echo "building muv (release)…" >&2
    cargo build --release --quiet --bin muv
    MUV=target/release/muv
fi
out="${STUDY_OUT:-runs/thruster-study-$(date -u +%Y%m%d-%H%M%S)}"
mkdir -p "$out"

run() { # name, args…
    local name=$1
    shift
    echo "muv sim topology/helix.toml $* → $out/$name" >&2
    "$MUV" sim topology/helix.toml --quiet --no-plot --out "$out/$name" "$@"
}

one=(--thruster-fault 2:1@40=off)
two=("${one[@]}" --thruster-fault 2:5@40=off)
three=("${two[@]}" --thruster-fault 2:2@40=off)
for aware in false true; do
    tell=(--set "controller.fault_aware=$aware" --set controller.diagnosis_delay_s=1)
    [[ $aware == true ]] && name=aware || name=unaware
    run "1-thruster-$name" "${tell[@]}" "${one[@]}"
    run "2-thrusters-$name" "${tell[@]}" "${two[@]}"
    run "3-thrusters-$name" "${tell[@]}" "${three[@]}"
done
run restart-unwrapped --kill 2@30 --restart 2@60 --set controller.wrap_angles=false
run restart-wrapped --kill 2@30 --restart 2@60 --set controller.wrap_angles=true

"$MUV" report --markdown \
    "$out"/1-thruster-unaware "$out"/1-thruster-aware \
    "$out"/2-thrusters-unaware "$out"/2-thrusters-aware \
    "$out"/3-thrusters-unaware "$out"/3-thrusters-aware \
    "$out"/restart-unwrapped "$out"/restart-wrapped
