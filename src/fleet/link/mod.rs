//! The links between vehicles as they are underwater: who sends its state when (the broadcast
//! policy), what the acoustic channel does to each packet (range, loss, bit rate, propagation
//! delay), and what a receiver makes of what arrived (hold or extrapolate). docs/model.md §10.
//!
//! Every vehicle broadcasts its state (η, ν, η̇ as measured at the sample it sends); every
//! directed neighbour edge j → i (i reads j) is a channel of its own with the parameters of
//! `[links]`, overridden per edge by `[[follower.neighbours]] link = { … }`. The on-board command
//! channel (a follower to its own thrusters) stays ideal.
//!
//! One decision for both runtimes: [`Network::step`] decides, from the states of sample k and
//! a random stream per edge derived from (`links.seed`, j, i), which packets are sent, lost or
//! delivered at k. `muv sim` calls it in the engine; in `muv run` the physics process (which
//! plays the water between the vehicles) calls it and publishes each delivery to its receiver,
//! so a follower process sees exactly what arrived, when it arrived.
//!
//! The defaults are the ideal link muv had before: every vehicle sends every sample, every
//! packet arrives in the sample it was sent, the receiver holds it. Then a receiver's view of j
//! is j's state of this sample, bit for bit.
//!
//! With `[links] medium = "shared"` the edges are no longer channels of their own: the water is
//! one channel ([`medium`]), on which a broadcast is one transmission heard by all in range,
//! modems are half-duplex, overlapping receptions collide, and a MAC ([`mac`]) decides who may
//! start when. The deliveries keep their shape, so both runtimes run it as they run the edges.

pub mod encoding;
pub mod mac;
pub mod medium;

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, VecDeque};

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::sample::StateSample;
use crate::wire;
use encoding::{Encoding, Q16Ranges, encode};
use muv_paper::control::NeighbourState;
use muv_paper::math::Num;

/// Bytes of one state packet when `packet_bytes = 0`: the size of the state message muv's
/// processes exchange ([`wire::STATE_BYTES`]).
pub const STATE_PACKET_BYTES: u32 = wire::STATE_BYTES as u32;

/// Slack when a delay in seconds is turned into samples: 0.05 s at dt = 0.01 s is 5 samples,
/// not 6 because 0.05 / 0.01 = 5.000000000000001.
pub(crate) const SAMPLE_SLACK: f64 = 1e-9;

/// What a busy link does with a packet that cannot be sent yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QueuePolicy {
    /// The waiting packet is replaced by the newer one (at most one waits): fresh states.
    #[default]
    Latest,
    /// Every packet waits its turn: nothing is dropped by the queue, the age grows.
    Fifo,
}

/// How the vehicles share the water.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MediumKind {
    /// Every directed edge is a channel of its own, with its own transmitter and queue.
    #[default]
    Edges,
    /// One channel for all: a broadcast is one transmission heard by every follower in range,
    /// modems are half-duplex, overlapping receptions collide ([`medium`]).
    Shared,
}

impl MediumKind {
    fn is_edges(&self) -> bool {
        *self == MediumKind::Edges
    }
}

/// How packets are lost on a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossModel {
    /// No packet is lost (out of range aside).
    #[default]
    None,
    /// Each packet lost independently with probability `loss_p`.
    Bernoulli,
    /// Two-state Markov chain (Good, Bad) per packet: bursts of loss.
    GilbertElliott,
}

/// When a vehicle sends its state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BroadcastPolicy {
    /// Every sample (the ideal link of the paper).
    #[default]
    EverySample,
    /// Every `period_s`, at the samples k with k mod round(period_s / dt) = 0.
    Periodic,
    /// When the receivers' prediction of the state is off by `threshold_m` or `threshold_rad`,
    /// or `max_silence_s` after the last send.
    Event,
}

/// What a receiver does with the newest state it received.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Predict {
    /// Use it as it is.
    #[default]
    Hold,
    /// Extrapolate it by its age with its own velocity: η + J(η)ν·age (η̇ held).
    ConstantVelocity,
}

/// The channel of one directed edge, as `[links]` writes it (and a per-edge `link = { … }`
/// overrides it key by key).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkParams {
    /// The fixed part of the delay, s (≥ 0).
    pub latency_s: f64,
    /// Speed of sound, m/s; > 0 adds distance / c (positions at the send sample) to the delay,
    /// 0 ignores propagation. 1500 m/s in water.
    pub sound_speed_mps: f64,
    /// Bit rate, bit/s; > 0: a packet takes `packet_bytes`·8 / `bitrate_bps` to send and the
    /// link sends one at a time (half duplex); 0: sending takes no time.
    pub bitrate_bps: f64,
    /// Bytes of one packet; 0: [`STATE_PACKET_BYTES`].
    pub packet_bytes: u32,
    /// What a busy link does with the next packet.
    pub queue: QueuePolicy,
    /// Range, m; > 0: a receiver farther away (at the send sample) gets nothing.
    pub max_range_m: f64,
    /// The loss model.
    pub loss: LossModel,
    /// Bernoulli: probability that a packet is lost, in [0, 1].
    pub loss_p: f64,
    /// Gilbert–Elliott: probability of going from Good to Bad after a packet, in [0, 1].
    pub ge_p_good_bad: f64,
    /// Gilbert–Elliott: probability of going from Bad to Good after a packet, in [0, 1]; the
    /// mean burst in Bad is 1 / `ge_p_bad_good` packets.
    pub ge_p_bad_good: f64,
    /// Gilbert–Elliott: loss probability in Good, in [0, 1].
    pub ge_loss_good: f64,
    /// Gilbert–Elliott: loss probability in Bad, in [0, 1].
    pub ge_loss_bad: f64,
}

