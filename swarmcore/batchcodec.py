"""The plant's side of the wire codec, vectorised with numpy: every robot's state of a tick, and frames.

:class:`StateBatch` writes the same bytes as :func:`swarmcore.codec.encode` of
each robot's :class:`~swarmcore.codec.StateMsg`, for all robots in one numpy
pass (the plant sends n states per tick, on the critical path of the barrier).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmcore.codec import HEADER, MAGIC, VERSION, DecodeError, Kind, check_header

#: The wire layout of a state message (swarmcore.codec), as a numpy record.
STATE_RECORD = np.dtype([("magic", "S2"), ("version", "u1"), ("kind", "u1"), ("index", "<u2"), ("tag", "<u4"),
                         ("tick", "<u4"), ("reserved", "<u2"), ("q", "<f8", (2,)), ("v", "<f8", (2,)),
                         ("prev", "<u2"), ("next", "<u2"), ("flags", "u1"), ("pad", "V3")])


class StateBatch:
    """The state messages of a fixed set of robots with fixed ring links, one tick after another."""

    def __init__(self, *, ring: dict[int, tuple[int, int, int]], tag: int) -> None:
        """``ring``: robot index -> (prev, next, flags) of this tick's state messages."""
        self.ring = ring  # kept: the plant reuses this batch while its ring is the same object
        self.index = list(ring)
        self.rows = np.array([i - 1 for i in self.index], dtype=np.intp)  # rows of q, v arrays of all robots
        self._records = np.zeros(len(ring), dtype=STATE_RECORD)
        r = self._records
        r["magic"], r["version"], r["kind"], r["tag"] = MAGIC, VERSION, Kind.STATE, tag
        r["index"] = self.index
        links = np.array(list(ring.values()), dtype=np.int64).reshape(-1, 3)
        r["prev"], r["next"], r["flags"] = links[:, 0], links[:, 1], links[:, 2]

    def encode(self, *, tick: int, q: np.ndarray, v: np.ndarray) -> list[bytes]:
        """Each robot's state message at ``tick``; ``q``, ``v`` [m, m/s]: shape (robots of the run, 2)."""
        r = self._records
        r["tick"] = tick
        r["q"], r["v"] = q[self.rows], v[self.rows]
        data, size = r.tobytes(), STATE_RECORD.itemsize
        return [data[j: j + size] for j in range(0, len(data), size)]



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
    return HEADER.size + robots + robots * 2 * len(FRAME_FIELDS) * 8


def encode_frame(frame: Frame, *, tag: int) -> bytes:
    n = frame.q.shape[0]
    body = np.stack([np.asarray(getattr(frame, f), dtype="<f8") for f in FRAME_FIELDS])  # (5, n, 2)
    return (HEADER.pack(MAGIC, VERSION, Kind.FRAME, n, tag, frame.tick, 0)
            + (np.asarray(frame.controlled, dtype=np.uint8) | (np.asarray(frame.alive, dtype=np.uint8) << 1)).tobytes()
            + body.tobytes())


def decode_frame(data: bytes, *, robots: int, tag: int) -> Frame:
    """Decode and validate a frame of a run with ``robots`` robots; raises :class:`DecodeError`."""
    n, tick = check_header(data, size=frame_size(robots), kind=Kind.FRAME, tag=tag)
    if n != robots:
        raise DecodeError("kind", f"frame of {n} robots, expected {robots}")
    offset = HEADER.size
    status = np.frombuffer(data, dtype=np.uint8, count=robots, offset=offset)
    controlled, alive = (status & 1).astype(bool), (status & 2).astype(bool)
    body = np.frombuffer(data, dtype="<f8", offset=offset + robots).reshape(len(FRAME_FIELDS), robots, 2)
    if not np.isfinite(body).all():
        raise DecodeError("nonfinite")
    return Frame(tick, controlled, alive, *(body[j].astype(float) for j in range(len(FRAME_FIELDS))))
