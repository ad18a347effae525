"""Broken scenario files and command lines: one line naming the problem, exit 2, no traceback, nothing left
that looks like a finished run."""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
from dataclasses import dataclass

import pytest

from tests.conftest import ROOT, small_scenario_text
from tests.procs import swarm_command

GOOD = small_scenario_text(robots=4, duration=0.2)


def scenario_with(tmp_path, old: str, new: str) -> str:
    text = GOOD.replace(old, new)
    assert text != GOOD or old == new
    path = tmp_path / "s.toml"
    path.write_text(text)
    return str(path)


@dataclass(frozen=True)
class Ended:
    """What a command left: its exit status and its standard error."""

    returncode: int
    stderr: str


def swarm_here(capfd, *args) -> Ended:
    """``swarm ARGS`` through its entry point in this process (``orchestrator.cli.main``, the function a
    ``python -m orchestrator.cli`` process exits with): the checks a user's mistake meets, without a new
    interpreter per case. Logging is set up by the command as in a process of its own (the root logger
    without pytest's handlers), so a stray log line shows in standard error as it would there."""
    from orchestrator.cli import main

    capfd.readouterr()
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    root.handlers[:] = []
    try:
        status = main([str(a) for a in args])
    except SystemExit as exc:  # argparse's own refusals exit here, as in a process
        status = exc.code
    finally:
        logging.captureWarnings(False)
        root.handlers[:] = handlers
        root.setLevel(level)
    return Ended(returncode=status, stderr=capfd.readouterr().err)


FILES = [  # (old, new, what the message must name)
    ("robots = 4", "robots = 2", "robots = 2: must be an integer in 3..1000"),
    ("robots = 4", 'robots = "4"', 'robots = "4": must be an integer'),
    ("dt = 0.005", "dt = -0.005", "dt = -0.005: must be a number in [1e-05, 1] [s]"),
    ("duration = 0.2", "duration = 0.2013", "whole number of steps"),
    ("seed = 3", "seed = -1", "seed = -1: must be an integer in 0..4294967295"),
    ('mode = "sync"', 'mode = "async"', 'mode = "async": must be one of'),
    ("a0 = 4.0", "a0 = 0.0", "a0 = 0.0: must be a number in [0.001, 10000] [m]"),
    ("angle_offset = 9.0", "angle_offset = 0.0", "lies on an axis"),
    ('shape = "ellipse"', 'shape = "blob"', 'shape = "blob": must be one of'),
    ("[control]", "[control]\nk_r = 0", "k_r = 0.0: must be a number in (0, 10000]"),
    ("[control]", "[control]\ngain = 3", "unknown key 'gain'"),
    ("[swarm]", "[swarms]\nx = 1\n[swarm]", "unknown table [swarms]"),
    ("position_noise = 0.05", "position_noise = [1]", "position_noise = [1]: must be a number"),
    ("[initial]", '[[faults]]\nkind = "kill"\nrobot = 7\nat = 0.1\n[initial]', "robot = 7: must be a robot index 1..4"),
    ("[initial]", '[[faults]]\nkind = "kill"\nrobot = 2\nat = 5.0\n[initial]', "at = 5.0: must be a time in (0, 0.2) s"),
    ("[initial]", '[[faults]]\nkind = "melt"\nrobot = 2\nat = 0.1\n[initial]', "kind = 'melt': must be one of"),
    ("[initial]", '[policy]\nneighbour = "pray"\n[initial]', "neighbour = 'pray'"),
    ("[swarm]", "[swarm\n", "not valid TOML"),
]


@pytest.mark.parametrize("old,new,needle", FILES, ids=[f[2][:30] for f in FILES])
def test_broken_scenario_files(tmp_path, capfd, old, new, needle):
    out = tmp_path / "run"
    r = swarm_here(capfd, "run", scenario_with(tmp_path, old, new), "--out", out)
    assert_one_line_error(r, needle)
    assert not out.exists()


