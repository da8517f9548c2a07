#!/usr/bin/env bash
# The shared-channel study of docs/results.md ("One channel for all: the formation at
# 2400 bit/s"): the helix over one shared acoustic channel (sound at 1500 m/s, 100 m range) at
# 9600 / 2400 / 800 bit/s with no MAC, ALOHA and TDMA; every-sample against event-triggered
# broadcast; f64 against quantised packets; receivers holding against predicting; with and
# without Gilbert–Elliott bursts. Each table is printed by `muv sweep --markdown`.
#
#   scripts/medium-study.sh [SCENARIO]
#
# MUV=path/to/muv uses that executable instead of building the release one.
set -euo pipefail
cd "$(dirname "$0")/.."
scenario=${1:-topology/helix.toml}
if [[ -z ${MUV:-} ]]; then
  cargo build --release --quiet --bin muv
fi
muv=${MUV:-target/release/muv}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
# The channel every table shares.
channel=(--set 'links.medium="shared"' --set links.sound_speed_mps=1500 --set links.max_range_m=100)
sweep() { # title, args…
  local title=$1
  shift
  echo
  echo "##### $title"
  echo
  "$muv" sweep "$scenario" --quiet --markdown --out "$out/$RANDOM" "${channel[@]}" "$@"
}
sweep "Bit rate and MAC: every sample offered, 168-byte packets, receivers predict (ALOHA p = 0.01)" \
  --set 'receiver.predict="constant_velocity"' --set mac.p_transmit=0.01 \
  --grid links.bitrate_bps=9600,2400,800 --grid mac.scheme=none,aloha,tdma
sweep "ALOHA at 2400 bit/s: how often a free modem tries, every sample or event-triggered" \
  --set links.bitrate_bps=2400 --set 'mac.scheme="aloha"' --set 'receiver.predict="constant_velocity"' \
  --set broadcast.threshold_m=0.05 --set broadcast.threshold_rad=0.05 \
  --grid broadcast.policy=every_sample,event --grid mac.p_transmit=0.002,0.005,0.02
sweep "TDMA at 2400 bit/s, a slot per vehicle: encoding and receiver" \
  --set links.bitrate_bps=2400 --set 'mac.scheme="tdma"' \
  --grid broadcast.encoding=f64,f32,q16 --grid receiver.predict=hold,constant_velocity
sweep "TDMA at 2400 bit/s, slots only for the vehicles read (leader, F1, F3): encoding and receiver" \
  --set links.bitrate_bps=2400 --set 'mac.scheme="tdma"' --set 'mac.order=[0, 1, 3]' \
  --grid broadcast.encoding=f64,f32,q16 --grid receiver.predict=hold,constant_velocity
sweep "TDMA (leader, F1, F3), predicting receivers: every sample or event-triggered broadcast" \
  --set links.bitrate_bps=2400 --set 'mac.scheme="tdma"' --set 'mac.order=[0, 1, 3]' \
  --set 'receiver.predict="constant_velocity"' --set broadcast.threshold_m=0.05 --set broadcast.threshold_rad=0.05 \
  --grid broadcast.policy=every_sample,event --grid broadcast.encoding=f32,q16
sweep "TDMA (leader, F1, F3), predicting receivers, q16: the range of positions (its resolution)" \
  --set links.bitrate_bps=2400 --set 'mac.scheme="tdma"' --set 'mac.order=[0, 1, 3]' \
  --set 'receiver.predict="constant_velocity"' --set 'broadcast.encoding="q16"' \
  --grid broadcast.q16_position_m=1000,100
# Bursts of mean length 5 receptions (p_BG = 0.2), 10 % of the time in Bad, which loses 80 %.
sweep "TDMA (leader, F1, F3), predicting receivers, without and with Gilbert–Elliott bursts" \
  --set links.bitrate_bps=2400 --set 'mac.scheme="tdma"' --set 'mac.order=[0, 1, 3]' \
  --set 'receiver.predict="constant_velocity"' --set links.ge_loss_bad=0.8 \
  --set links.ge_p_good_bad=0.0222222 --set links.ge_p_bad_good=0.2 \
  --grid links.loss=none,gilbert_elliott --grid broadcast.encoding=f32,q16
sweep "800 bit/s, TDMA (leader, F1, F3), predicting receivers" \
  --set links.bitrate_bps=800 --set 'mac.scheme="tdma"' --set 'mac.order=[0, 1, 3]' \
  --set 'receiver.predict="constant_velocity"' --grid broadcast.encoding=f64,f32,q16
