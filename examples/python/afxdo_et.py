"""The paper's follower, in Python: An et al., JMSE 2023, 11(8) 1522 (docs/model.md §3–5).

One follower of a `muv run`: the adaptive fixed-time disturbance observer (AFxDO, eq. 13–16),
the consensus error (25), the virtual control (27), the nonlinear filter (28), the control law
(29–31), the event trigger (32) and the thrust allocation (44–45). `ctx.controller` also selects
the time-triggered variant `afxdo-tt` and the NDO-DSC baseline `ndo-dsc`.

It is a port of src/paper/ (control.rs, observer.rs, model.rs, allocation.rs, math.rs) that
gives the same f64 bits as the Rust follower. That takes three things, kept everywhere below:

- scalars and the `math` module only: `math.log`, `exp`, `sin`, `cos`, `tanh`, `pow` call the
  same C library functions as Rust's `ln`, `exp`, `sin_cos`, `tanh`, `powf` (numpy ufuncs may not);
- every expression in the Rust order of operations (Rust never fuses a*b + c);
- nalgebra's summation order: a matrix-vector product y = A x is accumulated column by column,
  y = A[:,0] x0, then y += A[:,j] x_j for j = 1, 2, … (`matvec`), a norm is the sum of squares
  in index order, then its square root (`norm_sq`, `norm`).

python/tests/offline_afxdo.py checks it against a `muv sim` run, sample by sample, bit for bit.

Vectors are lists of six floats: η = [x y z φ θ ψ] (NED, m and rad), ν = [u v w p q r] (body,
m/s and rad/s), forces τ = [X Y Z K M N] (body, N and N·m); thrusts are lists of eight, N.
"""

import math

PITCH_SINGULARITY_COS = 1e-6  # below this |cos θ| the Euler kinematics are singular (θ = ±π/2)
UNIT_VECTOR_EPS = 1e-9  # below this ‖e‖ the unit vector e/‖e‖ of the AFxDO is taken as 0
FRAC_1_SQRT_2 = 0.7071067811865476  # Rust's std::f64::consts::FRAC_1_SQRT_2

# ---------------------------------------------------------------------------------------------
# nalgebra's arithmetic, in its order
# ---------------------------------------------------------------------------------------------


def matvec(a, x):
    """y = A x, A a list of rows: y = A[:,0]·x0, then y += A[:,j]·x_j, column after column."""
    x0 = x[0]
    y = [row[0] * x0 for row in a]
    for j in range(1, len(x)):
        xj = x[j]
        for i, row in enumerate(a):
            y[i] = row[j] * xj + y[i]
    return y


def matmul(a, b):
    """A B, one `matvec` per column of B (nalgebra's gemm for small fixed sizes)."""
    columns = [matvec(a, [row[j] for row in b]) for j in range(len(b[0]))]
    return [list(r) for r in zip(*columns)]


def transpose(a):
    return [list(r) for r in zip(*a)]


def norm_sq(v):
    """‖v‖², the squares summed in index order from 0."""
    s = 0.0
    for x in v:
        s += x * x
    return s


def norm(v):
    return math.sqrt(norm_sq(v))


def diag(d):
    return [[d[i] if i == j else 0.0 for j in range(len(d))] for i in range(len(d))]


def block_diag3(a, b):
    """The 6×6 matrix with the 3×3 blocks A (top left) and B (bottom right)."""
    return [list(r) + [0.0] * 3 for r in a] + [[0.0] * 3 + list(r) for r in b]


def inverse(m):
    """M⁻¹ as nalgebra's `try_inverse` computes it for n ≥ 5: LU with partial pivoting applied
    to the identity, then forward (unit lower) and back (upper) substitution."""
    n = len(m)
    a = [list(r) for r in m]
    out = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    for i in range(n):
        piv, best = i, abs(a[i][i])  # the first largest |a[k][i]|, k ≥ i
        for k in range(i + 1, n):
            if abs(a[k][i]) > best:
                piv, best = k, abs(a[k][i])
        d = a[piv][i]
        if d == 0.0:
            raise ValueError("singular matrix")
        if piv != i:
            out[i], out[piv] = out[piv], out[i]
            a[i], a[piv] = a[piv], a[i]
        inv_d = 1.0 / d
        for r in range(i + 1, n):
            a[r][i] *= inv_d
        for k in range(i + 1, n):
            p = -a[i][k]
            for r in range(i + 1, n):
                a[r][k] = p * a[r][i] + a[r][k]
    for c in range(n):
        for i in range(n - 1):  # L y = b (unit diagonal)
            coeff = -(out[i][c] / 1.0)
            for r in range(i + 1, n):
                out[r][c] = coeff * a[r][i] + out[r][c]
        for i in reversed(range(n)):  # U x = y
            coeff = out[i][c] / a[i][i]
            out[i][c] = coeff
            for r in range(i):
                out[r][c] = -coeff * a[r][i] + out[r][c]
    return out


