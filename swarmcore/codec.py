"""Binary wire messages: one layout per kind, encoded and validated here only.

Layout (little-endian): a 16-byte header ``magic "SW" | version u8 | kind u8 |
index u16 | run tag u32 | tick u32 | reserved u16`` followed by the kind's
float64 fields. The run tag is CRC-32 of the run id, so a message replayed from
another run is rejected even if it lands on this run's key. See docs/protocol.md.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

Vec2 = tuple[float, float]  # (x, y); encode also takes any 2-sequence, e.g. a numpy row
MAGIC = b"SW"
VERSION = 1
_HEADER = struct.Struct("<2sBBHIIH")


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


_FIELDS = {Kind.STATE: ("q", "v"), Kind.COUPLED: ("w", "dw", "E"), Kind.CONTROL: ("tau", "eps", "E")}
_TYPES = {Kind.STATE: StateMsg, Kind.COUPLED: CoupledMsg, Kind.CONTROL: ControlMsg}
_KIND_OF = {StateMsg: Kind.STATE, CoupledMsg: Kind.COUPLED, ControlMsg: Kind.CONTROL}
_BODY = {k: struct.Struct(f"<{2 * len(f)}d") for k, f in _FIELDS.items()}
_RING = struct.Struct("<HHB3x")  # state only: prev, next, flags, padding
_EXTRA = {Kind.STATE: _RING}
SIZES = {k: _HEADER.size + _BODY[k].size + (_EXTRA[k].size if k in _EXTRA else 0) for k in _BODY}
MAX_TICK = 2**32 - 1


def run_tag(run: str) -> int:
    """The 32-bit tag of a run id carried in every header."""
    return zlib.crc32(run.encode("utf-8"))


def encode(msg: StateMsg | CoupledMsg | ControlMsg, *, tag: int) -> bytes:
    """The message's bytes: header, body (and for a state, its ring links)."""
    kind = _KIND_OF[type(msg)]
    header = _HEADER.pack(MAGIC, VERSION, kind, msg.index, tag, msg.tick, 0)
    if kind == Kind.STATE:
        (qx, qy), (vx, vy) = msg.q, msg.v
        return header + _BODY[kind].pack(qx, qy, vx, vy) + _RING.pack(msg.prev, msg.next, msg.flags)
    if kind == Kind.COUPLED:
        (a, b), (c, d), (e, f) = msg.w, msg.dw, msg.E
    else:
        (a, b), (c, d), (e, f) = msg.tau, msg.eps, msg.E
    return header + _BODY[kind].pack(a, b, c, d, e, f)


def _check_header(data: bytes, *, size: int, kind: Kind, tag: int) -> tuple[int, int]:
    """Size, magic, version, kind and run tag of any message; returns (index or n, tick)."""
    if len(data) != size:
        raise DecodeError("size", f"{len(data)} bytes, expected {size}")
    magic, version, got_kind, index, got_tag, tick, _ = _HEADER.unpack_from(data)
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
    got_index, tick = _check_header(data, size=SIZES[kind], kind=kind, tag=tag)
    if got_index != index:
        raise DecodeError("index", f"{got_index} on the key of robot {index}")
    body = _BODY[kind].unpack_from(data, _HEADER.size)
    if not all(map(math.isfinite, body)):
        raise DecodeError("nonfinite")
    if kind == Kind.STATE:
        prev, nxt, flags = _RING.unpack_from(data, _HEADER.size + _BODY[kind].size)
        return StateMsg(got_index, tick, body[0:2], body[2:4], prev, nxt, flags)
    return _TYPES[kind](got_index, tick, body[0:2], body[2:4], body[4:6])


# ---------------------------------------------------------------- frames

FRAME_FIELDS = ("q", "v", "tau", "eps", "E")


@dataclass(frozen=True, slots=True)
class Frame:
    """Plant -> recorder: every robot at tick k, as arrays of shape (n, 2).

    ``controlled[i]`` is True when robot i+1's control for tick k is in the frame
    (False at the final tick K, and for a robot without a controller);
    ``alive[i]`` when robot i+1 has a live agent.
    """

    tick: int
    controlled: np.ndarray  # bool (n,)
    alive: np.ndarray  # bool (n,)
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    eps: np.ndarray
    E: np.ndarray


def frame_size(robots: int) -> int:
    return _HEADER.size + robots + robots * 2 * len(FRAME_FIELDS) * 8


def encode_frame(frame: Frame, *, tag: int) -> bytes:
    n = frame.q.shape[0]
    body = np.stack([np.asarray(getattr(frame, f), dtype="<f8") for f in FRAME_FIELDS])  # (5, n, 2)
    return (_HEADER.pack(MAGIC, VERSION, Kind.FRAME, n, tag, frame.tick, 0)
            + (np.asarray(frame.controlled, dtype=np.uint8) | (np.asarray(frame.alive, dtype=np.uint8) << 1)).tobytes()
            + body.tobytes())


def decode_frame(data: bytes, *, robots: int, tag: int) -> Frame:
    """Decode and validate a frame of a run with ``robots`` robots; raises :class:`DecodeError`."""
    n, tick = _check_header(data, size=frame_size(robots), kind=Kind.FRAME, tag=tag)
    if n != robots:
        raise DecodeError("kind", f"frame of {n} robots, expected {robots}")
    offset = _HEADER.size
    status = np.frombuffer(data, dtype=np.uint8, count=robots, offset=offset)
    controlled, alive = (status & 1).astype(bool), (status & 2).astype(bool)
    body = np.frombuffer(data, dtype="<f8", offset=offset + robots).reshape(len(FRAME_FIELDS), robots, 2)
    if not np.isfinite(body).all():
        raise DecodeError("nonfinite")
    return Frame(tick, controlled, alive, *(body[j].astype(float) for j in range(len(FRAME_FIELDS))))
