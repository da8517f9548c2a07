"""The payloads of a run's services, as muv's Rust side lays them out (`#[repr(C)]`).

iceoryx2 matches a payload by its type name and size: each class names the type name of the
Rust struct (`muv::State/v1`, ...), and `EXPECTED` holds each type name with the size `ctypes.sizeof` must give
(docs/protocol.md, "Payloads"). Only fixed-size integers and doubles: C lays them out the same
from any language.
"""

import ctypes

F6 = ctypes.c_double * 6
F8 = ctypes.c_double * 8

HELLO_STEP = 2**64 - 1
"""The `step` of a start-up hello: larger than any real sample."""


class StateMsg(ctypes.Structure):
    """The state of one vehicle at one sample, physics -> everyone (an element of `fleet/state`)."""

    _fields_ = [
        ("step", ctypes.c_uint64),  # sample k (t = k dt)
        ("t", ctypes.c_double),  # s
        ("id", ctypes.c_uint32),  # 0 = leader, 1..n followers
        ("alive", ctypes.c_uint32),  # 1 while its controller is alive
        ("eta", F6),  # NED pose: m, rad
        ("nu", F6),  # body velocity: m/s, rad/s
        ("eta_dot", F6),  # J(eta) nu, NED: m/s, rad/s
    ]

    @staticmethod
    def type_name():
        return "muv::State/v1"


class ThrustMsg(ctypes.Structure):
    """One event-triggered command, follower -> physics and monitor (`vehicle/<id>/thrust`)."""

    _fields_ = [
        ("step", ctypes.c_uint64),
        ("t", ctypes.c_double),
        ("id", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),  # 1 for the first command, contiguous
        ("tau", F6),  # body frame: N, N m
        ("thrust", F8),  # per thruster, N (the physics clamps)
    ]

    @staticmethod
    def type_name():
        return "muv::Thrust/v1"


class StepDoneMsg(ctypes.Structure):
    """"Follower `id` is done with sample `step`", follower -> physics (`step-done`)."""

    _fields_ = [
        ("step", ctypes.c_uint64),  # or HELLO_STEP before the first sample
        ("id", ctypes.c_uint32),
        ("events", ctypes.c_uint32),  # commands sent so far
        ("diverged", ctypes.c_uint32),  # 0, or the code of the first number not finite
        ("protocol", ctypes.c_uint32),  # the follower protocol spoken
    ]

    @staticmethod
    def type_name():
        return "muv::StepDone/v2"


class ControlMsg(ctypes.Structure):
    """Start, stop, physics gone: launcher or physics -> everyone (`control`)."""

    _fields_ = [
        ("kind", ctypes.c_uint32),  # 1 start, 2 stop, 3 physics gone
        ("_pad", ctypes.c_uint32),
        ("step", ctypes.c_uint64),
        ("config_hash", ctypes.c_uint64),  # FNV-1a of the run's scenario.toml
    ]

    @staticmethod
    def type_name():
        return "muv::Control/v1"


class DeliveryMsg(ctypes.Structure):
    """A packet the links delivered to a follower, physics -> receiver (`link/to/<id>`)."""

    _fields_ = [
        ("arrival", ctypes.c_uint64),  # the sample it arrived at
        ("sent", ctypes.c_uint64),  # the sample its state was measured at
        ("seq", ctypes.c_uint64),  # the receiver's count of deliveries, contiguous
        ("id", ctypes.c_uint32),  # the sender
        ("alive", ctypes.c_uint32),
        ("slot", ctypes.c_uint32),  # the receiver's edge it came in on
        ("_pad", ctypes.c_uint32),
        ("eta", F6),
        ("nu", F6),
        ("eta_dot", F6),
    ]

    @staticmethod
    def type_name():
        return "muv::Delivery/v1"


class DiagnosisMsg(ctypes.Structure):
    """What a fault-aware follower is told of its thrusters (`vehicle/<id>/diagnosis`)."""

    _fields_ = [
        ("step", ctypes.c_uint64),  # the sample from which it holds
        ("id", ctypes.c_uint32),
        ("faulty", ctypes.c_uint32),  # 1: weights hold; 0: every thruster works
        ("weights", F8),  # each thruster's share of its command
    ]

    @staticmethod
    def type_name():
        return "muv::Diagnosis/v1"


CONTROL_STOP = 2

EXPECTED = {
    "StateMsg": ("muv::State/v1", 168),
    "ThrustMsg": ("muv::Thrust/v1", 144),
    "StepDoneMsg": ("muv::StepDone/v2", 24),
    "ControlMsg": ("muv::Control/v1", 24),
    "DeliveryMsg": ("muv::Delivery/v1", 184),
    "DiagnosisMsg": ("muv::Diagnosis/v1", 80),
}
"""The type name and size of each payload of muv's services (its Rust side asserts the sizes at
compile time): a class of this module that differs (a user's replacement) is refused."""
