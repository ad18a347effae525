"""Binary wire messages: one layout per kind, encoded and validated here only.

Layout (little-endian): a 16-byte header ``magic "SW" | version u8 | kind u8 |
index u16 | run tag u32 | tick u32 | reserved u16`` followed by the kind's
float64 fields. The run tag is CRC-32 of the run id, so a message replayed from
another run is rejected even if it lands on this run's key. See docs/protocol.md.

Each kind is one :class:`struct.Struct` (header and body together): one pack to
encode, one unpack to decode, on every agent's hot path. Without numpy, so an
agent process does not import it; the plant's vectorised codecs (every robot's
state at once, frames) are in :mod:`swarmcore.batchcodec`.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

Vec2 = tuple[float, float]  # (x, y); encode also takes any 2-sequence, e.g. a numpy row
MAGIC = b"SW"
VERSION = 1


class Kind(IntEnum):
    STATE = 1
    COUPLED = 2
    CONTROL = 3
    FRAME = 4


class DecodeError(ValueError):
    """A message that must not be used; ``reason`` is a short counter name."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class StateMsg:
    """Plant -> agent i: the robot's state at tick k, and its ring neighbours for tick k.

    ``prev``/``next`` are the robots whose coupled messages i uses at tick k;
    ``flags`` (:mod:`swarmcore.ring`) say whether a side is held or decoupled and
    whether i starts afresh (first tick after joining).
    """

    index: int
    tick: int
    q: Vec2  # [m]
    v: Vec2  # [m/s]
    prev: int = 0
    next: int = 0
    flags: int = 0


@dataclass(frozen=True, slots=True)
class CoupledMsg:
    """Agent i -> its neighbours: w_i, dw_i/dt and the coupled error E_i of eq. (7) at tick k."""

    index: int
    tick: int
    w: Vec2
    dw: Vec2
    E: Vec2


@dataclass(frozen=True, slots=True)
class ControlMsg:
    """Agent i -> plant: tau_i of eq. (11) at tick k, the sync error eps_i and E_i it used."""

    index: int
    tick: int
    tau: Vec2  # [m/s^2]
    eps: Vec2
    E: Vec2


_HEADER_FORMAT = "<2sBBHIIH"
HEADER = struct.Struct(_HEADER_FORMAT)
_WHOLE = {Kind.STATE: struct.Struct(_HEADER_FORMAT + "4dHHB3x"),  # q, v; then prev, next, flags, padding
          Kind.COUPLED: struct.Struct(_HEADER_FORMAT + "6d"),  # w, dw, E
          Kind.CONTROL: struct.Struct(_HEADER_FORMAT + "6d")}  # tau, eps, E
_TYPES = {Kind.STATE: StateMsg, Kind.COUPLED: CoupledMsg, Kind.CONTROL: ControlMsg}
SIZES = {k: s.size for k, s in _WHOLE.items()}
MAX_TICK = 2**32 - 1
_isfinite = math.isfinite


def run_tag(run: str) -> int:
    """The 32-bit tag of a run id carried in every header."""
    return zlib.crc32(run.encode("utf-8"))


def encode(msg: StateMsg | CoupledMsg | ControlMsg, *, tag: int) -> bytes:
    """The message's bytes: header, body (and for a state, its ring links)."""
    t = type(msg)
    if t is StateMsg:
        (qx, qy), (vx, vy) = msg.q, msg.v
        return _WHOLE[Kind.STATE].pack(MAGIC, VERSION, Kind.STATE, msg.index, tag, msg.tick, 0,
                                       qx, qy, vx, vy, msg.prev, msg.next, msg.flags)
    if t is CoupledMsg:
        kind, ((a, b), (c, d), (e, f)) = Kind.COUPLED, (msg.w, msg.dw, msg.E)
    elif t is ControlMsg:
        kind, ((a, b), (c, d), (e, f)) = Kind.CONTROL, (msg.tau, msg.eps, msg.E)
    else:
        raise TypeError(f"cannot encode {t.__name__}")
    return _WHOLE[kind].pack(MAGIC, VERSION, kind, msg.index, tag, msg.tick, 0, a, b, c, d, e, f)


def check_header(data: bytes, *, size: int, kind: Kind, tag: int) -> tuple[int, int]:
    """Size, magic, version, kind and run tag of any message; returns (index or n, tick)."""
    if len(data) != size:
        raise DecodeError("size", f"{len(data)} bytes, expected {size}")
    magic, version, got_kind, index, got_tag, tick, _ = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise DecodeError("magic")
    if version != VERSION:
        raise DecodeError("version", f"{version}, expected {VERSION}")
    if got_kind != kind:
        raise DecodeError("kind", f"{got_kind}, expected {int(kind)}")
    if got_tag != tag:
        raise DecodeError("run", "message of another run")
    return index, tick


def decode(data: bytes, *, kind: Kind, index: int, tag: int) -> StateMsg | CoupledMsg | ControlMsg:
    """Decode and validate a message expected to be ``kind`` from robot ``index`` of run ``tag``.

    Raises :class:`DecodeError` with a reason: size, magic, version, kind, index, run, nonfinite.
    """
    layout = _WHOLE[kind]
    if len(data) != layout.size:
        raise DecodeError("size", f"{len(data)} bytes, expected {layout.size}")
    f = layout.unpack(data)
    if f[0] != MAGIC or f[1] != VERSION or f[2] != kind or f[4] != tag:
        check_header(data, size=layout.size, kind=kind, tag=tag)  # raises, with the reason
    if f[3] != index:
        raise DecodeError("index", f"{f[3]} on the key of robot {index}")
    if kind == Kind.STATE:
        if not (_isfinite(f[7]) and _isfinite(f[8]) and _isfinite(f[9]) and _isfinite(f[10])):
            raise DecodeError("nonfinite")
        return StateMsg(index, f[5], f[7:9], f[9:11], f[11], f[12], f[13])
    if not all(map(_isfinite, f[7:13])):
        raise DecodeError("nonfinite")
    return _TYPES[kind](index, f[5], f[7:9], f[9:11], f[11:13])
