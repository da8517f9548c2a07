"""Write a follower of a muv run in Python.

A controller is a class with `step(t, own, neighbours, leader)`; `muv_follower.run(controller)`
makes it the follower process that `muv run --follower-cmd ID='python3 ctrl.py'` starts: it
joins the run's lockstep over iceoryx2 shared memory, hands the controller its own state and
its neighbours' every sample, publishes a thrust command only when `step` returns one, writes
the follower's log and says each sample done (docs/protocol.md).

    import muv_follower

    class Hold:
        def step(self, t, own, neighbours, leader):
            return None          # no event: nothing is sent

    muv_follower.run(Hold())

`step` returns None (no event), the eight thruster forces (N, thruster order of the vehicle
file), a `(thrust, tau)` pair, or a `Command`. Optional methods: `setup(ctx)` once before the
first sample (`Context`: the scenario's values), `record()` after every step (the log record's
fields, for a controller that computes the paper's quantities), `resume(nu_before, own)` after
missed samples (real time), `diagnose(weights)` (fault-aware runs).
"""

import math
import os
import sys
import time
import tomllib

import iceoryx2 as iox2

from . import payload
from .log import Log
from .wakeup import FutexWakeup, SocketWakeup

PROTOCOL_VERSION = 2
"""The follower protocol this package speaks (docs/protocol.md)."""

# How often the hello is repeated until the first state arrives, and how long the follower waits
# for the physics before it asks whether it is alive, s (src/ipc/lockstep.rs, src/runtime/mod.rs).
HELLO_RESEND = 0.020
PHYSICS_SILENCE = 0.5
# The monitor drains the thrust queues every 5 ms: a publisher that goes takes what it holds, so
# the follower stays ten polls after the end (src/runtime/follower.rs `LINGER`).
LINGER = 0.050

__all__ = ["run", "Command", "Context", "State", "ProtocolError", "PROTOCOL_VERSION"]


class ProtocolError(RuntimeError):
    """The run and this follower do not fit together (environment, version, payload types)."""


class State:
    """A vehicle's state at one sample: `eta` (NED pose, m and rad), `nu` (body velocity, m/s and
    rad/s), `eta_dot` (J(eta) nu, NED); `alive` while its controller is."""

    __slots__ = ("step", "t", "id", "alive", "eta", "nu", "eta_dot")

    def __init__(self, step, t, id, alive, eta, nu, eta_dot):
        self.step, self.t, self.id, self.alive = step, t, id, alive
        self.eta, self.nu, self.eta_dot = eta, nu, eta_dot

    @staticmethod
    def of(m):
        return State(m.step, m.t, m.id, m.alive != 0, tuple(m.eta), tuple(m.nu), tuple(m.eta_dot))

    def __repr__(self):
        return f"State(step={self.step}, id={self.id}, alive={self.alive}, eta={self.eta})"


class Command:
    """A command: `thrust` (8 forces, N; the physics clamps each to its limit) and `tau` (the
    body wrench asked for, N and N m; logged)."""

    __slots__ = ("thrust", "tau")

    def __init__(self, thrust, tau=None):
        self.thrust = tuple(float(x) for x in thrust)
        self.tau = tuple(float(x) for x in tau) if tau is not None else (0.0,) * 6
        if len(self.thrust) != 8 or len(self.tau) != 6:
            raise ValueError(f"a command is 8 thruster forces and a 6-vector tau, not {len(self.thrust)} and {len(self.tau)}")


