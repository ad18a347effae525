"""The shape every process entry point shares (swarmcore.entry): its flags, its one-line errors, its exit codes.

The flag errors are checked in this process (``serve`` returns before any process-wide setting is made);
the rest, which sets signal handlers, logging and the parent-death signal, runs in a real child process.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from swarmcore.entry import EXIT_SIGNAL, add_process_args, serve
from swarmcore.errors import ConfigError, RunError
from swarmcore.process import SUPERVISOR_ENV
from swarmcore.seal import SECRET_ENV, RunSecret
from swarmcore.transport import LEASE_MS, LEAN_RUNTIME
from tests.conftest import ROOT

SECRET = RunSecret.generate().to_hex()


def parsed(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="proc")
    add_process_args(parser)
    return parser.parse_args(list(argv))


def test_the_flags_and_their_defaults():
    args = parsed("--run", "r1")
    assert (args.run, args.spec_timeout, args.secret_file) == ("r1", 30.0, None)
    assert (args.mode, args.connect, args.listen, args.config, args.gossip, args.lease_ms) == (
        "peer", [], [], None, True, LEASE_MS)
    args = parsed("--run", "r1", "--spec-timeout", "2.5", "--secret-file", "run/run.key")
    assert args.spec_timeout == 2.5 and isinstance(args.spec_timeout, float)
    assert args.secret_file == Path("run/run.key")


def test_the_flags_help_is_what_docs_multi_host_md_shows(monkeypatch):
    """The words a user reads for these flags (``bin/swarm agent --help``) are the docs' block, verbatim."""
    monkeypatch.setenv("COLUMNS", "100")  # argparse wraps at the terminal's width
    monkeypatch.setenv("NO_COLOR", "1")  # and may colour its help (Python 3.14) where FORCE_COLOR is set
    monkeypatch.delenv("FORCE_COLOR", raising=False)
    parser = argparse.ArgumentParser(prog="proc")
    add_process_args(parser)
    options = parser.format_help().split("show this help message and exit\n", 1)[1].split("\n\n", 1)[0]
    docs = (ROOT / "docs" / "multi-host.md").read_text()
    block = docs.split("### The flags of a process started by hand", 1)[1].split("```\n", 2)[1]
    assert block == options + "\n"
    assert "usage: proc [-h] --run RUN [--spec-timeout S] [--secret-file FILE] " in parser.format_usage()


def test_the_run_id_is_required(capsys):
    with pytest.raises(SystemExit) as exc:
        parsed()
    assert exc.value.code == 2 and "--run" in capsys.readouterr().err


def body_never_called(transport, stop, seal):
    raise AssertionError("body called despite a bad flag")


@pytest.mark.parametrize(("argv", "message"), [
    (["--run", "a b"], "proc: error: --run 'a b': must be 1-64 letters, digits, '-' or '_'"),
    (["--run", "r1", "--spec-timeout", "0"], "proc: error: --spec-timeout"),
    (["--run", "r1", "--spec-timeout", "3600.5"], "proc: error: --spec-timeout"),
    (["--run", "r1", "--connect", "localhost"], "proc: error: endpoint 'localhost': must look like PROTOCOL/"),
])
def test_a_bad_flag_is_one_line_and_exit_2_before_anything_runs(monkeypatch, capsys, argv, message):
    monkeypatch.setenv(SECRET_ENV, SECRET)
    assert serve(parsed(*argv), "proc", body_never_called) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1, err


def test_the_longest_spec_timeout_is_allowed(monkeypatch, capsys):
    """3600 s is the top of the range: the flags pass and the process's own check is next."""
    def check():
        raise ConfigError("the own check")
    monkeypatch.setenv(SECRET_ENV, SECRET)
    assert serve(parsed("--run", "r1", "--spec-timeout", "3600"), "proc", body_never_called, check=check) == 2
    assert capsys.readouterr().err == "proc: error: the own check\n"


def test_the_process_check_comes_after_the_common_flags(monkeypatch, capsys):
    def check():
        raise ConfigError("the own check")
    monkeypatch.setenv(SECRET_ENV, SECRET)
    assert serve(parsed("--run", "a b"), "proc", body_never_called, check=check) == 2
    assert "--run" in capsys.readouterr().err


def test_a_failure_that_is_not_bad_input_exits_1(monkeypatch, capsys):
    def check():
        raise RunError("the peers are gone")
    monkeypatch.setenv(SECRET_ENV, SECRET)
    assert serve(parsed("--run", "r1"), "proc", body_never_called, check=check) == 1
    assert capsys.readouterr().err == "proc: error: the peers are gone\n"


def test_no_secret_is_a_one_line_error_naming_where_it_comes_from(monkeypatch, capsys):
    monkeypatch.delenv(SECRET_ENV, raising=False)
    assert serve(parsed("--run", "r1"), "proc", body_never_called) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"proc: error: no run secret: the orchestrator passes it in {SECRET_ENV}"), err


def test_the_secret_file_wins_over_the_environment(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv(SECRET_ENV, SECRET)
    assert serve(parsed("--run", "r1", "--secret-file", str(tmp_path / "none")), "proc", body_never_called) == 2
    assert capsys.readouterr().err.startswith(f"proc: error: --secret-file {tmp_path / 'none'}: cannot read it")


CHILD = textwrap.dedent("""
    import argparse, ctypes, logging, os, sys
    from swarmcore.entry import add_process_args, serve
    from swarmcore.seal import Seal

    def body(transport, stop, seal):
        libc = ctypes.CDLL("libc.so.6")
        sig = ctypes.c_int()
        libc.prctl(2, ctypes.byref(sig))  # PR_GET_PDEATHSIG
        sealed = seal.seal(b"x", key="k")
        print(transport.mode, transport.lease_ms, transport.listen, stop.is_set(), isinstance(seal, Seal),
              len(sealed) > 1, sig.value, os.environ["ZENOH_RUNTIME"] == LEAN, sep=";", flush=True)
        logging.getLogger("child").info("hello")
        if sys.argv[1] == "wait":
            stop.wait()
            return 0
        return int(sys.argv[1])

    LEAN = sys.argv[2]
    parser = argparse.ArgumentParser()
    add_process_args(parser)
    sys.exit(serve(parser.parse_args(["--run", "r1", "--lease-ms", "2000"]), "proc", body))
""")


def child(arg: str) -> subprocess.Popen:
    env = {**os.environ, SECRET_ENV: SECRET, SUPERVISOR_ENV: str(os.getpid())}
    env.pop("ZENOH_RUNTIME", None)
    return subprocess.Popen([sys.executable, "-c", CHILD, arg, LEAN_RUNTIME], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_a_process_runs_its_body_with_the_run_s_settings_and_exits_with_its_status():
    proc = child("7")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 7, err
    assert out.strip().split(";") == ["peer", "2000", "('tcp/127.0.0.1:0',)", "False", "True", "True",
                                      str(int(signal.SIGTERM)), "True"]
    assert " proc INFO child: hello" in err  # the log line names the process


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_body_and_sets_the_exit_status(signum):
    proc = child("wait")
    assert proc.stdout.readline()  # the body is running (and the handlers are in place)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_SIGNAL[signum] == {signal.SIGINT: 130, signal.SIGTERM: 143}[signum], err
