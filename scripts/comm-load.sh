#!/usr/bin/env bash
# Communication load of the paper's two scenarios: the event-triggered controller (afxdo-et)
# against the time-triggered one (afxdo-tt), both as real processes (`muv run`), counted by the
# monitor. Prints the savings table (Markdown); with an argument, also writes it to that file.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
dirs=()
for scenario in helix dubins; do
  for controller in afxdo-et afxdo-tt; do
    dir="$out/$scenario-$controller"
    target/release/muv run "topology/$scenario.toml" --controller "$controller" --out "$dir" --quiet --no-plot
    dirs+=("$dir")
  done
done
table=$(target/release/muv report "${dirs[@]}")
echo "$table"
if [ $# -ge 1 ]; then
  echo "$table" > "$1"
fi
