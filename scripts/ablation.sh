#!/usr/bin/env bash
# Ablations of the observer's boundary layer and of the trigger thresholds, for the helix and
# the Dubins scenarios, through `muv sweep` (every grid point is a single-process `muv sim` run;
# the points of a sweep run in parallel on all cores).
#
#   boundary layer:     observer.boundary_layer = 0, 0.05, 0.2, 1, 5            (5 points)
#   trigger thresholds: controller.mu1 = 5, 10, 20, 40 × controller.mu2 = 0.05, 0.2, 1  (12 points)
#
# Prints one Markdown table per scenario and ablation (the grid values, then the means over the
# followers of: events, transmission savings %, RMS ‖η̃‖ after 20 s, settling time s) to
# standard output, and writes the same text to the file given as $1, if any.
#
# Usage: scripts/ablation.sh [TABLE.md]
#
# Environment (all optional):
#   MUV           a muv executable to use (default: `cargo build --release`, then target/release/muv)
#   ABLATION_OUT  where the sweep directories go (default: runs/ablation-<UTC date>-<time>)
#   CONTROLLER    the law of every follower (default: afxdo-et)
#   JOBS          points run at once (default: 0 = one per core)
#   ABLATION_SET  extra fixed overrides, space-separated (e.g. "scenario.duration=30")
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
table_file=""
if [[ $# -ge 1 ]]; then
    case "$1" in
        /*) table_file="$1" ;;
        *) table_file="$PWD/$1" ;;
    esac
fi
cd "$root"

if [[ -z "${MUV:-}" ]]; then
    echo "building muv (release)…" >&2
    cargo build --release --quiet --bin muv
    MUV="$root/target/release/muv"
fi
controller="${CONTROLLER:-afxdo-et}"
jobs="${JOBS:-0}"
out_root="${ABLATION_OUT:-runs/ablation-$(date -u +%Y%m%d-%H%M%S)}"
set_args=()
for s in ${ABLATION_SET:-}; do
    set_args+=(--set "$s")
done

tables="$(mktemp)"
trap 'rm -f "$tables"' EXIT

# sweep <scenario> <name> <title> <grid>… : runs one sweep and appends its table (printed by
# `muv sweep --markdown`).
sweep() {
    local scenario="$1" name="$2" title="$3"
    shift 3
    local grid_args=()
    for g in "$@"; do
        grid_args+=(--grid "$g")
    done
    local dir="$out_root/$scenario-$name"
    echo "sweep: $scenario, $title ($*) → $dir" >&2
    {
        echo "### $scenario: $title ($controller)"
        echo
        "$MUV" sweep "topology/$scenario.toml" "${grid_args[@]}" ${set_args[@]+"${set_args[@]}"} \
            --controller "$controller" --jobs "$jobs" --out "$dir" --quiet --markdown
        echo
        echo "Sweep directory: \`$dir\` (\`sweep.csv\`, \`tradeoff.png\`). Means over the followers;"
        echo "– : no value (a follower that never settles to ‖η̃‖ < 0.1, or a run of at most 20 s)."
        echo
    } >>"$tables"
}

for scenario in helix dubins; do
    sweep "$scenario" boundary-layer "observer boundary layer ε" "observer.boundary_layer=0,0.05,0.2,1,5"
    sweep "$scenario" trigger "trigger thresholds μ1, μ2" "controller.mu1=5,10,20,40" "controller.mu2=0.05,0.2,1"
done

cat "$tables"
if [[ -n "$table_file" ]]; then
    cp "$tables" "$table_file"
    echo "tables written to $table_file" >&2
fi
