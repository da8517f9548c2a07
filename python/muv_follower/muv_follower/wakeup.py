"""How a follower waits for the physics and tells it a sample is done (docs/protocol.md,
"Wake-ups"): the run's futex page (the default) or iceoryx2's socket events (`--wakeup
sockets`). Wake-ups are hints only: the samples decide, so a spurious one just makes the
follower look again.
"""

import ctypes
import mmap
import os
import platform
import struct
import time

import iceoryx2 as iox2

MAGIC = int.from_bytes(b"MUW1", "little")
PAGE = 4096
# Offsets of the page's 32-bit words (src/ipc/futex.rs `Words`).
ANNOUNCED, CONTROL, GONE, DONE, WAKE_AT = 4, 8, 12, 64, 68

FUTEX_WAIT, FUTEX_WAKE, FUTEX_WAKE_OP = 0, 1, 5
FUTEX_OP_ADD = 1
# futex(2)'s system call number; the page's words are shared (not FUTEX_PRIVATE).
SYS_FUTEX = {"x86_64": 202, "aarch64": 98}.get(platform.machine())

# Event ids (src/ipc/service.rs `wake`).
STEP, CTRL, PHYSICS_GONE, DONE_ID = 0, 1, 2, 0

_libc = ctypes.CDLL(None, use_errno=True)
# syscall(SYS_futex, uaddr, op, val, timeout or val2, uaddr2, val3): declared once, so that a call
# converts nothing it does not have to (a wake-up costs microseconds in ctypes otherwise).
_syscall = _libc.syscall
_syscall.restype = ctypes.c_long
_syscall.argtypes = [ctypes.c_long, ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_void_p,
                     ctypes.c_void_p, ctypes.c_uint32]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class Wake:
    """What woke the follower: new states, a control message, the physics closing."""

    __slots__ = ("step", "control", "physics_gone")

    def __init__(self, step=False, control=False, physics_gone=False):
        self.step, self.control, self.physics_gone = step, control, physics_gone


class FutexWakeup:
    """The run's page of futex words, `/dev/shm/<prefix>lockstep.futex`, mapped."""

    def __init__(self, prefix):
        if SYS_FUTEX is None:
            raise RuntimeError(f"futex wake-ups on {platform.machine()}: unknown system call; use --wakeup sockets")
        path = f"/dev/shm/{prefix}lockstep.futex"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            if os.fstat(fd).st_size < PAGE:
                os.ftruncate(fd, PAGE)
            self._map = mmap.mmap(fd, PAGE)
        finally:
            os.close(fd)
        magic = self._load(0)
        if magic == 0:
            # Whoever maps it first writes the magic; the physics writes the same value.
            struct.pack_into("<I", self._map, 0, MAGIC)
        elif magic != MAGIC:
            raise RuntimeError(f"{path}: not a muv wake-up page (magic {magic:#x})")
        self._words = {off: ctypes.c_uint32.from_buffer(self._map, off) for off in (ANNOUNCED, DONE)}
        self._addr = {off: ctypes.addressof(w) for off, w in self._words.items()}
        self._ts = _Timespec()
        self._ts_ref = ctypes.addressof(self._ts)
        self._seen = (self._load(ANNOUNCED), self._load(CONTROL))

    def _load(self, off):
        return struct.unpack_from("<I", self._map, off)[0]

    def _futex(self, off, op, val, timeout=None, val3=0, uaddr2=None):
        ts = None
        if timeout is not None:
            self._ts.tv_sec, self._ts.tv_nsec = int(timeout), int((timeout % 1) * 1e9)
            ts = self._ts_ref
        a2 = self._addr[uaddr2] if uaddr2 is not None else None
        return _syscall(SYS_FUTEX, self._addr[off], op, val, ts, a2, val3)

    def wait_ready(self, timeout):
        """Returns when the announcements move past what was last seen, or after `timeout` s."""
        deadline = time.monotonic() + timeout
        while True:
            announced, control = self._load(ANNOUNCED), self._load(CONTROL)
            if announced != self._seen[0]:
                got = Wake(step=True, control=control != self._seen[1], physics_gone=self._load(GONE) != 0)
                if got.physics_gone:
                    got.step = False
                self._seen = (announced, control)
                return got
            left = deadline - time.monotonic()
            if left <= 0:
                return Wake()
            # Sleeps only while the word still holds what was just compared: no lost wake-up.
            self._futex(ANNOUNCED, FUTEX_WAIT, announced, timeout=left)

    def arrive(self):
        """A step-done was published: bump `done` atomically (FUTEX_WAKE_OP's add, with no one
        woken by it), then wake the physics if this arrival reaches what it waits for."""
        op = (FUTEX_OP_ADD << 28) | (1 << 12)
        if self._futex(DONE, FUTEX_WAKE_OP, 0, timeout=None, val3=op, uaddr2=DONE) < 0:
            raise OSError(ctypes.get_errno(), "futex(FUTEX_WAKE_OP)")
        now, wake_at = self._load(DONE), self._load(WAKE_AT)
        # `now` may already be past `wake_at` (another arrival came in between): wake then too.
        if (now - wake_at) % 2**32 < 2**31:
            self._futex(DONE, FUTEX_WAKE, 1)

    def close(self):
        self._words, self._addr, self._ts = {}, {}, None
        self._map.close()


class SocketWakeup:
    """iceoryx2's events: a listener on `step-ready`, a notifier on `step-done`."""

    def __init__(self, node, run_name, n):
        nodes = n + 4
        ready = (
            node.service_builder(iox2.ServiceName.new(f"muv/{run_name}/step-ready"))
            .event()
            .max_notifiers(2)
            .max_listeners(n + 2)
            .max_nodes(nodes)
            .event_id_max_value(3)
            .notifier_dropped_event(iox2.EventId.new(PHYSICS_GONE))
            .notifier_dead_event(iox2.EventId.new(PHYSICS_GONE))
            .disable_notifier_created_event()
            .disable_deadline()
            .open_or_create()
        )
        done = (
            node.service_builder(iox2.ServiceName.new(f"muv/{run_name}/step-done"))
            .event()
            .max_notifiers(n + 2)
            .max_listeners(1)
            .max_nodes(nodes)
            .event_id_max_value(3)
            .notifier_dropped_event(iox2.EventId.new(1))
            .notifier_dead_event(iox2.EventId.new(1))
            .disable_notifier_created_event()
            .disable_deadline()
            .open_or_create()
        )
        self._services = [ready, done]
        self._listener = ready.listener_builder().create()
        self._notifier = done.notifier_builder().default_event_id(iox2.EventId.new(DONE_ID)).create()

    def wait_ready(self, timeout):
        got = Wake()
        for a in self._listener.timed_wait(iox2.Duration.from_secs_f64(timeout)):
            i = a.id.as_value
            i = i() if callable(i) else i
            got.step |= i == STEP
            got.control |= i == CTRL
            got.physics_gone |= i == PHYSICS_GONE
        return got

    def arrive(self):
        self._notifier.notify()

    def close(self):
        self._notifier.delete()
        self._listener.delete()
        self._services = []