impl Default for LinkParams {
    fn default() -> Self {
        LinkParams {
            latency_s: 0.0,
            sound_speed_mps: 0.0,
            bitrate_bps: 0.0,
            packet_bytes: 0,
            queue: QueuePolicy::Latest,
            max_range_m: 0.0,
            loss: LossModel::None,
            loss_p: 0.0,
            ge_p_good_bad: 0.0,
            ge_p_bad_good: 1.0,
            ge_loss_good: 0.0,
            ge_loss_bad: 1.0,
        }
    }
}

impl LinkParams {
    /// Whether this link is the ideal one: no delay, no range, no bit rate, and a loss model
    /// that never loses a packet (`bernoulli` with `loss_p` = 0; `gilbert_elliott` with
    /// `ge_loss_good` = 0 and either `ge_loss_bad` = 0 or `ge_p_good_bad` = 0).
    pub fn is_ideal(&self) -> bool {
        self.latency_s == 0.0
            && self.sound_speed_mps == 0.0
            && self.bitrate_bps == 0.0
            && self.max_range_m == 0.0
            && match self.loss {
                LossModel::None => true,
                LossModel::Bernoulli => self.loss_p == 0.0,
                LossModel::GilbertElliott => {
                    self.ge_loss_good == 0.0 && (self.ge_loss_bad == 0.0 || self.ge_p_good_bad == 0.0)
                }
            }
    }

    /// Bytes of one packet on this link.
    pub fn packet_bytes(&self) -> u32 {
        if self.packet_bytes == 0 { STATE_PACKET_BYTES } else { self.packet_bytes }
    }

    /// Time to send one packet, s (0 without a bit rate).
    pub fn transmission_s(&self) -> f64 {
        if self.bitrate_bps > 0.0 { f64::from(self.packet_bytes()) * 8.0 / self.bitrate_bps } else { 0.0 }
    }

    /// The first field that is out of its domain, with the reason: `(field, reason)`.
    pub fn invalid(&self) -> Option<(&'static str, String)> {
        let non_negative = [
            ("latency_s", self.latency_s),
            ("sound_speed_mps", self.sound_speed_mps),
            ("bitrate_bps", self.bitrate_bps),
            ("max_range_m", self.max_range_m),
        ];
        if let Some((k, v)) = non_negative.iter().find(|(_, v)| v.is_nan() || *v < 0.0) {
            return Some((k, format!("{}: must be ≥ 0", Num(*v))));
        }
        let probabilities = [
            ("loss_p", self.loss_p),
            ("ge_p_good_bad", self.ge_p_good_bad),
            ("ge_p_bad_good", self.ge_p_bad_good),
            ("ge_loss_good", self.ge_loss_good),
            ("ge_loss_bad", self.ge_loss_bad),
        ];
        if let Some((k, v)) = probabilities.iter().find(|(_, v)| !(0.0..=1.0).contains(v)) {
            return Some((k, format!("{}: a probability lies in [0, 1]", Num(*v))));
        }
        None
    }
}

/// A per-edge override: the keys given replace those of `[links]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs, reason = "each field is the `[links]` key of the same name, see LinkParams")]
pub struct LinkOverride {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sound_speed_mps: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bitrate_bps: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub packet_bytes: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queue: Option<QueuePolicy>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_range_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss: Option<LossModel>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss_p: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ge_p_good_bad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ge_p_bad_good: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ge_loss_good: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ge_loss_bad: Option<f64>,
}

impl LinkOverride {
    /// `base` with the keys of this override replaced.
    pub fn over(&self, base: &LinkParams) -> LinkParams {
        LinkParams {
            latency_s: self.latency_s.unwrap_or(base.latency_s),
            sound_speed_mps: self.sound_speed_mps.unwrap_or(base.sound_speed_mps),
            bitrate_bps: self.bitrate_bps.unwrap_or(base.bitrate_bps),
            packet_bytes: self.packet_bytes.unwrap_or(base.packet_bytes),
            queue: self.queue.unwrap_or(base.queue),
            max_range_m: self.max_range_m.unwrap_or(base.max_range_m),
            loss: self.loss.unwrap_or(base.loss),
            loss_p: self.loss_p.unwrap_or(base.loss_p),
            ge_p_good_bad: self.ge_p_good_bad.unwrap_or(base.ge_p_good_bad),
            ge_p_bad_good: self.ge_p_bad_good.unwrap_or(base.ge_p_bad_good),
            ge_loss_good: self.ge_loss_good.unwrap_or(base.ge_loss_good),
            ge_loss_bad: self.ge_loss_bad.unwrap_or(base.ge_loss_bad),
        }
    }

