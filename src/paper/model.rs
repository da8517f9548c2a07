//! The 6-DOF vehicle model of the paper's eq. (1), Fossen's conventions:
//!
//! ```text
//! η̇ = J(η) ν
//! M ν̇ + C(ν) ν + D(ν) ν + g(η) = τ + f(t)
//! ```
//!
//! η = [x y z φ θ ψ] is the pose in the inertial NED frame (z down; Euler angles ZYX, not
//! wrapped), ν = [u v w p q r] the velocity in the body frame, whose origin is the centre of
//! gravity. All quantities SI (m, rad, s, kg, N, N·m). The numbers of a vehicle come from its
//! vehicle file (see [`VehicleParams`]); nothing here is specific to ODIN.

use serde::{Deserialize, Serialize};

use crate::math::{Matrix3, Matrix6, Vector3, Vector6, angular, join, linear, skew};

/// Below this `|cos θ|` the Euler-angle kinematics are singular (θ = ±π/2): a fault, not a NaN.
pub const PITCH_SINGULARITY_COS: f64 = 1e-6;

/// What can go wrong in the model itself.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The pitch θ reached ±π/2, where T(η) of the ZYX Euler angles is singular.
    #[error(
        "pitch θ = {theta} rad is at the Euler-angle singularity (|cos θ| < {PITCH_SINGULARITY_COS}); \
         the vehicle flipped and the run cannot go on"
    )]
    PitchSingular {
        /// The pitch angle, rad.
        theta: f64,
    },
}

/// The numbers of one vehicle, as written in its vehicle file (`topology/odin.toml`).
///
/// Hydrodynamic derivatives follow SNAME notation with their usual signs (added mass and
/// damping derivatives are negative).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// A name for reports and figures.
    pub name: String,
    /// Rigid-body mass m, kg.
    pub mass: f64,
    /// Principal moments of inertia [Ix, Iy, Iz] about the centre of gravity, kg·m²
    /// (products of inertia zero).
    pub inertia: [f64; 3],
    /// Added-mass derivatives [X_u̇, Y_v̇, Z_ẇ, K_ṗ, M_q̇, N_ṙ], kg and kg·m² (negative).
    pub added_mass: [f64; 6],
    /// Linear damping derivatives [X_u, Y_v, Z_w, K_p, M_q, N_r], N·s/m and N·m·s (negative).
    pub linear_damping: [f64; 6],
    /// Quadratic damping derivatives [X_u|u|, …, N_r|r|], N·s²/m² and N·m·s² (negative).
    pub quadratic_damping: [f64; 6],
    /// Weight W = m g, N.
    pub weight: f64,
    /// Buoyancy B, N.
    pub buoyancy: f64,
    /// Centre of buoyancy r_B in the body frame (origin at the centre of gravity), m;
    /// z down, so a negative z puts it above the centre of gravity.
    pub centre_of_buoyancy: [f64; 3],
    /// The thrusters.
    pub thrusters: ThrusterParams,
}

/// Geometry and limits of the eight thrusters (paper eq. 44–45).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrusterParams {
    /// Saturation of every thruster, ±limit, N.
    pub limit: f64,
    /// L: distance from the centre to a vertical thruster, m.
    pub vertical_arm: f64,
    /// Lz: distance from the centre to a horizontal thruster, m.
    pub horizontal_arm: f64,
}

/// A vehicle model ready for the per-sample loop: the matrices that do not depend on the
/// state are computed once from [`VehicleParams`].
#[derive(Debug, Clone)]
pub struct Vehicle {
    /// Rigid-body mass, kg.
    pub mass: f64,
    /// Diagonal of the rigid-body inertia I_b, kg·m².
    pub inertia: Vector3,
    /// Diagonal of A11 = −diag(X_u̇, Y_v̇, Z_ẇ), kg.
    pub added_linear: Vector3,
    /// Diagonal of A22 = −diag(K_ṗ, M_q̇, N_ṙ), kg·m².
    pub added_angular: Vector3,
    /// M = M_RB + M_A.
    pub mass_matrix: Matrix6,
    /// M⁻¹, computed once.
    pub mass_inverse: Matrix6,
    /// The diagonal of M⁻¹ (M is diagonal for a body frame at the CG with symmetric added mass).
    pub mass_inverse_diagonal: Vector6,
    /// −[X_u … N_r] (positive), the linear part of D.
    pub linear_damping: Vector6,
    /// −[X_u|u| … N_r|r|] (positive), the quadratic part of D.
    pub quadratic_damping: Vector6,
    /// Weight W, N.
    pub weight: f64,
    /// Buoyancy B, N.
    pub buoyancy: f64,
    /// Centre of buoyancy in the body frame, m.
    pub centre_of_buoyancy: Vector3,
}