class Context:
    """What a controller is told before its first sample: `id`, `dt` (s), `steps`, `controller`
    (the run's --controller), `scenario` and `vehicle` (the run's files, parsed), `spec` (this
    follower's table), `edges` (its neighbours in order, each with `id` and `offset`), `restart_at`
    (the sample a restarted process joins at, else None) and `run_dir`."""

    def __init__(self, run_dir, id, controller, restart_at):
        self.run_dir, self.id, self.controller, self.restart_at = run_dir, id, controller, restart_at
        path = os.path.join(run_dir, "scenario.toml")
        with open(path, "rb") as f:
            raw = f.read()
        self.scenario = tomllib.loads(raw.decode())
        self.config_hash = fnv1a(raw)
        s = self.scenario["scenario"]
        with open(os.path.join(run_dir, s["vehicle"]), "rb") as f:
            self.vehicle = tomllib.load(f)
        self.dt = float(s["dt"])
        self.steps = round(float(s["duration"]) / self.dt)
        followers = self.scenario["follower"]
        self.n = len(followers)
        spec = [f for f in followers if int(f["id"]) == id]
        if not spec:
            raise ProtocolError(f"the scenario has no follower with id {id}")
        self.spec = spec[0]
        self.edges = self.spec["neighbours"]
        self.wrap_angles = bool(self.scenario.get("controller", {}).get("wrap_angles", False))
        # Where it reads its neighbours: the state services (ideal links) or the deliveries.
        self.ideal_links = _env("MUV_LINKS") == "ideal"
        self.predict = self.scenario.get("receiver", {}).get("predict", "hold")
        ctrl = self.scenario.get("controller", {})
        self.told = bool(ctrl.get("fault_aware", False)) and bool(self.scenario.get("thruster_fault"))


def fnv1a(data):
    """The scenario hash muv puts in its control messages (FNV-1a, 64 bits)."""
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def _env(name):
    value = os.environ.get(name)
    if value is None:
        raise ProtocolError(f"{name} is not set: a follower program is started by `muv run --follower-cmd`")
    return value


def check_payloads():
    """Every payload class has the type name and size muv's services carry; yields the class name,
    the expected and the found (type name, size) of each that does not."""
    import ctypes

    for attr, want in payload.EXPECTED.items():
        cls = getattr(payload, attr)
        found = (cls.type_name() if hasattr(cls, "type_name") else cls.__name__, ctypes.sizeof(cls))
        if found != want:
            yield attr, want, found


def _service(node, name, cls, **settings):
    b = node.service_builder(iox2.ServiceName.new(name)).publish_subscribe(cls)
    for k, v in settings.items():
        b = getattr(b, k)(v)
    return b.open_or_create()


def _retry(create, timeout=5.0):
    """Creates a port, retrying while a dead predecessor's slot is not yet reclaimed."""
    until = time.monotonic() + timeout
    while True:
        try:
            return create()
        except Exception:
            if time.monotonic() >= until:
                raise
            time.sleep(0.01)