    /// Whether it overrides nothing.
    pub fn is_empty(&self) -> bool {
        *self == LinkOverride::default()
    }
}

/// The `[links]` table: the seed of the loss streams and the channel of every edge.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinksSection {
    /// Seed of the random streams; edge j → i draws from the stream derived from (seed, j, i).
    pub seed: u64,
    /// `edges` (default): a channel per directed edge; `shared`: one channel for all, with
    /// collisions and half-duplex modems (then `bitrate_bps` > 0, and a per-edge `link` may set
    /// the loss keys only). Written back only when `shared`.
    #[serde(skip_serializing_if = "MediumKind::is_edges")]
    pub medium: MediumKind,
    /// See [`LinkParams::latency_s`].
    pub latency_s: f64,
    /// See [`LinkParams::sound_speed_mps`].
    pub sound_speed_mps: f64,
    /// See [`LinkParams::bitrate_bps`].
    pub bitrate_bps: f64,
    /// See [`LinkParams::packet_bytes`].
    pub packet_bytes: u32,
    /// See [`LinkParams::queue`].
    pub queue: QueuePolicy,
    /// See [`LinkParams::max_range_m`].
    pub max_range_m: f64,
    /// See [`LinkParams::loss`].
    pub loss: LossModel,
    /// See [`LinkParams::loss_p`].
    pub loss_p: f64,
    /// See [`LinkParams::ge_p_good_bad`].
    pub ge_p_good_bad: f64,
    /// See [`LinkParams::ge_p_bad_good`].
    pub ge_p_bad_good: f64,
    /// See [`LinkParams::ge_loss_good`].
    pub ge_loss_good: f64,
    /// See [`LinkParams::ge_loss_bad`].
    pub ge_loss_bad: f64,
}

impl Default for LinksSection {
    fn default() -> Self {
        let l = LinkParams::default();
        LinksSection {
            seed: 1,
            medium: MediumKind::Edges,
            latency_s: l.latency_s,
            sound_speed_mps: l.sound_speed_mps,
            bitrate_bps: l.bitrate_bps,
            packet_bytes: l.packet_bytes,
            queue: l.queue,
            max_range_m: l.max_range_m,
            loss: l.loss,
            loss_p: l.loss_p,
            ge_p_good_bad: l.ge_p_good_bad,
            ge_p_bad_good: l.ge_p_bad_good,
            ge_loss_good: l.ge_loss_good,
            ge_loss_bad: l.ge_loss_bad,
        }
    }
}

impl LinksSection {
    /// The channel every edge has unless it overrides it.
    pub fn link(&self) -> LinkParams {
        LinkParams {
            latency_s: self.latency_s,
            sound_speed_mps: self.sound_speed_mps,
            bitrate_bps: self.bitrate_bps,
            packet_bytes: self.packet_bytes,
            queue: self.queue,
            max_range_m: self.max_range_m,
            loss: self.loss,
            loss_p: self.loss_p,
            ge_p_good_bad: self.ge_p_good_bad,
            ge_p_bad_good: self.ge_p_bad_good,
            ge_loss_good: self.ge_loss_good,
            ge_loss_bad: self.ge_loss_bad,
        }
    }
}

/// The `[broadcast]` table: when every vehicle sends its state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BroadcastParams {
    /// The policy.
    pub policy: BroadcastPolicy,
    /// `periodic`: the period, s (> 0; rounded to whole samples, at least one).
    pub period_s: f64,
    /// `event`: send when the position the receivers would use now is this far off, m (≥ 0).
    pub threshold_m: f64,
    /// `event`: or when the attitude they would use is this far off (Euclidean norm of the
    /// three Euler-angle errors), rad (≥ 0).
    pub threshold_rad: f64,
    /// `event`: send at least this often (a heartbeat), s (> 0).
    pub max_silence_s: f64,
    /// How η, ν, η̇ are written into a packet: `f64` (default, as they are), `f32`, or `q16`
    /// over the ranges below; the receivers see the rounded values, and with `packet_bytes` =
    /// 0 a packet is [`Encoding::packet_bytes`] long (168, 96, 60 B). Written back only when
    /// not `f64`, as are the ranges when not their defaults.
    #[serde(skip_serializing_if = "is_f64")]
    pub encoding: Encoding,
    /// `q16`: positions are sent within ± this, m (> 0; resolution range / 32767: 3 cm for
    /// 1000 m).
    #[serde(skip_serializing_if = "is_default_position")]
    pub q16_position_m: f64,
    /// `q16`: Euler angles within ± this, rad (> 0; not wrapped, so a turning yaw grows: 32 rad
    /// is five turns either way, at 1 mrad).
    #[serde(skip_serializing_if = "is_default_angle")]
    pub q16_angle_rad: f64,
    /// `q16`: linear velocities (ν and η̇) within ± this, m/s (> 0).
    #[serde(skip_serializing_if = "is_default_speed")]
    pub q16_speed_mps: f64,
    /// `q16`: angular rates (ν and η̇) within ± this, rad/s (> 0).
    #[serde(skip_serializing_if = "is_default_turn_rate")]
    pub q16_turn_rate_radps: f64,
}

