"""Plant process shell: Zenoh I/O around :class:`plant.core.PlantCore`."""

from __future__ import annotations

import logging
import struct
import threading
import time
from pathlib import Path

import numpy as np

from plant.core import PlantCore
from swarmcore.codec import DecodeError, Kind, decode, encode, encode_frame, run_tag
from swarmcore.errors import RunError
from swarmcore.keys import Keys
from swarmcore.liveliness import Presence
from swarmcore.process import fetch_spec
from swarmcore.rejects import RejectCounter
from swarmcore.specs import PlantSpec
from swarmcore.transport import Transport, direct, zenoh_config

log = logging.getLogger(__name__)
PROGRESS = struct.Struct("<Id")  # tick, wall time of that tick [s since epoch]
TRACE_FILE = "trace.npz"


def run_plant(*, run: str, transport: Transport, stop: threading.Event, out: Path,
              spec_timeout_s: float = 30.0, progress_period_s: float = 0.2) -> int:
    """Integrate the swarm in lock-step until tick K (or ``stop``); writes ``out/trace.npz``."""
    import zenoh

    keys, tag = Keys(run), run_tag(run)
    finished = threading.Event()
    failure: list[str] = []
    presence = Presence(keys)
    ready = Presence.ready_agents(keys)
    with zenoh.open(zenoh_config(transport)) as session:
        watchers = [presence.subscribe(session), ready.subscribe(session)]
        spec = fetch_spec(session, key=keys.config("plant"), presence=presence, parse=PlantSpec.from_json,
                          timeout_s=spec_timeout_s, stop=stop)
        core = PlantCore(spec)
        n, K = core.robots, core.ticks
        tick_wall = np.full(K + 1, np.nan)  # wall time at which each tick's states went out
        rejects = RejectCounter(log, where="plant")
        lock = threading.Lock()
        block = zenoh.CongestionControl.BLOCK
        state_pubs = [session.declare_publisher(keys.state(i), congestion_control=block, express=True)
                      for i in range(1, n + 1)]
        progress_pub = session.declare_publisher(keys.progress())
        frame_pub = session.declare_publisher(keys.frame(), congestion_control=block) if spec.record else None

        def publish_states() -> None:
            tick_wall[core.tick] = time.time()
            for pub, msg in zip(state_pubs, core.states()):
                pub.put(encode(msg, tag=tag))
            if core.done:
                finished.set()

        def on_control(sample) -> None:
            i = keys.robot_index(str(sample.key_expr))
            if i is None or not 1 <= i <= n:
                rejects.count("key")
                return
            try:
                msg = decode(sample.payload.to_bytes(), kind=Kind.CONTROL, index=i, tag=tag)
            except DecodeError as exc:
                rejects.count(exc.reason)
                return
            with lock:
                if core.on_control(msg):
                    if frame_pub is not None:
                        frame_pub.put(encode_frame(core.frame(), tag=tag))
                    core.step()
                    publish_states()
                    if core.done and frame_pub is not None:
                        frame_pub.put(encode_frame(core.frame(), tag=tag))

        sub = session.declare_subscriber(keys.all_controls(), direct(on_control))
        alive = session.liveliness().declare_token(keys.alive("plant"))
        everyone = {("agent", i) for i in range(1, n + 1)}
        missing = ready.wait_for(everyone, timeout=spec_timeout_s, stop=stop)
        if missing and not stop.is_set():
            failure.append(f"agents never became ready: {sorted(i for _, i in missing)}")
        if spec.record and not failure and presence.wait_for({("recorder", None)}, timeout=spec_timeout_s, stop=stop):
            failure.append("the recorder never joined")
        if not failure and not stop.is_set():
            log.info("plant: all %d agents ready; tick 0", n)
            with lock:
                publish_states()
            last_tick, last_change, last_progress = -1, time.monotonic(), 0.0
            while not (finished.is_set() or stop.is_set()):
                finished.wait(0.02)
                now = time.monotonic()
                with lock:
                    tick, waiting_for = core.tick, core.missing()
                if tick != last_tick:
                    last_tick, last_change = tick, now
                elif now - last_change > spec.tick_deadline_s:
                    failure.append(f"tick {tick}: no control from robots {waiting_for} within "
                                   f"{spec.tick_deadline_s:g} s")
                    break
                if now - last_progress >= progress_period_s:
                    progress_pub.put(PROGRESS.pack(tick, time.time()))
                    last_progress = now
            progress_pub.put(PROGRESS.pack(core.tick, time.time()))
        for handle in [alive, sub, progress_pub, *state_pubs, *watchers, *([frame_pub] if frame_pub else [])]:
            handle.undeclare()
    with lock:
        write_trace(out / TRACE_FILE, core=core, tick_wall=tick_wall, rejects=dict(rejects.counts))
    rejects.flush()
    if failure:
        raise RunError(f"plant: {failure[0]}")
    return 0 if finished.is_set() else 1


def write_trace(path: Path, *, core: PlantCore, tick_wall: np.ndarray, rejects: dict[str, int]) -> None:
    """States up to the last completed tick, controls, and per-tick wall times (atomic write)."""
    k = core.tick
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, q=core.q[: k + 1], v=core.v[: k + 1], tau=core.tau[:k], tick_wall=tick_wall[: k + 1],
             ticks=np.array(core.ticks), rejected=np.array(sum(rejects.values())))
    tmp.replace(path)
