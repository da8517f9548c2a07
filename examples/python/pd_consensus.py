"""A consensus PD follower (with an integral) with its own threshold trigger: a short controller that holds the
paper's formation on muv's physics (helix: RMS formation error after 20 s about 0.04 m, three
commands in four saved; the paper's AFxDO-ET: 0.06 m, 74 %).

    muv run topology/helix.toml --follower-cmd 2='python3 examples/python/pd_consensus.py'

Each sample it forms the consensus errors of eq. 25 over its live neighbours (position and
rate, NED), turns them into a wrench with PD gains and an integral, adds the buoyancy/weight
compensation, rotates the force into the body frame, allocates the wrench to the eight
thrusters (T = E+ tau) and sends it only when it differs from the command held by more than a
threshold: every send is one message.
"""

import math

import numpy as np

import muv_follower

KP = 300.0  # N per m (and N m per rad) of formation error
KI = 60.0  # N per m s of its integral: what holds against the disturbance's steady part
KD = 300.0  # N per m/s (N m s per rad) of formation-rate error
THRESHOLD = 5.0  # N: send when the wrench moved this far from the one held


def rotation(eta):
    """R(Θ), body to NED (ZYX Euler angles)."""
    phi, theta, psi = eta[3], eta[4], eta[5]
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    return np.array([
        [cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
        [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
        [-st, ct * sf, ct * cf],
    ])


class PdConsensus:
    def setup(self, ctx):
        t = ctx.vehicle["thrusters"]
        a, l, lz = 1 / math.sqrt(2), float(t["vertical_arm"]), float(t["horizontal_arm"])
        E = np.array([  # thrust (N) to [X Y Z K M N] (paper eq. 44)
            [a, -a, -a, a, 0, 0, 0, 0],
            [a, a, -a, -a, 0, 0, 0, 0],
            [0, 0, 0, 0, -1, -1, -1, -1],
            [0, 0, 0, 0, a * l, a * l, -a * l, -a * l],
            [0, 0, 0, 0, a * l, -a * l, -a * l, a * l],
            [lz, -lz, lz, -lz, 0, 0, 0, 0],
        ])
        self.E_pinv = np.linalg.pinv(E)  # eq. 45
        self.net_weight = float(ctx.vehicle["weight"]) - float(ctx.vehicle["buoyancy"])  # N, down
        self.offsets = [np.array(e["offset"], dtype=float) for e in ctx.edges]
        self.held = None
        self.dt = ctx.dt
        self.integral = np.zeros(6)

    def step(self, t, own, neighbours, leader):
        eta, eta_dot = np.array(own.eta), np.array(own.eta_dot)
        e, de, h = np.zeros(6), np.zeros(6), 0
        for offset, j in zip(self.offsets, neighbours):
            if j.alive:
                e += eta - np.array(j.eta) - offset
                de += eta_dot - np.array(j.eta_dot)
                h += 1
        if h == 0:
            return None
        self.integral += e / h * self.dt
        u = -(KP * e + KD * de) / h - KI * self.integral
        R = rotation(own.eta)
        force_ned = u[:3].copy()
        force_ned[2] -= self.net_weight  # hold the vehicle up against its net weight
        moment = u[3:]
        tau = np.concatenate([R.T @ force_ned, moment])
        if self.held is not None and np.linalg.norm(tau - self.held) < THRESHOLD:
            return None
        self.held = tau
        return self.E_pinv @ tau, tau


if __name__ == "__main__":
    muv_follower.run(PdConsensus())
