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
    """Agent i -> its neighbours: the values its control law publishes at tick k, per axis.

    ``values[a]`` holds the law's ``published`` numbers for axis a (x, y); the
    paper's law publishes (w_i, dw_i/dt, E_i). On the wire: every x value, then
    every y value (docs/laws.md).
    """

    index: int
    tick: int
    values: tuple[tuple[float, ...], tuple[float, ...]]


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
          Kind.CONTROL: struct.Struct(_HEADER_FORMAT + "6d")}  # tau, eps, E
_TYPES = {Kind.STATE: StateMsg, Kind.CONTROL: ControlMsg}
SIZES = {k: s.size for k, s in _WHOLE.items()}
MAX_WIDTH = 64  # most numbers per axis a law may publish
_COUPLED: dict[int, struct.Struct] = {}  # published numbers per axis -> layout: header, x values, y values
MAX_TICK = 2**32 - 1
_isfinite = math.isfinite


def run_tag(run: str) -> int:
    """The 32-bit tag of a run id carried in every header."""
    return zlib.crc32(run.encode("utf-8"))


def coupled_layout(width: int) -> struct.Struct:
    """The coupled message's layout for a law publishing ``width`` numbers per axis."""
    layout = _COUPLED.get(width)
    if layout is None:
        if not 1 <= width <= MAX_WIDTH:
            raise ValueError(f"coupled width {width}: must be 1..{MAX_WIDTH} numbers per axis")
        layout = _COUPLED[width] = struct.Struct(f"{_HEADER_FORMAT}{2 * width}d")
    return layout


def coupled_size(width: int) -> int:
    """Bytes of a coupled message of ``width`` numbers per axis."""
    return coupled_layout(width).size


def encode(msg: StateMsg | CoupledMsg | ControlMsg, *, tag: int) -> bytes:
    """The message's bytes: header, body (and for a state, its ring links)."""
    t = type(msg)
    if t is StateMsg:
        (qx, qy), (vx, vy) = msg.q, msg.v
        return _WHOLE[Kind.STATE].pack(MAGIC, VERSION, Kind.STATE, msg.index, tag, msg.tick, 0,
                                       qx, qy, vx, vy, msg.prev, msg.next, msg.flags)
    if t is CoupledMsg:
        x, y = msg.values
        if len(x) != len(y):
            raise ValueError(f"coupled message of robot {msg.index}: {len(x)} x values but {len(y)} y values")
        return coupled_layout(len(x)).pack(MAGIC, VERSION, Kind.COUPLED, msg.index, tag, msg.tick, 0, *x, *y)
    if t is ControlMsg:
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


def decode(data: bytes, *, kind: Kind, index: int, tag: int,
           width: int = 0) -> StateMsg | CoupledMsg | ControlMsg:
    """Decode and validate a message expected to be ``kind`` from robot ``index`` of run ``tag``.

    A coupled message needs its law's ``width`` (numbers per axis). Raises
    :class:`DecodeError` with a reason: size, magic, version, kind, index, run, nonfinite.
    """
    layout = coupled_layout(width) if kind == Kind.COUPLED else _WHOLE[kind]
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
    if kind == Kind.COUPLED:
        body = f[7:]
        if not all(map(_isfinite, body)):
            raise DecodeError("nonfinite")
        return CoupledMsg(index, f[5], (body[:width], body[width:]))
    if not all(map(_isfinite, f[7:13])):
        raise DecodeError("nonfinite")
    return _TYPES[kind](index, f[5], f[7:9], f[9:11], f[11:13])