impl Vehicle {
    /// Builds the model. `params` must have been validated (positive definite M).
    pub fn new(params: &VehicleParams) -> Self {
        let added = Vector6::from_column_slice(&params.added_mass);
        let inertia = Vector3::from_column_slice(&params.inertia);
        let m = params.mass;
        let rigid = Vector6::new(m, m, m, inertia.x, inertia.y, inertia.z);
        let mass_diag = rigid - added;
        let mass_matrix = Matrix6::from_diagonal(&mass_diag);
        let mass_inverse_diagonal = mass_diag.map(|d| 1.0 / d);
        let mass_inverse = Matrix6::from_diagonal(&mass_inverse_diagonal);
        Vehicle {
            mass: m,
            inertia,
            added_linear: -linear(&added),
            added_angular: -angular(&added),
            mass_matrix,
            mass_inverse,
            mass_inverse_diagonal,
            linear_damping: -Vector6::from_column_slice(&params.linear_damping),
            quadratic_damping: -Vector6::from_column_slice(&params.quadratic_damping),
            weight: params.weight,
            buoyancy: params.buoyancy,
            centre_of_buoyancy: Vector3::from_column_slice(&params.centre_of_buoyancy),
        }
    }

    /// C(ν) = C_RB(ν) + C_A(ν), the skew-symmetric forms of Fossen 2011 (eq. 3.56, 6.43) with
    /// the body origin at the centre of gravity. Skew-symmetric, so νᵀC(ν)ν = 0.
    pub fn coriolis(&self, nu: &Vector6) -> Matrix6 {
        let nu1 = linear(nu);
        let nu2 = angular(nu);
        // Rigid body and added mass share the block structure; their sums give C directly.
        let s_lin = skew(&(nu1 * self.mass + self.added_linear.component_mul(&nu1)));
        let s_ang = skew(&(self.inertia.component_mul(&nu2) + self.added_angular.component_mul(&nu2)));
        let mut c = Matrix6::zeros();
        c.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-s_lin));
        c.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-s_lin));
        c.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-s_ang));
        c
    }

    /// C(ν)ν without forming C: [−p₁ × ν₂; −p₁ × ν₁ − p₂ × ν₂] with p₁ = (m + A11) ν₁ and
    /// p₂ = (I_b + A22) ν₂, the momenta of [`Vehicle::coriolis`]'s blocks (the hot path of RK4).
    #[inline]
    pub fn coriolis_times(&self, nu: &Vector6) -> Vector6 {
        let nu1 = linear(nu);
        let nu2 = angular(nu);
        let p1 = nu1 * self.mass + self.added_linear.component_mul(&nu1);
        let p2 = self.inertia.component_mul(&nu2) + self.added_angular.component_mul(&nu2);
        join(&-p1.cross(&nu2), &(-p1.cross(&nu1) - p2.cross(&nu2)))
    }

    /// D(ν) = −diag(X_u…N_r) − diag(X_u|u| |u|, …, N_r|r| |r|): positive diagonal, so
    /// dissipative (νᵀD(ν)ν ≥ 0).
    pub fn damping(&self, nu: &Vector6) -> Matrix6 {
        Matrix6::from_diagonal(&self.damping_diagonal(nu))
    }

    fn damping_diagonal(&self, nu: &Vector6) -> Vector6 {
        self.linear_damping + self.quadratic_damping.component_mul(&nu.abs())
    }

    /// g(η), Fossen's restoring forces and moments (eq. 4.6) with r_G = 0, in the body frame.
    pub fn restoring(&self, eta: &Vector6) -> Vector6 {
        self.restoring_of(&Attitude::of(eta))
    }

    fn restoring_of(&self, a: &Attitude) -> Vector6 {
        let Attitude { sphi, cphi, sth, cth, .. } = *a;
        let w = self.weight;
        let b = self.buoyancy;
        let rb = &self.centre_of_buoyancy;
        // With r_G = 0 the moment terms (x_G W − x_B B) reduce to −x_B B.
        let (mx, my, mz) = (-rb.x * b, -rb.y * b, -rb.z * b);
        Vector6::new(
            (w - b) * sth,
            -(w - b) * cth * sphi,
            -(w - b) * cth * cphi,
            -my * cth * cphi + mz * cth * sphi,
            mz * sth + mx * cth * cphi,
            -mx * cth * sphi - my * sth,
        )
    }

    /// n(η, ν) = C(ν)ν + D(ν)ν + g(η): every term of eq. (1) besides M ν̇ and the inputs.
    /// The observer, the controller and the plant all call this one function.
    #[inline]
    #[doc(alias = "eq1")]
    pub fn n(&self, eta: &Vector6, nu: &Vector6) -> Vector6 {
        self.n_of(&Attitude::of(eta), nu)
    }

    /// [`Vehicle::n`] with the attitude's trigonometry already computed.
    pub fn n_of(&self, a: &Attitude, nu: &Vector6) -> Vector6 {
        self.coriolis_times(nu) + self.damping_diagonal(nu).component_mul(nu) + self.restoring_of(a)
    }

    /// ν̇ = M⁻¹ (τ + f − C(ν)ν − D(ν)ν − g(η)).
    #[inline]
    #[doc(alias = "eq1")]
    pub fn acceleration(&self, eta: &Vector6, nu: &Vector6, tau: &Vector6, f: &Vector6) -> Vector6 {
        self.acceleration_of(&Attitude::of(eta), nu, tau, f)
    }

    fn acceleration_of(&self, a: &Attitude, nu: &Vector6, tau: &Vector6, f: &Vector6) -> Vector6 {
        self.mass_inverse_diagonal.component_mul(&(tau + f - self.n_of(a, nu)))
    }

    /// Advances (η, ν) by one sample `dt` with classic RK4, the thrust `tau` held over the
    /// step and the disturbance evaluated at the stage times t, t + dt/2, t + dt (docs/model.md §5).
    pub fn advance(
        &self,
        eta: &mut Vector6,
        nu: &mut Vector6,
        tau: &Vector6,
        disturbance: impl Fn(f64) -> Vector6,
        t: f64,
        dt: f64,
    ) -> Result<(), ModelError> {
        let f = [disturbance(t), disturbance(t + 0.5 * dt), disturbance(t + dt)];
        let attitude = Attitude::of(eta);
        self.advance_with(eta, nu, tau, &f, &attitude, dt)
    }

    /// [`Vehicle::advance`] with the disturbance already evaluated at the three stage times
    /// (`f` = [f(t), f(t + dt/2), f(t + dt)]) and the attitude of the current `eta`, which a
    /// fleet shares or already has: the same numbers, bit for bit.
    pub fn advance_with(
        &self,
        eta: &mut Vector6,
        nu: &mut Vector6,
        tau: &Vector6,
        f: &[Vector6; 3],
        attitude: &Attitude,
        dt: f64,
    ) -> Result<(), ModelError> {
        let deriv = |a: &Attitude, e: &Vector6, v: &Vector6, f: &Vector6| -> Result<(Vector6, Vector6), ModelError> {
            Ok((pose_rate_of(a, e[4], v)?, self.acceleration_of(a, v, tau, f)))
        };
        let stage = |e: &Vector6, v: &Vector6, f: &Vector6| deriv(&Attitude::of(e), e, v, f);
        let (ke1, kv1) = deriv(attitude, eta, nu, &f[0])?;
        let (ke2, kv2) = stage(&(*eta + ke1 * (0.5 * dt)), &(*nu + kv1 * (0.5 * dt)), &f[1])?;
        let (ke3, kv3) = stage(&(*eta + ke2 * (0.5 * dt)), &(*nu + kv2 * (0.5 * dt)), &f[1])?;
        let (ke4, kv4) = stage(&(*eta + ke3 * dt), &(*nu + kv3 * dt), &f[2])?;
        *eta += (ke1 + ke2 * 2.0 + ke3 * 2.0 + ke4) * (dt / 6.0);
        *nu += (kv1 + kv2 * 2.0 + kv3 * 2.0 + kv4) * (dt / 6.0);
        Ok(())
    }
}

