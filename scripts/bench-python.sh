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
  [rust-sockets]=""
  [afxdo_et-sockets]="2=$py examples/python/afxdo_et.py"
)
kinds=(rust pd_consensus afxdo_et rust-sockets afxdo_et-sockets)
echo "machine: $(nproc) cores, $(uname -r); load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for r in $(seq "$rounds"); do
  for k in "${kinds[@]}"; do
    extra=(); [ -n "${cmd[$k]}" ] && extra=(--follower-cmd "${cmd[$k]}")
    case $k in *-sockets) extra+=(--wakeup sockets) ;; esac
    "$muv" run topology/helix.toml --quiet --no-plot --csv none --out "$tmp/$k-$r" "${extra[@]}"
  done
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
# Where follower 2's time goes: its process under cProfile, one more run. The profile is Python's
# own (pstats), nothing a muv command knows, read by the venv's Python.
"$muv" run topology/helix.toml --quiet --no-plot --csv none --out "$tmp/profile" \
  --follower-cmd "2=$py -m cProfile -o $tmp/follower-2.prof examples/python/afxdo_et.py"
"$py" - "$tmp/follower-2.prof" <<'PY'
import pstats, sys
s = pstats.Stats(sys.argv[1])
total = s.total_tt
print(f"follower 2 (afxdo_et.py) under cProfile: {total:.2f} s of wall time in its Python functions (waiting included)")
rows = sorted(s.stats.items(), key=lambda kv: -kv[1][3])
print("| function | cumulative s | share |")
print("|---|---|---|")
for (file, line, name), (cc, nc, tt, ct, callers) in rows:
    if name in ("step", "_sample", "wait_ready", "arrive", "_step_done", "push", "receive", "send_copy", "_neighbours", "run"):
        print(f"| {name} ({file.rsplit('/', 1)[-1]}:{line}) | {ct:.2f} | {100 * ct / total:.0f} % |")
PY
dirs=()
for k in "${kinds[@]}"; do
  for r in $(seq "$rounds"); do dirs+=("$tmp/$k-$r"); done
done
echo
echo "follower 2: µs per sample (median of $rounds per kind)"
echo
"$muv" report --runtime --markdown --baseline rust "${dirs[@]}"
