"""Multi-host runs: host files, and real network namespaces standing in for machines.

``pytest -k multihost`` selects every test here. The namespace tests need root
(CI runs as root); elsewhere they are skipped with the reason.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiments.reference import run_reference
from orchestrator import run
from orchestrator.deploy.hosts import parse_hosts
from orchestrator.deploy.layout import Layout
from orchestrator.deploy.ports import reserve_ports
from orchestrator.deploy.netns import NetnsLab, unavailable
from swarmcore.errors import ConfigError, RunError
from swarmcore.scenario import load_scenario
from swarmcore.simulation import simulate
from tests.conftest import ROOT, small_scenario_text

NO_NETNS = unavailable()
needs_netns = pytest.mark.skipif(NO_NETNS is not None, reason=f"multi-host namespace tests skipped: {NO_NETNS}")
networks = pytest.mark.heavy  # real network namespaces, made as root (docs/testing.md, "Heavy tests")


def hosts_doc(**extra_host) -> dict:
    return {"orchestrator": {"address": "127.0.0.1"},
            "host": [{"name": "a", "address": "127.0.0.1", "plant": True, "robots": "1-3"},
                     {"name": "b", "address": "127.0.0.1", "robots": [4, 5], **extra_host}]}


def test_multihost_host_file_places_processes():
    plan = parse_hosts(hosts_doc(base_port=8000))
    layout = Layout.from_hosts(plan, robots=5)
    assert [p.host for p in layout.agents] == ["a", "a", "a", "b", "b"]
    assert [p.port for p in layout.agents[3:]] == [8000, 8001]
    assert layout.plant.host == "a" and layout.recorder.host == "a"
    # a host cut off takes its block of ring neighbours: every agent pair has a direct link to rewire over
    assert all(len(layout.agent_transport(i).connect) == 2 + 5 - i for i in range(1, 6))
    assert layout.hub.endpoint == "tcp/127.0.0.1:7447"


@pytest.mark.parametrize(("doc", "message"), [
    ({"host": [{"name": "a", "address": "127.0.0.1", "plant": True}]}, "[orchestrator] address is missing"),
    (hosts_doc(address="10.0.0"), "must be an IP address"),
    (hosts_doc(robots="1-x"), "robots"),
    (hosts_doc(start="ssh"), 'must be one of "local", "netns", "manual"'),
    (hosts_doc(start="netns"), "needs netns"),
    (hosts_doc(plant=True), "exactly one host runs the plant"),
    (hosts_doc(colour="red"), "unknown key 'colour'"),
    (hosts_doc(robots=[3, 4, 5]), "robot 3 is on both"),
    ({**hosts_doc(), "extra": {}}, "unknown table [extra]"),
])
def test_multihost_bad_host_file(doc, message):
    with pytest.raises(ConfigError) as err:
        plan = parse_hosts(doc, source="hosts.toml")
        plan.check_robots(5)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_multihost_missing_robots_are_named(tmp_path):
    """Robots placed on a host started by hand that never joins: the run ends naming them."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=4, duration=0.1))
    hosts = tmp_path / "hosts.toml"
    # held for the run: the hub; here: plant, recorder, two viewer ports, robots 1-2; faraway: robots 3-4
    with reserve_ports(9, consecutive=True) as reserved:
        hub, here, far = reserved.ports[0], reserved.ports[1], reserved.ports[7]
        hosts.write_text(f"""
[orchestrator]
address = "127.0.0.1"
port = {hub}
[[host]]
name = "here"
address = "127.0.0.1"
plant = true
robots = "1-2"
base_port = {here}
[[host]]
name = "faraway"
address = "127.0.0.1"
start = "manual"
robots = "3-4"
base_port = {far}
""")
        with pytest.raises(RunError) as err:
            run(scenario, out=tmp_path / "run", progress=False, record=False, hosts=hosts, startup_timeout_s=4.0)
    message = str(err.value)
    assert "agent-3 (host faraway)" in message and "agent-4 (host faraway)" in message
    assert "agent-1" not in message and "\n" not in message
    commands = (tmp_path / "run" / "manual-commands.txt").read_text()
    # from Python, the command that starts swarm here is this interpreter's `-m orchestrator`
    assert f"{sys.executable} -m orchestrator agent --index 3" in commands
    assert f"--connect tcp/127.0.0.1:{hub}" in commands


@pytest.fixture(scope="module")
def lab():
    if NO_NETNS is not None:
        pytest.skip(f"multi-host namespace tests skipped: {NO_NETNS}")
    with NetnsLab(hosts=("h0", "h1", "h2")) as made:
        yield made