/// The sines and cosines of the Euler angles of a pose, computed once for all the matrices of
/// one evaluation (they are a fifth of the cost of a fleet step otherwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    sphi: f64,
    cphi: f64,
    sth: f64,
    cth: f64,
    spsi: f64,
    cpsi: f64,
}

impl Attitude {
    /// Of the angles [φ θ ψ] = η[3..6].
    #[inline]
    pub fn of(eta: &Vector6) -> Self {
        let (sphi, cphi) = eta[3].sin_cos();
        let (sth, cth) = eta[4].sin_cos();
        let (spsi, cpsi) = eta[5].sin_cos();
        Attitude { sphi, cphi, sth, cth, spsi, cpsi }
    }
}

/// R_zyx(φ, θ, ψ): body-frame linear velocity to NED (Fossen 2011, eq. 2.18). Orthonormal.
pub fn rotation(eta: &Vector6) -> Matrix3 {
    rotation_of(&Attitude::of(eta))
}

fn rotation_of(a: &Attitude) -> Matrix3 {
    let Attitude { sphi, cphi, sth, cth, spsi, cpsi } = *a;
    Matrix3::new(
        cpsi * cth,
        -spsi * cphi + cpsi * sth * sphi,
        spsi * sphi + cpsi * cphi * sth,
        spsi * cth,
        cpsi * cphi + sphi * sth * spsi,
        -cpsi * sphi + sth * spsi * cphi,
        -sth,
        cth * sphi,
        cth * cphi,
    )
}

