"""Progress of a run: a bar on a terminal, plain log lines otherwise."""

from __future__ import annotations

import logging
import sys
import time
from typing import TextIO

log = logging.getLogger(__name__)


class ProgressView:
    def __init__(self, *, ticks: int, dt: float, stream: TextIO = sys.stderr, tty: bool | None = None,
                 enabled: bool = True) -> None:
        self.ticks, self.dt, self.stream, self.enabled = ticks, dt, stream, enabled
        self.tty = stream.isatty() if tty is None else tty
        self.start: float | None = None
        self.tick = 0
        self._last_decile = -1

    def update(self, tick: int) -> None:
        now = time.monotonic()
        if self.start is None:
            self.start = now
        self.tick = tick
        if not self.enabled:
            return
        elapsed = now - self.start
        rate = tick / elapsed if elapsed > 0 and tick > 0 else 0.0  # [ticks/s]
        rtf = rate * self.dt
        eta = f"{(self.ticks - tick) / rate:.1f}s" if rate > 0 else "--"
        frac = tick / self.ticks if self.ticks else 1.0
        text = (f"tick {tick}/{self.ticks}  t={tick * self.dt:.2f}s  {rate:.0f} ticks/s  "
                f"RTF {rtf:.2f}x  ETA {eta}")
        if self.tty:
            width = 24
            filled = int(frac * width)
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {text}   ")
            self.stream.flush()
        elif (decile := int(frac * 10)) > self._last_decile:
            self._last_decile = decile
            log.info("%3d%% %s", decile * 10, text)

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
