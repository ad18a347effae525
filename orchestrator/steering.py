"""Steering a running swarm: ``swarm ctl RUN pause|resume|step N`` at the orchestrator's end.

A request arrives as a query on ``ctl``, sealed with the run's secret (swarmcore.seal, like every
control-plane message); the orchestrator checks it against the run's state, tells the plant (a
sealed command on ``steer``), waits until the plant says what it did (its ``paused`` /
``resumed`` events, which carry the command's number) and answers with a sealed reply carrying
the request's nonce. Anything unsealed, replayed or malformed gets no answer and is counted in
``rejected_messages``. The terminal running ``swarm run`` steers through :meth:`Steering.command`
too (orchestrator/terminal.py).

``swarm ctl`` finds the run through ``RUN/ctl.json`` (the endpoint and the run id) and seals with
``RUN/run.key`` (0600: the run's owner only).
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from swarmcore.atomic import write_text_atomic
from swarmcore.codec import Steer, SteerReply, decode_steer, encode_steer, encode_steer_reply
from swarmcore.errors import ConfigError
from swarmcore.keys import Keys
from swarmcore.rejects import RejectCounter
from swarmcore.seal import Seal

log = logging.getLogger(__name__)
CTL_FILE = "ctl.json"  # in the run directory while the run lasts


def write_ctl_file(path: Path, *, run_id: str, connect: str, secure: bool) -> None:
    """Where ``swarm ctl`` reaches this run: the orchestrator's endpoint and the run id (no secret)."""
    write_text_atomic(path, json.dumps({"run_id": run_id, "connect": connect, "secure": secure}) + "\n")


@dataclass(frozen=True, slots=True)
class CtlFile:
    """RUN/ctl.json, read back by ``swarm ctl``."""

    run_id: str
    connect: str
    secure: bool = False

    @staticmethod
    def read(run_dir: Path) -> CtlFile:
        path = run_dir / CTL_FILE
        if not run_dir.is_dir():
            raise ConfigError(f"{run_dir}: not a directory (give the run directory `swarm run` printed)")
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            return CtlFile(run_id=str(doc["run_id"]), connect=str(doc["connect"]), secure=bool(doc["secure"]))
        except FileNotFoundError:
            done = (run_dir / "summary.json").exists()
            raise ConfigError(f"{run_dir}: " + ("the run has ended (summary.json is written)" if done else
                              f"no {CTL_FILE}: not the directory of a running `swarm run`")) from None
        except (ValueError, KeyError, TypeError, OSError):
            raise ConfigError(f"{path}: not a swarm ctl file") from None