/// T_zyx(φ, θ): body angular velocity to Euler-angle rates (Fossen 2011, eq. 2.29).
pub fn euler_rate_transform(eta: &Vector6) -> Result<Matrix3, ModelError> {
    euler_rate_transform_of(&Attitude::of(eta), eta[4])
}

fn euler_rate_transform_of(a: &Attitude, theta: f64) -> Result<Matrix3, ModelError> {
    let Attitude { sphi, cphi, sth, cth, .. } = *a;
    if cth.abs() < PITCH_SINGULARITY_COS {
        return Err(ModelError::PitchSingular { theta });
    }
    let tth = sth / cth;
    Ok(Matrix3::new(1.0, sphi * tth, cphi * tth, 0.0, cphi, -sphi, 0.0, sphi / cth, cphi / cth))
}

/// J(η) = blockdiag(R_zyx, T_zyx), so that η̇ = J(η) ν.
#[doc(alias = "eq1")]
pub fn kinematics(eta: &Vector6) -> Result<Matrix6, ModelError> {
    let a = Attitude::of(eta);
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&rotation_of(&a));
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&euler_rate_transform_of(&a, eta[4])?);
    Ok(j)
}

/// J⁻¹(η) = blockdiag(Rᵀ, T⁻¹), in closed form (T⁻¹ has no division, but is only meaningful
/// where T is regular; [`kinematics`] reports the singularity).
pub fn kinematics_inverse(eta: &Vector6) -> Matrix6 {
    kinematics_inverse_of(&Attitude::of(eta))
}

/// [`kinematics_inverse`] with the attitude's trigonometry already computed.
pub fn kinematics_inverse_of(a: &Attitude) -> Matrix6 {
    let Attitude { sphi, cphi, sth, cth, .. } = *a;
    let t_inv = Matrix3::new(1.0, 0.0, -sth, 0.0, cphi, cth * sphi, 0.0, -sphi, cth * cphi);
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&rotation_of(a).transpose());
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&t_inv);
    j
}

/// η̇ = J(η) ν, the pose rate that a follower reads of its neighbours.
pub fn pose_rate(eta: &Vector6, nu: &Vector6) -> Result<Vector6, ModelError> {
    pose_rate_of(&Attitude::of(eta), eta[4], nu)
}

/// [`pose_rate`] with the attitude of `eta` already evaluated (`theta` is θ = `eta[4]`).
pub fn pose_rate_of(a: &Attitude, theta: f64, nu: &Vector6) -> Result<Vector6, ModelError> {
    let lin = rotation_of(a) * linear(nu);
    let ang = euler_rate_transform_of(a, theta)? * angular(nu);
    Ok(join(&lin, &ang))
}
