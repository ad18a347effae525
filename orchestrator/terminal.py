"""Steering from the terminal running ``swarm run``: space pauses and resumes, ``s`` steps one tick.

Only when the run is interactive: stdin and stderr are a terminal and ``swarm run`` is in its
foreground (a run in the background, piped, or under a test never touches the terminal). The
terminal goes into cbreak mode (keys arrive one at a time, unechoed; Ctrl-C still interrupts)
and is restored when the run ends.
"""

from __future__ import annotations

import logging
import os
import select
import sys
import threading

from orchestrator.steering import Steering

log = logging.getLogger(__name__)
POLL_S = 0.1  # [s] how often the key thread looks at ``closing`` while no key comes


class TerminalKeys:
    """Keys in the terminal, turned into :meth:`Steering.command` calls (from a thread of their own)."""

    def __init__(self, *, steering: Steering) -> None:
        self.steering = steering
        self.closing = threading.Event()
        self.saved = None  # the terminal's attributes before cbreak
        self.fd = -1
        self.thread: threading.Thread | None = None

    @staticmethod
    def interactive() -> bool:
        try:
            fd = sys.stdin.fileno()
            return os.isatty(fd) and sys.stderr.isatty() and os.tcgetpgrp(fd) == os.getpgrp()
        except (OSError, ValueError, AttributeError):  # no stdin, a closed one, or not a real file
            return False

    def start(self) -> bool:
        """Listen for keys if the run is interactive; True if it does."""
        if not self.interactive():
            return False
        import termios
        import tty

        self.fd = sys.stdin.fileno()
        self.saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)  # ISIG stays on: Ctrl-C is still SIGINT
        self.thread = threading.Thread(target=self._listen, name="terminal-keys", daemon=True)
        self.thread.start()
        log.info("keys: space pauses and resumes, s steps one tick (or: swarm ctl RUN pause|resume|step N)")
        return True

    def close(self) -> None:
        """Stop listening and give the terminal back as it was."""
        self.closing.set()
        if self.thread is not None:
            self.thread.join(timeout=2 * POLL_S + self.steering.confirm_s)
        if self.saved is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)
            self.saved = None

    def _listen(self) -> None:
        while not self.closing.is_set():
            ready, _, _ = select.select([self.fd], [], [], POLL_S)  # a bounded wait, to see ``closing``
            if not ready:
                continue
            key = os.read(self.fd, 1)
            if not key:
                return  # end of input
            command = {b" ": "toggle", b"p": "toggle", b"s": "step"}.get(key.lower())
            if command is None:
                continue
            if command == "toggle":
                command = "resume" if self.steering.state == "paused" else "pause"
            ok, message = self.steering.command(command, ticks=1 if command == "step" else 0, by="terminal")
            (log.info if ok else log.warning)("%s", message)