def sig_pair(x, a, b):
    """(sig^a(x), sig^b(x)) element-wise, sig^a(x) = |x|^a sign(x), sign(0) = 0: exp(a ln|x|)
    from one logarithm and, when a + b = 2, |x|^b = x²/|x|^a (math.rs `sig_pair6`)."""
    complementary = abs(a + b - 2.0) < 1e-15
    pa, pb = [0.0] * 6, [0.0] * 6
    for i, xi in enumerate(x):
        if xi != 0.0:
            lg = math.log(abs(xi))
            ea = math.exp(a * lg)
            pa[i] = math.copysign(ea, xi)
            pb[i] = math.copysign(xi * xi / ea if complementary else math.exp(b * lg), xi)
    return pa, pb


def gain(g):
    """A `[controller]`-style gain: a number k (k·I6) or a list of six (the diagonal)."""
    return [float(g)] * 6 if isinstance(g, (int, float)) else [float(k) for k in g]


def wrap_angle(x):
    """An angle wrapped to (−π, π], rad."""
    return x - math.tau * math.ceil((x - math.pi) / math.tau)


# ---------------------------------------------------------------------------------------------
# The vehicle, eq. 1 (model.rs, Fossen's conventions)
# ---------------------------------------------------------------------------------------------


def attitude(eta):
    """sin, cos of φ, θ, ψ = η[3:6]."""
    return [f(eta[k]) for k in (3, 4, 5) for f in (math.sin, math.cos)]


