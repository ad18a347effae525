"""The run's secret, and control-plane messages sealed with it: a sequence number and an HMAC tag.

Every control-plane message (progress, hold, nudge, go, events, the event log, the summary, the
recorder's report, the specs) goes out as ``payload | sequence u64 | tag 16 bytes``. The tag is
HMAC-SHA256, truncated to 128 bits, keyed with the run's secret, over the Zenoh key the message
is put on, the sequence number and the payload: a peer without the secret can neither make a
message nor alter one it saw, nor move a seen message to another key (a hold and a nudge are
both one tick). The sequence number stops a replay: it is the sender's nanosecond clock at the
send (and always above the sender's previous one), so a restarted process starts above everything
its predecessor sent; each receiver takes a sequence number once per key, and none more than
REPLAY_WINDOW_NS below the newest it took on that key (messages a few threads of one sender, or
two senders of one key, put out of order still pass). See docs/security.md.

The secret is 32 bytes from ``os.urandom``, made by the orchestrator for one run and handed to
its children in their environment (``SWARM_RUN_SECRET``, hex), never on a command line; a
process started by hand reads it from the run directory's ``run.key`` (``--secret-file``).

Data-plane messages (states, coupled values, controls, frames) are not sealed: their hot path
stays as it was (their run tag is in :mod:`swarmcore.codec`).
"""

from __future__ import annotations

import hmac
import os
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from swarmcore.codec import DecodeError
from swarmcore.errors import ConfigError

SECRET_ENV = "SWARM_RUN_SECRET"  # hex of the run's secret, in a child's environment
SECRET_FILE = "run.key"  # the same, in the run directory (0600), for processes started by hand
SECRET_BYTES = 32
TAG_BYTES = 16
TRAILER = struct.Struct("<Q16s")  # sequence number, tag
REPLAY_WINDOW_NS = 10 * 10**9  # [ns] how far below a key's newest sequence number one may still arrive (out of order)


@dataclass(frozen=True, slots=True)
class RunSecret:
    """The run's 32-byte secret (never printed: its repr shows nothing of it)."""

    key: bytes = field(repr=False)

    @staticmethod
    def generate() -> RunSecret:
        return RunSecret(os.urandom(SECRET_BYTES))

    def to_hex(self) -> str:
        return self.key.hex()

    @staticmethod
    def from_hex(text: str, *, source: str) -> RunSecret:
        """From its hex form; a one-line ConfigError naming ``source`` unless it is 64 hex digits."""
        try:
            key = bytes.fromhex(text.strip())
        except ValueError:
            key = b""
        if len(key) != SECRET_BYTES:
            raise ConfigError(f"{source}: the run secret must be {2 * SECRET_BYTES} hex digits")
        return RunSecret(key)

    def write(self, path: Path) -> None:
        """``path`` (new, mode 0600 from its creation) holding the hex form; OSError if it cannot."""
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(self.to_hex() + "\n")


def secret_from(*, secret_file: Path | None, environ: dict[str, str]) -> RunSecret:
    """The run's secret: from ``secret_file`` if given, else from ``environ[SECRET_ENV]``."""
    if secret_file is not None:
        try:
            text = secret_file.read_text(encoding="ascii")
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"--secret-file {secret_file}: cannot read it "
                              f"({getattr(exc, 'strerror', None) or exc})") from None
        return RunSecret.from_hex(text, source=f"--secret-file {secret_file}")
    if SECRET_ENV not in environ:
        raise ConfigError(f"no run secret: the orchestrator passes it in {SECRET_ENV}; a process started by "
                          f"hand needs --secret-file RUN/{SECRET_FILE}")
    return RunSecret.from_hex(environ[SECRET_ENV], source=SECRET_ENV)


class _Window:
    """The sequence numbers one key has taken: the newest, and those within the window below it
    (pruned when the set has doubled since the last prune: amortized constant time per message)."""

    __slots__ = ("newest", "taken", "prune_at")

    def __init__(self) -> None:
        self.newest = -1
        self.taken: set[int] = set()
        self.prune_at = 1024

    def take(self, sequence: int) -> bool:
        if sequence <= self.newest - REPLAY_WINDOW_NS or sequence in self.taken:
            return False
        self.taken.add(sequence)
        if sequence > self.newest:
            self.newest = sequence
            if len(self.taken) > self.prune_at:
                floor = sequence - REPLAY_WINDOW_NS
                self.taken = {s for s in self.taken if s > floor}
                self.prune_at = max(1024, 2 * len(self.taken))
        return True


class Seal:
    """One process's sealing: it seals what it sends, and opens (checks) what it receives.

    Thread-safe: Zenoh callbacks of several subscribers may open at once.
    """

    def __init__(self, secret: RunSecret, *, first_sequence: int | None = None) -> None:
        """``first_sequence``: count up from there instead of following the clock (tests)."""
        self._key = secret.key
        self._clock = first_sequence is None
        self._last = -1 if first_sequence is None else first_sequence - 1
        self._windows: dict[str, _Window] = {}
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()

    def _next_sequence(self) -> int:
        with self._send_lock:
            self._last = max(time.time_ns(), self._last + 1) if self._clock else self._last + 1
            return self._last

    def _tag(self, key: str, sequence: int, payload: bytes) -> bytes:
        message = b"".join((key.encode("utf-8"), b"\x00", sequence.to_bytes(8, "little"), payload))
        return hmac.digest(self._key, message, "sha256")[:TAG_BYTES]

    def seal(self, payload: bytes, *, key: str) -> bytes:
        """``payload`` as it goes out on ``key``: followed by the next sequence number and the tag."""
        sequence = self._next_sequence()
        return payload + TRAILER.pack(sequence, self._tag(key, sequence, payload))

    def open(self, data: bytes, *, key: str) -> bytes:
        """The payload of a message that arrived on ``key``; DecodeError ``tag`` (no or a wrong tag:
        made or altered without the secret) or ``replay`` (a sequence number this key took before)."""
        if len(data) < TRAILER.size:
            raise DecodeError("tag", f"{len(data)} bytes: too short to be sealed")
        payload, (sequence, tag) = data[:-TRAILER.size], TRAILER.unpack_from(data, len(data) - TRAILER.size)
        if not hmac.compare_digest(tag, self._tag(key, sequence, payload)):
            raise DecodeError("tag", "not sealed with this run's secret")
        with self._lock:
            window = self._windows.get(key)
            if window is None:
                window = self._windows[key] = _Window()
            if not window.take(sequence):
                raise DecodeError("replay", f"sequence number {sequence} on {key} was seen before")
        return payload
