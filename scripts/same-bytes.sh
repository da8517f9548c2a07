#!/usr/bin/env bash
# Two builds of muv, the same outputs: runs a set of cases (both scenarios × three controllers,
# kills and restarts, lossy links, thruster faults, --pack) with executable A and executable B
# and compares the run directories byte for byte, leaving out only what a clock decides
# (report.json's wall times and runtime statistics, processes.json's pids, the summaries of the
# processes), the figures (drawn from the same recordings) and the processes' configurations
# (roles/, which a build before them did not write).
#
#   scripts/same-bytes.sh OLD_MUV NEW_MUV
#
# Exits 1 on the first case whose outputs differ, naming the file.
set -euo pipefail
A=${1:?usage: same-bytes.sh OLD_MUV NEW_MUV}
B=${2:?usage: same-bytes.sh OLD_MUV NEW_MUV}
cd "$(dirname "$0")/.."
tmp=$(mktemp -d /tmp/muv-same-bytes.XXXXXX)
trap 'rm -rf "$tmp"' EXIT

short=(--set scenario.duration=40)
lossy=(--set 'links.loss="gilbert_elliott"' --set links.bitrate_bps=80000)
cases=()
for scenario in helix dubins; do
  for controller in afxdo-et afxdo-tt ndo-dsc; do
    cases+=("sim topology/$scenario.toml --controller $controller")
    cases+=("run topology/$scenario.toml --controller $controller")
  done
done
cases+=(
  "sim topology/helix.toml --kill 2@10 --restart 2@20 ${short[*]}"
  "run topology/helix.toml --kill 2@10 --restart 2@20 ${short[*]}"
  "sim topology/helix.toml ${lossy[*]} ${short[*]}"
  "run topology/helix.toml ${lossy[*]} ${short[*]}"
  "sim topology/helix.toml --thruster-fault 2:3@10=off,until:20 --set controller.fault_aware=true ${short[*]}"
  "run topology/helix.toml --thruster-fault 2:3@10=off,until:20 --set controller.fault_aware=true ${short[*]}"
  "run topology/helix.toml --pack 2 ${short[*]}"
  "sim --followers 16 ${short[*]}"
)

# report.json without what a clock decides.
strip() {
  jq -S 'del(.wall_s, .realtime_factor, .runtime, .hosts)' "$1"
}

n=0
for c in "${cases[@]}"; do
  n=$((n + 1))
  read -r -a args <<<"$c"
  for side in a b; do
    exe=$A; [ "$side" = b ] && exe=$B
    "$exe" "${args[@]}" --quiet --no-plot --out "$tmp/$side-$n" >/dev/null
  done
  cmp -s <(ls "$tmp/a-$n" | grep -vx roles) <(ls "$tmp/b-$n" | grep -vx roles) || { echo "same-bytes: $c: not the same files"; exit 1; }
  for f in "$tmp/a-$n"/*; do
    name=$(basename "$f")
    case "$name" in
      processes.json | physics.json | monitor.json | figures | roles) continue ;;
      report.json)
        cmp -s <(strip "$f") <(strip "$tmp/b-$n/$name") || { echo "same-bytes: $c: report.json differs"; exit 1; } ;;
      *)
        cmp -s "$f" "$tmp/b-$n/$name" || { echo "same-bytes: $c: $name differs"; exit 1; } ;;
    esac
  done
  echo "same-bytes: $c: same"
done
# The exports of a recorded run (the lossy helix: every channel there is).
for side in a b; do
  exe=$A; [ "$side" = b ] && exe=$B
  "$exe" export "$tmp/a-15" --mcap "$tmp/$side.mcap" >/dev/null 2>&1
  "$exe" export "$tmp/a-15" --parquet "$tmp/$side-parquet" >/dev/null 2>&1
done
cmp -s "$tmp/a.mcap" "$tmp/b.mcap" || { echo "same-bytes: muv export --mcap differs"; exit 1; }
for f in "$tmp/a-parquet"/*; do
  cmp -s "$f" "$tmp/b-parquet/$(basename "$f")" || { echo "same-bytes: muv export --parquet: $(basename "$f") differs"; exit 1; }
done
echo "same-bytes: muv export --mcap and --parquet: same"
echo "same-bytes: $n cases, every output the same"
