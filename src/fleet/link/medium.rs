//! The shared acoustic medium (`[links] medium = "shared"`, docs/model.md §10): the water is
//! one channel. A vehicle's broadcast is one transmission of `packet_bytes` at `bitrate_bps`,
//! heard by every follower within `max_range_m` after `latency_s` + distance / `sound_speed_mps`;
//! a modem is half-duplex (what arrives while its vehicle transmits is lost to it); two
//! receptions that overlap in time at one receiver both fail there; what survives meets the
//! edge's loss model, drawn from the edge's own stream as with independent edges.
//!
//! A reception is decided once it has ended: every transmission that could overlap it has
//! started by then (a transmission starts at a sample, at or after the one it is decided in),
//! so the decision is final and the same in both runtimes.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::mac::{Mac, MacParams, MacScheme, TdmaFrame};
use super::{Channel, Delivery, Inbox, LinkParams, Network, Packet, QueuePolicy, SAMPLE_SLACK, distance};
use crate::sample::StateSample;

/// One transmission on the shared channel: who sent, when it was on the air.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transmission {
    /// The sender's id (0 = the leader).
    pub from: u32,
    /// The sample whose state it carries.
    pub packet_step: u64,
    /// When it started, s (a sample's instant).
    pub start_s: f64,
    /// When its last bit left the transmitter, s.
    pub end_s: f64,
}

/// What one vehicle's modem did over a run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ModemStats {
    /// The vehicle's id (0 = the leader).
    pub id: u32,
    /// Transmissions started.
    pub transmissions: u64,
    /// Time on the air, s (each transmission counted whole when it starts).
    pub airtime_s: f64,
}

/// What the shared channel did over a run, beside the per-edge counts.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MediumStats {
    /// The MAC scheme.
    pub scheme: MacScheme,
    /// `tdma`: a slot's length, s (0 otherwise).
    pub slot_s: f64,
    /// Airtime of one packet, s.
    pub airtime_s: f64,
    /// Time at least one transmission was on the air, s (the union of all transmissions,
    /// up to the end of the last one started).
    pub busy_s: f64,
    /// When the last transmission started so far ends, s (what of `busy_s` lies past the
    /// run's end is taken off by the report).
    pub busy_until_s: f64,
    /// Per vehicle (the leader first, then the followers in file order).
    pub modems: Vec<ModemStats>,
}

/// A vehicle's modem: what waits for it, when it is free, what it sent lately.
#[derive(Debug, Clone)]
struct Modem {
    mac: Mac,
    waiting: VecDeque<Packet>,
    free_at_s: f64,
    /// Its transmissions that could still overlap a reception not yet decided, oldest first.
    recent: VecDeque<(f64, f64)>,
    stats: ModemStats,
}

/// A packet on its way into one receiver.
#[derive(Debug, Clone, Copy)]
struct Reception {
    /// The receiver's edge it comes in on (the neighbour's place in its list), if it reads the
    /// sender; else the reception only interferes.
    edge: Option<usize>,
    packet: Packet,
    start_s: f64,
    end_s: f64,
    collided: bool,
}

/// The shared channel of a fleet.
#[derive(Debug, Clone)]
pub(super) struct Medium {
    airtime_s: f64,
    latency_s: f64,
    sound_speed_mps: f64,
    max_range_m: f64,
    queue: QueuePolicy,
    scheme: MacScheme,
    frame: Option<TdmaFrame>,
    /// Per state-list slot (0 = leader, 1 + i = follower i).
    modems: Vec<Modem>,
    /// Per follower: the receptions not yet decided, in the order they started.
    pending: Vec<Vec<Reception>>,
    /// Per state-list slot: the channels (edges) out of it.
    out_edges: Vec<Vec<usize>>,
    /// The transmissions started in the last sample (reused), and their senders' slots and
    /// packets.
    started: Vec<Transmission>,
    started_packets: Vec<(usize, Packet)>,
    busy_s: f64,
    busy_until_s: f64,
}

