"""A follower's log, `follower-<id>.bin` of the run directory, in muv's recording format: the 8
bytes `MUVREC1\\0`, the number of record bytes that follow (u64, little endian), then bincode
records (bincode 2's standard configuration: unsigned integers as varints, f64 as 8 bytes
little endian, bool as one byte, fixed-size arrays without a length). The count is written
after each record, so a process killed at any moment leaves a readable file.
"""

import os
import struct

MAGIC = b"MUVREC1\0"
HEADER = 16


def varint(n):
    """bincode 2's unsigned varint."""
    if n < 251:
        return bytes((n,))
    if n < 2**16:
        return b"\xfb" + struct.pack("<H", n)
    if n < 2**32:
        return b"\xfc" + struct.pack("<I", n)
    return b"\xfd" + struct.pack("<Q", n)


_F6 = struct.Struct("<6d")
_F8 = struct.Struct("<8d")
_F1 = struct.Struct("<d")


def encode_sample(step, r):
    """One `FollowerSample` (src/paper/control.rs), fields in their declared order."""
    return b"".join(
        (
            varint(step),
            _F6.pack(*r["eta_tilde"]),
            _F6.pack(*r["nu_tilde"]),
            _F6.pack(*r["f_hat"]),
            _F1.pack(r["gamma_hat"]),
            _F6.pack(*r["chi_c"]),
            _F6.pack(*r["tau_bar"]),
            _F6.pack(*r["tau"]),
            _F8.pack(*r["thrust"]),
            b"\x01" if r["event"] else b"\x00",
            varint(r["seq"]),
        )
    )


class Log:
    """Appends records to a recording; `append`: go on after the last complete record of the
    file a killed predecessor left (a restarted follower)."""

    def __init__(self, path, append=False):
        self._fd = os.open(path, os.O_RDWR | os.O_CREAT | (0 if append else os.O_TRUNC), 0o644)
        self._len = 0
        if append:
            head = os.pread(self._fd, HEADER, 0)
            if len(head) == HEADER and head[:8] == MAGIC:
                size = os.fstat(self._fd).st_size
                self._len = min(struct.unpack("<Q", head[8:])[0], size - HEADER)
        os.ftruncate(self._fd, HEADER + self._len)
        os.pwrite(self._fd, MAGIC + struct.pack("<Q", self._len), 0)

    def push(self, step, record):
        data = encode_sample(step, record)
        os.pwrite(self._fd, data, HEADER + self._len)
        self._len += len(data)
        os.pwrite(self._fd, struct.pack("<Q", self._len), 8)

    def close(self):
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
