"""Agent process shell: Zenoh I/O around :class:`agents.core.AgentCore`."""

from __future__ import annotations

import logging
import threading

import numpy as np

from agents.core import AgentCore
from swarmcore.codec import DecodeError, Kind, decode, encode, run_tag
from swarmcore.keys import Keys, ring_neighbours
from swarmcore.liveliness import Presence
from swarmcore.process import fetch_spec
from swarmcore.rejects import RejectCounter
from swarmcore.simulation import controller_references, formation_references
from swarmcore.specs import AgentSpec
from swarmcore.transport import Transport, direct, zenoh_config

log = logging.getLogger(__name__)


def run_agent(*, index: int, run: str, transport: Transport, stop: threading.Event,
              spec_timeout_s: float = 30.0) -> int:
    """Serve robot ``index`` until the run ends or ``stop`` is set; returns an exit status."""
    import zenoh

    keys, tag = Keys(run), run_tag(run)
    done = threading.Event()
    lost_supervisor = threading.Event()

    def on_presence(member, up):
        if member == ("orchestrator", None) and not up:
            lost_supervisor.set()
            stop.set()

    presence = Presence(keys, on_presence)
    with zenoh.open(zenoh_config(transport)) as session:
        watcher = presence.subscribe(session)
        spec = fetch_spec(session, key=keys.config("agent", index), presence=presence,
                          parse=AgentSpec.from_json, timeout_s=spec_timeout_s, stop=stop)
        scenario = spec.model()
        n = scenario.swarm.robots
        prev, nxt = ring_neighbours(index, n)
        reference = controller_references(scenario, formation_references(scenario, index=np.array([index])))
        core = AgentCore(index=index, prev=prev, next=nxt, reference=reference,
                         gains=scenario.gains(), dt=scenario.swarm.dt)
        rejects = RejectCounter(log, where=f"agent {index}")
        lock = threading.Lock()
        coupled_pub = session.declare_publisher(keys.coupled(index), congestion_control=zenoh.CongestionControl.BLOCK,
                                                express=True)
        control_pub = session.declare_publisher(keys.control(index), congestion_control=zenoh.CongestionControl.BLOCK,
                                                express=True)

        def on_state(sample) -> None:
            try:
                msg = decode(sample.payload.to_bytes(), kind=Kind.STATE, index=index, tag=tag)
            except DecodeError as exc:
                rejects.count(exc.reason)
                return
            if msg.tick >= core.ticks:
                done.set()
                return
            with lock:
                coupled = core.on_state(msg)
                if coupled is not None:
                    coupled_pub.put(encode(coupled, tag=tag))
                    control = core.try_control()
                    if control is not None:
                        control_pub.put(encode(control, tag=tag))

        def on_coupled(sample, j: int) -> None:
            try:
                msg = decode(sample.payload.to_bytes(), kind=Kind.COUPLED, index=j, tag=tag)
            except DecodeError as exc:
                rejects.count(exc.reason)
                return
            with lock:
                core.on_coupled(msg)
                control = core.try_control()
                if control is not None:
                    control_pub.put(encode(control, tag=tag))

        subs = [session.declare_subscriber(keys.state(index), direct(on_state))]
        for j in {prev, nxt}:
            subs.append(session.declare_subscriber(keys.coupled(j), direct(lambda s, j=j: on_coupled(s, j))))
        alive = session.liveliness().declare_token(keys.alive("agent", index))
        # Ready once the plant and both neighbours are alive: their subscribers were declared
        # before their tokens, so our first puts to them cannot be lost.
        needed = {("plant", None), ("agent", prev), ("agent", nxt)}
        missing = presence.wait_for(needed, timeout=spec_timeout_s, stop=stop)
        ready = None
        if not missing and not stop.is_set():
            ready = session.liveliness().declare_token(keys.ready(index))
            log.info("agent %d ready (neighbours %d and %d)", index, prev, nxt)
            while not (done.is_set() or stop.is_set()):
                done.wait(0.1)
        elif missing:
            log.error("agent %d: never saw %s", index, sorted(m for m in missing))
        for handle in [ready, alive, *subs, coupled_pub, control_pub, watcher]:
            if handle is not None:
                handle.undeclare()
    rejects.flush()
    if lost_supervisor.is_set():
        log.warning("agent %d: the orchestrator is gone; stopping", index)
        return 1
    return 0 if done.is_set() else (0 if stop.is_set() else 1)
