"""Counting rejected messages per reason (and per kind and sender), logged at most once per second per reason."""

from __future__ import annotations

import logging
import time
from collections import Counter

from swarmcore.codec import DecodeError


class RejectCounter:
    def __init__(self, log: logging.Logger, *, where: str, interval_s: float = 1.0) -> None:
        self.log, self.where, self.interval_s = log, where, interval_s
        self.counts: Counter[str] = Counter()  # per reason
        self.by_kind: Counter[str] = Counter()  # per message kind ("event", "hold", ...), where told
        self.by_sender: Counter[str] = Counter()  # per sender (its key, e.g. "event/agent/3"), where told
        self._last_logged: dict[str, float] = {}

    def count(self, reason: str, *, what: str = "", sender: str = "") -> None:
        self.counts[reason] += 1
        if what:
            self.by_kind[what] += 1
        if sender:
            self.by_sender[sender] += 1
        now = time.monotonic()
        if now - self._last_logged.get(reason, -1e9) >= self.interval_s:
            self._last_logged[reason] = now
            self.log.warning("%s: rejected message (%s), %d so far", self.where, reason, self.counts[reason])

    def decoded(self, decoder, data: bytes, *, what: str = "", sender: str = "", **expected):
        """``decoder(data, **expected)``, or None after counting the reason it was rejected
        (and the message kind ``what`` and ``sender``, if given)."""
        try:
            return decoder(data, **expected)
        except DecodeError as exc:
            self.count(exc.reason, what=what, sender=sender)
            return None

    def flush(self) -> None:
        if self.counts:
            self.log.info("%s: rejected messages by reason: %s", self.where, dict(self.counts))


class RateLimit:
    """A token bucket per sender: ``rate_per_s`` messages a second on average, bursts of ``burst``.

    Thread-safe enough for Zenoh callbacks of one subscriber (one callback thread per subscriber).
    """

    def __init__(self, *, rate_per_s: float, burst: int) -> None:
        self.rate_per_s, self.burst = rate_per_s, burst
        self._tokens: dict[str, float] = {}
        self._stamp: dict[str, float] = {}

    def allow(self, sender: str, *, now: float | None = None) -> bool:
        """Take one token of ``sender``'s bucket; False (send nothing) if it is empty."""
        now = time.monotonic() if now is None else now
        tokens = min(self.burst, self._tokens.get(sender, self.burst)
                     + (now - self._stamp.get(sender, now)) * self.rate_per_s)
        self._stamp[sender] = now
        if tokens < 1.0:
            self._tokens[sender] = tokens
            return False
        self._tokens[sender] = tokens - 1.0
        return True
