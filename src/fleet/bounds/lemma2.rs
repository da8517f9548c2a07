//! Lemma 2, the fixed-time stability lemma both theorems end in.
//!
//! If a Lyapunov function satisfies `V̇ ≤ −A V^p − B V^q + Ω` with `A, B, Ω > 0`,
//! `0 < p < 1 < q`, then for any `ω ∈ (0, 1]` the state reaches the residual set
//! `V ≤ min{ (Ω/(A(1−ω)))^(1/p), (Ω/(B(1−ω)))^(1/q) }` within
//! `T_max = 1/(ω A (1−p)) + 1/(ω B (q−1))` ([`lemma2_settling_time`],
//! [`lemma2_residual`]). With ω = 1 the time is the shortest but the residual set is the whole
//! space (the bound on V is infinite); a smaller ω trades a longer time for a finite set.

/// T_max of Lemma 2: `1/(ω a (1−p)) + 1/(ω b (q−1))`, s; None unless `a, b > 0`,
/// `0 < p < 1 < q` and `0 < ω ≤ 1`.
///
/// ```
/// use muv_fleet::bounds::lemma2_settling_time;
/// // 1/(1·0.1·0.1) + 1/(1·0.2·0.1) = 100 + 50
/// let t = lemma2_settling_time(0.1, 0.2, 0.9, 1.1, 1.0).unwrap();
/// assert!((t - 150.0).abs() < 1e-9);
/// ```
pub fn lemma2_settling_time(a: f64, b: f64, p: f64, q: f64, omega: f64) -> Option<f64> {
    let ok = a > 0.0 && b > 0.0 && p > 0.0 && p < 1.0 && q > 1.0 && omega > 0.0 && omega <= 1.0;
    ok.then(|| 1.0 / (omega * a * (1.0 - p)) + 1.0 / (omega * b * (q - 1.0)))
}

/// The residual set of Lemma 2, `V ≤ min{(Ω/(a(1−ω)))^(1/p), (Ω/(b(1−ω)))^(1/q)}`, unit(V);
/// None unless `a, b > 0`, `Ω ≥ 0` and `0 < ω < 1` (for ω = 1 the set is unbounded).
pub fn lemma2_residual(a: f64, b: f64, p: f64, q: f64, big_omega: f64, omega: f64) -> Option<f64> {
    let ok = a > 0.0 && b > 0.0 && big_omega >= 0.0 && omega > 0.0 && omega < 1.0;
    ok.then(|| (big_omega / (a * (1.0 - omega))).powf(1.0 / p).min((big_omega / (b * (1.0 - omega))).powf(1.0 / q)))
}