fn is_f64(e: &Encoding) -> bool {
    *e == Encoding::F64
}
fn is_default_position(v: &f64) -> bool {
    *v == BroadcastParams::default().q16_position_m
}
fn is_default_angle(v: &f64) -> bool {
    *v == BroadcastParams::default().q16_angle_rad
}
fn is_default_speed(v: &f64) -> bool {
    *v == BroadcastParams::default().q16_speed_mps
}
fn is_default_turn_rate(v: &f64) -> bool {
    *v == BroadcastParams::default().q16_turn_rate_radps
}

impl Default for BroadcastParams {
    fn default() -> Self {
        BroadcastParams {
            policy: BroadcastPolicy::EverySample,
            period_s: 0.1,
            threshold_m: 0.1,
            threshold_rad: 0.05,
            max_silence_s: 1.0,
            encoding: Encoding::F64,
            q16_position_m: 1000.0,
            q16_angle_rad: 32.0,
            q16_speed_mps: 5.0,
            q16_turn_rate_radps: 2.0,
        }
    }
}

impl BroadcastParams {
    /// Whether every vehicle sends at every sample of period `dt` s under this policy:
    /// `every_sample`; `periodic` with `period_s` rounding to one sample or less; `event` with
    /// both thresholds 0 (a state always differs by ≥ 0 from any prediction).
    pub fn sends_every_sample(&self, dt: f64) -> bool {
        match self.policy {
            BroadcastPolicy::EverySample => true,
            BroadcastPolicy::Periodic => (self.period_s / dt).round() <= 1.0,
            BroadcastPolicy::Event => self.threshold_m == 0.0 && self.threshold_rad == 0.0,
        }
    }

    /// The first field out of its domain, with the reason.
    pub fn invalid(&self) -> Option<(&'static str, String)> {
        if self.period_s.is_nan() || self.period_s <= 0.0 {
            return Some(("period_s", format!("{}: must be > 0", Num(self.period_s))));
        }
        if self.threshold_m.is_nan() || self.threshold_m < 0.0 {
            return Some(("threshold_m", format!("{}: must be ≥ 0", Num(self.threshold_m))));
        }
        if self.threshold_rad.is_nan() || self.threshold_rad < 0.0 {
            return Some(("threshold_rad", format!("{}: must be ≥ 0", Num(self.threshold_rad))));
        }
        if self.max_silence_s.is_nan() || self.max_silence_s <= 0.0 {
            return Some(("max_silence_s", format!("{}: must be > 0", Num(self.max_silence_s))));
        }
        self.q16().invalid()
    }

    /// The ranges of the `q16` encoding.
    pub fn q16(&self) -> Q16Ranges {
        Q16Ranges {
            position_m: self.q16_position_m,
            angle_rad: self.q16_angle_rad,
            speed_mps: self.q16_speed_mps,
            turn_rate_radps: self.q16_turn_rate_radps,
        }
    }
}

/// The `[receiver]` table.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReceiverParams {
    /// What a receiver makes of the newest state it has.
    pub predict: Predict,
}

/// A state as it travels: what vehicle `state.id` measured at `state.step`.
pub type Packet = StateSample;

/// What a receiver uses of a packet `age` samples old: the packet itself (`hold`) or its pose
/// moved on by its own velocity (`constant_velocity`: η + J(η)ν·age, with the J(η)ν = η̇ the
/// packet carries; η̇ held).
pub fn view(packet: &Packet, age_s: f64, predict: Predict) -> NeighbourState {
    let held = packet.as_neighbour();
    match predict {
        Predict::Hold => held,
        Predict::ConstantVelocity if age_s == 0.0 => held,
        Predict::ConstantVelocity => {
            // The packet carries η̇ = J(η)ν as the sender computed it.
            NeighbourState { eta: held.eta + held.eta_dot * age_s, ..held }
        }
    }
}

/// The newest state a receiver holds of each of its neighbours, in the order of its edges.
///
/// Both runtimes keep one per follower: the engine in [`Network`], a follower process from the
/// deliveries it reads; they are fed the same packets, so they hold the same states.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Inbox {
    held: Vec<Option<Packet>>,
}

impl Inbox {
    /// An inbox for `neighbours` edges, empty.
    pub fn new(neighbours: usize) -> Self {
        Inbox { held: vec![None; neighbours] }
    }

    /// A packet arrived on edge `slot`; an older one than what is held is ignored (with a
    /// FIFO link and a shrinking distance, packets can overtake each other).
    pub fn receive(&mut self, slot: usize, packet: Packet) {
        let held = &mut self.held[slot];
        if held.is_none_or(|h| h.step < packet.step) {
            *held = Some(packet);
        }
    }

    /// Fills edges nothing has arrived on yet: before its first packet a receiver uses the
    /// neighbour's state at t = 0, the formation's starting point in the mission plan.
    pub fn prefill(&mut self, slot: usize, packet: &Packet) {
        self.held[slot].get_or_insert(*packet);
    }

    /// The packet held on edge `slot`.
    pub fn held(&self, slot: usize) -> Option<&Packet> {
        self.held[slot].as_ref()
    }

    /// Age of the packet held on edge `slot` at sample `step`, in samples.
    pub fn age(&self, slot: usize, step: u64) -> Option<u64> {
        self.held[slot].map(|p| step.saturating_sub(p.step))
    }
}

