//! Medium access on the shared channel (`[mac]`, docs/model.md §10): who may start a
//! transmission when. The broadcast policy decides what a vehicle offers; the MAC decides when
//! its modem sends what waits.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use muv_paper::math::Num;

use super::SAMPLE_SLACK;

/// The medium-access scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MacScheme {
    /// A modem sends as soon as it is free and has a packet: collisions are the channel's.
    #[default]
    None,
    /// Time-division: each vehicle owns one slot of a frame and starts a transmission only at
    /// the first sample of its slot; the slot is long enough that receptions of different slots
    /// never overlap at a receiver in range.
    Tdma,
    /// Slotted on samples, p-persistent: a free modem with a packet starts it at a sample with
    /// probability `p_transmit`, else tries again at the next.
    Aloha,
}

/// The `[mac]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MacParams {
    /// The scheme; anything but `none` needs `links.medium = "shared"`.
    pub scheme: MacScheme,
    /// `tdma`: the guard time added to a slot beyond the packet's airtime and the largest
    /// propagation delay in range, s (≥ 0).
    pub guard_s: f64,
    /// `tdma`: the vehicles' ids in slot order, each at most once (the leader is 0), every
    /// vehicle some follower reads among them; a vehicle left out has no slot and never
    /// transmits (nobody reads it: its airtime would be the others' loss). Empty: the leader,
    /// then the followers in file order.
    pub order: Vec<u32>,
    /// `aloha`: probability that a free modem with a packet starts it at a sample, in (0, 1].
    pub p_transmit: f64,
}

impl Default for MacParams {
    fn default() -> Self {
        MacParams { scheme: MacScheme::None, guard_s: 0.01, order: Vec::new(), p_transmit: 0.1 }
    }
}

impl MacParams {
    /// The first field out of its domain, with the reason; `ids` are the vehicles' ids (0 the
    /// leader), `read` those some follower reads.
    pub fn invalid(&self, ids: &[u32], read: &[u32]) -> Option<(&'static str, String)> {
        if self.guard_s.is_nan() || self.guard_s < 0.0 {
            return Some(("guard_s", format!("{}: must be ≥ 0", Num(self.guard_s))));
        }
        if !(self.p_transmit > 0.0 && self.p_transmit <= 1.0) {
            return Some(("p_transmit", format!("{}: a probability in (0, 1]", Num(self.p_transmit))));
        }
        if !self.order.is_empty() {
            if let Some(id) = self.order.iter().find(|id| !ids.contains(id)) {
                return Some(("order", format!("{id}: no vehicle has this id")));
            }
            if let Some((n, id)) = self.order.iter().enumerate().find(|(n, id)| self.order[..*n].contains(id)) {
                return Some(("order", format!("{id} is listed twice (at {n})")));
            }
            if let Some(id) = read.iter().find(|id| !self.order.contains(id)) {
                return Some((
                    "order",
                    format!("vehicle {id} has no slot, yet a follower reads it: list it (the leader is 0)"),
                ));
            }
        }
        None
    }
}

/// TDMA's frame: how long a slot is, in samples, and which slot each vehicle owns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdmaFrame {
    /// Samples of one slot: ⌈(airtime + guard + largest propagation delay) / dt⌉, at least one.
    pub slot_samples: u64,
    /// Slots in a frame (the vehicles).
    pub slots: u64,
}

impl TdmaFrame {
    /// The frame of `vehicles` slots for packets of `airtime_s`, a guard of `guard_s` and
    /// receptions at most `propagation_s` after their transmission, at a sample period `dt`.
    pub fn new(airtime_s: f64, guard_s: f64, propagation_s: f64, dt: f64, vehicles: usize) -> Self {
        let slot = ((airtime_s + guard_s + propagation_s) / dt - SAMPLE_SLACK).ceil();
        // Saturating: a slot past what a sample count holds is one that never comes again.
        let slot_samples = if slot.is_nan() || slot >= u64::MAX as f64 { u64::MAX } else { (slot as u64).max(1) };
        TdmaFrame { slot_samples, slots: vehicles as u64 }
    }

    /// Slot length, s.
    pub fn slot_s(&self, dt: f64) -> f64 {
        self.slot_samples as f64 * dt
    }

    /// Whether the owner of slot `position` may start a transmission at sample `step`: at the
    /// first sample of its slot only.
    pub fn opens(&self, position: u64, step: u64) -> bool {
        let frame = self.slot_samples.saturating_mul(self.slots);
        step % frame == position.saturating_mul(self.slot_samples)
    }

    /// The slot (counted from the run's start) that sample `step` lies in.
    pub fn slot_of(&self, step: u64) -> u64 {
        step / self.slot_samples
    }
}

/// One vehicle's MAC as it runs.
#[derive(Debug, Clone)]
pub(super) enum Mac {
    None,
    Tdma {
        frame: TdmaFrame,
        position: u64,
    },
    /// TDMA, a vehicle without a slot: it never transmits.
    Never,
    Aloha {
        p: f64,
        rng: Box<ChaCha8Rng>,
    },
}

impl Mac {
    /// The MAC of the vehicle `id` at slot-order `position`; ALOHA draws from the stream keyed
    /// by (`seed`, `id`, "mac"), apart from every edge's loss stream.
    pub(super) fn new(params: &MacParams, frame: Option<TdmaFrame>, seed: u64, id: u32, position: Option<u64>) -> Self {
        match (params.scheme, frame) {
            (MacScheme::Tdma, Some(frame)) => match position {
                Some(position) => Mac::Tdma { frame, position },
                None => Mac::Never,
            },
            (MacScheme::Aloha, _) => {
                let mut key = [0u8; 32];
                key[..8].copy_from_slice(&seed.to_le_bytes());
                key[8..12].copy_from_slice(&id.to_le_bytes());
                key[16..19].copy_from_slice(b"mac");
                Mac::Aloha { p: params.p_transmit, rng: Box::new(ChaCha8Rng::from_seed(key)) }
            }
            _ => Mac::None,
        }
    }

    /// Whether the vehicle ever transmits.
    pub(super) fn transmits(&self) -> bool {
        !matches!(self, Mac::Never)
    }

    /// Whether a free modem with a packet may start it at sample `step`.
    pub(super) fn may_start(&mut self, step: u64) -> bool {
        match self {
            Mac::None => true,
            Mac::Tdma { frame, position } => frame.opens(*position, step),
            Mac::Never => false,
            Mac::Aloha { p, rng } => *p >= 1.0 || unit(rng) < *p,
        }
    }
}

/// Uniform in [0, 1), 53 random bits.
pub(super) fn unit(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}
