"""Counting rejected messages per reason, logged at most once per second per reason."""

from __future__ import annotations

import logging
import time
from collections import Counter

from swarmcore.codec import DecodeError


class RejectCounter:
    def __init__(self, log: logging.Logger, *, where: str, interval_s: float = 1.0) -> None:
        self.log, self.where, self.interval_s = log, where, interval_s
        self.counts: Counter[str] = Counter()
        self._last_logged: dict[str, float] = {}

    def count(self, reason: str) -> None:
        self.counts[reason] += 1
        now = time.monotonic()
        if now - self._last_logged.get(reason, -1e9) >= self.interval_s:
            self._last_logged[reason] = now
            self.log.warning("%s: rejected message (%s), %d so far", self.where, reason, self.counts[reason])

    def decoded(self, decoder, data: bytes, **expected):
        """``decoder(data, **expected)``, or None after counting the reason it was rejected."""
        try:
            return decoder(data, **expected)
        except DecodeError as exc:
            self.count(exc.reason)
            return None

    def flush(self) -> None:
        if self.counts:
            self.log.info("%s: rejected messages by reason: %s", self.where, dict(self.counts))
