#!/usr/bin/env bash
# iceoryx2 operations per sample of a lockstep `muv run`, per process (BENCHMARKS.md §3.4):
# uprobes on iceoryx2's zero-copy connection — `ZeroCopySender::try_send` (one per message and
# receiving subscriber: a publish to k subscribers is k of them) and `ZeroCopyReceiver::receive`
# (one per sample taken from a subscriber's queue) — counted with `perf record` over two runs of
# the same scenario, D0 and D1 simulated seconds, so that start-up cancels: per sample =
# (count at D1 − count at D0) / (samples at D1 − samples at D0), split by role with processes.json.
#
#   scripts/count-ipc-ops.sh [SCENARIO] [D0] [D1]      # default topology/helix.toml 1 11
#   N=64 scripts/count-ipc-ops.sh                     # `muv gen --followers 64`, 1 s and 3 s
#
# Needs root (uprobes), perf, python3 and a release build (MUV, default target/release/muv, is
# copied: the probes are set on the copy and removed at the end).
set -euo pipefail
cd "$(dirname "$0")/.."
MUV=${MUV:-target/release/muv}
[ -x "$MUV" ] || { echo "count-ipc-ops: build $MUV first (cargo build --release)"; exit 1; }
tmp=$(mktemp -d)
bin="$tmp/muv"
cp "$MUV" "$bin"
cleanup() { perf probe -q -d 'probe_muv:*' >/dev/null 2>&1 || true; rm -rf "$tmp"; }
trap cleanup EXIT
if [ -n "${N:-}" ]; then
  "$bin" gen --followers "$N" >"$tmp/fleet.toml"
  SCENARIO=$tmp/fleet.toml
  D0=${1:-1}
  D1=${2:-3}
else
  SCENARIO=${1:-topology/helix.toml}
  D0=${2:-1}
  D1=${3:-11}
fi
# The probes by file offset (perf's symbol lookup in this binary's debug info can crash):
# the symbol's address less the text segment's offset between address and file.
read -r off vaddr < <(readelf -lW "$bin" | awk '$1 == "LOAD" && / R E / { print $2, $3; exit }')
delta=$((vaddr - off))
events=()
i=0
while read -r addr kind; do
  i=$((i + 1))
  perf probe -q -x "$bin" -a "$kind$i=0x$(printf '%x' $((0x$addr - delta)))" </dev/null
  events+=("probe_muv:$kind$i")
done < <(nm "$bin" | awk '/ZeroCopySender.GT.8try_send/ { print $1, "send" } /ZeroCopyReceiver.GT.7receive/ { print $1, "receive" }')
list=$(IFS=,; echo "${events[*]}")
for d in "$D0" "$D1"; do
  perf record -q -o "$tmp/$d.data" -e "$list" "$bin" run "$SCENARIO" --set scenario.duration="$d" \
    --quiet --no-plot --out "$tmp/run-$d" 2>/dev/null
  perf script -i "$tmp/$d.data" -F pid,event 2>/dev/null | awk '{ print $1, $2 }' >"$tmp/$d.events"
done
echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'); load at start: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$tmp" "$D0" "$D1" <<'EOF'
import collections, json, sys
tmp, d0, d1 = sys.argv[1:]

def counts(d):
    p = json.load(open(f"{tmp}/run-{d}/processes.json"))
    role = {str(p["physics"]): "physics", str(p["monitor"]): "monitor", str(p["launcher"]): "launcher"}
    for k, v in p["followers"].items():
        role.setdefault(str(v), "followers")
    out = collections.Counter()
    for line in open(f"{tmp}/{d}.events"):
        pid, ev = line.split()
        kind = "send" if ":send" in ev else "receive"
        out[(role.get(pid, "other"), kind)] += 1
    steps = json.load(open(f"{tmp}/run-{d}/report.json"))["steps"]
    return out, steps, len(p["followers"])

(a, sa, n), (b, sb, _) = counts(d0), counts(d1)
print(f"\n{n} followers, {sb - sa} samples between the runs of {d0} s and {d1} s\n")
print("| process | try_send per sample | receive per sample |")
print("| --- | ---: | ---: |")
total = collections.Counter()
for r in ["physics", "followers", "monitor", "launcher", "other"]:
    per = {k: (b[(r, k)] - a[(r, k)]) / (sb - sa) for k in ["send", "receive"]}
    if any(b[(r, k)] for k in ["send", "receive"]):
        total.update(per)
        each = f" (each: {per['send'] / n:.2f}, {per['receive'] / n:.2f})" if r == "followers" else ""
        print(f"| {r}{each} | {per['send']:.2f} | {per['receive']:.2f} |")
print(f"| all | {total['send']:.2f} | {total['receive']:.2f} |")
EOF
