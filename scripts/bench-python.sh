#!/usr/bin/env bash
# µs per sample of the lockstep helix (150 s, 15 000 samples, one process per follower) with
# follower 2 a Python program (pd_consensus.py, afxdo_et.py) against all four muv's own, side by
# side: the three alternate, N rounds, median of the physics loop's wall time per sample.
#   scripts/bench-python.sh [ROUNDS]     (default 5; release build)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-5}
cargo build --release --quiet
muv=target/release/muv
py=$(scripts/python-env.sh)
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
declare -A cmd=(
  [rust]=""
  [pd_consensus]="2=$py examples/python/pd_consensus.py"
  [afxdo_et]="2=$py examples/python/afxdo_et.py"
)
echo "machine: $(nproc) cores, $(uname -r); load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for r in $(seq "$rounds"); do
  for k in rust pd_consensus afxdo_et; do
    extra=(); [ -n "${cmd[$k]}" ] && extra=(--follower-cmd "${cmd[$k]}")
    "$muv" run topology/helix.toml --quiet --no-plot --csv none --out "$tmp/$k-$r" "${extra[@]}"
  done
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$tmp" "$rounds" <<'PY'
import json, statistics, sys
tmp, rounds = sys.argv[1], int(sys.argv[2])
print("| follower 2 | µs per sample (median of %d) | runs |" % rounds)
print("|---|---|---|")
for k in ("rust", "pd_consensus", "afxdo_et"):
    us = [json.load(open(f"{tmp}/{k}-{r}/report.json"))["wall_s"] / 15000 * 1e6 for r in range(1, rounds + 1)]
    print(f"| {k} | {statistics.median(us):.0f} | {', '.join(f'{u:.0f}' for u in us)} |")
PY