impl Medium {
    /// The channel of vehicles `ids` (the leader's 0 first, then the followers), with the
    /// channel keys of `link` and the MAC of `mac`; `edges[i]` are follower i's
    /// (slot, channel) pairs.
    pub(super) fn new(
        seed: u64,
        link: &LinkParams,
        mac: &MacParams,
        dt: f64,
        ids: &[u32],
        edges: &[Vec<(usize, usize)>],
    ) -> Self {
        let airtime_s = link.transmission_s();
        let propagation_s = if link.sound_speed_mps > 0.0 { link.max_range_m / link.sound_speed_mps } else { 0.0 };
        let slots = if mac.order.is_empty() { ids.len() } else { mac.order.len() };
        let frame =
            (mac.scheme == MacScheme::Tdma).then(|| TdmaFrame::new(airtime_s, mac.guard_s, propagation_s, dt, slots));
        // A vehicle's slot: its place in `order` (none if left out), or in the fleet.
        let position = |slot: usize| -> Option<u64> {
            if mac.order.is_empty() {
                return Some(slot as u64);
            }
            mac.order.iter().position(|o| *o == ids[slot]).map(|p| p as u64)
        };
        let modems = ids
            .iter()
            .enumerate()
            .map(|(slot, id)| Modem {
                mac: Mac::new(mac, frame, seed, *id, position(slot)),
                waiting: VecDeque::new(),
                free_at_s: 0.0,
                recent: VecDeque::new(),
                stats: ModemStats { id: *id, ..ModemStats::default() },
            })
            .collect();
        let mut out_edges = vec![Vec::new(); ids.len()];
        for mine in edges {
            for &(slot, c) in mine {
                out_edges[slot].push(c);
            }
        }
        Medium {
            airtime_s,
            latency_s: link.latency_s,
            sound_speed_mps: link.sound_speed_mps,
            max_range_m: link.max_range_m,
            queue: link.queue,
            scheme: mac.scheme,
            frame,
            modems,
            pending: vec![Vec::new(); edges.len()],
            out_edges,
            started: Vec::new(),
            started_packets: Vec::new(),
            busy_s: 0.0,
            busy_until_s: 0.0,
        }
    }

    /// TDMA's frame, if the MAC is TDMA.
    pub(super) fn frame(&self) -> Option<TdmaFrame> {
        self.frame
    }

    /// The transmissions started in the last sample.
    pub(super) fn started(&self) -> &[Transmission] {
        &self.started
    }

    /// What the channel did so far.
    pub(super) fn stats(&self, dt: f64) -> MediumStats {
        MediumStats {
            scheme: self.scheme,
            slot_s: self.frame.map_or(0.0, |f| f.slot_s(dt)),
            airtime_s: self.airtime_s,
            busy_s: self.busy_s,
            busy_until_s: self.busy_until_s,
            modems: self.modems.iter().map(|m| m.stats.clone()).collect(),
        }
    }

    /// Packets of edge `m` of follower `i` (from state-list slot `slot`) not decided yet:
    /// waiting at the sender's modem or on their way in.
    pub(super) fn undecided(&self, i: usize, m: usize, slot: usize) -> u64 {
        let incoming = self.pending[i].iter().filter(|r| r.edge == Some(m)).count();
        (incoming + self.modems[slot].waiting.len()) as u64
    }

    /// Packets held in memory: waiting at a modem or on their way into a receiver.
    pub(super) fn held(&self) -> usize {
        self.modems.iter().map(|m| m.waiting.len()).sum::<usize>() + self.pending.iter().map(Vec::len).sum::<usize>()
    }
}

