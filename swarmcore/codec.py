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

import json
import math
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from swarmcore.seal import Seal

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


class StateMsg(NamedTuple):
    """Plant -> agent i: the robot's state at tick k, and its ring neighbours for tick k.

    ``prev``/``next`` are the robots whose coupled messages i uses at tick k;
    ``flags`` (:mod:`swarmcore.ring`) say whether a side is held or decoupled and
    whether i starts afresh (first tick after joining).

    The three per-tick messages are named tuples rather than frozen dataclasses: immutable the same
    way, and every agent decodes three and builds two per tick, where a frozen dataclass's
    ``__init__`` (one ``object.__setattr__`` per field) costs about four times a tuple's.
    """

    index: int
    tick: int
    q: Vec2  # [m]
    v: Vec2  # [m/s]
    prev: int = 0
    next: int = 0
    flags: int = 0


class CoupledMsg(NamedTuple):
    """Agent i -> its neighbours: the values its control law publishes at tick k, per axis.

    ``values[a]`` holds the law's ``published`` numbers for axis a (x, y); the
    paper's law publishes (w_i, dw_i/dt, E_i). On the wire: every x value, then
    every y value (docs/laws.md).
    """

    index: int
    tick: int
    values: tuple[tuple[float, ...], tuple[float, ...]]


