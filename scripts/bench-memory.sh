#!/usr/bin/env bash
# Recording at fleet scale (BENCHMARKS.md §5): peak memory (max RSS, GNU time's %M) and wall time
# of `muv sim` (and of one `muv run`) at fleet scale, and the whole command against its simulation
# loop (`wall_s` as `muv report --runtime` prints it; for `muv run`, the physics' loop; the peak
# memory then is the launcher's alone). Prints Markdown. The peak memory, the whole command's time
# and the disk use are the shell's (GNU time, du): no muv command can know them.
#
#   scripts/bench-memory.sh                 # builds release, runs every case once
#   REF=/path/to/an/older/muv scripts/bench-memory.sh   # the same cases with REF beside, alternating
#   MUV=target/debug/muv REF=… scripts/bench-memory.sh   # a given binary instead of a release build
#
# Every run writes into a temporary directory, removed after it.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x /usr/bin/time ] || { echo "/usr/bin/time (GNU time) is needed for the peak memory" >&2; exit 1; }
if [ -z "${MUV:-}" ]; then
  cargo build --release --quiet --bin muv
  MUV=$PWD/target/release/muv
fi
BINS=("$MUV")
[ -n "${REF:-}" ] && BINS+=("$REF")
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
# loop_s DIR: the loop's wall_s of the run in DIR, the cell of that column in the text form of
# `muv report --runtime` (a header line, then the run's line). $MUV reads REF's runs too.
loop_s() {
  local head vals i
  { read -r -a head && read -r -a vals; } < <("$MUV" report --runtime "$1")
  for i in "${!head[@]}"; do if [ "${head[i]}" = wall_s ]; then echo "${vals[i]}"; fi; done
}

echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'); load at start: $(cut -d' ' -f1-3 /proc/loadavg)"
echo
echo "| binary | case | peak memory MB | whole command s | loop s | on disk MB |"
echo "| --- | --- | ---: | ---: | ---: | ---: |"
run() { # label, muv subcommand (sim | run), args…
  local label=$1 command=$2; shift 2
  for b in "${BINS[@]}"; do
    rm -rf "$TMP/run"
    # %M: the peak resident set in KiB; %e: the elapsed seconds.
    /usr/bin/time -f '%M %e' -o "$TMP/time" "$b" "$command" --quiet "$@" --out "$TMP/run" >/dev/null 2>&1
    local kib wall disk
    read -r kib wall <"$TMP/time"
    disk=$(du -sm "$TMP/run" | cut -f1)
    printf '| %s | %s | %d | %.1f | %.1f | %s |\n' "$b" "$label" $(((kib + 512) / 1024)) "$wall" \
      "$(loop_s "$TMP/run")" "$disk"
  done
}
run "helix, 4 followers, 150 s" sim topology/helix.toml
run "helix, 4 followers, 150 s, --no-plot" sim topology/helix.toml --no-plot
run "64 followers, 150 s, --no-plot" sim --followers 64 --no-plot
run "256 followers, 30 s, --no-plot" sim --followers 256 --set scenario.duration=30 --no-plot
run "256 followers, 150 s, --no-plot" sim --followers 256 --no-plot
run "256 followers, 30 s, with figures" sim --followers 256 --set scenario.duration=30
run "1024 followers, 30 s, --no-plot" sim --followers 1024 --set scenario.duration=30 --no-plot
run "256 followers, 150 s, with figures" sim --followers 256
run "1024 followers, 30 s, with figures" sim --followers 1024 --set scenario.duration=30
run "64 followers, 150 s, --no-plot, muv run" run --followers 64 --no-plot