impl Network {
    /// Sample `step` over the shared channel, once the senders have decided (`self.sending`):
    /// what they offer waits at their modems; the MAC lets free modems start; each
    /// transmission reaches every follower in range; the receptions that have ended are
    /// decided and what survives is delivered.
    pub(super) fn step_shared(&mut self, step: u64, states: &[StateSample]) {
        let dt = self.dt;
        let now_s = step as f64 * dt;
        let last_s = self.last as f64 * dt + SAMPLE_SLACK * dt;
        let Network { medium, edges, channels, inboxes, deliveries, sending, outgoing, .. } = self;
        let Some(medium) = medium.as_mut() else { return };
        for mine in edges.iter() {
            for &(slot, c) in mine {
                let channel = &mut channels[c];
                channel.sent_now = sending[slot];
                channel.delivered_now = 0;
                if sending[slot] {
                    channel.stats.sent += 1;
                }
            }
        }
        // What is offered waits at the modem; a `latest` queue keeps the newest only, the one
        // it replaces is lost on every edge out of the sender.
        for (slot, modem) in medium.modems.iter_mut().enumerate() {
            // A vehicle without a slot keeps nothing: nobody reads it.
            if !sending[slot] || !modem.mac.transmits() {
                continue;
            }
            if medium.queue == QueuePolicy::Latest && modem.waiting.pop_back().is_some() {
                for &c in &medium.out_edges[slot] {
                    channels[c].stats.dropped += 1;
                    channels[c].stats.lost();
                }
            }
            modem.waiting.push_back(outgoing[slot]);
        }
        // Free modems start what waits, as their MAC lets them, at this sample's instant.
        medium.started.clear();
        medium.started_packets.clear();
        for (slot, modem) in medium.modems.iter_mut().enumerate() {
            if modem.free_at_s > now_s + SAMPLE_SLACK * dt || modem.waiting.is_empty() || !modem.mac.may_start(step) {
                continue;
            }
            let Some(packet) = modem.waiting.pop_front() else { continue };
            let end_s = now_s + medium.airtime_s;
            modem.free_at_s = end_s;
            modem.recent.push_back((now_s, end_s));
            modem.stats.transmissions += 1;
            modem.stats.airtime_s += medium.airtime_s;
            // The union of the transmissions: they start in time order.
            if now_s >= medium.busy_until_s {
                medium.busy_s += medium.airtime_s;
            } else if end_s > medium.busy_until_s {
                medium.busy_s += end_s - medium.busy_until_s;
            }
            medium.busy_until_s = medium.busy_until_s.max(end_s);
            medium.started.push(Transmission { from: packet.id, packet_step: packet.step, start_s: now_s, end_s });
            medium.started_packets.push((slot, packet));
        }
        // Each transmission into every follower but its sender: out of range, or a reception
        // that collides with every other it overlaps at that receiver.
        for (tx, &(from, sent)) in medium.started.iter().zip(&medium.started_packets) {
            for (i, mine) in edges.iter().enumerate() {
                if 1 + i == from {
                    continue;
                }
                let edge = mine.iter().position(|(slot, _)| *slot == from);
                let d = distance(&sent, &states[1 + i]);
                if medium.max_range_m > 0.0 && d > medium.max_range_m {
                    if let Some(m) = edge {
                        let stats = &mut channels[mine[m].1].stats;
                        stats.dropped_out_of_range += 1;
                        stats.lost();
                    }
                    continue;
                }
                let propagation_s = if medium.sound_speed_mps > 0.0 { d / medium.sound_speed_mps } else { 0.0 };
                let start_s = tx.start_s + medium.latency_s + propagation_s;
                let end_s = start_s + medium.airtime_s;
                if start_s.is_nan() || start_s > last_s {
                    // It reaches the receiver after the run: it cannot disturb anything the run
                    // decides, and is only counted.
                    if let Some(m) = edge {
                        channels[mine[m].1].beyond += 1;
                    }
                    continue;
                }
                let mut collided = false;
                for other in &mut medium.pending[i] {
                    if other.start_s < end_s && start_s < other.end_s {
                        other.collided = true;
                        collided = true;
                    }
                }
                medium.pending[i].push(Reception { edge, packet: sent, start_s, end_s, collided });
            }
        }
        // The receptions that have ended are decided: half-duplex, collision, the loss model.
        let decided_by_s = now_s + SAMPLE_SLACK * dt;
        for (i, mine) in edges.iter().enumerate() {
            let own = &medium.modems[1 + i].recent;
            let pending = &mut medium.pending[i];
            let mut n = 0;
            while n < pending.len() {
                if pending[n].end_s > decided_by_s {
                    n += 1;
                    continue;
                }
                let r = pending.remove(n);
                let Some(m) = r.edge else { continue };
                let channel: &mut Channel = &mut channels[mine[m].1];
                let deaf = own.iter().any(|&(t0, t1)| t0 < r.end_s && r.start_s < t1);
                // The edge's loss stream moves with every reception in range, as it moves with
                // every transmission of an independent edge.
                let lost = channel.loses();
                if deaf {
                    channel.stats.half_duplex += 1;
                    channel.stats.lost();
                } else if r.collided {
                    channel.stats.collisions += 1;
                    channel.stats.lost();
                } else if lost {
                    channel.stats.dropped += 1;
                    channel.stats.lost();
                } else {
                    channel.stats.delivered += 1;
                    channel.delivered_now += 1;
                    channel.stats.consecutive = 0;
                    inboxes[i].receive(m, r.packet);
                    deliveries.push(Delivery { receiver: i, slot: m, packet: r.packet });
                }
            }
        }
        // A transmission that ended before the oldest reception still undecided could start
        // cannot make its vehicle deaf to anything still to decide.
        let forget_before_s = now_s - medium.airtime_s - dt;
        for modem in &mut medium.modems {
            while modem.recent.front().is_some_and(|&(_, t1)| t1 < forget_before_s) {
                modem.recent.pop_front();
            }
        }
        for (i, mine) in edges.iter().enumerate() {
            let inbox: &mut Inbox = &mut inboxes[i];
            for (m, &(slot, c)) in mine.iter().enumerate() {
                if step == 0 {
                    inbox.prefill(m, &states[slot]);
                }
                if let Some(age) = inbox.age(m, step) {
                    *channels[c].stats.ages.entry(age).or_insert(0) += 1;
                }
            }
        }
    }
}
