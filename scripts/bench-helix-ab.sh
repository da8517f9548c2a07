#!/usr/bin/env bash
# "The 4-follower helix, no slower" (BENCHMARKS.md §5.3): the whole `muv sim topology/helix.toml`
# (150 s) of two binaries, alternating, N rounds each, without and with figures. Prints Markdown.
#
#   scripts/bench-helix-ab.sh OLD_MUV [NEW_MUV] [ROUNDS]   # NEW_MUV: a release build of this tree
#
# Every run writes into a temporary directory, removed after it.
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=${1:?usage: scripts/bench-helix-ab.sh OLD_MUV [NEW_MUV] [ROUNDS]}
NEW=${2:-}
ROUNDS=${3:-10}
if [ -z "$NEW" ]; then
  cargo build --release --quiet --bin muv
  NEW=$PWD/target/release/muv
fi
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'); load at start: $(cut -d' ' -f1-3 /proc/loadavg)"
echo
echo "| case | binary | mean s | min s | max s | runs |"
echo "| --- | --- | ---: | ---: | ---: | ---: |"
# seconds NS: nanoseconds as seconds, rounded to the millisecond.
seconds() {
  local ms=$((($1 + 500000) / 1000000))
  printf '%d.%03d' $((ms / 1000)) $((ms % 1000))
}
for figures in --no-plot ""; do
  # Nanoseconds of wall time per binary: the sum, the least, the most.
  declare -A sum=() min=() max=()
  for _ in $(seq 1 "$ROUNDS"); do
    for which in old new; do
      b=$OLD; [ "$which" = new ] && b=$NEW
      rm -rf "$TMP/run"
      s=$(date +%s%N)
      # shellcheck disable=SC2086 # $figures is one flag or none
      "$b" sim topology/helix.toml --quiet $figures --out "$TMP/run" >/dev/null
      t=$(($(date +%s%N) - s))
      sum[$which]=$((${sum[$which]:-0} + t))
      ((t < ${min[$which]:-t + 1})) && min[$which]=$t
      ((t > ${max[$which]:-t - 1})) && max[$which]=$t
    done
  done
  for which in old new; do
    b=$OLD; [ "$which" = new ] && b=$NEW
    printf "| helix 150 s %s | %s | %s | %s | %s | %s |\n" "${figures:-with figures}" "$b" \
      "$(seconds $((sum[$which] / ROUNDS)))" "$(seconds "${min[$which]}")" "$(seconds "${max[$which]}")" "$ROUNDS"
  done
  unset sum min max
done
