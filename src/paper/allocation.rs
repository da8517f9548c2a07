//! Thrust allocation of ODIN (paper eq. 44–45): τ = E T with eight thrusters.
//!
//! The controller asks for a generalised force τ and allocates T = E⁺ τ with the
//! Moore–Penrose pseudo-inverse; the thrusters (the physics side) clamp each force to
//! ±limit, so the vehicle feels E · clamp(T).

use crate::math::{Matrix6x8, Matrix8x6, Vector6, Vector8};
use crate::model::ThrusterParams;

/// The thrust configuration E (6×8), its pseudo-inverse and the saturation.
#[derive(Debug, Clone, PartialEq)]
pub struct Allocation {
    /// E: thruster forces (N) to body-frame τ = [X Y Z K M N] (N, N·m).
    pub e: Matrix6x8,
    /// E⁺ = Eᵀ (E Eᵀ)⁻¹, computed once.
    pub e_pinv: Matrix8x6,
    /// Each thruster saturates at ±limit, N.
    pub limit: f64,
}

/// Why an allocation cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AllocationError {
    /// E Eᵀ is singular: the thrusters cannot produce every direction of τ.
    #[error("the thrust configuration matrix has rank < 6 (E Eᵀ is singular)")]
    RankDeficient,
}

impl Allocation {
    /// The geometrically consistent layout of docs/model.md §1: four horizontal thrusters
    /// tangential on a ring with alternating directions (arm Lz), four vertical thrusters
    /// pushing −z at the four diagonal corners (arm L).
    #[doc(alias = "eq44", alias = "eq45")]
    pub fn odin(params: &ThrusterParams) -> Result<Self, AllocationError> {
        let a = std::f64::consts::FRAC_1_SQRT_2;
        let l = params.vertical_arm;
        let lz = params.horizontal_arm;
        let al = a * l;
        #[rustfmt::skip]
        let e = Matrix6x8::from_row_slice(&[
            a,  -a,  -a,   a,   0.0,  0.0,  0.0,  0.0,
            a,   a,  -a,  -a,   0.0,  0.0,  0.0,  0.0,
            0.0, 0.0, 0.0, 0.0, -1.0, -1.0, -1.0, -1.0,
            0.0, 0.0, 0.0, 0.0,  al,   al,  -al,  -al,
            0.0, 0.0, 0.0, 0.0,  al,  -al,  -al,   al,
            lz, -lz,  lz, -lz,   0.0,  0.0,  0.0,  0.0,
        ]);
        let eet_inv = (e * e.transpose()).try_inverse().ok_or(AllocationError::RankDeficient)?;
        Ok(Allocation { e, e_pinv: e.transpose() * eet_inv, limit: params.limit })
    }

    /// T = E⁺ τ, the least-norm thruster forces for τ (before saturation).
    #[inline]
    #[doc(alias = "eq45")]
    pub fn allocate(&self, tau: &Vector6) -> Vector8 {
        self.e_pinv * tau
    }

    /// Each thruster force clamped to ±limit.
    #[inline]
    pub fn clamp(&self, thrust: &Vector8) -> Vector8 {
        thrust.map(|f| f.clamp(-self.limit, self.limit))
    }

    /// τ_applied = E · clamp(T): what the thrusters really produce for the command T.
    #[inline]
    pub fn applied(&self, thrust: &Vector8) -> Vector6 {
        self.e * self.clamp(thrust)
    }

    /// The allocation of a follower that knows its thrusters give `weights` times their
    /// command (0 for a failed one): the pseudo-inverse of E·diag(w), and whether the working
    /// thrusters still span the six degrees of freedom (rank 6). When they do not, the
    /// pseudo-inverse is the least-squares allocation (the least-norm T of the least residual).
    pub fn weighted(&self, weights: &Vector8) -> (Matrix8x6, bool) {
        let mut ew = self.e;
        for (j, mut column) in ew.column_iter_mut().enumerate() {
            column *= weights[j];
        }
        // Singular values below this are rounding (E's entries are of order 1 m and 1).
        let eps = 1e-9;
        let svd = ew.svd(true, true);
        let spans = svd.rank(eps) == 6;
        let pinv = svd.pseudo_inverse(eps).unwrap_or_else(|_| Matrix8x6::zeros());
        (pinv, spans)
    }

    /// Whether any thruster of T is beyond its limit.
    #[inline]
    pub fn saturates(&self, thrust: &Vector8) -> bool {
        thrust.iter().any(|f| f.abs() > self.limit)
    }
}
