"""A local run's listener ports: outside the kernel's ephemeral range, and held so that no other run
(of this user or another) picks them while the run lasts."""

from __future__ import annotations

import errno
import random
import socket
import subprocess
import sys

import pytest

from orchestrator.deploy import ports
from orchestrator.deploy.ports import candidate_ports, ephemeral_range, reserve_ports
from swarmcore.errors import RunError
from tests.conftest import ROOT, load_strict_json, small_scenario_text


def plain_bind(port: int) -> int:
    """0 if a plain socket (no SO_REUSEADDR: what another run's search does) can bind ``port``, else the errno."""
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            return exc.errno
    return 0


def test_the_ephemeral_range_is_the_kernels(tmp_path, monkeypatch):
    monkeypatch.setattr(ports, "EPHEMERAL_RANGE_FILE", tmp_path / "range")
    (tmp_path / "range").write_text("40000\t50000\n")
    assert ephemeral_range() == (40000, 50000)
    candidates = candidate_ports()
    assert candidates[0] == 10_000 and 39_999 in candidates and 50_001 in candidates and candidates[-1] == 65_535
    assert not [p for p in candidates if 40000 <= p <= 50000]
    assert len(candidates) == 65_535 - 10_000 + 1 - 10_001
    (tmp_path / "range").unlink()  # not Linux: Linux's default start to the end of the IANA range
    assert ephemeral_range() == (32768, 65535) and candidate_ports() == list(range(10_000, 32768))


def test_reserved_ports_are_outside_the_ephemeral_range_and_refuse_a_plain_bind():
    low, high = ephemeral_range()
    with reserve_ports(12) as reserved:
        assert len(set(reserved.ports)) == 12
        assert all(10_000 <= p < low or high < p <= 65_535 for p in reserved.ports), reserved.ports
        assert {plain_bind(p) for p in reserved.ports} == {errno.EADDRINUSE}
    assert {plain_bind(p) for p in reserved.ports} == {0}  # freed by close


def test_a_second_reservation_passes_the_first_by_even_from_the_same_start():
    with reserve_ports(8, rng=random.Random(5)) as first, reserve_ports(8, rng=random.Random(5)) as second:
        assert not set(first.ports) & set(second.ports), (first.ports, second.ports)


def test_consecutive_ports_skip_a_taken_one():
    candidates = candidate_ports()
    with reserve_ports(1, rng=random.Random(9)) as probe:  # the first free port from that start
        first = candidates.index(probe.ports[0])
    taken_port = candidates[(first + 3) % len(candidates)]
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", taken_port))
        with reserve_ports(6, consecutive=True, rng=random.Random(9)) as reserved:
            assert list(reserved.ports) == list(range(reserved.ports[0], reserved.ports[0] + 6))
            assert taken_port not in reserved.ports


def test_a_listener_with_reuseaddr_binds_and_listens_on_a_held_port():
    """What Zenoh's and the Rerun viewer's listeners do (both set SO_REUSEADDR): the run's own processes
    can listen on the ports the orchestrator holds, and again after a restart."""
    with reserve_ports(1) as reserved:
        (port,) = reserved.ports
        for _ in range(2):
            with socket.socket() as listener:
                listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                listener.bind(("127.0.0.1", port))
                listener.listen()
                socket.create_connection(("127.0.0.1", port), timeout=5).close()


def test_no_free_port_is_a_one_line_error(tmp_path, monkeypatch):
    monkeypatch.setattr(ports, "EPHEMERAL_RANGE_FILE", tmp_path / "range")
    (tmp_path / "range").write_text("1024 65535\n")
    with pytest.raises(RunError, match=r"^no 3 free ports on 127\.0\.0\.1 outside the ephemeral range 1024-65535 "
                                       r"\(from 10000 to 65535\)$"):
        reserve_ports(3)


@pytest.mark.integration
def test_a_zenoh_listener_binds_a_held_port():
    import zenoh

    with reserve_ports(1) as reserved:
        (port,) = reserved.ports
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
        with zenoh.open(conf):
            socket.create_connection(("127.0.0.1", port), timeout=5).close()


@pytest.mark.integration
def test_two_runs_at_once_both_complete(tmp_path):
    """Two users' `swarm run` at the same moment: each holds its own ports, neither is refused a bind."""
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(robots=4, duration=0.3))
    procs = [subprocess.Popen([sys.executable, "-m", "orchestrator", "run", str(scenario), "--out", str(tmp_path / name),
                               "--no-progress", "--no-record"], cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for name in ("a", "b")]
    outputs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs
    for name in ("a", "b"):
        assert load_strict_json(tmp_path / name / "summary.json")["status"] == "completed"
