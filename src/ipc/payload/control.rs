//! [`ControlMsg`] and its [`ControlKind`]: start, stop, physics gone; launcher or physics →
//! everyone.

use iceoryx2::prelude::ZeroCopySend;

/// Run control from the launcher or the physics to all processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[repr(C)]
#[type_name("muv::Control/v1")]
pub struct ControlMsg {
    /// [`ControlKind`] as u32: 1 = start, 2 = stop, 3 = physics gone.
    pub kind: u32,
    /// Explicit padding so the layout has no hidden bytes; always 0.
    pub _pad: u32,
    /// Step the message refers to (first step for start, last step for stop).
    pub step: u64,
    /// Hash of the resolved scenario, so that a process started with another configuration
    /// refuses to join.
    pub config_hash: u64,
}

/// The kinds of [`ControlMsg`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ControlKind {
    /// The run starts (or started) at `step`.
    Start = 1,
    /// The run ends after `step`; processes shut down cleanly.
    Stop = 2,
    /// The physics is gone (sent by whoever detects it); followers shut down.
    PhysicsGone = 3,
}

impl ControlKind {
    /// Decodes the `kind` field; `None` for a value no version of this program sends.
    pub fn from_u32(kind: u32) -> Option<Self> {
        match kind {
            1 => Some(Self::Start),
            2 => Some(Self::Stop),
            3 => Some(Self::PhysicsGone),
            _ => None,
        }
    }
}

impl ControlMsg {
    /// Size on the wire, bytes.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// A control message with the padding zeroed.
    pub fn new(kind: ControlKind, step: u64, config_hash: u64) -> Self {
        Self { kind: kind as u32, _pad: 0, step, config_hash }
    }

    /// The decoded kind, `None` if unknown.
    pub fn kind(&self) -> Option<ControlKind> {
        ControlKind::from_u32(self.kind)
    }
}

// The layout is part of the `/v1` type name: changing it must change the name.
const _: () = assert!(ControlMsg::SIZE == 24);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_kinds_round_trip() {
        for k in [ControlKind::Start, ControlKind::Stop, ControlKind::PhysicsGone] {
            assert_eq!(ControlMsg::new(k, 1, 2).kind(), Some(k));
        }
        assert_eq!(ControlKind::from_u32(0), None);
    }
}