class ControlMsg(NamedTuple):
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
_STATE, _CONTROL = _WHOLE[Kind.STATE], _WHOLE[Kind.CONTROL]
SIZES = {k: s.size for k, s in _WHOLE.items()}
MAX_WIDTH = 64  # most numbers per axis a law may publish
_COUPLED: dict[int, struct.Struct] = {}  # published numbers per axis -> layout: header, x values, y values
MAX_TICK = 2**32 - 1
_isfinite = math.isfinite
# plain ints for decode's comparisons: an IntEnum operand makes each comparison several times slower
_STATE_KIND, _COUPLED_KIND, _CONTROL_KIND = int(Kind.STATE), int(Kind.COUPLED), int(Kind.CONTROL)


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
        return _STATE.pack(MAGIC, VERSION, _STATE_KIND, msg.index, tag, msg.tick, 0,
                           qx, qy, vx, vy, msg.prev, msg.next, msg.flags)
    if t is CoupledMsg:
        x, y = msg.values
        if len(x) != len(y):
            raise ValueError(f"coupled message of robot {msg.index}: {len(x)} x values but {len(y)} y values")
        return coupled_layout(len(x)).pack(MAGIC, VERSION, _COUPLED_KIND, msg.index, tag, msg.tick, 0, *x, *y)
    if t is not ControlMsg:
        raise TypeError(f"cannot encode {t.__name__}")
    (a, b), (c, d), (e, f) = msg.tau, msg.eps, msg.E
    return _CONTROL.pack(MAGIC, VERSION, _CONTROL_KIND, msg.index, tag, msg.tick, 0, a, b, c, d, e, f)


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
    On a hot path, call the kind's own decoder (:func:`decode_state`, :func:`decode_coupled`,
    :func:`decode_control`).
    """
    if kind == _STATE_KIND:
        return decode_state(data, index=index, tag=tag)
    if kind == _COUPLED_KIND:
        return decode_coupled(data, index=index, tag=tag, width=width)
    if kind == _CONTROL_KIND:
        return decode_control(data, index=index, tag=tag)
    raise ValueError(f"no decoder for message kind {kind!r} here (frames: swarmcore.batchcodec)")


def _fields(data: bytes, *, layout: struct.Struct, kind: int, index: int, tag: int) -> tuple:
    """The unpacked fields of a message of ``layout`` whose header is ``kind``, ``index``, ``tag``."""
    if len(data) != layout.size:
        raise DecodeError("size", f"{len(data)} bytes, expected {layout.size}")
    f = layout.unpack(data)
    if f[0] != MAGIC or f[1] != VERSION or f[2] != kind or f[4] != tag:
        check_header(data, size=layout.size, kind=kind, tag=tag)  # raises, with the reason
    if f[3] != index:
        raise DecodeError("index", f"{f[3]} on the key of robot {index}")
    return f


# The per-kind decoders below build their named tuple with tuple.__new__ (one C call) rather than
# through the class (a Python-level __new__): they run on every message of an agent's hot path.
_new = tuple.__new__


def decode_state(data: bytes, *, index: int, tag: int) -> StateMsg:
    """:func:`decode` of a state message."""
    f = _fields(data, layout=_STATE, kind=_STATE_KIND, index=index, tag=tag)
    if not (_isfinite(f[7]) and _isfinite(f[8]) and _isfinite(f[9]) and _isfinite(f[10])):
        raise DecodeError("nonfinite")
    return _new(StateMsg, (index, f[5], f[7:9], f[9:11], f[11], f[12], f[13]))


def decode_coupled(data: bytes, *, index: int, tag: int, width: int) -> CoupledMsg:
    """:func:`decode` of a coupled message of ``width`` numbers per axis."""
    f = _fields(data, layout=_COUPLED.get(width) or coupled_layout(width), kind=_COUPLED_KIND, index=index, tag=tag)
    body = f[7:]
    if not all(map(_isfinite, body)):
        raise DecodeError("nonfinite")
    return _new(CoupledMsg, (index, f[5], (body[:width], body[width:])))


def decode_control(data: bytes, *, index: int, tag: int) -> ControlMsg:
    """:func:`decode` of a control message."""
    f = _fields(data, layout=_CONTROL, kind=_CONTROL_KIND, index=index, tag=tag)
    if not (_isfinite(f[7]) and _isfinite(f[8]) and _isfinite(f[9]) and _isfinite(f[10]) and _isfinite(f[11])
            and _isfinite(f[12])):
        raise DecodeError("nonfinite")
    return _new(ControlMsg, (index, f[5], f[7:9], f[9:11], f[11:13]))


# ---------------------------------------------------------------- the control plane
#
# Progress, hold and nudge are small structs; go, events, the summary and the recorder's report are JSON
# objects with a size limit and a schema. Every one is sealed with the run's secret (swarmcore.seal: a
# sequence number and an HMAC tag over the key it goes out on and the payload); every decoder opens the
# seal first, and raises DecodeError (reason "size", "tag", "replay", "json", "schema", "tick", "robot",
# "nonfinite") and nothing else, whatever the bytes.

PROGRESS = struct.Struct("<Id")  # plant -> orchestrator: tick, wall time of that tick [s since epoch]
TICK = struct.Struct("<I")  # hold (plant -> orchestrator: held at tick), nudge (plant -> agents: overdue tick)
EVENT_ACK = struct.Struct("<QI")  # orchestrator -> a process: its boot, and the seq up to which its events are held
MAX_SEQ = 2**32 - 1  # an event's number (swarmcore.delivery)
MAX_BOOT = 2**64 - 1  # a process's start [ns since epoch]
MAX_GO_BYTES = 65_536  # a go names at most every robot twice
# the biggest event of the biggest ring fits: a ring-revised of 1000 robots names about 1000 (5.9 KB with
# its number), a nudge waiting for all of them as much (4096 refused both from about 820 robots)
MAX_EVENT_BYTES = 16384
MAX_REFUSED_EVENT_BYTES = 4 * MAX_EVENT_BYTES  # a refused event's number is still read up to this size
MAX_EVENT_KIND = 64  # characters
MAX_SUMMARY_BYTES = 64 * 2**20
MAX_RECORDING_BYTES = 16 * 2**20  # the recorder's report names every tick it lacks
SEAL_BYTES = 24  # what sealing adds: swarmcore.seal.TRAILER


@dataclass(frozen=True, slots=True)
class Progress:
    tick: int
    wall: float  # [s since epoch]


@dataclass(frozen=True, slots=True)
class Go:
    """Orchestrator -> plant: the held ``tick`` may go on; robots ``gone`` left, ``ready`` are back."""

    tick: int
    gone: tuple[int, ...] = ()
    ready: tuple[int, ...] = ()


def _opened(data: bytes, *, seal: Seal, key: str, limit: int) -> bytes:
    """The payload of a sealed message of at most ``limit`` bytes that arrived on ``key``."""
    if len(data) > limit + SEAL_BYTES:
        raise DecodeError("size", f"{len(data)} bytes, at most {limit + SEAL_BYTES}")
    return seal.open(data, key=key)


def encode_progress(*, tick: int, wall: float, seal: Seal, key: str) -> bytes:
    return seal.seal(PROGRESS.pack(tick, wall), key=key)


def decode_progress(data: bytes, *, ticks: int, seal: Seal, key: str) -> Progress:
    """A progress report of a run of ``ticks`` ticks (tick 0..ticks, a finite wall time)."""
    data = _opened(data, seal=seal, key=key, limit=PROGRESS.size)
    if len(data) != PROGRESS.size:
        raise DecodeError("size", f"{len(data)} bytes, expected {PROGRESS.size}")
    tick, wall = PROGRESS.unpack(data)
    if tick > ticks:
        raise DecodeError("tick", f"{tick} > {ticks}")
    if not _isfinite(wall):
        raise DecodeError("nonfinite")
    return Progress(tick=tick, wall=wall)


def encode_tick(tick: int, *, seal: Seal, key: str) -> bytes:
    return seal.seal(TICK.pack(tick), key=key)


def decode_tick(data: bytes, *, ticks: int, seal: Seal, key: str) -> int:
    """A hold or a nudge: one tick in 0..ticks."""
    data = _opened(data, seal=seal, key=key, limit=TICK.size)
    if len(data) != TICK.size:
        raise DecodeError("size", f"{len(data)} bytes, expected {TICK.size}")
    (tick,) = TICK.unpack(data)
    if tick > ticks:
        raise DecodeError("tick", f"{tick} > {ticks}")
    return tick


@dataclass(frozen=True, slots=True)
class EventAck:
    """Orchestrator -> a process: every event of process start ``boot`` numbered up to ``upto`` is logged
    (:mod:`swarmcore.delivery`)."""

    boot: int
    upto: int


def encode_event_ack(ack: EventAck, *, seal: Seal, key: str) -> bytes:
    return seal.seal(EVENT_ACK.pack(ack.boot, ack.upto), key=key)


def decode_event_ack(data: bytes, *, seal: Seal, key: str) -> EventAck:
    """A confirmation of events: a boot and a seq (any u64 and u32: whose boot it is, the receiver knows)."""
    data = _opened(data, seal=seal, key=key, limit=EVENT_ACK.size)
    if len(data) != EVENT_ACK.size:
        raise DecodeError("size", f"{len(data)} bytes, expected {EVENT_ACK.size}")
    boot, upto = EVENT_ACK.unpack(data)
    return EventAck(boot=boot, upto=upto)


def _json_object(data: bytes, *, limit: int) -> dict:
    if len(data) > limit:
        raise DecodeError("size", f"{len(data)} bytes, at most {limit}")
    try:
        doc = json.loads(data, parse_constant=_refuse_constant, parse_float=_finite_float)
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise DecodeError("json") from None
    if not isinstance(doc, dict):
        raise DecodeError("schema", "not a JSON object")
    return doc


def _refuse_constant(name: str):
    raise ValueError(name)


def _finite_float(text: str) -> float:
    """A JSON number as a float, refused if it does not fit one (``1e999`` reads as inf)."""
    x = float(text)
    if not _isfinite(x):
        raise ValueError(text)
    return x


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _robots(value, *, robots: int, what: str) -> tuple[int, ...]:
    if not isinstance(value, list) or len(value) > robots:
        raise DecodeError("schema", f"{what} must be a list of at most {robots} robots")
    if not all(_is_int(i) and 1 <= i <= robots for i in value):
        raise DecodeError("robot", f"{what} names a robot outside 1..{robots}")
    return tuple(value)


def encode_go(go: Go, *, seal: Seal, key: str) -> bytes:
    return seal.seal(json.dumps({"tick": go.tick, "gone": list(go.gone), "ready": list(go.ready)}).encode(), key=key)


def decode_go(data: bytes, *, ticks: int, robots: int, seal: Seal, key: str) -> Go:
    """A go for a run of ``robots`` robots and ``ticks`` ticks."""
    doc = _json_object(_opened(data, seal=seal, key=key, limit=MAX_GO_BYTES), limit=MAX_GO_BYTES)
    if set(doc) - {"tick", "gone", "ready"}:
        raise DecodeError("schema", "unknown keys")
    tick = doc.get("tick")
    if not _is_int(tick):
        raise DecodeError("schema", "tick must be an integer")
    if not 0 <= tick <= ticks:
        raise DecodeError("tick", f"{tick} outside 0..{ticks}")
    return Go(tick=tick, gone=_robots(doc.get("gone", []), robots=robots, what="gone"),
              ready=_robots(doc.get("ready", []), robots=robots, what="ready"))


def encode_event(event: dict, *, seal: Seal, key: str) -> bytes:
    """An event's bytes (strict JSON: a non-finite number is an error here, not at the reader)."""
    return seal.seal(json.dumps(event, allow_nan=False).encode(), key=key)


