"""The bare Zenoh barrier: the run's process layout exchanging empty messages in lock-step.

The same processes (one plant, n agents), the same links, the same Zenoh
settings and the same message pattern per tick as a real run (plant -> agent i
state; agent i -> its two neighbours coupled; agent i -> plant control, once
it has both neighbours'), but each message carries only its tick and the wall
time it was sent: no codec, no math, no recording. Its tick rate is the limit
of this transport on this machine; ``swarm bench`` reports the real protocol
as a fraction of it, and the per-hop latencies measured here.

    python -m experiments.bare plant --robots N --ticks K --run ID <transport flags>
    python -m experiments.bare agent --index I --robots N --run ID <transport flags>
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from orchestrator.children import ONE_BLAS_THREAD
from orchestrator.deploy.layout import Layout
from orchestrator.deploy.ports import reserve_ports
from swarmcore.keys import Keys, ring_neighbours
from swarmcore.liveliness import Presence
from swarmcore.transport import add_transport_args, direct, open_session, transport_from_args, use_lean_runtime

MSG = struct.Struct("<Id")  # tick, wall time it was sent [s since epoch]
END = 2**32 - 1  # the tick that ends the run


def run_bare(*, robots: int, ticks: int, work: Path, timeout_s: float = 120.0) -> dict:
    """Launch the bare layout, run ``ticks`` ticks; ticks/s and per-hop latencies [ms]."""
    import secrets

    run_id = "bare-" + secrets.token_hex(3)
    common = ["--robots", str(robots), "--run", run_id]
    work.mkdir(parents=True, exist_ok=True)
    env = {**ONE_BLAS_THREAD, **os.environ}
    logs = [open(work / f"bare-{k}.log", "wb") for k in range(robots + 1)]  # noqa: SIM115 (closed below)
    reserved = reserve_ports(robots + 5)  # held until the processes are gone
    layout = Layout.local(robots, ports=reserved.ports)
    procs = []
    try:
        for i in range(1, robots + 1):
            procs.append(subprocess.Popen([sys.executable, "-m", "experiments.bare", "agent", "--index", str(i),
                                           *common, *_without_hub(layout.agent_transport(i), layout).to_args()],
                                          stdout=logs[i], stderr=subprocess.STDOUT, env=env))
        plant = subprocess.Popen([sys.executable, "-m", "experiments.bare", "plant", "--ticks", str(ticks), *common,
                                  "--out", str(work / "bare.json"),
                                  *_without_hub(layout.plant_transport(), layout).to_args()],
                                 stdout=logs[0], stderr=subprocess.STDOUT, env=env)
        procs.append(plant)
        cpu = {}
        deadline = time.monotonic() + timeout_s
        for name, p in [("plant", plant), *((f"agent-{i}", procs[i - 1]) for i in range(1, robots + 1))]:
            while (waited := os.wait4(p.pid, os.WNOHANG))[0] == 0:
                if time.monotonic() > deadline:
                    raise RuntimeError("bare barrier: timed out")
                time.sleep(0.01)  # reaping children, not synchronizing with them
            p.returncode = os.waitstatus_to_exitcode(waited[1])
            cpu[name] = waited[2].ru_utime + waited[2].ru_stime
            if p.returncode != 0:
                raise RuntimeError(f"bare barrier {name} failed: {p.returncode}")
        result = json.loads((work / "bare.json").read_text())
        agents = [cpu[f"agent-{i}"] for i in range(1, robots + 1)]
        result["cpu_s"] = {"plant": round(cpu["plant"], 3), "agent_median": round(float(np.median(agents)), 3)}
        return result
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        for f in logs:
            f.close()
        reserved.close()


def _without_hub(transport, layout: Layout):
    """The run's links minus the orchestrator's (there is none here)."""
    return replace(transport, connect=tuple(e for e in transport.connect if e != layout.hub.endpoint))


def _percentiles(values: list[float]) -> dict:
    a = np.asarray(values) * 1e3
    return {"p50": round(float(np.percentile(a, 50)), 4), "p99": round(float(np.percentile(a, 99)), 4)}


def _agent(args, transport) -> int:
    i, n = args.index, args.robots
    keys = Keys(args.run)
    prev, nxt = ring_neighbours(i, n)
    both = {prev, nxt}
    lock = threading.Lock()
    heard: dict[int, set[int]] = {}  # tick -> neighbours heard
    mine: set[int] = set()  # ticks whose state arrived
    sent: set[int] = set()  # ticks whose control went out
    hops: dict[str, list[float]] = {"state": [], "coupled": []}
    done = threading.Event()
    now = time.time
    with open_session(transport) as session:
        coupled_pub = session.declare_publisher(keys.coupled(i), express=True)
        control_pub = session.declare_publisher(keys.control(i), express=True)

        def control_due(tick: int) -> bool:  # lock held
            if tick in mine and heard.get(tick, set()) >= both and tick not in sent:
                sent.add(tick)
                heard.pop(tick - 2, None)
                return True
            return False

        def on_state(sample) -> None:
            tick, at = MSG.unpack(sample.payload.to_bytes())
            if tick == END:
                done.set()
                return
            hops["state"].append(now() - at)
            coupled_pub.put(MSG.pack(tick, now()))
            with lock:
                mine.add(tick)
                due = control_due(tick)
            if due:
                control_pub.put(MSG.pack(tick, now()))

        def on_coupled(sample, j: int) -> None:
            tick, at = MSG.unpack(sample.payload.to_bytes())
            hops["coupled"].append(now() - at)
            with lock:
                heard.setdefault(tick, set()).add(j)
                due = control_due(tick)
            if due:
                control_pub.put(MSG.pack(tick, now()))

        subs = [session.declare_subscriber(keys.state(i), direct(on_state)),
                session.declare_subscriber(keys.coupled(prev), direct(lambda s: on_coupled(s, prev))),
                session.declare_subscriber(keys.coupled(nxt), direct(lambda s: on_coupled(s, nxt)))]
        presence = Presence(keys)
        watcher = presence.subscribe(session)
        alive = session.liveliness().declare_token(keys.alive("agent", i))
        presence.wait_for({("agent", prev), ("agent", nxt), ("plant", None)}, timeout=60)
        ready = session.liveliness().declare_token(keys.ready(i))
        done.wait(timeout=300)
        report = session.declare_publisher(keys.event(f"agent/{i}"))
        report.put(json.dumps(hops))
        for h in [*subs, watcher, alive, ready, coupled_pub, control_pub, report]:
            h.undeclare()
    return 0


def _plant(args, transport) -> int:
    n, K = args.robots, args.ticks
    keys = Keys(args.run)
    got: set[int] = set()
    lock = threading.Lock()
    finished = threading.Event()
    control_hops: list[float] = []
    agent_hops: dict[int, dict] = {}
    tick_wall: list[float] = []
    state = {"tick": 0}
    with open_session(transport) as session:
        pubs = {i: session.declare_publisher(keys.state(i), express=True) for i in range(1, n + 1)}

        def release(tick: int) -> None:
            tick_wall.append(time.time())
            for p in pubs.values():
                p.put(MSG.pack(tick, time.time()))

        def on_control(sample, i: int) -> None:
            tick, sent = MSG.unpack(sample.payload.to_bytes())
            control_hops.append(time.time() - sent)
            with lock:
                if tick != state["tick"]:
                    return
                got.add(i)
                complete = len(got) == n
                if complete:
                    got.clear()
                    state["tick"] += 1
            if complete:
                if state["tick"] >= K:
                    tick_wall.append(time.time())
                    finished.set()
                else:
                    release(state["tick"])

        def on_hops(sample) -> None:
            i = int(str(sample.key_expr).rsplit("/", 1)[1])
            agent_hops[i] = json.loads(sample.payload.to_bytes())

        subs = [session.declare_subscriber(keys.control(i), direct(lambda s, i=i: on_control(s, i)))
                for i in range(1, n + 1)]
        subs.append(session.declare_subscriber(keys.event("agent/*"), on_hops))
        ready = Presence.ready_agents(keys)
        watcher = ready.subscribe(session)
        alive = session.liveliness().declare_token(keys.alive("plant"))
        missing = ready.wait_for({("agent", i) for i in range(1, n + 1)}, timeout=60)
        if missing:
            print(f"agents never ready: {sorted(missing)}", file=sys.stderr)
            return 1
        release(0)
        if not finished.wait(timeout=300):
            print(f"stuck at tick {state['tick']}", file=sys.stderr)
            return 1
        for p in pubs.values():  # the end: agents report their hop times and leave
            p.put(MSG.pack(END, time.time()))
        deadline = time.monotonic() + 10
        while len(agent_hops) < n and time.monotonic() < deadline:
            time.sleep(0.01)  # collecting the agents' reports, not synchronizing a protocol step
        wall = tick_wall[-1] - tick_wall[0]
        states = [x for h in agent_hops.values() for x in h["state"]]
        coupled = [x for h in agent_hops.values() for x in h["coupled"]]
        Path(args.out).write_text(json.dumps({
            "robots": n, "ticks": K, "ticks_per_s": round(K / wall, 1),
            "hop_ms": {"state": _percentiles(states), "coupled": _percentiles(coupled),
                       "control": _percentiles(control_hops)}}))
        for h in [*subs, watcher, alive, *pubs.values()]:
            h.undeclare()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bare", description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=("plant", "agent"))
    parser.add_argument("--robots", type=int, required=True)
    parser.add_argument("--run", required=True)
    parser.add_argument("--index", type=int, default=0)
    parser.add_argument("--ticks", type=int, default=1000)
    parser.add_argument("--out", default="bare.json")
    add_transport_args(parser)
    args = parser.parse_args(argv)
    use_lean_runtime()
    transport = transport_from_args(args)
    return _plant(args, transport) if args.role == "plant" else _agent(args, transport)


if __name__ == "__main__":
    sys.exit(main())
