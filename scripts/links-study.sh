#!/usr/bin/env bash
# The links study of docs/results.md ("Links as they are underwater"): the helix over lossy,
# bursty, slow and event-triggered links, each table printed by `muv sweep --markdown`, and the
# study's figure of the formation error against the loss (both receivers), written to
# docs/figures/<scenario>-links-error-vs-loss.png.
#
#   scripts/links-study.sh [SCENARIO]
set -euo pipefail
cd "$(dirname "$0")/.."
scenario=${1:-topology/helix.toml}
cargo build --release --quiet --bin muv
muv=target/release/muv
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
sweep() { # title, args…
  local title=$1
  shift
  echo
  echo "#### $title"
  echo
  "$muv" sweep "$scenario" --quiet --markdown --out "$out/$RANDOM" "$@"
}
sweep "Bernoulli loss, receiver holds" --set 'links.loss="bernoulli"' --grid links.loss_p=0,0.05,0.1,0.2,0.4
sweep "Bernoulli loss, receiver extrapolates (constant velocity)" --set 'links.loss="bernoulli"' \
  --set 'receiver.predict="constant_velocity"' --grid links.loss_p=0,0.05,0.1,0.2,0.4
# Bursts of mean length 1/p_BG packets; p_GB keeps the share of Bad at 10 %.
for burst in 2:0.5:0.0555556 5:0.2:0.0222222 20:0.05:0.00555556; do
  IFS=: read -r len bg gb <<<"$burst"
  sweep "Gilbert–Elliott, mean burst $len packets, 10 % of the time in Bad" --set 'links.loss="gilbert_elliott"' \
    --set links.ge_p_good_bad=$gb --grid links.ge_p_bad_good=$bg
done
sweep "Acoustic bit rates, sound at 1500 m/s, 168-byte state packets" --set links.sound_speed_mps=1500 \
  --grid links.bitrate_bps=80000,9600,2400,800
sweep "Event-triggered broadcast (thresholds in m and rad), constant-velocity receivers" \
  --set 'broadcast.policy="event"' --set 'receiver.predict="constant_velocity"' \
  --grid broadcast.threshold_m=0.001,0.01,0.05,0.1 --grid broadcast.threshold_rad=0.01,0.05
# The figure: `muv sweep` draws error-vs-loss.png for a grid over a loss parameter; one curve per
# receiver.
fig="$out/error-vs-loss"
"$muv" sweep "$scenario" --quiet --out "$fig" --set 'links.loss="bernoulli"' \
  --grid receiver.predict=hold,constant_velocity --grid links.loss_p=0,0.05,0.1,0.2,0.4
png="docs/figures/$(basename "$scenario" .toml)-links-error-vs-loss.png"
cp "$fig/error-vs-loss.png" "$png"
echo
echo "figure: $png"
