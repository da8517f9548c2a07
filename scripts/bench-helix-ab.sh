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
for figures in --no-plot ""; do
  declare -A sum=() min=() max=()
  for _ in $(seq 1 "$ROUNDS"); do
    for which in old new; do
      b=$OLD; [ "$which" = new ] && b=$NEW
      rm -rf "$TMP/run"
      s=$(date +%s.%N)
      # shellcheck disable=SC2086 # $figures is one flag or none
      "$b" sim topology/helix.toml --quiet $figures --out "$TMP/run" >/dev/null
      t=$(echo "$(date +%s.%N) - $s" | bc)
      sum[$which]=$(echo "${sum[$which]:-0} + $t" | bc)
      min[$which]=$(echo "m=${min[$which]:-$t}; if ($t < m) $t else m" | bc)
      max[$which]=$(echo "m=${max[$which]:-$t}; if ($t > m) $t else m" | bc)
    done
  done
  for which in old new; do
    b=$OLD; [ "$which" = new ] && b=$NEW
    printf "| helix 150 s %s | %s | %.3f | %.3f | %.3f | %s |\n" "${figures:-with figures}" "$b" \
      "$(echo "${sum[$which]} / $ROUNDS" | bc -l)" "${min[$which]}" "${max[$which]}" "$ROUNDS"
  done
  unset sum min max
done
