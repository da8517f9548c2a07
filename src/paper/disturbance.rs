//! The environmental disturbance f(t) of the paper's §4.1, in the body frame.
//!
//! Only the physics side evaluates it; the followers estimate it with their observers.

use serde::{Deserialize, Serialize};

use crate::math::Vector6;

/// Whether a [`Wave`] is a sine or a cosine of `rate·t`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WaveShape {
    /// amplitude · sin(rate·t)
    Sin,
    /// amplitude · cos(rate·t)
    Cos,
}

/// One sinusoidal term of a component of f(t).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wave {
    /// Sine or cosine.
    pub wave: WaveShape,
    /// Amplitude, N (force components) or N·m (moment components).
    pub amplitude: f64,
    /// Angular rate, rad/s.
    pub rate: f64,
}

/// f(t) = scale · f₁(t), with f₁ component k = `bias[k]` + the sum of `waves[k]` in their order
/// (docs/model.md §2; the paper's coefficients are [`Disturbance::paper`], the lost signs taken
/// as plus). Scenario 1 uses scale 1, scenario 2 scale 2.
///
/// The scenario's `[disturbance]` table holds these fields: `scale`, `bias` and one list of
/// waves per component, `u v w p q r`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Multiplies every component, dimensionless.
    pub scale: f64,
    /// The constant part of each component [N N N N·m N·m N·m] (body frame: u v w p q r).
    #[serde(default = "paper_bias")]
    pub bias: [f64; 6],
    /// Waves of the surge force f_u.
    #[serde(default = "paper_u")]
    pub u: Vec<Wave>,
    /// Waves of the sway force f_v.
    #[serde(default = "paper_v")]
    pub v: Vec<Wave>,
    /// Waves of the heave force f_w.
    #[serde(default = "paper_w")]
    pub w: Vec<Wave>,
    /// Waves of the roll moment f_p.
    #[serde(default = "paper_p")]
    pub p: Vec<Wave>,
    /// Waves of the pitch moment f_q.
    #[serde(default = "paper_q")]
    pub q: Vec<Wave>,
    /// Waves of the yaw moment f_r.
    #[serde(default = "paper_r")]
    pub r: Vec<Wave>,
}

/// The distinct rates whose sine and cosine [`Disturbance::at`] keeps for its other waves; the
/// waves of further rates are evaluated each on its own.
const DISTINCT_RATES: usize = 8;

const fn sin(amplitude: f64, rate: f64) -> Wave {
    Wave { wave: WaveShape::Sin, amplitude, rate }
}

const fn cos(amplitude: f64, rate: f64) -> Wave {
    Wave { wave: WaveShape::Cos, amplitude, rate }
}

// The paper's f₁ (§4.1), one function per component so that serde can default each field.
fn paper_bias() -> [f64; 6] {
    [4.0, 3.0, 2.0, 1.0, 2.0, 3.0]
}
fn paper_u() -> Vec<Wave> {
    vec![sin(3.0, 0.3), cos(2.0, 0.2)]
}
fn paper_v() -> Vec<Wave> {
    vec![sin(2.0, 0.2), sin(1.5, 0.1)]
}
fn paper_w() -> Vec<Wave> {
    vec![sin(3.0, 0.1), cos(2.0, 0.2)]
}
fn paper_p() -> Vec<Wave> {
    vec![sin(1.0, 0.2), cos(1.0, 0.1)]
}
fn paper_q() -> Vec<Wave> {
    vec![sin(2.0, 0.1), cos(3.0, 0.3)]
}
fn paper_r() -> Vec<Wave> {
    vec![cos(2.0, 0.2), cos(2.0, 0.1)]
}

impl Disturbance {
    /// The paper's f(t) times `scale`.
    pub fn paper(scale: f64) -> Self {
        Disturbance {
            scale,
            bias: paper_bias(),
            u: paper_u(),
            v: paper_v(),
            w: paper_w(),
            p: paper_p(),
            q: paper_q(),
            r: paper_r(),
        }
    }

    /// The waves of each component, u v w p q r.
    pub fn components(&self) -> [&[Wave]; 6] {
        [&self.u, &self.v, &self.w, &self.p, &self.q, &self.r]
    }

    /// f(t) = [f_u f_v f_w f_p f_q f_r] at time `t` (s): N for the forces, N·m for the moments.
    ///
    /// ```
    /// use muv_paper::disturbance::Disturbance;
    /// let f = Disturbance::paper(1.0).at(0.0);
    /// assert_eq!(f[0], 6.0); // 4 + 3 sin 0 + 2 cos 0
    /// ```
    pub fn at(&self, t: f64) -> Vector6 {
        // The sine and cosine of each distinct argument rate·t, computed once (one sincos) and
        // shared by every wave of that rate: the paper's twelve waves have three rates. The
        // same argument gives the same bits, so the sum is the one of a sin or cos per wave.
        let mut known = [(0u64, 0.0, 0.0); DISTINCT_RATES];
        let mut count = 0;
        let mut sin_cos = |x: f64| {
            if let Some((_, s, c)) = known[..count].iter().find(|(bits, _, _)| *bits == x.to_bits()) {
                return (*s, *c);
            }
            let (s, c) = x.sin_cos();
            if count < DISTINCT_RATES {
                known[count] = (x.to_bits(), s, c);
                count += 1;
            }
            (s, c)
        };
        let mut f = Vector6::from(self.bias);
        for (k, waves) in self.components().into_iter().enumerate() {
            // Added in file order, so that the paper's f₁ is evaluated as it is written.
            for wave in waves {
                let (s, c) = sin_cos(wave.rate * t);
                f[k] += wave.amplitude
                    * match wave.wave {
                        WaveShape::Sin => s,
                        WaveShape::Cos => c,
                    };
            }
        }
        f * self.scale
    }
}