class _Follower:
    """The follower side of the protocol for one controller (src/runtime/follower.rs)."""

    def __init__(self, controller):
        protocol = int(_env("MUV_PROTOCOL"))
        if protocol != PROTOCOL_VERSION:
            raise ProtocolError(
                f"this run speaks follower protocol {protocol}, muv_follower speaks {PROTOCOL_VERSION}: "
                "install the muv_follower of the muv that runs it"
            )
        self.id = int(_env("MUV_FOLLOWER"))
        self.prefix = _env("MUV_RUN")
        restart = os.environ.get("MUV_RESTART_AT")
        self.restart_at = int(restart) if restart is not None else None
        self.ctx = Context(_env("MUV_RUN_DIR"), self.id, _env("MUV_CONTROLLER"), self.restart_at)
        for attr, want, found in check_payloads():
            raise ProtocolError(
                f"follower {self.id}: payload {attr}: muv's services carry {want[0]} of {want[1]} bytes, "
                f"this follower's type is {found[0]} of {found[1]} bytes"
            )
        self.controller = controller
        ctx, n = self.ctx, self.ctx.n
        run_name = self.prefix.rstrip("_")

        cfg = iox2.config.default()
        cfg.global_cfg.prefix = iox2.FileName.new(self.prefix)
        cfg.global_cfg.root_path = iox2.Path.new(f"/tmp/iceoryx2/{self.prefix}/")
        cfg.global_cfg.node.cleanup_dead_nodes_on_creation = True
        cfg.global_cfg.node.cleanup_dead_nodes_on_destruction = True
        self.cfg = cfg
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"follower-{self.id}"))
            .config(cfg)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        nodes = n + 4
        self.services, self.ports = [], []

        def sub(name, cls, **settings):
            s = _service(self.node, name, cls, **settings)
            self.services.append(s)
            p = _retry(lambda: s.subscriber_builder().create())
            self.ports.append(p)
            return p

        def pub(name, cls, **settings):
            s = _service(self.node, name, cls, **settings)
            self.services.append(s)
            p = _retry(lambda: s.publisher_builder().create())
            self.ports.append(p)
            return p

        # One sample a step holds every vehicle's state: the leader's, then the followers' in the
        # scenario's order. Where the own state and the neighbours' (in edge order) are in it:
        fleet_ids = [0] + [int(f["id"]) for f in ctx.scenario["follower"]]
        self.picks = [fleet_ids.index(i) for i in [self.id] + [int(e["id"]) for e in ctx.edges]]
        self.fleet_len = n + 1
        self.fleet = sub(
            f"muv/{run_name}/fleet/state", iox2.Slice[payload.StateMsg], max_publishers=1, max_subscribers=n + 3,
            max_nodes=nodes, subscriber_max_buffer_size=4, subscriber_max_borrowed_samples=2, history_size=1,
            enable_safe_overflow=True,
        )
        self.thrust = pub(
            f"muv/{run_name}/vehicle/{self.id}/thrust", payload.ThrustMsg, max_publishers=1, max_subscribers=2,
            max_nodes=nodes, subscriber_max_buffer_size=1024, subscriber_max_borrowed_samples=2, history_size=1,
            enable_safe_overflow=True,
        )
        self.control = sub(
            f"muv/{run_name}/control", payload.ControlMsg, max_publishers=2, max_subscribers=n + 4, max_nodes=nodes,
            subscriber_max_buffer_size=4, subscriber_max_borrowed_samples=2, history_size=1, enable_safe_overflow=True,
        )
        self.done = pub(
            f"muv/{run_name}/step-done", payload.StepDoneMsg, max_publishers=max(n, 1), max_subscribers=1,
            max_nodes=nodes, subscriber_max_buffer_size=max(2 * n, 2), subscriber_max_borrowed_samples=2,
            history_size=0, enable_safe_overflow=True,
        )
        self.deliveries = None
        if not ctx.ideal_links:
            k = len(ctx.edges)
            self.deliveries = sub(
                f"muv/{run_name}/link/to/{self.id}", payload.DeliveryMsg, max_publishers=1, max_subscribers=3,
                max_nodes=nodes, subscriber_max_buffer_size=1024 * max(k, 1), subscriber_max_borrowed_samples=2,
                history_size=0, enable_safe_overflow=True,
            )
            self.inbox = [None] * k
            self.pending = []
            self.last_seq = None
        self.diagnosis = None
        if ctx.told:
            self.diagnosis = sub(
                f"muv/{run_name}/vehicle/{self.id}/diagnosis", payload.DiagnosisMsg, max_publishers=1,
                max_subscribers=2, max_nodes=nodes, subscriber_max_buffer_size=16, subscriber_max_borrowed_samples=2,
                history_size=0, enable_safe_overflow=True,
            )
            self.told_due, self.told_ahead, self.known = None, None, None
        mechanism = _env("MUV_WAKEUP")
        if mechanism == "futex":
            self.wakeup = FutexWakeup(self.prefix)
        elif mechanism == "sockets":
            self.wakeup = SocketWakeup(self.node, run_name, n)
        else:
            raise ProtocolError(f"MUV_WAKEUP={mechanism}: futex or sockets")
        self.log = Log(os.path.join(ctx.run_dir, f"follower-{self.id}.bin"), append=self.restart_at is not None)
        self.latest = [None] * len(self.picks)
        self.started = False
        self.events = 0
        self.held = Command((0.0,) * 8)
        self.next_step = self.restart_at
        self.last_nu = None
        self.last_heard = time.monotonic()
        if hasattr(controller, "setup"):
            controller.setup(ctx)

    # --- the lockstep ---------------------------------------------------------------------

    def _step_done(self, step, diverged=0):
        msg = payload.StepDoneMsg(step, self.id, self.events & 0xFFFFFFFF, diverged, PROTOCOL_VERSION)
        self.done.send_copy(msg)
        # After the sample is sent: a woken physics must find it.
        self.wakeup.arrive()

    def _physics_gone(self):
        for state in iox2.Node.list(iox2.ServiceType.Ipc, self.cfg):
            details = state.details() if callable(getattr(state, "details", None)) else getattr(state, "details", None)
            if details is not None and str(details.name) == "physics" and type(state).__name__ == "AliveNodeView":
                return False
        return True

    def run(self):
        """Runs until the physics says the run is over (True) or is gone (False)."""
        while True:
            if not self.started:
                self._step_done(payload.HELLO_STEP)
            wake = self.wakeup.wait_ready(HELLO_RESEND if not self.started else PHYSICS_SILENCE)
            # The stop comes with the physics' end: read it before concluding.
            msg = None
            while True:
                s = self.control.receive()
                if s is None:
                    break
                msg = payload.ControlMsg.from_buffer_copy(s.payload().contents)
                s.delete()
            if msg is not None:
                if msg.config_hash != self.ctx.config_hash:
                    raise ProtocolError(f"follower {self.id}: the physics runs another scenario")
                if msg.kind == payload.CONTROL_STOP:
                    return True
            if wake.physics_gone:
                return False
            while True:
                s = self.fleet.receive()
                if s is None:
                    break
                # iceoryx2 0.10's wheel reports a slice's length in bytes, not elements: the run's
                # fleet is the length, and the elements are read by position.
                states = s.payload()
                self.latest = [payload.StateMsg.from_buffer_copy(states[i]) for i in self.picks]
                s.delete()
            own = self.latest[0]
            if own is None or (self.next_step is not None and own.step < self.next_step) or any(
                m is None or m.step != own.step for m in self.latest
            ):
                if time.monotonic() - self.last_heard > PHYSICS_SILENCE and self._physics_gone():
                    return False
                continue
            if self.restart_at is not None and not self.started and self.diagnosis is not None:
                self._told_drain(own.step)
                if not (self.told_due is not None and self.told_due.step == own.step):
                    continue
            self.last_heard = time.monotonic()
            self._sample(own)

    # --- links and diagnoses ---------------------------------------------------------------

    def _take(self, step):
        """Every delivery that has arrived by `step` into the inbox (src/runtime/follower.rs)."""
        due = [m for m in self.pending if m.arrival <= step]
        self.pending = [m for m in self.pending if m.arrival > step]
        for m in due:
            self._receive(m)
        while True:
            s = self.deliveries.receive()
            if s is None:
                break
            m = payload.DeliveryMsg.from_buffer_copy(s.payload().contents)
            s.delete()
            if self.last_seq is not None and m.seq != self.last_seq + 1:
                raise ProtocolError(f"follower {self.id}: delivery {m.seq} came after delivery {self.last_seq}")
            self.last_seq = m.seq
            if m.arrival <= step:
                self._receive(m)
            else:
                self.pending.append(m)

    def _receive(self, m):
        held = self.inbox[m.slot]
        # An older packet than the one held is ignored (packets can overtake each other).
        if held is None or held.step < m.sent:
            self.inbox[m.slot] = State(m.sent, m.sent * self.ctx.dt, m.id, m.alive != 0, tuple(m.eta), tuple(m.nu),
                                       tuple(m.eta_dot))

    def _told_drain(self, step):
        if self.told_ahead is not None and self.told_ahead.step <= step:
            self.told_due, self.told_ahead = self.told_ahead, None
        while True:
            s = self.diagnosis.receive()
            if s is None:
                break
            m = payload.DiagnosisMsg.from_buffer_copy(s.payload().contents)
            s.delete()
            if m.step <= step:
                self.told_due = m
            else:
                self.told_ahead = m

    # --- one sample ----------------------------------------------------------------------

    def _neighbours(self, step):
        out = []
        for m, s in enumerate(self.latest[1:]):
            held = self.inbox[m] if self.deliveries is not None else None
            if held is None:
                out.append(State.of(s))
                continue
            age = (step - held.step) * self.ctx.dt if step > held.step else 0.0
            eta = held.eta
            if self.ctx.predict == "constant_velocity" and age != 0.0:
                eta = tuple(e + d * age for e, d in zip(held.eta, held.eta_dot))
            out.append(State(held.step, held.t, held.id, held.alive, eta, held.nu, held.eta_dot))
        return out

    def _sample(self, own_msg):
        step = own_msg.step
        if self.deliveries is not None:
            self._take(step)
            if not self.started:
                # The first sample: its neighbours' states of that sample (every edge at a restart).
                if self.restart_at is not None:
                    self.inbox = [None] * len(self.inbox)
                for m, s in enumerate(self.latest[1:]):
                    if self.inbox[m] is None or self.restart_at is not None:
                        self.inbox[m] = State.of(s)
        own = State.of(own_msg)
        neighbours = self._neighbours(step)
        leader = next((nb for nb in neighbours if nb.id == 0), None)
        c = self.controller
        if not self.started:
            self.started = True
        elif self.next_step is not None and step > self.next_step and self.last_nu is not None:
            if hasattr(c, "resume"):
                c.resume(self.last_nu, own)
        self.last_nu = own.nu
        if self.diagnosis is not None:
            self._told_drain(step)
            if self.told_due is not None:
                known = tuple(self.told_due.weights) if self.told_due.faulty else None
                if known != self.known and hasattr(c, "diagnose"):
                    c.diagnose(known)
                self.known = known
        out = c.step(own.t, own, neighbours, leader)
        command = _command(out)
        if command is not None:
            self.events += 1
            self.held = command
            self.thrust.send_copy(payload.ThrustMsg(step, own.t, self.id, 0, self.events, command.tau, command.thrust))
        record = c.record() if hasattr(c, "record") else None
        if record is None:
            record = {
                "eta_tilde": _eta_tilde(own.eta, self.ctx, neighbours),
                "nu_tilde": (0.0,) * 6,
                "f_hat": (0.0,) * 6,
                "gamma_hat": 0.0,
                "chi_c": (0.0,) * 6,
                "tau_bar": self.held.tau,
                "tau": self.held.tau,
                "thrust": self.held.thrust,
            }
        record = dict(record, event=command is not None, seq=self.events)
        self.log.push(step, record)
        self._step_done(step, _diverged(record))
        self.next_step = step + 1

    def close(self):
        self.log.close()
        time.sleep(LINGER)
        self.wakeup.close()
        for p in reversed(self.ports):
            p.delete()
        # The node goes last, with the last reference to it (its files with it).
        self.ports, self.services, self.fleet, self.thrust, self.control, self.done = [], [], None, None, None, None
        self.deliveries = self.diagnosis = self.wakeup = None
        self.node = None
        import gc

        gc.collect()