def decode_event(data: bytes, *, robots: int, ticks: int, seal: Seal, key: str, source: str | None = None) -> dict:
    """An event: a JSON object with a short string ``kind``; ``tick`` (if any) in 0..ticks or null,
    ``robot`` (if any) in 1..robots. From ``source`` ``agent/<i>`` (its key), ``robot`` must be i:
    a robot speaks for itself only."""
    return parse_event(_opened(data, seal=seal, key=key, limit=MAX_EVENT_BYTES), robots=robots, ticks=ticks,
                       source=source)


def parse_event(payload: bytes, *, robots: int, ticks: int, source: str | None = None) -> dict:
    """An event's payload once its seal is open (:func:`decode_event` without the seal: for a receiver
    that checks the seal, then its own limits, then the event)."""
    doc = _json_object(payload, limit=MAX_EVENT_BYTES)
    _check_event(doc, robots=robots, ticks=ticks, source=source)
    return doc


def event_number(payload: bytes) -> tuple[int, int] | None:
    """The (boot, seq) of a sealed event refused for what it holds (too big, a wrong field), if it can
    be read: the orchestrator confirms it all the same, or its sender would put it again for the rest of
    the run and nothing after it could be confirmed (the confirmation says "every event up to seq")."""
    try:
        doc = _json_object(payload, limit=MAX_REFUSED_EVENT_BYTES)
    except DecodeError:
        return None
    boot, seq = doc.get("boot"), doc.get("seq")
    if _is_int(boot) and _is_int(seq) and 0 <= boot <= MAX_BOOT and 0 <= seq <= MAX_SEQ:
        return boot, seq
    return None


