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

/// Distinct rates whose sines and cosines [`Waves::at`] keeps on the stack.
const STACK_RATES: usize = 8;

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
        Waves::of(self).at(t)
    }
}

/// A [`Disturbance`] made ready to be evaluated at many times (the plant evaluates it three
/// times a sample): the distinct rates found once, and at each time the sine and cosine of each
/// rate·t computed once (one sincos) and shared by every wave of that rate — the paper's twelve
/// waves have three rates. The same argument gives the same bits, so f(t) is, bit for bit, the
/// sum of a sine or cosine evaluated per wave.
#[derive(Debug, Clone, PartialEq)]
pub struct Waves {
    scale: f64,
    bias: [f64; 6],
    /// The distinct rates, rad/s, in the order they first appear.
    rates: Vec<f64>,
    /// Each component's waves in file order: amplitude, the index of its rate, sine or cosine.
    terms: [Vec<(f64, usize, WaveShape)>; 6],
}

impl Waves {
    /// The waves of `d`.
    pub fn of(d: &Disturbance) -> Self {
        let mut rates: Vec<f64> = Vec::new();
        let terms = d.components().map(|waves| {
            waves
                .iter()
                .map(|w| {
                    let index = match rates.iter().position(|r| r.to_bits() == w.rate.to_bits()) {
                        Some(i) => i,
                        None => {
                            rates.push(w.rate);
                            rates.len() - 1
                        }
                    };
                    (w.amplitude, index, w.wave)
                })
                .collect()
        });
        Waves { scale: d.scale, bias: d.bias, rates, terms }
    }

    /// f(t), as [`Disturbance::at`].
    pub fn at(&self, t: f64) -> Vector6 {
        // The paper's rates fit on the stack; a scenario with more takes a vector.
        let mut stack = [(0.0, 0.0); STACK_RATES];
        let mut heap = Vec::new();
        let values: &mut [(f64, f64)] = match self.rates.len() <= STACK_RATES {
            true => &mut stack[..self.rates.len()],
            false => {
                heap.resize(self.rates.len(), (0.0, 0.0));
                &mut heap
            }
        };
        for (v, rate) in values.iter_mut().zip(&self.rates) {
            *v = (rate * t).sin_cos();
        }
        let mut f = Vector6::from(self.bias);
        for (k, terms) in self.terms.iter().enumerate() {
            // Added in file order, so that the paper's f₁ is evaluated as it is written.
            for (amplitude, index, shape) in terms {
                let (s, c) = values[*index];
                f[k] += amplitude
                    * match shape {
                        WaveShape::Sin => s,
                        WaveShape::Cos => c,
                    };
            }
        }
        f * self.scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f(t) as written: a sine or cosine evaluated per wave, summed in file order.
    fn per_wave(d: &Disturbance, t: f64) -> Vector6 {
        let mut f = Vector6::from(d.bias);
        for (k, waves) in d.components().into_iter().enumerate() {
            for w in waves {
                let x = w.rate * t;
                f[k] += w.amplitude
                    * match w.wave {
                        WaveShape::Sin => x.sin(),
                        WaveShape::Cos => x.cos(),
                    };
            }
        }
        f * d.scale
    }

    /// The shared sines and cosines change no bit, for the paper's waves and for a disturbance
    /// with more rates than fit on the stack.
    #[test]
    fn shared_sines_and_cosines_give_the_bits_of_one_per_wave() {
        let mut many = Disturbance::paper(2.0);
        many.u =
            (0..12).map(|i| if i % 2 == 0 { sin(0.5 + i as f64, 0.05 * i as f64) } else { cos(1.0, 0.7) }).collect();
        for d in [Disturbance::paper(1.0), many] {
            let waves = Waves::of(&d);
            for k in 0..20_000u64 {
                let t = k as f64 * 0.0137 - 3.0;
                let (a, b) = (waves.at(t), per_wave(&d, t));
                assert!(a.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits()), "t = {t}: {a} {b}");
            }
        }
    }
}