def _command(out):
    if out is None:
        return None
    if isinstance(out, Command):
        return out
    if isinstance(out, tuple) and len(out) == 2 and not isinstance(out[0], (int, float)):
        return Command(out[0], out[1])
    return Command(out)


def _eta_tilde(eta, ctx, neighbours):
    """Eq. 25 over the live neighbours: sum of (eta_i - eta_j - offset_ij)."""
    total = [0.0] * 6
    for e, j in zip(ctx.edges, neighbours):
        if not j.alive:
            continue
        term = [a - b - float(o) for a, b, o in zip(eta, j.eta, e["offset"])]
        if ctx.wrap_angles:
            term[3:] = [math.remainder(x, 2 * math.pi) for x in term[3:]]
        total = [s + x for s, x in zip(total, term)]
    return total


# The codes of src/fleet/engine/divergence.rs `Quantity`, in the log's column order.
_CODES = [("eta_tilde", 6), ("nu_tilde", 7), ("f_hat", 8), ("gamma_hat", 9), ("chi_c", 10), ("tau_bar", 11),
          ("tau", 12), ("thrust", 13)]


def _diverged(record):
    for field, code in _CODES:
        v = record[field]
        values = (v,) if isinstance(v, (int, float)) else v
        if not all(math.isfinite(x) for x in values):
            return code
    return 0


def run(controller):
    """Runs `controller` as the follower `muv run` started this process for, until the run ends.

    Exits the process: 0 when the run ended, 1 when the physics went away first, 2 when this
    process does not fit the run (printed on standard error, which muv keeps in
    follower-<id>.log). An exception of the controller propagates: its traceback is the log's,
    and the follower's death is the run's.
    """
    try:
        f = _Follower(controller)
    except ProtocolError as e:
        print(f"muv_follower: {e}", file=sys.stderr)
        sys.exit(2)
    try:
        stopped = f.run()
    finally:
        f.close()
    if not stopped:
        print(f"muv_follower: follower {f.id}: the physics process is gone; stopping (log kept)", file=sys.stderr)
        sys.exit(1)
    sys.exit(0)
