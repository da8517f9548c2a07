//! [`DeliveryMsg`]: one packet of a link that arrived, physics (the water) → its receiver and
//! the monitor.

use iceoryx2::prelude::ZeroCopySend;

use muv_fleet::link::{Delivery, Packet};

/// A packet the links delivered to one follower at one sample, published by the physics on the
/// receiver's delivery service (`link/to/<id>`) before it announces the sample: the receiver
/// reads only these, at the sample they arrive, never a lost packet nor an early one.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[repr(C)]
#[type_name("muv::Delivery/v1")]
pub struct DeliveryMsg {
    /// Sample k at which the packet arrived (the physics publishes it at k).
    pub arrival: u64,
    /// Sample at which the sender measured and sent the state.
    pub sent: u64,
    /// The receiver's count of deliveries so far, 1 for its first, contiguous: a gap proves a
    /// delivery was lost in a full buffer, which is an error, never a silent drop.
    pub seq: u64,
    /// The sender's id (0 = leader).
    pub id: u32,
    /// 1 while the sender's controller was alive at `sent`.
    pub alive: u32,
    /// The receiver's edge the packet came in on (the neighbour's position in its list).
    pub slot: u32,
    /// Explicit padding so the layout has no hidden bytes; always 0.
    pub _pad: u32,
    /// The sender's η at `sent`, NED: m and rad.
    pub eta: [f64; 6],
    /// The sender's ν at `sent`, body: m/s and rad/s.
    pub nu: [f64; 6],
    /// The sender's η̇ = J(η)ν at `sent`, NED: m/s and rad/s.
    pub eta_dot: [f64; 6],
}

impl DeliveryMsg {
    /// Size on the wire, bytes.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// The message of delivery `d` at sample `arrival`, the `seq`-th of its receiver.
    pub fn new(d: &Delivery, arrival: u64, seq: u64) -> Self {
        let p = &d.packet;
        DeliveryMsg {
            arrival,
            sent: p.step,
            seq,
            id: p.id,
            alive: u32::from(p.alive),
            // A slot is a position in a neighbour list, which the scenario limits far below u32.
            slot: d.slot as u32,
            _pad: 0,
            eta: p.eta,
            nu: p.nu,
            eta_dot: p.eta_dot,
        }
    }

    /// The packet as the receiver's inbox holds it. The true disturbance is the physics' own
    /// and never travels: 0, which no receiver reads ([`muv_fleet::link::view`] does not).
    pub fn packet(&self) -> Packet {
        Packet {
            step: self.sent,
            id: self.id,
            alive: self.alive != 0,
            eta: self.eta,
            nu: self.nu,
            eta_dot: self.eta_dot,
            disturbance: [0.0; 6],
        }
    }
}

// The layout is part of the `/v1` type name: changing it must change the name.
const _: () = assert!(DeliveryMsg::SIZE == 184);