_SCALARS = (str, int, float, bool, type(None))


def _check_event(doc: dict, *, robots: int, ticks: int, source: str | None) -> None:
    """An event's schema; DecodeError naming what is wrong."""
    for key, value in doc.items():
        if len(key) > MAX_EVENT_KIND:
            raise DecodeError("schema", "a key is too long")
        if not isinstance(value, _SCALARS) and not (isinstance(value, list)
                                                     and all(isinstance(x, _SCALARS) for x in value)):
            raise DecodeError("schema", f"{key[:MAX_EVENT_KIND]} must be a number, string or list of them")
    wall = doc.get("wall_s")
    if wall is not None and (not isinstance(wall, (int, float)) or isinstance(wall, bool)):
        raise DecodeError("schema", "wall_s must be a number")
    if not isinstance(doc.get("source", ""), str):
        raise DecodeError("schema", "source must be a string")
    kind = doc.get("kind")
    if not isinstance(kind, str) or not 0 < len(kind) <= MAX_EVENT_KIND:
        raise DecodeError("schema", "kind must be a short string")
    tick = doc.get("tick")
    if tick is not None and not (_is_int(tick) and 0 <= tick <= ticks):
        raise DecodeError("tick", f"{tick!r} outside 0..{ticks}")
    for name, top in (("boot", MAX_BOOT), ("seq", MAX_SEQ)):  # its number (swarmcore.delivery), if any
        if name in doc and not (_is_int(doc[name]) and 0 <= doc[name] <= top):
            raise DecodeError("schema", f"{name} must be an integer in 0..{top}")
    if ("boot" in doc) != ("seq" in doc):
        raise DecodeError("schema", "boot and seq come together")
    if "robot" in doc:
        robot = doc["robot"]
        if not (_is_int(robot) and 1 <= robot <= robots):
            raise DecodeError("robot", f"{robot!r} outside 1..{robots}")
        if source is not None and source.startswith("agent/") and str(robot) != source.removeprefix("agent/"):
            raise DecodeError("speaker", f"{source} spoke for robot {robot}")


