//! What a state packet carries (`[broadcast] encoding`, docs/model.md §10): η, ν and η̇ as
//! 64-bit floats (as muv's processes exchange them), as 32-bit floats, or as 16-bit integers
//! over documented ranges, so that a smaller packet is an honest one: the receiver sees the
//! values as they were sent, rounded.

use serde::{Deserialize, Serialize};

use muv_paper::math::Num;

use super::Packet;

/// How a state's values are written into a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Encoding {
    /// 64-bit floats: the state as it is.
    #[default]
    F64,
    /// 32-bit floats: each value rounded to the nearest `f32` (about 7 significant digits).
    F32,
    /// 16-bit signed integers, each value v over its range ±R written as round(v/R·32767),
    /// clamped to ±32767: a resolution of R/32767 (the ranges are `q16_*`), 0 sent exactly.
    Q16,
}

impl Encoding {
    /// Bytes of one state packet in this encoding: the header of [`crate::wire::STATE_BYTES`]
    /// (step, t, id, alive: 24 B) and η, ν, η̇ (18 values) at 8, 4 or 2 bytes each: 168, 96, 60.
    pub fn packet_bytes(self) -> u32 {
        let value = match self {
            Encoding::F64 => 8,
            Encoding::F32 => 4,
            Encoding::Q16 => 2,
        };
        HEADER_BYTES + 18 * value
    }
}

/// The header of a state packet, bytes.
const HEADER_BYTES: u32 = (crate::wire::STATE_BYTES - 18 * 8) as u32;

/// The ranges of `q16`: each value is sent within ± its range (a value beyond it is clamped).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Q16Ranges {
    /// Positions x, y, z (NED), m.
    pub position_m: f64,
    /// Euler angles φ, θ, ψ, rad (not wrapped: a yaw that turns on grows).
    pub angle_rad: f64,
    /// Linear velocities (ν's u, v, w; η̇'s ẋ, ẏ, ż), m/s.
    pub speed_mps: f64,
    /// Angular rates (ν's p, q, r; η̇'s φ̇, θ̇, ψ̇), rad/s.
    pub turn_rate_radps: f64,
}

impl Q16Ranges {
    /// The first range that is not > 0, as `(field, reason)` with the `[broadcast]` key's name.
    pub fn invalid(&self) -> Option<(&'static str, String)> {
        let ranges = [
            ("q16_position_m", self.position_m),
            ("q16_angle_rad", self.angle_rad),
            ("q16_speed_mps", self.speed_mps),
            ("q16_turn_rate_radps", self.turn_rate_radps),
        ];
        let (k, v) = ranges.iter().find(|(_, v)| v.is_nan() || *v <= 0.0)?;
        Some((k, format!("{}: a range must be > 0", Num(*v))))
    }
}

/// `packet` as the receivers see it in `encoding`: η, ν and η̇ rounded; the header (step, id,
/// alive) exact, and the disturbance (which only the physics knows, and no receiver reads)
/// untouched.
pub fn encode(packet: &Packet, encoding: Encoding, q16: &Q16Ranges) -> Packet {
    let mut p = *packet;
    match encoding {
        Encoding::F64 => {}
        Encoding::F32 => {
            for v in p.eta.iter_mut().chain(&mut p.nu).chain(&mut p.eta_dot) {
                *v = f64::from(*v as f32);
            }
        }
        Encoding::Q16 => {
            let q = |v: f64, range: f64| (v / range * 32767.0).round().clamp(-32767.0, 32767.0) * range / 32767.0;
            for (n, v) in p.eta.iter_mut().enumerate() {
                *v = q(*v, if n < 3 { q16.position_m } else { q16.angle_rad });
            }
            for (n, v) in p.nu.iter_mut().chain(&mut p.eta_dot).enumerate() {
                *v = q(*v, if n % 6 < 3 { q16.speed_mps } else { q16.turn_rate_radps });
            }
        }
    }
    p
}