/// The per-edge counts the report gives for a link.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EdgeStats {
    /// Packets offered to the link (the sender's broadcasts).
    pub sent: u64,
    /// Packets that arrived.
    pub delivered: u64,
    /// Packets lost: by the loss model, or replaced while waiting on a busy `latest` link.
    pub dropped: u64,
    /// Packets the receiver was out of range for.
    pub dropped_out_of_range: u64,
    /// The longest run of consecutive packets that did not arrive.
    pub max_consecutive_dropped: u64,
    /// Packets still waiting or in flight when the run ended.
    pub in_flight: u64,
    /// Shared medium: receptions lost because another overlapped them at the receiver.
    #[serde(default)]
    pub collisions: u64,
    /// Shared medium: receptions lost because the receiver was transmitting.
    #[serde(default)]
    pub half_duplex: u64,
    /// How many samples the receiver used a state of each age (in samples).
    pub ages: BTreeMap<u64, u64>,
    consecutive: u64,
}

impl EdgeStats {
    fn lost(&mut self) {
        self.consecutive += 1;
        self.max_consecutive_dropped = self.max_consecutive_dropped.max(self.consecutive);
    }
}

/// What one directed edge did in one sample: a record of `links.bin` (docs/runtime.md §5),
/// written for runs whose links are not ideal only.
///
/// `age` is the age of the state of `from` that `to` holds after the sample's deliveries (and
/// after a restart of `to` at this sample, which hands it the state of this sample): the state
/// its controller uses at this sample, since a follower process's inbox is fed the same
/// deliveries ([`Inbox`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkSample {
    /// Sample index k (t = k·dt).
    pub step: u64,
    /// The sender j (0 = the leader).
    pub from: u32,
    /// The receiver i.
    pub to: u32,
    /// Whether j's packet of this sample was offered to the link (counted in [`EdgeStats::sent`]).
    pub sent: bool,
    /// Packets that arrived at i in this sample on this edge (counted in
    /// [`EdgeStats::delivered`]).
    pub delivered: u32,
    /// Age of the state i holds of j, in samples (seconds: `age`·dt).
    pub age: u64,
}

/// A packet under way: the sample it arrives at and its place in the send order. Ordered by
/// (arrival, send order), so that the packets of one sample's arrivals come out of the heap in
/// the order they were sent, as they arrive.
#[derive(Debug, Clone, Copy)]
struct Flying {
    at: u64,
    seq: u64,
    packet: Packet,
}

impl PartialEq for Flying {
    fn eq(&self, other: &Self) -> bool {
        (self.at, self.seq) == (other.at, other.seq)
    }
}

impl Eq for Flying {}

impl PartialOrd for Flying {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Flying {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.at, self.seq).cmp(&(other.at, other.seq))
    }
}

/// One directed edge's channel.
#[derive(Debug, Clone)]
struct Channel {
    from: u32,
    to: u32,
    params: LinkParams,
    rng: ChaCha8Rng,
    /// Gilbert–Elliott state.
    bad: bool,
    /// Time the transmitter is free again, s.
    free_at_s: f64,
    /// Packets waiting for the transmitter.
    waiting: VecDeque<Packet>,
    /// Packets under way, the next to arrive on top: a sample looks at what arrives only, not
    /// at everything under way.
    flying: BinaryHeap<Reverse<Flying>>,
    /// Packets sent so far (the send order of [`Flying`]).
    seq: u64,
    /// Packets that will still be under way (or waiting) after the run's last sample: never
    /// delivered, so never kept, only counted as in flight.
    beyond: u64,
    stats: EdgeStats,
    /// Whether a packet was offered in the last sample, and how many arrived in it.
    sent_now: bool,
    delivered_now: u32,
}

