"""The wire types of the formation tick protocol as ctypes structures.

Every type mirrors a `#[repr(C)]` struct of the Rust crate `ipc-types` field for field; its
`type_name()` is the iceoryx2 type name the Rust side registers, so a service opened with a
structure of another layout or version fails with *incompatible types*. `tests/test_layout.py`
checks every structure against `formation layout --json`, the table `ipc-types` prints of
itself, so the two cannot drift apart.
"""

import ctypes

# Version of the message layouts (`ipc_types::PROTOCOL_VERSION`); part of every type name.
PROTOCOL_VERSION = 2
# The most obstacles one scan reports (`ipc_types::MAX_SCAN_HITS`).
MAX_SCAN_HITS = 8
# The tick of an `Ack` that says "my ports are open, start the run".
READY = 2**64 - 1

ROLE_LEADER = 0
ROLE_VIRTUAL = 1
ROLE_FOLLOWER = 2


class _Named(ctypes.Structure):
    """A structure with an iceoryx2 type name (None for one only embedded in others)."""

    TYPE_NAME = None

    @classmethod
    def type_name(cls):
        return cls.TYPE_NAME

    def __repr__(self):
        fields = ", ".join(f"{n}={getattr(self, n)!r}" for n, _ in self._fields_)
        return f"{type(self).__name__}({fields})"


class Header(_Named):
    """First field of every message: the run id (the `ps` run id read as hex) and tick k."""

    TYPE_NAME = "formation.v2.Header"
    _fields_ = [("run_id", ctypes.c_uint64), ("tick", ctypes.c_uint64)]


class RobotId(_Named):
    """role: 0 leader, 1 virtual, 2 follower; index: 1-based (0 for the leader)."""

    _fields_ = [("role", ctypes.c_uint32), ("index", ctypes.c_uint32)]

    def name(self):
        return robot_name(self.role, self.index)


class Tick(_Named):
    TYPE_NAME = "formation.v2.Tick"
    _fields_ = [
        ("header", Header),
        ("t", ctypes.c_double),
        ("last", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
    ]


class RobotState(_Named):
    TYPE_NAME = "formation.v2.RobotState"
    _fields_ = [
        ("header", Header),
        ("robot", RobotId),
        ("x", ctypes.c_double),
        ("y", ctypes.c_double),
        ("theta", ctypes.c_double),
        ("omega_r", ctypes.c_double),
        ("omega_l", ctypes.c_double),
    ]


class Diagnostics(_Named):
    _fields_ = [
        ("ref_x", ctypes.c_double),
        ("ref_y", ctypes.c_double),
        ("e_x", ctypes.c_double),
        ("e_y", ctypes.c_double),
        ("eta_ref_r", ctypes.c_double),
        ("eta_ref_l", ctypes.c_double),
        ("offset_x", ctypes.c_double),
        ("offset_y", ctypes.c_double),
        ("tau_es_r", ctypes.c_double),
        ("tau_es_l", ctypes.c_double),
    ]


class VirtualState(_Named):
    TYPE_NAME = "formation.v2.VirtualState"
    _fields_ = [
        ("header", Header),
        ("robot", RobotId),
        ("x", ctypes.c_double),
        ("y", ctypes.c_double),
        ("theta", ctypes.c_double),
        ("omega_r", ctypes.c_double),
        ("omega_l", ctypes.c_double),
        ("tau_r", ctypes.c_double),
        ("tau_l", ctypes.c_double),
        ("diag", Diagnostics),
    ]


class ScanHit(_Named):
    _fields_ = [
        ("obstacle", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("range", ctypes.c_double),
        ("bearing", ctypes.c_double),
        ("radius", ctypes.c_double),
    ]


class Scan(_Named):
    TYPE_NAME = "formation.v2.Scan"
    _fields_ = [
        ("header", Header),
        ("robot", RobotId),
        ("count", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("hits", ScanHit * MAX_SCAN_HITS),
    ]

    def valid_hits(self):
        return list(self.hits[: min(self.count, MAX_SCAN_HITS)])


class Command(_Named):
    TYPE_NAME = "formation.v2.Command"
    _fields_ = [
        ("header", Header),
        ("robot", RobotId),
        ("tau_r", ctypes.c_double),
        ("tau_l", ctypes.c_double),
        ("diag", Diagnostics),
    ]


class Ack(_Named):
    TYPE_NAME = "formation.v2.Ack"
    _fields_ = [
        ("header", Header),
        ("participant", ctypes.c_uint32),
        ("rejected", ctypes.c_uint32),
        ("compute_ns", ctypes.c_uint64),
        ("wait_ns", ctypes.c_uint64),
    ]


# Every structure by the name `ipc-types` gives it (`formation layout --json`).
BY_NAME = {
    t.__name__: t
    for t in (Header, RobotId, Tick, RobotState, Diagnostics, VirtualState, ScanHit, Scan, Command, Ack)
}

# The payload names of the tick graph (`Payload::name`) and their structures; a snapshot is a
# `[u8]` slice with a `Header` user header.
PAYLOADS = {
    "Tick": Tick,
    "RobotState": RobotState,
    "VirtualState": VirtualState,
    "Scan": Scan,
    "Command": Command,
    "Ack": Ack,
}


def robot_name(role, index):
    """The paper's name of a robot: RL, RV<i>, RF<i>."""
    if role == ROLE_LEADER:
        return "RL"
    if role == ROLE_VIRTUAL:
        return f"RV{index}"
    if role == ROLE_FOLLOWER:
        return f"RF{index}"
    return f"R?{role}.{index}"


def robot_id(name):
    """The RobotId of `RL`, `RV<i>` or `RF<i>`."""
    if name == "RL":
        return RobotId(ROLE_LEADER, 0)
    for prefix, role in (("RV", ROLE_VIRTUAL), ("RF", ROLE_FOLLOWER)):
        rest = name[len(prefix):]
        if name.startswith(prefix) and rest.isdigit() and not rest.startswith("0"):
            return RobotId(role, int(rest))
    raise ValueError(f"{name!r} is no robot name (RL, RV<i>, RF<i>)")


def copy(struct_type, address):
    """A copy of the `struct_type` at `address` (a sample's payload in shared memory)."""
    out = struct_type()
    ctypes.memmove(ctypes.byref(out), address, ctypes.sizeof(struct_type))
    return out
