#!/usr/bin/env bash
# "The 4-follower helix, no slower" (BENCHMARKS.md §5.3, §5.4): the whole `muv sim
# topology/helix.toml` (150 s) of two binaries, alternating, N rounds each, without and with
# figures: the whole command's wall time (mean, min, max, median) and the median of its loop
# (report.json's `wall_s`). Prints Markdown.
#
#   scripts/bench-helix-ab.sh OLD_MUV [NEW_MUV] [ROUNDS]   # NEW_MUV: a release build of this tree
#   OLD_SCENARIO=/tmp/old-tree/topology/helix.toml scripts/bench-helix-ab.sh OLD_MUV
#
# OLD_SCENARIO: the helix the old binary reads (default topology/helix.toml; a muv from before
# the scenario's `[disturbance]` waves refuses today's file, and takes its own tree's).
#
# Every run writes into a temporary directory, removed after it.
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=${1:?usage: scripts/bench-helix-ab.sh OLD_MUV [NEW_MUV] [ROUNDS]}
NEW=${2:-}
ROUNDS=${3:-10}
OLD_SCENARIO=${OLD_SCENARIO:-topology/helix.toml}
if [ -z "$NEW" ]; then
  cargo build --release --quiet --bin muv
  NEW=$PWD/target/release/muv
fi
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'); load at start: $(cut -d' ' -f1-3 /proc/loadavg)"
echo
echo "| case | binary | mean s | min s | max s | median s | loop median ms | runs |"
echo "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"
# seconds NS: nanoseconds as seconds, rounded to the millisecond.
seconds() {
  local ms=$((($1 + 500000) / 1000000))
  printf '%d.%03d' $((ms / 1000)) $((ms % 1000))
}
# middle VALUES…: the median (the lower of the middle two of an even count).
middle() {
  local sorted
  mapfile -t sorted < <(printf '%s\n' "$@" | sort -g)
  echo "${sorted[$(((${#sorted[@]} - 1) / 2))]}"
}
for figures in --no-plot ""; do
  # Nanoseconds of wall time per binary: the sum, the least, the most, every run; the loops' ms.
  declare -A sum=() min=() max=() all=() loops=()
  for _ in $(seq 1 "$ROUNDS"); do
    for which in old new; do
      b=$OLD scenario=$OLD_SCENARIO
      [ "$which" = new ] && b=$NEW scenario=topology/helix.toml
      rm -rf "$TMP/run"
      s=$(date +%s%N)
      # shellcheck disable=SC2086 # $figures is one flag or none
      "$b" sim "$scenario" --quiet $figures --out "$TMP/run" >/dev/null
      t=$(($(date +%s%N) - s))
      sum[$which]=$((${sum[$which]:-0} + t))
      ((t < ${min[$which]:-t + 1})) && min[$which]=$t
      ((t > ${max[$which]:-t - 1})) && max[$which]=$t
      all[$which]+="$t "
      # The loop's seconds, as report.json says them (either schema), in ms.
      wall=$(sed -n 's/.*"wall_s": *\([0-9.e+-]*\).*/\1/p' "$TMP/run/report.json" | head -n 1)
      loops[$which]+="$(printf '%.1f' "$(bc -l <<<"$wall * 1000")") "
    done
  done
  for which in old new; do
    b=$OLD; [ "$which" = new ] && b=$NEW
    # shellcheck disable=SC2086 # word lists
    printf "| helix 150 s %s | %s | %s | %s | %s | %s | %s | %s |\n" "${figures:-with figures}" "$b" \
      "$(seconds $((sum[$which] / ROUNDS)))" "$(seconds "${min[$which]}")" "$(seconds "${max[$which]}")" \
      "$(seconds "$(middle ${all[$which]})")" "$(middle ${loops[$which]})" "$ROUNDS"
  done
  unset sum min max all loops
done