def rotation(att):
    """R_zyx(φ, θ, ψ): body linear velocity to NED."""
    sphi, cphi, sth, cth, spsi, cpsi = att
    return [
        [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
        [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
        [-sth, cth * sphi, cth * cphi],
    ]


def euler_rate_transform(att, theta):
    """T_zyx(φ, θ): body angular velocity to Euler-angle rates."""
    sphi, cphi, sth, cth, _, _ = att
    if abs(cth) < PITCH_SINGULARITY_COS:
        raise ArithmeticError(f"pitch θ = {theta} rad is at the Euler-angle singularity")
    tth = sth / cth
    return [[1.0, sphi * tth, cphi * tth], [0.0, cphi, -sphi], [0.0, sphi / cth, cphi / cth]]


def kinematics(eta):
    """J(η) = blockdiag(R, T): η̇ = J(η) ν."""
    att = attitude(eta)
    return block_diag3(rotation(att), euler_rate_transform(att, eta[4]))


def kinematics_inverse(att):
    """J⁻¹(η) = blockdiag(Rᵀ, T⁻¹) in closed form."""
    sphi, cphi, sth, cth, _, _ = att
    t_inv = [[1.0, 0.0, -sth], [0.0, cphi, cth * sphi], [0.0, -sphi, cth * cphi]]
    return block_diag3(transpose(rotation(att)), t_inv)


def pose_rate(eta, nu):
    """η̇ = J(η) ν (what a follower publishes of itself), NED."""
    att = attitude(eta)
    return matvec(rotation(att), nu[:3]) + matvec(euler_rate_transform(att, eta[4]), nu[3:])


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


class Vehicle:
    """M, D, g of a vehicle file (model.rs `Vehicle::new`)."""

    def __init__(self, v):
        m = float(v["mass"])
        self.mass = m
        self.inertia = [float(x) for x in v["inertia"]]  # kg·m²
        added = [float(x) for x in v["added_mass"]]  # X_u̇ … N_ṙ (negative)
        self.added_linear = [-x for x in added[:3]]  # kg
        self.added_angular = [-x for x in added[3:]]  # kg·m²
        rigid = [m, m, m] + self.inertia
        self.M = diag([r - a for r, a in zip(rigid, added)])  # M = M_RB + M_A, kg and kg·m²
        self.linear_damping = [-float(x) for x in v["linear_damping"]]  # N·s/m, N·m·s
        self.quadratic_damping = [-float(x) for x in v["quadratic_damping"]]  # N·s²/m², N·m·s²
        self.weight, self.buoyancy = float(v["weight"]), float(v["buoyancy"])  # N
        self.rb = [float(x) for x in v["centre_of_buoyancy"]]  # m, body frame

    def n(self, att, nu):
        """n(η, ν) = C(ν)ν + D(ν)ν + g(η), N and N·m (eq. 1, `Vehicle::n_of`)."""
        nu1, nu2 = nu[:3], nu[3:]
        p1 = [x * self.mass + a * x for x, a in zip(nu1, self.added_linear)]
        p2 = [i * x + a * x for i, x, a in zip(self.inertia, nu2, self.added_angular)]
        c1 = [-x for x in cross(p1, nu2)]
        c2 = [-x - y for x, y in zip(cross(p1, nu1), cross(p2, nu2))]
        coriolis = c1 + c2
        damping = [(ld + qd * abs(x)) * x for ld, qd, x in zip(self.linear_damping, self.quadratic_damping, nu)]
        sphi, cphi, sth, cth, _, _ = att
        w, b = self.weight, self.buoyancy
        mx, my, mz = (-self.rb[0] * b, -self.rb[1] * b, -self.rb[2] * b)
        g = [
            (w - b) * sth,
            -(w - b) * cth * sphi,
            -(w - b) * cth * cphi,
            -my * cth * cphi + mz * cth * sphi,
            mz * sth + mx * cth * cphi,
            -mx * cth * sphi - my * sth,
        ]
        return [c + d + r for c, d, r in zip(coriolis, damping, g)]


class Allocation:
    """Thrust allocation of ODIN, eq. 44–45: τ = E T, T = E⁺τ with E⁺ = Eᵀ(EEᵀ)⁻¹."""

    def __init__(self, thrusters):
        a = FRAC_1_SQRT_2
        l, lz = float(thrusters["vertical_arm"]), float(thrusters["horizontal_arm"])  # m
        al = a * l
        self.E = [  # thrust (N) to [X Y Z K M N]
            [a, -a, -a, a, 0.0, 0.0, 0.0, 0.0],
            [a, a, -a, -a, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, -1.0, -1.0, -1.0, -1.0],
            [0.0, 0.0, 0.0, 0.0, al, al, -al, -al],
            [0.0, 0.0, 0.0, 0.0, al, -al, -al, al],
            [lz, -lz, lz, -lz, 0.0, 0.0, 0.0, 0.0],
        ]
        et = transpose(self.E)
        self.E_pinv = matmul(et, inverse(matmul(self.E, et)))
        self.limit = float(thrusters["limit"])  # each thruster saturates at ±limit, N

    def allocate(self, tau):
        """T = E⁺τ, eq. 45, before saturation, N."""
        return matvec(self.E_pinv, tau)

    def applied(self, thrust):
        """E·clamp(T): what the thrusters produce for the command T, N and N·m."""
        lim = self.limit
        clamped = [-lim if f < -lim else lim if f > lim else f for f in thrust]
        return matvec(self.E, clamped)


# ---------------------------------------------------------------------------------------------
# The follower (control.rs `Follower::step_with`, observer.rs)
# ---------------------------------------------------------------------------------------------


def consensus(eta, edges, neighbours, wrap):
    """Eq. 25: η̃ = Σ a_ij (η_i − η_j − Δη_ij), Σ a_ij η̇_j and h_i over the live neighbours
    (`neighbours[m]` is `edges[m]`'s); None if none is alive."""
    eta_tilde, rate_sum, h = [0.0] * 6, [0.0] * 6, 0.0
    for offset, j in zip(edges, neighbours):
        if not j.alive:
            continue
        term = [e - ej - o for e, ej, o in zip(eta, j.eta, offset)]
        if wrap:
            term[3:] = [wrap_angle(x) for x in term[3:]]
        eta_tilde = [s + x for s, x in zip(eta_tilde, term)]
        rate_sum = [s + x for s, x in zip(rate_sum, j.eta_dot)]
        h += 1.0
    return (eta_tilde, rate_sum, h) if h > 0.0 else None


class AfxdoEt:
    """One follower: observer, virtual control, filter, law, trigger and allocation."""

    def setup(self, ctx):
        s = ctx.scenario
        self.kind = ctx.controller  # "afxdo-et" | "afxdo-tt" | "ndo-dsc"
        if self.kind not in ("afxdo-et", "afxdo-tt", "ndo-dsc"):
            raise ValueError(f"unknown controller {self.kind!r}")
        c, o, nd = s["controller"], s["observer"], s["ndo_dsc"]
        if c.get("fault_aware", False) and s.get("thruster_fault"):
            raise NotImplementedError("controller.fault_aware (re-allocation by SVD) is not ported")
        self.dt = float(ctx.dt)  # s
        self.vehicle = Vehicle(ctx.vehicle)
        self.alloc = Allocation(ctx.vehicle["thrusters"])
        self.edge_ids = [int(e["id"]) for e in ctx.edges]  # the neighbours j, 0 the leader
        self.edges = [[float(x) for x in e["offset"]] for e in ctx.edges]  # Δη_ij, m and rad
        self.wrap = bool(c.get("wrap_angles", False))
        # AFxDO (eq. 13–16)
        self.a0, self.b0 = 2.0 * float(o["alpha0"]) - 1.0, 2.0 * float(o["beta0"]) - 1.0
        self.k10, self.k20 = gain(o["k10"]), gain(o["k20"])
        self.lambda0, self.lambda1, self.lambda2 = float(o["lambda0"]), float(o["lambda1"]), float(o["lambda2"])
        self.eps = float(o["boundary_layer"])  # ε, kg·m/s
        # controller (eq. 27–32)
        self.a1, self.b1 = 2.0 * float(c["alpha1"]) - 1.0, 2.0 * float(c["beta1"]) - 1.0
        self.k11, self.k21 = gain(c["k11"]), gain(c["k21"])  # 1/s
        self.k12, self.k22 = gain(c["k12"]), gain(c["k22"])  # N·s/m
        self.kappa = float(c["kappa"])  # s
        self.mu1, self.mu2, self.rho = float(c["mu1"]), float(c["mu2"]), float(c["rho"])  # N·s/m, N, m/s
        # NDO-DSC baseline
        self.k0, self.k1, self.k2 = gain(nd["k0"]), gain(nd["k1"]), gain(nd["k2"])
        self.tf = float(nd["tf"])  # s
        self.xi = None  # AFxDO: ξ, kg·m/s; NDO: z, N (set at the first sample)
        self.gamma_hat = 0.0  # γ̂, N
        self.chi_d = None  # χ_d, the filter state, m/s and rad/s
        self.tau = None  # τ held since the last event, N and N·m
        self.seq = 0  # events so far
        self.hold = None  # where to hold position when no neighbour is alive
        self.last = None  # (step, ν) of the last sample run
        self._record = None

    # -- observers --------------------------------------------------------------------------

    def start_observer(self, nu):
        """AFxDO: ξ(0) = Mν(0), γ̂(0) = 0, so e(0) = 0. NDO: z(0) = −K0 M ν(0), so f̂(0) = 0."""
        m_nu = matvec(self.vehicle.M, nu)
        self.xi = [-(k * x) for k, x in zip(self.k0, m_nu)] if self.kind == "ndo-dsc" else m_nu
        self.gamma_hat = 0.0

    def afxdo_estimate(self, nu):
        """Eq. 13 and 15: e = Mν − ξ (kg·m/s, kg·m²/s) and
        f̂ = K10 sig^(2α0−1)(e) + K20 sig^(2β0−1)(e) + γ̂ e/(‖e‖ + ε), N and N·m."""
        e = [m - x for m, x in zip(matvec(self.vehicle.M, nu), self.xi)]
        ne = norm(e)
        unit = [0.0] * 6 if ne < UNIT_VECTOR_EPS else [x / (ne + self.eps) for x in e]
        sa, sb = sig_pair(e, self.a0, self.b0)
        f_hat = [k1 * x + k2 * y + u * self.gamma_hat for k1, x, k2, y, u in zip(self.k10, sa, self.k20, sb, unit)]
        return f_hat, e

    def afxdo_advance(self, n, applied, f_hat, e):
        """Eq. 14 and 16, one Euler step: ξ += dt (τ_applied + f̂ − n),
        γ̂ ← max(0, γ̂ + dt (λ0‖e‖ − λ1γ̂ − λ2 γ̂^(2β0−1)))."""
        dt = self.dt
        self.xi = [x + (t + f - m) * dt for x, t, f, m in zip(self.xi, applied, f_hat, n)]
        g = self.gamma_hat
        rate = self.lambda0 * norm(e) - self.lambda1 * g - self.lambda2 * math.pow(g, self.b0)
        g_next = g + dt * rate
        self.gamma_hat = g_next if g_next >= 0.0 else 0.0  # max(0, ·), a NaN too gives 0 as in Rust

    def ndo_advance(self, nu, n, applied):
        """ż = −K0 z − K0 (τ_applied − n + K0 M ν), one Euler step."""
        inner = [t - m + k * x for t, m, k, x in zip(applied, n, self.k0, matvec(self.vehicle.M, nu))]
        z_dot = [-(k * z) - k * i for k, z, i in zip(self.k0, self.xi, inner)]
        self.xi = [z + zd * self.dt for z, zd in zip(self.xi, z_dot)]

    def ndo_estimate(self, nu):
        """NDO: f̂ = z + K0 M ν, N and N·m."""
        return [z + k * x for z, k, x in zip(self.xi, self.k0, matvec(self.vehicle.M, nu))]

    def ndo_virtual_control(self, att, eta_tilde, rate_sum, h):
        """NDO-DSC: α = (1/h) J⁻¹(η) [Σ η̇_j − K1 η̃], m/s and rad/s."""
        inner = [r - k * x for r, k, x in zip(rate_sum, self.k1, eta_tilde)]
        return [x / h for x in matvec(kinematics_inverse(att), inner)]

    def ndo_law(self, eta, n, f_hat, chi_d_dot, nu_tilde, eta_tilde, h):
        """NDO-DSC: τ = M χ̇_d + n − f̂ − Jᵀ(η) η̃ h − K2 (ν − χ_d), N and N·m."""
        jt_eta = [x * h for x in matvec(transpose(kinematics(eta)), eta_tilde)]
        m_chi = matvec(self.vehicle.M, chi_d_dot)
        return [mc + ni - fi - je - k2 * v for mc, ni, fi, je, k2, v in zip(m_chi, n, f_hat, jt_eta, self.k2, nu_tilde)]

    # -- the law ----------------------------------------------------------------------------

    def virtual_control(self, att, eta_tilde, rate_sum, h):
        """Eq. 27: χ_c = (1/h) J⁻¹(η) [Σ η̇_j − K11 sig^(2α1−1)(η̃) − K21 sig^(2β1−1)(η̃)],
        m/s and rad/s."""
        sa, sb = sig_pair(eta_tilde, self.a1, self.b1)
        inner = [r - k1 * x - k2 * y for r, k1, x, k2, y in zip(rate_sum, self.k11, sa, self.k21, sb)]
        return [x / h for x in matvec(kinematics_inverse(att), inner)]

    def filter_rate(self, chi_d, chi_c):
        """Eq. 28 solved for χ̇_d: κ χ̇_d = −sig^(2α1−1)(χ_d − χ_c) − sig^(2β1−1)(χ_d − χ_c),
        m/s² and rad/s²."""
        sa, sb = sig_pair([d - c for d, c in zip(chi_d, chi_c)], self.a1, self.b1)
        return [-(x + y) / self.kappa for x, y in zip(sa, sb)]

    def control_law(self, n, f_hat, chi_d_dot, nu_tilde):
        """Eq. 29–31: τ̄ = n − f̂ + M χ̇_d − K12 sig^(2α1−1)(ν̃) − K22 sig^(2β1−1)(ν̃)
        − μ2 tanh(ν̃/ϱ) − ½ ν̃ ‖ν̃‖², N and N·m."""
        sa, sb = sig_pair(nu_tilde, self.a1, self.b1)
        m_chi = matvec(self.vehicle.M, chi_d_dot)
        half_sq = 0.5 * norm_sq(nu_tilde)
        return [
            ni - fi + mi - k1 * x - k2 * y - math.tanh(v / self.rho) * self.mu2 - v * half_sq
            for ni, fi, mi, k1, x, k2, y, v in zip(n, f_hat, m_chi, self.k12, sa, self.k22, sb, nu_tilde)
        ]

    def trigger_fires(self, tau_bar, nu_tilde):
        """Eq. 32: an event when ‖τ̄ − τ‖ ≥ μ1 ‖ν̃‖ + μ2."""
        return norm([a - b for a, b in zip(tau_bar, self.tau)]) >= self.mu1 * norm(nu_tilde) + self.mu2

    # -- one sample -------------------------------------------------------------------------

    def _resume(self, nu_before, nu_now):
        """After missed samples: take the unobserved momentum change out of the observer and
        restart the filter (control.rs `Follower::resume`)."""
        unobserved = matvec(self.vehicle.M, [a - b for a, b in zip(nu_now, nu_before)])
        if self.kind == "ndo-dsc":
            self.xi = [z - k * u for z, k, u in zip(self.xi, self.k0, unobserved)]
        else:
            self.xi = [x + u for x, u in zip(self.xi, unobserved)]
        self.chi_d = None

    def step(self, t, own, neighbours, leader):
        """One sample (docs/model.md §5): returns None, or (T, τ) on an event."""
        if [j.id for j in neighbours] != self.edge_ids:
            raise ValueError(f"neighbours {[j.id for j in neighbours]} are not the edges {self.edge_ids}")
        eta, nu = [float(x) for x in own.eta], [float(x) for x in own.nu]
        if self.last is None:
            self.start_observer(nu)  # `Follower::new` takes the ν of the first sample run
        elif own.step > self.last[0] + 1:
            self._resume(self.last[1], nu)  # missed samples: it sees the jump in own.step itself
        self.last = (own.step, nu)
        att = attitude(eta)
        n = self.vehicle.n(att, nu)
        c = consensus(eta, self.edges, neighbours, self.wrap)
        if c is None:  # no live neighbour: hold the position of that moment
            if self.hold is None:
                self.hold = eta
            c = ([e - h for e, h in zip(eta, self.hold)], [0.0] * 6, 1.0)
        else:
            self.hold = None
        eta_tilde, rate_sum, h = c
        if self.kind == "ndo-dsc":
            f_hat, gamma_hat = self.ndo_estimate(nu), 0.0
            chi_c = self.ndo_virtual_control(att, eta_tilde, rate_sum, h)  # α of the baseline
        else:
            f_hat, e = self.afxdo_estimate(nu)
            gamma_hat = self.gamma_hat
            chi_c = self.virtual_control(att, eta_tilde, rate_sum, h)
        if self.chi_d is None:
            self.chi_d = chi_c  # the filter starts at the first virtual control
        chi_d = self.chi_d
        nu_tilde = [v - d for v, d in zip(nu, chi_d)]  # eq. 29
        if self.kind == "ndo-dsc":
            chi_d_dot = [(a - d) / self.tf for a, d in zip(chi_c, chi_d)]  # first-order filter
            tau_bar = self.ndo_law(eta, n, f_hat, chi_d_dot, nu_tilde, eta_tilde, h)
            event = True  # time-triggered
        else:
            chi_d_dot = self.filter_rate(chi_d, chi_c)
            tau_bar = self.control_law(n, f_hat, chi_d_dot, nu_tilde)
            event = self.tau is None or self.kind == "afxdo-tt" or self.trigger_fires(tau_bar, nu_tilde)
        if event:
            self.tau = tau_bar
            self.seq += 1
        thrust = self.alloc.allocate(self.tau)  # eq. 45
        applied = self.alloc.applied(thrust)  # what the follower believes its thrusters give
        if self.kind == "ndo-dsc":
            self.ndo_advance(nu, n, applied)
        else:
            self.afxdo_advance(n, applied, f_hat, e)
        self.chi_d = [d + dd * self.dt for d, dd in zip(chi_d, chi_d_dot)]
        self._record = {
            "eta_tilde": eta_tilde,
            "nu_tilde": nu_tilde,
            "f_hat": f_hat,
            "gamma_hat": gamma_hat,  # γ̂ before this sample's update: the one in f̂
            "chi_c": chi_c,
            "tau_bar": tau_bar,
            "tau": self.tau,
            "thrust": thrust,  # E⁺τ before the clamp, as Rust sends it (the thrusters clamp)
            "event": event,
            "seq": self.seq,
        }
        return (thrust, self.tau) if event else None

    def record(self):
        return self._record


if __name__ == "__main__":
    import muv_follower

    muv_follower.run(AfxdoEt())