@dataclass
class Steering:
    """The run's steering state and its ``ctl`` queryable's handler thread.

    ``put(key, payload)`` sends a sealed command to the plant; ``record`` adds an event to the run's log.
    """

    seal: Seal
    keys: Keys
    ticks: int  # K
    dt: float  # [s]
    confirm_s: float  # [s] longest wait for the plant to say it did what it was told
    rejects: RejectCounter
    put: Callable[[str, bytes], object]
    record: Callable[..., None]
    realtime: bool = False
    state: str = "starting"  # starting (before tick 0), running, paused, ended
    tick: int | None = None  # the held tick while paused; the last tick once ended
    seq: int = 0  # the last command sent to the plant
    heard: dict[int, tuple[str, int]] = field(default_factory=dict)  # command -> the plant's (kind, tick)
    changed: threading.Condition = field(default_factory=threading.Condition)
    inbox: queue.SimpleQueue = field(default_factory=queue.SimpleQueue)
    thread: threading.Thread | None = None

    # ------------------------------------------------------------ Zenoh callbacks (no waiting here)

    def on_query(self, query) -> None:
        self.inbox.put(query)  # answered by the handler thread: an answer waits for the plant

    def on_plant_event(self, event: dict) -> None:
        kind, command, tick = event.get("kind"), event.get("command"), event.get("tick")
        if kind not in ("paused", "resumed", "stepping") or not isinstance(command, int) or not isinstance(tick, int):
            return
        with self.changed:
            if kind == "paused":
                self.state, self.tick = "paused", tick
            elif kind == "resumed":
                self.state, self.tick = "running", None
            if kind != "stepping":
                self.heard[command] = (kind, tick)
            self.changed.notify_all()

    def started(self) -> None:
        """Tick 0 is out: the plant listens (it subscribed before it released tick 0)."""
        with self.changed:
            if self.state == "starting":
                self.state = "running"

    def ended(self, tick: int) -> None:
        """The plant is past its last tick (or the run is stopping): nothing to steer any more."""
        with self.changed:
            self.state, self.tick = "ended", tick
            self.changed.notify_all()

    # ------------------------------------------------------------ the handler thread

    def start(self) -> None:
        self.thread = threading.Thread(target=self._serve, name="steering", daemon=True)
        self.thread.start()

    def close(self) -> None:
        """No more answers (pending requests are dropped unanswered); returns once the thread is gone."""
        self.ended(self.tick if self.tick is not None else self.ticks)
        self.inbox.put(None)
        if self.thread is not None:
            self.thread.join(timeout=self.confirm_s + 1.0)

    def _serve(self) -> None:
        while (query := self.inbox.get()) is not None:
            try:
                self._answer(query)
            finally:
                query.drop()

    def _answer(self, query) -> None:
        payload = query.payload
        steer = self.rejects.decoded(decode_steer, payload.to_bytes() if payload is not None else b"", what="ctl",
                                     sender="ctl", ticks=self.ticks, to_plant=False, seal=self.seal,
                                     key=self.keys.ctl())
        if steer is None:
            return  # unsealed, replayed or malformed: no answer at all
        ok, message = self.command(steer.command, ticks=steer.ticks, by="swarm ctl")
        with self.changed:
            state, tick = self.state, self.tick
        query.reply(query.key_expr, encode_steer_reply(
            SteerReply(ok=ok, message=message, state=state, tick=tick, nonce=steer.nonce), seal=self.seal,
            key=self.keys.ctl()))

    # ------------------------------------------------------------ commands (ctl and the terminal)

    def command(self, command: str, *, ticks: int = 0, by: str) -> tuple[bool, str]:
        """Carry out pause, resume or step ``ticks``; (done, one line saying what happened)."""
        with self.changed:
            refusal = self._refusal(command)
            if refusal is not None:
                return refusal
            self.seq += 1
            seq = self.seq
        self.record("steer", command=command, **({"ticks": ticks} if command == "step" else {}), by=by)
        key = self.keys.steer()
        self.put(key, encode_steer(Steer(command=command, ticks=ticks, seq=seq), to_plant=True, seal=self.seal, key=key))
        deadline = time.monotonic() + self.confirm_s + (ticks * self.dt if command == "step" else 0.0)
        with self.changed:
            self.changed.wait_for(lambda: seq in self.heard or self.state == "ended",
                                  timeout=max(0.0, deadline - time.monotonic()))
            heard, state, tick = self.heard.get(seq), self.state, self.tick
        if heard is None:
            if state == "ended":
                return True, f"the run ended at tick {tick} (t = {tick * self.dt:.3f} s)"
            return False, f"the plant did not confirm the {command} within {self.confirm_s:g} s"
        kind, at = heard
        return True, f"{kind} at tick {at} (t = {at * self.dt:.3f} s)"

    def _refusal(self, command: str) -> tuple[bool, str] | None:
        """Why ``command`` is not sent now (``changed`` held), or None."""
        if self.realtime:
            return False, 'a realtime run (clock = "realtime") steps on the wall clock: it cannot be paused'
        if self.state == "ended":
            return False, f"the run has ended (tick {self.tick})"
        if self.state == "starting":
            return False, "the run has not started yet (tick 0 is not out); try again in a moment"
        if command == "pause" and self.state == "paused":
            return True, f"already paused at tick {self.tick} (t = {self.tick * self.dt:.3f} s)"
        if command == "resume" and self.state == "running":
            return True, "not paused: running"
        if command == "step" and self.state != "paused":
            return False, "not paused: pause first (swarm ctl RUN pause), then step"
        return None