def encode_summary(summary: dict, *, seal: Seal, key: str) -> bytes:
    return seal.seal(json.dumps(summary).encode(), key=key)


def decode_summary(data: bytes, *, robots: int, ticks: int, seal: Seal, key: str) -> dict:
    """The run's summary (orchestrator -> recorder): a JSON object whose ``events`` are events."""
    doc = _json_object(_opened(data, seal=seal, key=key, limit=MAX_SUMMARY_BYTES), limit=MAX_SUMMARY_BYTES)
    events = doc.get("events", [])
    if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
        raise DecodeError("schema", "events must be a list of objects")
    for event in events:
        _check_event(event, robots=robots, ticks=ticks, source=None)
    return doc


@dataclass(frozen=True, slots=True)
class RecordingReport:
    """Recorder -> orchestrator, its last word: the ticks its recording lacks, where it is, and the
    ticks it lacked and got by asking the plant again (``resend``)."""

    missing: tuple[int, ...]
    path: str
    resent: tuple[int, ...] = ()


def encode_recording(report: RecordingReport, *, ticks: int, seal: Seal, key: str) -> bytes:
    doc = {"missing": list(report.missing), "ticks": ticks, "path": report.path}
    if report.resent:  # absent: none (the report as it was before the field)
        doc["resent"] = list(report.resent)
    return seal.seal(json.dumps(doc).encode(), key=key)


def decode_recording(data: bytes, *, ticks: int, seal: Seal, key: str) -> RecordingReport:
    """The recorder's report on a run of ``ticks`` ticks: ``missing`` and ``resent`` ticks in 0..ticks
    (``resent`` may be absent: none), a string ``path``."""
    doc = _json_object(_opened(data, seal=seal, key=key, limit=MAX_RECORDING_BYTES), limit=MAX_RECORDING_BYTES)
    missing, path, resent = doc.get("missing"), doc.get("path", ""), doc.get("resent", [])
    if (not isinstance(missing, list) or not all(_is_int(k) for k in missing) or not isinstance(path, str)
            or not isinstance(resent, list) or not all(_is_int(k) for k in resent)):
        raise DecodeError("schema", "missing and resent must be lists of ticks and path a string")
    if not all(0 <= k <= ticks for k in [*missing, *resent]):
        raise DecodeError("tick", f"a missing or resent tick outside 0..{ticks}")
    return RecordingReport(missing=tuple(missing), path=path, resent=tuple(resent))


# ---------------------------------------------------------------- steering: swarm ctl pause|resume|step
#
# ``swarm ctl`` asks the orchestrator (a query on ``ctl``: a request with a fresh nonce), the
# orchestrator tells the plant (a put on ``steer``: a command numbered 1, 2, ...) and answers the
# query once the plant's ``paused``/``resumed`` event names that number (the answer carries the
# request's nonce). All three are sealed with the run's secret like every control-plane message
# (``swarm ctl`` reads it from RUN/run.key), so a request cannot pass for a command to the plant
# (another key under the tag), and a request or command is taken once.

STEER_COMMANDS = ("pause", "resume", "step")
STEER_STATES = ("starting", "running", "paused", "ended")
MAX_STEER_BYTES = 1024
_NONCE_HEX = 32  # characters: 16 random bytes