def test_a_broken_scenario_file_exits_2_from_a_process_of_its_own(tmp_path):
    out = tmp_path / "run"
    r = swarm_command("run", scenario_with(tmp_path, "[swarm]", "[swarm\n"), "--out", out, timeout_s=60)
    assert_one_line_error(r, "not valid TOML")
    assert not out.exists()


def assert_one_line_error(r, needle):
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [line for line in r.stderr.strip().splitlines() if line]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


@pytest.fixture
def busy_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    yield s.getsockname()[1]
    s.close()


#: Cases of test_command_lines that run as a process of their own (``python -m orchestrator.cli``), not
#: through the entry point in the test's process: the one that gets as far as opening a Zenoh session
#: (the process's signal handlers and parent-death signal are set by then), and one of each other program,
#: for the exit status and the one line as a user's shell sees them.
REAL_PROCESS = ("no such scenario file", "cannot open a Zenoh session",
                "no run secret: the orchestrator passes it in SWARM_RUN_SECRET", "not a directory", "missing.rrd")


def test_command_lines(tmp_path, capfd, busy_port):
    good = scenario_with(tmp_path, "seed = 3", "seed = 3")
    not_a_run = tmp_path / "notes"
    not_a_run.mkdir()
    (not_a_run / "keep.txt").write_text("mine")
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    half_hosts = tmp_path / "hosts.toml"
    key_file = tmp_path / "run.key"
    key_file.write_text("ab" * 32)
    half_hosts.write_text('[orchestrator]\naddress = "127.0.0.1"\n[[host]]\nname = "a"\naddress = "127.0.0.1"\n'
                          'plant = true\nrobots = "1-2"\n')
    cases = [
        (["run", tmp_path / "missing.toml"], "no such scenario file"),
        (["run", tmp_path], "cannot read the scenario file"),
        (["run", good, "--out", not_a_run], "directory exists and is not empty"),
        (["run", good, "--out", a_file], "exists and is not a directory"),
        (["run", good, "--out", tmp_path / "r1", "--port", busy_port], f"--port {busy_port}: cannot listen there"),
        (["run", good, "--out", tmp_path / "r2", "--port", 70000], "--port 70000: must be 1..65535"),
        (["run", good, "--out", tmp_path / "r3", "--viewer", "hologram"], "--viewer 'hologram': must be one of none, spawn, connect, web"),
        (["run", good, "--out", tmp_path / "r4", "--viewer", "connect", "--viewer-url", "http://x"],
         "--viewer-url 'http://x': must look like rerun+http://HOST:PORT/proxy"),
        (["run", good, "--out", tmp_path / "r4b", "--viewer", "web", "--viewer-bind", "nowhere"],
         "--viewer-bind 'nowhere': must be an IP address"),
        (["run", good, "--out", tmp_path / "r4c", "--viewer", "spawn", "--viewer-url", "rerun+http://a:1/proxy"],
         "--viewer-url is for --viewer connect"),
        (["run", good, "--out", tmp_path / "r4d", "--viewer", "none", "--web-port", "9999"],
         "--viewer-bind and --web-port are for --viewer web"),
        (["run", good, "--out", tmp_path / "r4e", "--viewer", "web", "--web-port", "0"], "--web-port 0: must be 1..65535"),
        (["view", tmp_path / "missing"], "missing: no such recording"),
        (["run", good, "--out", tmp_path / "r5", "--tick-deadline", "0"], "--tick-deadline 0.0: must be a number in (0, 3600] [s]"),
        (["run", good, "--out", tmp_path / "r6", "--no-record", "--viewer", "web"], "--viewer needs the recorder"),
        (["run", good, "--out", tmp_path / "r7", "--run-id", "a/b"], "--run-id 'a/b': must be 1-64 letters"),
        (["run", good, "--out", tmp_path / "r8", "--hosts", tmp_path / "nohosts.toml"], "no such host file"),
        (["run", good, "--out", tmp_path / "r9", "--hosts", half_hosts], "no host runs robot(s) 3-4"),
        (["run", good, "--out", tmp_path / "r10", "--hosts", half_hosts, "--port", "7000"], "--port and --hosts"),
        (["run", good, "--out", tmp_path / "r11", "--startup-timeout", "0"], "--startup-timeout 0.0: must be a number in (0, 3600] [s]"),
        (["agent", "--index", "0", "--run", "abc"], "--index 0: must be a robot index >= 1"),
        (["agent", "--index", "2", "--run", "a/b"], "--run 'a/b': must be 1-64 letters"),
        (["agent", "--index", "2", "--run", "abc", "--connect", "localhost"], "endpoint 'localhost': must look like"),
        (["agent", "--index", "2", "--run", "abc", "--spec-timeout", "-1"], "--spec-timeout -1.0: must be a number in (0, 3600] [s]"),
        (["agent", "--index", "2", "--run", "abc", "--config", tmp_path / "none.json5"], "no such Zenoh configuration"),
        (["agent", "--index", "2", "--run", "abc", "--listen", f"tcp/127.0.0.1:{busy_port}", "--secret-file", key_file],
         "cannot open a Zenoh session"),
        (["agent", "--index", "2", "--run", "abc"], "no run secret: the orchestrator passes it in SWARM_RUN_SECRET"),
        (["agent", "--index", "2", "--run", "abc", "--secret-file", tmp_path / "none.key"], "none.key: cannot read it"),
        (["agent", "--index", "2", "--run", "abc", "--secret-file", a_file], "must be 64 hex digits"),
        (["plant", "--run", "abc", "--out", tmp_path / "nowhere"], "not a directory"),
        (["inspect", tmp_path / "missing.rrd"], "missing.rrd"),
        (["bench", "--sizes", "five"], "--sizes 'five': must be comma-separated integers"),
        (["compare", good, "--policies", "--out", tmp_path / "c1"], "--policies needs a scenario with [[faults]]"),
    ]
    assert all(any(needle == real for _, needle in cases) for real in REAL_PROCESS)
    for args, needle in cases:
        r = swarm_command(*args, timeout_s=60) if needle in REAL_PROCESS else swarm_here(capfd, *args)
        assert_one_line_error(r, needle)
    assert (not_a_run / "keep.txt").read_text() == "mine"
    assert not any((tmp_path / f"r{k}").exists() for k in range(1, 12))


