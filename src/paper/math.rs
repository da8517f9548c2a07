//! Fixed-size vector types and the element-wise power `sig^a` of the fixed-time laws.
//!
//! Everything in the per-sample loop uses these stack-allocated nalgebra types, so that a fleet
//! step allocates nothing.

/// A 6-vector: η = [x y z φ θ ψ] (NED, m and rad), ν = [u v w p q r] (body, m/s and rad/s),
/// or a generalised force τ = [X Y Z K M N] (body, N and N·m).
pub type Vector6 = nalgebra::Vector6<f64>;
/// The eight thruster forces T of ODIN, in N.
pub type Vector8 = nalgebra::SVector<f64, 8>;
/// A 3-vector (a linear or an angular part of a 6-vector).
pub type Vector3 = nalgebra::Vector3<f64>;
/// A 6×6 matrix (J, M, C, D).
pub type Matrix6 = nalgebra::Matrix6<f64>;
/// A 3×3 matrix (R, T, S).
pub type Matrix3 = nalgebra::Matrix3<f64>;
/// The 6×8 thrust configuration matrix E.
pub type Matrix6x8 = nalgebra::SMatrix<f64, 6, 8>;
/// The 8×6 pseudo-inverse E⁺.
pub type Matrix8x6 = nalgebra::SMatrix<f64, 8, 6>;

/// `sig^a(x) = |x|^a · sign(x)` for one number, with `sign(0) = 0`.
///
/// Odd in `x` for every `a`; for `0 < a < 1` it is steeper than linear near 0 (the
/// finite-time part of a fixed-time law), for `a > 1` it dominates far from 0.
///
/// ```
/// use muv_paper::math::sig;
/// assert_eq!(sig(-4.0, 0.5), -2.0);
/// assert_eq!(sig(0.0, 0.8), 0.0);
/// ```
#[inline]
pub fn sig(x: f64, a: f64) -> f64 {
    if x == 0.0 { 0.0 } else { x.abs().powf(a).copysign(x) }
}

/// Element-wise [`sig`] of a 6-vector.
#[inline]
pub fn sig6(x: &Vector6, a: f64) -> Vector6 {
    x.map(|xi| sig(xi, a))
}

/// `(sig^a(x), sig^b(x))` element-wise, the pair every fixed-time term of the paper uses.
///
/// Computed as `exp(a·ln|x|)` and `exp(b·ln|x|)` from one logarithm: the same numbers as
/// [`sig`] to within an ulp or two, at a third of the cost of two `powf` (the pair is the
/// hottest code of a fleet step).
#[inline]
pub fn sig_pair6(x: &Vector6, a: f64, b: f64) -> (Vector6, Vector6) {
    let mut pa = Vector6::zeros();
    let mut pb = Vector6::zeros();
    // With a + b = 2 (α + β = 1 + 1, as in the paper's gains) |x|^b = x²/|x|^a: one exp less.
    let complementary = (a + b - 2.0).abs() < 1e-15;
    for i in 0..6 {
        let xi = x[i];
        if xi != 0.0 {
            let l = xi.abs().ln();
            let ea = (a * l).exp();
            pa[i] = ea.copysign(xi);
            pb[i] = if complementary { xi * xi / ea } else { (b * l).exp() }.copysign(xi);
        }
    }
    (pa, pb)
}

/// The cross-product (skew-symmetric) matrix: `skew(a) * b == a × b`.
#[inline]
pub fn skew(a: &Vector3) -> Matrix3 {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// A diagonal 6×6 matrix from its diagonal.
#[inline]
pub fn diag6(d: &Vector6) -> Matrix6 {
    Matrix6::from_diagonal(d)
}

/// The linear part `[0..3]` of a 6-vector.
#[inline]
pub fn linear(v: &Vector6) -> Vector3 {
    Vector3::new(v[0], v[1], v[2])
}

/// The angular part `[3..6]` of a 6-vector.
#[inline]
pub fn angular(v: &Vector6) -> Vector3 {
    Vector3::new(v[3], v[4], v[5])
}

/// Joins a linear and an angular part into a 6-vector.
#[inline]
pub fn join(lin: &Vector3, ang: &Vector3) -> Vector6 {
    Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
}

/// A diagonal gain matrix of a scenario file: one number `k` means k·I6, a list of six numbers
/// gives the diagonal. Stored as the diagonal; applied with `component_mul`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gain(pub Vector6);

impl Gain {
    /// k·I6.
    pub fn scalar(k: f64) -> Self {
        Gain(Vector6::repeat(k))
    }

    /// The gain applied to a vector: diag(k) · x.
    #[inline]
    pub fn apply(&self, x: &Vector6) -> Vector6 {
        self.0.component_mul(x)
    }
}

impl serde::Serialize for Gain {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let d = &self.0;
        if d.iter().all(|x| *x == d[0]) { s.serialize_f64(d[0]) } else { d.as_slice().serialize(s) }
    }
}

impl<'de> serde::Deserialize<'de> for Gain {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = Gain;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number k (meaning k·I6) or a list of 6 numbers (the diagonal)")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Gain, E> {
                Ok(Gain::scalar(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Gain, E> {
                Ok(Gain::scalar(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Gain, E> {
                Ok(Gain::scalar(v as f64))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Gain, A::Error> {
                let mut d = [0.0; 6];
                let mut n = 0;
                while let Some(x) = seq.next_element::<f64>()? {
                    if n < 6 {
                        d[n] = x;
                    }
                    n += 1;
                }
                if n != 6 {
                    return Err(serde::de::Error::invalid_length(n, &"6 numbers (the diagonal)"));
                }
                Ok(Gain(Vector6::from(d)))
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// A number as a message prints it: the shortest digits that read back to the same f64, plain
/// for magnitudes in [1e-4, 1e16) and with an exponent otherwise, so that a user's `1e308` is
/// printed as `1e308`, not as 309 digits.
///
/// ```
/// use muv_paper::math::Num;
/// assert_eq!(Num(1e308).to_string(), "1e308");
/// assert_eq!(Num(4.999).to_string(), "4.999");
/// assert_eq!(Num(1.8e-22).to_string(), "1.8e-22");
/// assert_eq!(Num(150.0).to_string(), "150");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub f64);

impl Num {
    /// The time of sample `k` at period `dt` (s) for a message: k·dt to 12 significant digits,
    /// so that sample 2999 at dt = 0.01 s prints as 29.99, not 29.990000000000002.
    pub fn sample_time(k: u64, dt: f64) -> Num {
        let t = k as f64 * dt;
        Num(format!("{t:.11e}").parse().unwrap_or(t))
    }
}

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = self.0.abs();
        if a == 0.0 || !a.is_finite() || (1e-4..1e16).contains(&a) {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}