@dataclass(frozen=True, slots=True)
class Steer:
    """Pause, resume, or step ``ticks`` ticks. From ``swarm ctl``: ``nonce`` (32 hex digits, fresh);
    from the orchestrator to the plant: ``seq``, the command's number (1, 2, ... in the order sent)."""

    command: str
    ticks: int = 0  # step: 1..K ticks; 0 otherwise
    seq: int = 0
    nonce: str = ""


@dataclass(frozen=True, slots=True)
class SteerReply:
    """The orchestrator's answer to one ``swarm ctl`` request (``nonce``: the request's)."""

    ok: bool
    message: str
    state: str  # starting, running, paused, ended
    tick: int | None
    nonce: str


def _is_nonce(x) -> bool:
    return isinstance(x, str) and len(x) == _NONCE_HEX and all(c in "0123456789abcdef" for c in x)


def encode_steer(steer: Steer, *, to_plant: bool, seal: Seal, key: str) -> bytes:
    """A request (``swarm ctl`` -> orchestrator) or, ``to_plant``, a command (orchestrator -> plant)."""
    doc = {"command": steer.command, "ticks": steer.ticks}
    doc |= {"seq": steer.seq} if to_plant else {"nonce": steer.nonce}
    return seal.seal(json.dumps(doc).encode(), key=key)


def decode_steer(data: bytes, *, ticks: int, to_plant: bool, seal: Seal, key: str) -> Steer:
    """A sealed request or command of a run of ``ticks`` ticks (a step: 1..ticks ticks)."""
    doc = _json_object(_opened(data, seal=seal, key=key, limit=MAX_STEER_BYTES), limit=MAX_STEER_BYTES)
    if set(doc) != {"command", "ticks", "seq" if to_plant else "nonce"}:
        raise DecodeError("schema", "keys must be command, ticks and " + ("seq" if to_plant else "nonce"))
    command, n = doc["command"], doc["ticks"]
    if command not in STEER_COMMANDS:
        raise DecodeError("schema", "command must be " + ", ".join(STEER_COMMANDS))
    if not _is_int(n) or not (1 <= n <= ticks if command == "step" else n == 0):
        raise DecodeError("tick", f"ticks {n!r}: a step is 1..{ticks} ticks, pause and resume 0")
    if to_plant:
        if not _is_int(doc["seq"]) or not 1 <= doc["seq"] <= MAX_TICK:
            raise DecodeError("schema", "seq must be a positive integer")
        return Steer(command=command, ticks=n, seq=doc["seq"])
    if not _is_nonce(doc["nonce"]):
        raise DecodeError("schema", f"nonce must be {_NONCE_HEX} lower-case hex digits")
    return Steer(command=command, ticks=n, nonce=doc["nonce"])


def encode_steer_reply(reply: SteerReply, *, seal: Seal, key: str) -> bytes:
    return seal.seal(json.dumps({"ok": reply.ok, "message": reply.message, "state": reply.state, "tick": reply.tick,
                                 "nonce": reply.nonce}).encode(), key=key)


def decode_steer_reply(data: bytes, *, nonce: str, seal: Seal, key: str) -> SteerReply:
    """The orchestrator's sealed answer to the request that carried ``nonce``."""
    doc = _json_object(_opened(data, seal=seal, key=key, limit=MAX_STEER_BYTES), limit=MAX_STEER_BYTES)
    if set(doc) != {"ok", "message", "state", "tick", "nonce"}:
        raise DecodeError("schema", "keys must be ok, message, state, tick and nonce")
    if doc["nonce"] != nonce:
        raise DecodeError("replay", "the answer to another request")
    tick = doc["tick"]
    if not isinstance(doc["ok"], bool) or not isinstance(doc["message"], str) or doc["state"] not in STEER_STATES \
            or not (tick is None or _is_int(tick) and 0 <= tick <= MAX_TICK):
        raise DecodeError("schema", "ok a boolean, message a string, state " + ", ".join(STEER_STATES)
                          + ", tick an integer or null")
    return SteerReply(ok=doc["ok"], message=doc["message"], state=doc["state"], tick=tick, nonce=nonce)
