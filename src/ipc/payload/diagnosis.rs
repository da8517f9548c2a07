//! [`DiagnosisMsg`]: what a fault-aware follower is told of its thrusters, physics → follower.

use iceoryx2::prelude::ZeroCopySend;

/// "From sample `step` on, follower `id`'s thrusters give `weights` times their command", sent
/// by the physics on the follower's diagnosis service (`vehicle/<id>/diagnosis`) before it
/// announces `step`: at the sample a fault or a recovery becomes known
/// (`controller.diagnosis_delay_s` after it, [`muv_fleet::engine::known_weights`]), and to a
/// restarted follower at every sample until its first step-done. Only runs with `controller.fault_aware = true` and
/// thruster faults have the service. The newest message of a sample not after the follower's
/// own is what it knows ([`Follower::diagnose`](muv_paper::control::Follower::diagnose)).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[repr(C)]
#[type_name("muv::Diagnosis/v1")]
pub struct DiagnosisMsg {
    /// Sample k from which the diagnosis holds.
    pub step: u64,
    /// Follower id (1..=n).
    pub id: u32,
    /// 1: `weights` hold (some thruster failed); 0: every thruster works (again).
    pub faulty: u32,
    /// Each thruster's share of its command, thruster order of the vehicle file: 1 working, 0
    /// off or stuck, X for `scale:X` (dimensionless); all 1 when `faulty` is 0.
    pub weights: [f64; 8],
}

impl DiagnosisMsg {
    /// Size on the wire, bytes.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// The diagnosis of follower `id` at sample `step` (`None`: all thrusters work).
    pub fn new(step: u64, id: u32, weights: Option<[f64; 8]>) -> Self {
        DiagnosisMsg { step, id, faulty: u32::from(weights.is_some()), weights: weights.unwrap_or([1.0; 8]) }
    }

    /// What the follower is told: the weights, or `None` when every thruster works.
    pub fn weights(&self) -> Option<[f64; 8]> {
        (self.faulty != 0).then_some(self.weights)
    }
}

// The layout is part of the `/v1` type name: changing it must change the name.
const _: () = assert!(DiagnosisMsg::SIZE == 80);