@pytest.mark.integration
def test_agent_index_out_of_range_is_refused_by_the_running_orchestrator(tmp_path):
    from tests.procs import children_of, cmdline, wait_until

    scenario = tmp_path / "long.toml"
    scenario.write_text(small_scenario_text(robots=3, duration=30.0))
    from orchestrator.deploy.ports import reserve_ports

    # a port below the kernel's ephemeral range (docs/testing.md, "Two workers"), freed for the run's own
    # --port check, which binds it plainly; another run's search skips it only while it is held
    with reserve_ports(1) as reserved:
        port = reserved.ports[0]
    run = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(scenario), "--out", str(tmp_path / "run"),
                            "--port", str(port), "--no-progress", "--no-record"], cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        log = tmp_path / "run" / "logs" / "plant.log"
        wait_until(lambda: log.exists() and "tick 0" in log.read_text(), 30, "tick 0")
        child = children_of(run.pid)[0]  # its command line carries the run id
        argv = cmdline(child).split()
        rid = argv[argv.index("--run") + 1]
        r = swarm_command("agent", "--index", "9", "--run", rid, "--connect", f"tcp/127.0.0.1:{port}", "--spec-timeout", "10",
                  "--secret-file", tmp_path / "run" / "run.key", timeout_s=60)
        assert_one_line_error(r, "no such process in run")
        assert "robots are 1..3" in r.stderr
    finally:
        run.terminate()
        run.communicate(timeout=15)