def run_in_lab(lab, tmp_path, scenario, hosts_text, *extra):
    hosts = tmp_path / "hosts.toml"
    hosts.write_text(hosts_text)
    out = tmp_path / "run"
    done = subprocess.run([*lab.exec_argv("h0"), sys.executable, "-m", "orchestrator", "run", str(scenario),
                           "--hosts", str(hosts), "--out", str(out), "--no-progress", "--startup-timeout", "60",
                           *extra], cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-3000:]
    return out


@needs_netns
@networks
@pytest.mark.integration
def test_multihost_namespaces_equal_single_host(lab, tmp_path):
    """Plant on h0, robots on h1 and h2: the same trajectory as the single-host run, to 1e-9 (the in-process
    reference stands in for it: a single-host run equals it bit for bit, tests/test_stuck_links.py and the
    floods of tests/test_faults.py)."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=6, duration=0.5))
    out = run_in_lab(lab, tmp_path, scenario, lab.host_file(plant="h0", robots={"h1": "1-3", "h2": "4-6"}))
    single = run_reference(load_scenario(scenario))
    with np.load(out / "trace.npz") as trace:
        assert np.allclose(trace["q"], single.trajectory.q, rtol=0, atol=1e-9)
        assert np.allclose(trace["v"], single.trajectory.v, rtol=0, atol=1e-9)
    summary = json.loads((out / "summary.json").read_text())
    for ra, rb in zip(summary["per_robot"], single.summary["per_robot"], strict=True):
        assert ra["final_position_error"] == pytest.approx(rb["final_position_error"], abs=1e-9)
    assert (out / "recording.rrd").stat().st_size > 0
    # (each process listens on its host's address, which exists only inside that namespace: a process
    # started anywhere else could not have opened its session)


def percent(line: str) -> int:
    """The percentage of a progress line ("INFO orchestrator.progress:  30% tick ..."), else -1."""
    head, sep, _ = line.partition("% tick")
    return int(head.rsplit(" ", 1)[-1]) if sep and head.rsplit(" ", 1)[-1].isdigit() else -1


@needs_netns
@networks
@pytest.mark.integration
def test_multihost_partition_rewire_and_rejoin(lab, tmp_path):
    """Cut h2 (robots 4-6) off mid-run, restore it: the rest rewires, the robots come back, all converge.

    Paced at real time: the robots come back a wall-clock delay after the restore (0.2-1.0 s measured,
    the kernel's next SYN and Zenoh's handshake), and unpaced, the three robots left ran 550-1200 ticks
    (up to 6 of the run's 10 simulated seconds) in that delay: they rejoined with as little as 0.7 s
    left and ended up to 1.7e-2 m off (about 1 run in 10 failed the bound below; once, under the
    suite's load, they were not back at all by the end)."""
    from recorder.inspect import inspect_recording

    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=6, duration=10.0))
    hosts = tmp_path / "hosts.toml"
    hosts.write_text(lab.host_file(plant="h0", robots={"h1": "1-3", "h2": "4-6"}))
    out = tmp_path / "run"
    proc = subprocess.Popen([*lab.exec_argv("h0"), sys.executable, "-m", "orchestrator", "run", str(scenario),
                             "--hosts", str(hosts), "--out", str(out), "--startup-timeout", "60",
                             "--tick-deadline", "30", "--pace", "2"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    stage, lost, log = "running", set(), []
    try:
        for line in proc.stderr:  # the orchestrator's progress and event lines drive the cut and the restore
            log.append(line)
            if stage == "running" and percent(line) >= 20:
                lab.cut("h2")
                stage = "cut"
            elif stage == "cut" and "kind=lost" in line:
                lost.add(int(line.split("robot=")[1].split()[0]))
                if lost >= {4, 5, 6}:
                    stage = "lost"
            elif stage == "lost" and percent(line) >= 0:  # the swarm went on without them for a while
                lab.restore("h2")
                stage = "restored"
        code = proc.wait(timeout=120)
        assert code == 0, "".join(log[-30:]) + _log_tails(out / "logs", ("plant", "agent-3", "agent-4"))
    finally:
        lab.restore("h2")
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert stage == "restored", "".join(log[-30:])
    summary = json.loads((out / "summary.json").read_text())
    kinds = [(e["kind"], e.get("robot")) for e in summary["events"]]
    story = "".join(log[-60:])  # the orchestrator's own account, for any failure below
    assert {("lost", r) for r in (4, 5, 6)} <= set(kinds), story
    assert {("rejoined", r) for r in (4, 5, 6)} <= set(kinds), story
    rewired = {e["robot"]: e for e in summary["events"] if e["kind"] == "rewired" and e["robot"] in (1, 3)}
    assert set(rewired) == {1, 3}, story  # the robots next to the cut closed the ring over it
    assert all(summary["per_robot"][i]["alive"] for i in range(6))
    assert summary["survivors"]["robots"] == [1, 2, 3, 4, 5, 6]
    assert summary["survivors"]["final_position_error"] < 1e-2, summary["survivors"]  # everyone converged again
    recorded = [e.text for e in inspect_recording(out / "recording.rrd").events]
    assert any("lost" in t and "4" in t for t in recorded) and any("rejoined" in t for t in recorded)


@needs_netns
@networks
@pytest.mark.integration
def test_multihost_reverse_split_a_link_lapsed_between_agents_only_changes_nothing(lab, tmp_path):
    """The reverse split, as a lease lapse between two agents on a starved machine makes one: robot 3
    (alone on h2) loses its links to robots 1, 2, 4 and 5 (h1) for a moment, and to nobody else; the plant
    (h0) keeps it. Robots 2 and 4 hear robot 3 go, and back. Who is lost is the plant's to decide, and it
    lost nobody: nobody rewires or gives anything back, and the run is the fault-free one (it equals the
    in-process reference). When an agent gave back its shares of a link on hearing the robot there lost,
    such a run ended off the reference, its integrals no longer summing to zero, and said nothing."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=5, duration=3.0))
    hosts = tmp_path / "hosts.toml"
    hosts.write_text(lab.host_file(plant="h0", robots={"h1": "1-2,4-5", "h2": "3"}))
    out = tmp_path / "run"
    proc = subprocess.Popen([*lab.exec_argv("h0"), sys.executable, "-m", "orchestrator", "run", str(scenario),
                             "--hosts", str(hosts), "--out", str(out), "--startup-timeout", "60", "--pace", "2",
                             "--no-record"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    heard = "robot 3's agent is gone from this agent's view"
    stage, log = "running", []
    try:
        for line in proc.stderr:  # the orchestrator's progress lines drive the cut
            log.append(line)
            if stage == "running" and percent(line) >= 20:
                lab.sever("h1", "h2")  # the connections closed: robots 2 and 4 see robot 3's token go at once
                deadline = time.monotonic() + 30
                while time.monotonic() < deadline and not all(
                        heard in (out / "logs" / f"agent-{i}.log").read_text() for i in (2, 4)):
                    time.sleep(0.05)  # polling the agents' logs for what they saw
                lab.mend("h1", "h2")
                stage = "mended"
        code = proc.wait(timeout=120)
    finally:
        lab.mend("h1", "h2")
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    story = "".join(log[-40:]) + _log_tails(out / "logs", ("plant", "agent-2", "agent-3", "agent-4"))
    assert stage == "mended" and code == 0, story
    for i in (2, 4):
        assert heard in (out / "logs" / f"agent-{i}.log").read_text(), story
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed", story
    changed = [e for e in summary["events"] if e["kind"] in ("lost", "ring-revised", "rewired", "rejoined-link")]
    assert changed == [], story
    reference = simulate(load_scenario(scenario))
    with np.load(out / "trace.npz") as trace:
        assert np.abs(trace["q"] - reference.q).max() <= 1e-9, story
        assert np.abs(trace["v"] - reference.v).max() <= 1e-9, story


@needs_netns
@networks
@pytest.mark.integration
def test_multihost_split_view_a_robot_lost_to_the_plant_only_is_closed_over_and_taken_back(lab, tmp_path):
    """A split view, as a lease lapse on a starved machine makes one: robot 3 (alone on h2) loses its
    link to the plant (h0) and to nobody else; its neighbours 2 and 4 (h1) still hear it.

    The swarm is paused, the h0-h2 route cut, the swarm resumed: the state of the paused tick never
    reaches robot 3, so robots 2 and 4 wait for robot 3's coupled message of that tick; then the
    h0-h2 connections are closed and the plant drops robot 3 in the middle of that tick. The plant's ring is what counts: 2 and 4
    close the ring over robot 3 at that tick (the plant tells them), the run goes on, and robot 3
    is taken back (fresh) once the link is mended. Before this was handled the barrier stalled
    ("no control from robots [2, 4] within 5 s")."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=5, duration=5.0))
    hosts = tmp_path / "hosts.toml"
    # a lease longer than the cut takes to set up (two `swarm ctl` calls), so that only the closing ends it
    hosts.write_text(lab.host_file(plant="h0", robots={"h1": "1-2,4-5", "h2": "3"}, lease_ms=3000))
    out = tmp_path / "run"
    # paced at 1x: the `swarm ctl pause` below (a process of its own, seconds to start on a loaded machine) must
    # land while the run goes on; at 2x, beside two busy loops, it once came after the last tick ("the run
    # has ended (tick 1000)")
    proc = subprocess.Popen([*lab.exec_argv("h0"), sys.executable, "-m", "orchestrator", "run", str(scenario),
                             "--hosts", str(hosts), "--out", str(out), "--startup-timeout", "60", "--pace", "1"],
                            cwd=ROOT, stderr=subprocess.PIPE, text=True)

    def ctl(command: str) -> None:
        done = subprocess.run([*lab.exec_argv("h0"), sys.executable, "-m", "orchestrator", "ctl", str(out), command],
                              cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr

    stage, log = "running", []
    try:
        for line in proc.stderr:  # the orchestrator's progress and event lines drive the cut and the mend
            log.append(line)
            if stage == "running" and percent(line) >= 10:
                ctl("pause")  # answered once the plant holds the next tick's states back
                lab.blackhole("h0", "h2")
                ctl("resume")  # that tick's states go out: robot 3's stays in a TCP buffer on the cut route
                lab.sever("h0", "h2")  # ... and is gone with the connection; the plant drops robot 3
                stage = "cut"
            elif stage == "cut" and "kind=lost" in line and "robot=3" in line:
                lab.mend("h0", "h2")
                stage = "mended"
        code = proc.wait(timeout=120)
    finally:
        lab.mend("h0", "h2")
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    story = "".join(log[-40:]) + _log_tails(out / "logs", ("plant", "agent-2", "agent-3", "agent-4"))
    assert stage == "mended", story
    assert code == 0, story
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed", story
    events = summary["events"]
    (lost,) = [e for e in events if e["kind"] == "lost"]
    assert (lost["robot"], lost["detected_by"], lost["how"]) == (3, "plant", "liveliness token gone"), lost
    # robots 2 and 4 closed the ring over robot 3 at the tick the plant lost it, in the middle of it
    rewired = {e["robot"]: e for e in events if e["kind"] == "rewired"}
    assert {r: (e["lost"], e["to"], e["tick"]) for r, e in rewired.items()} == \
        {2: (3, 4, lost["tick"]), 4: (3, 2, lost["tick"])}, events
    (back,) = [e for e in events if e["kind"] == "rejoined"]
    assert back["robot"] == 3 and back["tick"] > lost["tick"], back
    # (not from robot 3's own fresh-start event: an agent's events put while its link to the orchestrator is
    # still down are lost, and robot 3 may be back at the plant before it is back at the orchestrator)
    with np.load(out / "trace.npz") as trace:
        controlled = trace["controlled"][:, 2]
        assert not controlled[lost["tick"]:back["tick"]].any() and controlled[back["tick"]:-1].all()
        assert trace["alive"][:, [0, 1, 3, 4]].all()  # nobody else was ever dropped
    assert all(r["alive"] for r in summary["per_robot"]), summary["per_robot"]
    assert summary["recording"]["missing_ticks"] == "", summary["recording"]


def _log_tails(logs: Path, names: tuple[str, ...], lines: int = 15) -> str:
    """The last lines of some processes' logs, for a failure message (the run's own account)."""
    out = []
    for name in names:
        path = logs / f"{name}.log"
        if path.is_file():
            out += [f"\n--- {name}.log ---\n", *path.read_text(errors="replace").splitlines(keepends=True)[-lines:]]
    return "".join(out)


def test_multihost_colliding_ports_are_refused():
    doc = hosts_doc(base_port=7450)  # both hosts on 127.0.0.1, both counting up from 7450
    doc["host"][0]["base_port"] = 7450
    with pytest.raises(ConfigError, match="would both listen on 127.0.0.1:7450"):
        Layout.from_hosts(parse_hosts(doc, source="hosts.toml"), robots=5)


def test_multihost_process_faults_on_hand_started_robots_are_refused(tmp_path):
    from swarmcore.faults import Kill

    doc = hosts_doc(start="manual", base_port=8100)
    hosts = parse_hosts(doc, source="hosts.toml")
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=5, duration=0.5))
    with pytest.raises(ConfigError, match="kill robot 4: that robot runs on host 'b', started by hand"):
        run(scenario, out=tmp_path / "run", hosts=hosts, faults=[Kill(robot=4, at=0.1)], progress=False)
    assert not (tmp_path / "run").exists()