impl Channel {
    fn new(seed: u64, from: u32, to: u32, params: LinkParams) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..12].copy_from_slice(&from.to_le_bytes());
        key[12..16].copy_from_slice(&to.to_le_bytes());
        Channel {
            from,
            to,
            params,
            rng: ChaCha8Rng::from_seed(key),
            bad: false,
            free_at_s: 0.0,
            waiting: VecDeque::new(),
            flying: BinaryHeap::new(),
            seq: 0,
            beyond: 0,
            stats: EdgeStats::default(),
            sent_now: false,
            delivered_now: 0,
        }
    }

    /// Uniform in [0, 1), 53 random bits.
    fn unit(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Whether the next transmitted packet is lost; a Gilbert–Elliott link then moves on.
    fn loses(&mut self) -> bool {
        match self.params.loss {
            LossModel::None => false,
            LossModel::Bernoulli => self.params.loss_p > 0.0 && self.unit() < self.params.loss_p,
            LossModel::GilbertElliott => {
                let p = if self.bad { self.params.ge_loss_bad } else { self.params.ge_loss_good };
                let lost = self.unit() < p;
                let flip = if self.bad { self.params.ge_p_bad_good } else { self.params.ge_p_good_bad };
                if self.unit() < flip {
                    self.bad = !self.bad;
                }
                lost
            }
        }
    }

    /// Starts sending `packet` at `start_s` (in sample `step`): out of range, lost, or in flight
    /// to its arrival; one that arrives after `last`, the run's last sample, is only counted.
    fn transmit(&mut self, packet: Packet, start_s: f64, distance_m: f64, dt: f64, step: u64, last: u64) {
        let tx = self.params.transmission_s();
        self.free_at_s = start_s + tx;
        if self.params.max_range_m > 0.0 && distance_m > self.params.max_range_m {
            self.stats.dropped_out_of_range += 1;
            self.stats.lost();
            return;
        }
        if self.loses() {
            self.stats.dropped += 1;
            self.stats.lost();
            return;
        }
        let propagation =
            if self.params.sound_speed_mps > 0.0 { distance_m / self.params.sound_speed_mps } else { 0.0 };
        let sent_s = packet.step as f64 * dt;
        let delay_s = (start_s - sent_s) + tx + self.params.latency_s + propagation;
        // In samples, saturating: a delay of 1e17 s (or an infinite one, distance over a
        // vanishing sound speed) arrives never, not at a wrapped-around sample.
        let delay = (delay_s / dt - SAMPLE_SLACK).ceil();
        let at = if delay.is_nan() { u64::MAX } else { packet.step.saturating_add(delay.max(0.0) as u64) };
        if at > last {
            self.beyond += 1;
            return;
        }
        // A packet due before this sample arrives in it (it is delivered now, in send order).
        let seq = self.seq;
        self.seq += 1;
        self.flying.push(Reverse(Flying { at: at.max(step), seq, packet }));
    }

    /// Packets under way or waiting, counted or kept.
    fn in_flight(&self) -> u64 {
        (self.waiting.len() + self.flying.len()) as u64 + self.beyond
    }
}

