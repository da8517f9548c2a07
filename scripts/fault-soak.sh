#!/usr/bin/env bash
# Fault soak: N runs of the helix (20 s simulated, lockstep, real processes), each killing a
# random follower at a random time and restarting it in every third run. Prints per run whether
# it finished, the detection latency, the sequence gaps, the files it left in /dev/shm and
# whether its recordings equal `muv sim` with the same faults byte for byte (nothing lost), then
# a final count. Usage: scripts/fault-soak.sh N   (default 10). Ends by itself: every run has a
# 120 s timeout. MUV=… picks a muv executable (default: `cargo build --release`, then
# target/release/muv).
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-10}
if [[ -z "${MUV:-}" ]]; then
  cargo build --release --quiet
  MUV=target/release/muv
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
# cells DIR: the run's `muv report --runtime` line, column by column, in C.
. scripts/report-cells.sh
finished=0; hangs=0; gaps_total=0; leftovers_total=0; differ=0
printf '%-4s %-14s %-9s %-14s %-5s %-9s %-8s\n' run fault finished detection_ms gaps leftovers same_as_sim
for i in $(seq 1 "$n"); do
  id=$(( RANDOM % 4 + 1 ))
  s=$(( RANDOM % 18 + 1 )) tenth=$(( RANDOM % 10 ))
  at=$s.$tenth
  args=(--kill "$id@$at")
  fault="kill $id@$at"
  if (( i % 3 == 0 )); then
    args+=(--restart "$id@$(( s + 1 )).$tenth")
    fault="$fault+r"
  fi
  before=$(ls /dev/shm | grep -c '^muv' || true)
  dir="$out/run-$i"
  status=ok
  timeout 120 "$MUV" run topology/helix.toml --set scenario.duration=20 "${args[@]}" \
    --out "$dir" --quiet --no-plot >/dev/null 2>"$dir.err" || status=$?
  after=$(ls /dev/shm | grep -c '^muv' || true)
  left=$(( after - before ))
  if [ "$status" = ok ] && [ -f "$dir/report.json" ]; then
    finished=$(( finished + 1 ))
    cells "$dir"
    detection=${C[detection_ms]%%,*} gaps=${C[sequence_gaps]}
    same=yes
    "$MUV" sim topology/helix.toml --set scenario.duration=20 "${args[@]}" \
      --out "$dir-sim" --quiet --no-plot >/dev/null 2>&1 || same=no
    for f in states.bin events.bin follower-1.bin follower-2.bin follower-3.bin follower-4.bin; do
      cmp -s "$dir/$f" "$dir-sim/$f" || same=no
    done
    [ "$same" = yes ] || differ=$(( differ + 1 ))
  else
    [ "$status" = 124 ] && hangs=$(( hangs + 1 ))
    detection=-; gaps=-; same=-
  fi
  [ "$gaps" != - ] && gaps_total=$(( gaps_total + gaps ))
  leftovers_total=$(( leftovers_total + left ))
  printf '%-4s %-14s %-9s %-14s %-5s %-9s %-8s\n' "$i" "$fault" "$status" "$detection" "$gaps" "$left" "$same"
done
echo "finished $finished/$n, hangs $hangs, sequence gaps $gaps_total, files left in /dev/shm $leftovers_total, runs that differ from muv sim $differ"
[ "$finished" = "$n" ] && [ "$gaps_total" = 0 ] && [ "$leftovers_total" = 0 ] && [ "$differ" = 0 ]