/// Euclidean distance between two vehicles' positions, m.
fn distance(a: &StateSample, b: &StateSample) -> f64 {
    let d = [a.eta[0] - b.eta[0], a.eta[1] - b.eta[1], a.eta[2] - b.eta[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// What happened on the links in one sample: the packets that arrived, per receiver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Delivery {
    /// Index of the receiving follower, in scenario order.
    pub receiver: usize,
    /// Its edge the packet came in on (the position of the neighbour in its list).
    pub slot: usize,
    /// The packet.
    pub packet: Packet,
}

/// The sender side of one vehicle: when it broadcasts.
#[derive(Debug, Clone, Default)]
struct Sender {
    last: Option<Packet>,
}

impl Sender {
    fn sends(&self, state: &StateSample, b: &BroadcastParams, predict: Predict, dt: f64) -> bool {
        let Some(last) = &self.last else { return true };
        match b.policy {
            BroadcastPolicy::EverySample => true,
            BroadcastPolicy::Periodic => {
                let every = ((b.period_s / dt).round() as u64).max(1);
                state.step.is_multiple_of(every)
            }
            BroadcastPolicy::Event => {
                let age = state.step.saturating_sub(last.step);
                if age as f64 * dt >= b.max_silence_s - SAMPLE_SLACK * dt || state.alive != last.alive {
                    return true;
                }
                // What the receivers would use now, if they got the last packet.
                let seen = view(last, age as f64 * dt, predict);
                let off =
                    |r: std::ops::Range<usize>| r.map(|i| (state.eta[i] - seen.eta[i]).powi(2)).sum::<f64>().sqrt();
                off(0..3) >= b.threshold_m || off(3..6) >= b.threshold_rad
            }
        }
    }
}

/// Every link of a fleet: the senders, one channel per directed edge and one inbox per
/// follower. Deterministic in the scenario and the states it is fed.
#[derive(Debug, Clone)]
pub struct Network {
    broadcast: BroadcastParams,
    predict: Predict,
    dt: f64,
    /// Per vehicle slot of the state list (0 = leader, 1 + i = follower i).
    senders: Vec<Sender>,
    /// Per follower i, per neighbour m: (state-list slot of the neighbour, channel index).
    edges: Vec<Vec<(usize, usize)>>,
    channels: Vec<Channel>,
    inboxes: Vec<Inbox>,
    /// Whether every link is ideal and every vehicle sends every sample
    /// ([`BroadcastParams::sends_every_sample`], [`LinkParams::is_ideal`]).
    ideal: bool,
    deliveries: Vec<Delivery>,
    /// Whether each vehicle sends in this sample (reused: the loop allocates nothing).
    sending: Vec<bool>,
    /// What each vehicle sends in this sample: its state as the encoding writes it (reused).
    outgoing: Vec<Packet>,
    /// The run's last sample: what would arrive after it is counted in flight, not kept
    /// (`u64::MAX` unless [`Network::until`] says).
    last: u64,
    /// Per vehicle slot of the state list, its id (0 = the leader).
    ids: Vec<u32>,
    /// The shared channel, when the water is one ([`Network::shared`]); else every edge is a
    /// channel of its own.
    medium: Option<medium::Medium>,
}

/// The links of one follower's edges as the scenario sets them: (neighbour id, parameters).
pub type EdgeLinks = Vec<(u32, LinkParams)>;

impl Network {
    /// The links of a fleet. `slots[i][m]` is the state-list slot of follower i's m-th
    /// neighbour, `links[i][m]` its edge's channel; `ids[i]` follower i's id.
    pub fn new(
        seed: u64,
        broadcast: BroadcastParams,
        receiver: ReceiverParams,
        dt: f64,
        ids: &[u32],
        slots: &[Vec<usize>],
        links: &[EdgeLinks],
    ) -> Self {
        let mut channels = Vec::new();
        let mut edges = Vec::with_capacity(ids.len());
        for (i, (slots, links)) in slots.iter().zip(links).enumerate() {
            let mut mine = Vec::with_capacity(slots.len());
            for (slot, (from, params)) in slots.iter().zip(links) {
                mine.push((*slot, channels.len()));
                channels.push(Channel::new(seed, *from, ids[i], *params));
            }
            edges.push(mine);
        }
        // Every packet of every sample arrives in its sample: the receivers see this sample's
        // states, bit for bit, as without links.
        // A packet that rounds the state is not the state: its receivers need the deliveries.
        let ideal = broadcast.sends_every_sample(dt)
            && broadcast.encoding == Encoding::F64
            && channels.iter().all(|c| c.params.is_ideal());
        Network {
            broadcast,
            predict: receiver.predict,
            dt,
            senders: vec![Sender::default(); ids.len() + 1],
            inboxes: edges.iter().map(|e| Inbox::new(e.len())).collect(),
            edges,
            channels,
            ideal,
            deliveries: Vec::new(),
            sending: Vec::with_capacity(ids.len() + 1),
            outgoing: Vec::with_capacity(ids.len() + 1),
            last: u64::MAX,
            ids: std::iter::once(0).chain(ids.iter().copied()).collect(),
            medium: None,
        }
    }

    /// The same fleet over one shared channel: `link`'s channel keys (latency, sound speed,
    /// bit rate, packet size, queue, range) are the channel's, each edge keeps its loss model
    /// and stream, and `mac` decides who may start a transmission when. Never ideal: a
    /// transmission takes time (`bitrate_bps` > 0, which the scenario checks).
    pub fn shared(mut self, seed: u64, link: &LinkParams, mac: &mac::MacParams) -> Self {
        self.medium = Some(medium::Medium::new(seed, link, mac, self.dt, &self.ids, &self.edges));
        self.ideal = false;
        self
    }

    /// Whether the vehicles share one channel.
    pub fn is_shared(&self) -> bool {
        self.medium.is_some()
    }

    /// Shared channel: the transmissions started in the last [`Network::step`] (none with
    /// independent edges).
    pub fn transmissions(&self) -> &[medium::Transmission] {
        self.medium.as_ref().map_or(&[], |m| m.started())
    }

    /// Shared channel with TDMA: its frame.
    pub fn tdma_frame(&self) -> Option<mac::TdmaFrame> {
        self.medium.as_ref().and_then(medium::Medium::frame)
    }

    /// Shared channel: what it did so far (airtime per vehicle, busy time).
    pub fn medium_stats(&self) -> Option<medium::MediumStats> {
        self.medium.as_ref().map(|m| m.stats(self.dt))
    }

    /// The network of a run of `steps` samples: a packet that would arrive after the last one
    /// (or wait for a transmitter busy past it) is counted in flight and not kept, so that a
    /// long delay costs no memory and no time per sample. What the network delivers and
    /// counts is the same with or without it.
    pub fn until(mut self, steps: u64) -> Self {
        self.last = steps.saturating_sub(1);
        self
    }

    /// Packets the network holds in memory (waiting or under way, every edge): at most what
    /// arrives within the run, and with `latest` queues one waiting per edge.
    pub fn held(&self) -> usize {
        self.channels.iter().map(|c| c.waiting.len() + c.flying.len()).sum::<usize>()
            + self.medium.as_ref().map_or(0, medium::Medium::held)
    }

    /// Whether every link is ideal and every vehicle sends every sample: then every receiver
    /// sees every state of its sample, `muv run` needs no delivery services, and a run writes
    /// no `links.bin` and no age columns (the files of a run without links).
    pub fn is_ideal(&self) -> bool {
        self.ideal
    }

    /// Sample `step` on the links, from the states just published (`states[0]` the leader,
    /// `states[1 + i]` follower i): who sends, what is lost, what arrives now. The arrivals are
    /// in [`Network::deliveries`] and in the inboxes.
    pub fn step(&mut self, step: u64, states: &[StateSample]) {
        self.deliveries.clear();
        let dt = self.dt;
        let now_s = step as f64 * dt;
        let last = self.last;
        // A transmitter free only after this instant is never free again within the run.
        let never_free_s = last as f64 * dt + SAMPLE_SLACK * dt;
        let sending = &mut self.sending;
        sending.clear();
        self.outgoing.clear();
        let q16 = self.broadcast.q16();
        for (s, sender) in states.iter().zip(&mut self.senders) {
            let sends = sender.sends(s, &self.broadcast, self.predict, dt);
            // What goes out is what the receivers will see (an event policy measures against it).
            let packet = encode(s, self.broadcast.encoding, &q16);
            if sends {
                sender.last = Some(packet);
            }
            sending.push(sends);
            self.outgoing.push(packet);
        }
        if self.medium.is_some() {
            self.step_shared(step, states);
            return;
        }
        for (i, edges) in self.edges.iter().enumerate() {
            for (m, &(slot, c)) in edges.iter().enumerate() {
                let channel = &mut self.channels[c];
                channel.sent_now = self.sending[slot];
                channel.delivered_now = 0;
                let receiver = &states[1 + i];
                // The transmitter takes what waited, in order, as soon as it is free.
                while channel.free_at_s <= now_s + SAMPLE_SLACK * dt
                    && let Some(packet) = channel.waiting.pop_front()
                {
                    let start = channel.free_at_s.max(packet.step as f64 * dt);
                    // From where the sender was when it sent to where the receiver is now.
                    channel.transmit(packet, start, distance(&packet, receiver), dt, step, last);
                }
                if self.sending[slot] {
                    let packet = self.outgoing[slot];
                    channel.stats.sent += 1;
                    if channel.free_at_s <= now_s + SAMPLE_SLACK * dt && channel.waiting.is_empty() {
                        channel.transmit(packet, now_s, distance(&packet, receiver), dt, step, last);
                    } else if channel.params.queue == QueuePolicy::Fifo && channel.free_at_s > never_free_s {
                        // Behind a transmitter busy past the run: it waits to the end, uncounted.
                        channel.beyond += 1;
                    } else {
                        if channel.params.queue == QueuePolicy::Latest && channel.waiting.pop_back().is_some() {
                            channel.stats.dropped += 1;
                            channel.stats.lost();
                        }
                        channel.waiting.push_back(packet);
                    }
                }
                let inbox = &mut self.inboxes[i];
                let Channel { flying, stats, delivered_now, .. } = channel;
                // What arrives now, in send order (with propagation a later packet can arrive
                // first): the heap's top, never the packets still under way.
                while let Some(Reverse(f)) = flying.peek()
                    && f.at <= step
                {
                    let packet = f.packet;
                    flying.pop();
                    stats.delivered += 1;
                    *delivered_now += 1;
                    stats.consecutive = 0;
                    inbox.receive(m, packet);
                    self.deliveries.push(Delivery { receiver: i, slot: m, packet });
                }
                if step == 0 {
                    inbox.prefill(m, &states[slot]);
                }
                if let Some(age) = inbox.age(m, step) {
                    *channel.stats.ages.entry(age).or_insert(0) += 1;
                }
            }
        }
    }

    /// Follower i restarted at this sample: a controller that boots is handed its neighbours'
    /// states of this sample (`slots` are their places in `states`), and what arrives later
    /// only counts if it is newer.
    pub fn restart(&mut self, i: usize, slots: &[usize], states: &[StateSample]) {
        let inbox = &mut self.inboxes[i];
        for (m, slot) in slots.iter().enumerate() {
            inbox.held[m] = Some(states[*slot]);
        }
    }

    /// The packets that arrived in the last [`Network::step`].
    pub fn deliveries(&self) -> &[Delivery] {
        &self.deliveries
    }

    /// What every edge did in the last [`Network::step`] (`step` its sample), in the order of
    /// [`Network::stats`], into `out` (cleared first; reused, so the loop allocates nothing).
    /// Call it after the restarts of the sample ([`Network::restart`]): the ages are those of
    /// the states the receivers use.
    pub fn samples(&self, step: u64, out: &mut Vec<LinkSample>) {
        out.clear();
        for (i, edges) in self.edges.iter().enumerate() {
            for (m, &(_, c)) in edges.iter().enumerate() {
                let ch = &self.channels[c];
                out.push(LinkSample {
                    step,
                    from: ch.from,
                    to: ch.to,
                    sent: ch.sent_now,
                    delivered: ch.delivered_now,
                    age: self.inboxes[i].age(m, step).unwrap_or(0),
                });
            }
        }
    }

    /// The number of directed edges.
    pub fn edges(&self) -> usize {
        self.channels.len()
    }

    /// What follower i uses of its m-th neighbour at sample `step`.
    pub fn neighbour(&self, i: usize, m: usize, step: u64) -> Option<NeighbourState> {
        let inbox = &self.inboxes[i];
        let packet = inbox.held(m)?;
        let age = step.saturating_sub(packet.step) as f64 * self.dt;
        Some(view(packet, age, self.predict))
    }

    /// The age of follower i's m-th neighbour's state at `step`, in samples.
    pub fn age(&self, i: usize, m: usize, step: u64) -> Option<u64> {
        self.inboxes[i].age(m, step)
    }

    /// (from, to, counts) of every edge, packets still under way counted as in flight.
    pub fn stats(&self) -> Vec<(u32, u32, LinkParams, EdgeStats)> {
        let mut out: Vec<_> = self
            .channels
            .iter()
            .map(|c| {
                let mut s = c.stats.clone();
                s.in_flight = c.in_flight();
                (c.from, c.to, c.params, s)
            })
            .collect();
        if let Some(medium) = &self.medium {
            // What waits at the sender's modem or is on its way in is in flight on the edge.
            for (i, edges) in self.edges.iter().enumerate() {
                for (m, &(slot, c)) in edges.iter().enumerate() {
                    out[c].3.in_flight += medium.undecided(i, m, slot);
                }
            }
        }
        out
    }
}
