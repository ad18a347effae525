"""Hostile input replayed (issue: nothing from the network or a file can crash, stall or silently change a run).

Absurd numbers in scenario files and on the command line: each is refused before anything starts with
one line naming the key, the value and the allowed range (exit 2), and leaves no run directory. A run too
big for the machine is refused the same way. A run whose state diverges still writes strict JSON and
says so (exit 1). The run's secret: a process without it, or with a malformed one, stops with one
line; the issue's control-plane messages, forged (no seal, a guessed secret), altered, moved to
another key or replayed, are refused by every decoder with their reason.

The network cases run against live runs in ``tests/test_hostile_network.py`` (an open run: a plain peer
on every endpoint, forged and replayed control-plane messages, event floods with and without the
secret) and ``tests/test_hostile_secure.py`` (``--secure``: plain TCP against TLS, TLS without a
certificate, connection floods, an event flood with stolen credentials).
"""

from __future__ import annotations

import resource
import subprocess
import sys

import pytest

from orchestrator.cli import main
from tests.conftest import ROOT, load_strict_json, small_scenario_text

GOOD = small_scenario_text(robots=4, duration=0.2)


def scenario_file(tmp_path, old: str, new: str):
    text = GOOD.replace(old, new, 1)
    assert text != GOOD
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def refused(capsys, argv: list, needle: str) -> None:
    """``swarm argv`` exits 2 with one line on stderr holding ``needle``."""
    status = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2, err
    assert len(err) == 1 and needle in err[0], err
    assert "Traceback" not in err[0]


ABSURD = [  # (old, new, what the one-line error must say): the cases first
    ("a0 = 4.0", "a0 = 1e308", "[formation] a0 = 1e+308: must be a number in [0.001, 10000] [m]"),
    ("[formation]", "[formation]\nrate = 1e300", "[formation] rate = 1e+300: must be a number in [1e-06, 1000] [1/s]"),
    ("[control]", "[control]\nk_r = 1e300", "[control] k_r = 1e+300: must be a number in (0, 10000]"),
    ('shape = "ellipse"', 'shape = "superellipse"\nexponent = 1e300', "exponent = 1e+300: must be a number in [1, 100]"),
    ("angle_offset = 9.0", "angle_offset = 1e300", "angle_offset = 1e+300: must be a number in [-360, 360] [deg]"),
    ("position_noise = 0.05", "position_noise = 1e200", "position_noise = 1e+200: must be a number in [0, 100] [m]"),
    ("[initial]", "[[disturbances]]\nrobot = 2\nstart = 0.05\nduration = 0.05\nforce = [1e300, 0.0]\n[initial]",
     "force = [1e+300, 0.0]: must be two numbers [fx, fy], each a number in [-10000, 10000] [m/s^2]"),
    ("[initial]", "[policy]\nbrake = inf\n[initial]", "[policy] brake = inf: must be a number in (0, 10000] [1/s]"),
    ("[initial]", "[policy]\nbrake = 5000.0\n[initial]", "brake = 5000.0: must be <= 1/dt = 200 [1/s]"),
    ("robots = 4", "robots = 1000000", "robots = 1000000: must be an integer in 3..1000"),
    ("robots = 4", "robots = 9223372036854775807", "robots = 9223372036854775807: must be an integer in 3..1000"),
    ("duration = 0.2", "duration = 1e9", "duration = 1000000000.0: must be a number in (0, 86400] [s]"),
    ("dt = 0.005", "dt = 1e-300", "dt = 1e-300: must be a number in [1e-05, 1] [s]"),
    # and the rest of the table
    ("dt = 0.005", "dt = nan", "dt = nan: must be a finite number"),
    ("dt = 0.005\nduration = 0.2", "dt = 0.00001\nduration = 1000.0", "must be 1..10000000 steps"),
    ("seed = 3", "seed = 9223372036854775807", "seed = 9223372036854775807: must be an integer in 0..4294967295"),
    ("[swarm]", "[swarm]\nmax_control_age = 100000", "max_control_age = 100000: must be an integer in 1..10000 [ticks]"),
    ("af = 2.0", "af = -inf", "af = -inf: must be a finite number"),
    ("b0 = 2.0", "b0 = 1e-9", "b0 = 1e-09: must be a number in [0.001, 10000] [m]"),
    ("[formation]", "[formation]\ncoupling_scale = 1e9", "coupling_scale = 1000000000.0: must be a number in [1e-06, 1000]"),
    ("[control]", "[[formation.switch]]\nat = 1e300\na = 2.0\nb = 3.0\n[control]",
     "at = 1e+300: must be a number in (0, 86400] [s]"),
    ("[control]", "[control]\nlambda = 1e5", "lambda = 100000.0: must be a number in (0, 10000]"),
    ("[control]", "[control]\nbeta = -0.5", "beta = -0.5: must be a number in (0, 10000]"),
    ("[control]", "[control]\nk_eps = nan", "k_eps = nan: must be a finite number"),
    ("[initial]", "[[disturbances]]\nrobot = 2\nstart = 1e300\nduration = 0.1\nforce = [1.0, 0.0]\n[initial]",
     "start = 1e+300: must be a number in [0, 86400] [s]"),
    ("[initial]", "[[disturbances]]\nrobot = 2\nstart = 0.0\nduration = inf\nforce = [1.0, 0.0]\n[initial]",
     "duration = inf: must be a finite number"),
    ("[initial]", "[[disturbances]]\nrobot = 2\nstart = 0.0\nduration = 0.1\nforce = [nan, 0.0]\n[initial]",
     "must be two numbers [fx, fy]"),
    ("[initial]", '[[faults]]\nkind = "loss"\nrobot = 2\nat = 0.1\nprobability = nan\nduration = 0.05\n[initial]',
     "probability = nan: must be a number in [0, 1]"),
    ("[initial]", '[[faults]]\nkind = "delay"\nrobot = 2\nat = 0.1\nticks = 1000000000\nduration = 0.05\n[initial]',
     "ticks = 1000000000: must be an integer in 1..10000 [ticks]"),
    ("[initial]", '[[faults]]\nkind = "garbage"\nrobot = 2\nat = 0.1\nrate = 1e300\nduration = 0.05\n[initial]',
     "rate = 1e+300: must be a number in (0, 10000] [1/s]"),
    ("[initial]", '[[faults]]\nkind = "freeze"\nrobot = 2\nat = 0.1\nduration = inf\n[initial]',
     "duration = inf: must be a number in (0, 86400] [s]"),
    ("[initial]", '[[faults]]\nkind = "kill"\nrobot = 2\nat = nan\n[initial]', "at = nan: must be a time in (0, 0.2) s"),
]


@pytest.mark.parametrize("old,new,needle", ABSURD, ids=[c[2][:40] for c in ABSURD])
def test_absurd_scenario_numbers_are_refused_before_anything_starts(tmp_path, capsys, old, new, needle):
    path = scenario_file(tmp_path, old, new)
    out = tmp_path / "run"
    refused(capsys, ["run", path, "--out", out, "--no-progress"], needle)
    assert not out.exists()


FLAGS = [  # (flags after `swarm run SCENARIO --out DIR`, the error)
    (["--startup-timeout", "nan"], "--startup-timeout nan: must be a number in (0, 3600] [s]"),
    (["--startup-timeout", "inf"], "--startup-timeout inf: must be a number in (0, 3600] [s]"),
    (["--startup-timeout", "1e9"], "--startup-timeout 1000000000.0: must be a number in (0, 3600] [s]"),
    (["--tick-deadline", "nan"], "--tick-deadline nan: must be a number in (0, 3600] [s]"),
    (["--tick-deadline", "-1"], "--tick-deadline -1.0: must be a number in (0, 3600] [s]"),
    (["--port", "-1"], "--port -1: must be 1..65535"),
]


@pytest.mark.parametrize("flags,needle", FLAGS, ids=[f[1][:30] for f in FLAGS])
def test_absurd_run_flags_are_refused(tmp_path, capsys, flags, needle):
    path = tmp_path / "s.toml"
    path.write_text(GOOD)
    out = tmp_path / "run"
    refused(capsys, ["run", path, "--out", out, "--no-progress", *flags], needle)
    assert not out.exists()


@pytest.mark.parametrize("argv,needle", [
    (["bench", "--duration", "nan"], "--duration nan: must be a number in (0, 86400] [s]"),
    (["bench", "--repeats", "0"], "--repeats 0: must be an integer in 1..100"),
    (["bench", "--sizes", "5,1000000"], "--sizes 1000000: must be an integer in 3..1000"),
    (["agent", "--index", "2", "--run", "abc", "--spec-timeout", "nan"], "--spec-timeout nan: must be a number"),
    (["plant", "--run", "abc", "--spec-timeout", "inf"], "--spec-timeout inf: must be a number in (0, 3600] [s]"),
])
def test_absurd_flags_of_other_commands_are_refused(capsys, argv, needle):
    refused(capsys, argv, needle)


def test_a_run_bigger_than_the_memory_is_refused(tmp_path, capsys):
    path = scenario_file(tmp_path, "dt = 0.005\nduration = 0.2", "dt = 0.0001\nduration = 1000.0")
    text = path.read_text().replace("robots = 4", "robots = 999").replace("angle_offset = 9.0", "angle_offset = 0.1")
    path.write_text(text)
    out = tmp_path / "run"
    refused(capsys, ["run", path, "--out", out], "GiB of memory")
    refused(capsys, ["reference", path, "--out", out], "GiB of memory")
    assert not out.exists()


def test_a_run_with_more_processes_than_open_files_allow_is_refused(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(GOOD.replace("robots = 4", "robots = 200").replace("angle_offset = 9.0", "angle_offset = 0.1"))

    def few_files():
        resource.setrlimit(resource.RLIMIT_NOFILE, (256, 256))

    r = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(path), "--out", str(tmp_path / "run")],
                       capture_output=True, text=True, cwd=ROOT, timeout=60, preexec_fn=few_files)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "robots = 200, 40 ticks needs about 734 open files per process; the limit here is 256" in lines[0]
    assert not (tmp_path / "run").exists()


def test_a_diverging_reference_writes_strict_json_and_says_so(tmp_path, capsys):
    path = scenario_file(tmp_path, "[control]", "[control]\nk_r = 10000.0")
    path.write_text(path.read_text().replace("duration = 0.2", "duration = 2.0"))
    status = main(["reference", str(path), "--out", str(tmp_path / "ref")])
    err = capsys.readouterr().err
    assert status == 1
    assert "swarm: warning: the state diverged" in err
    doc = load_strict_json(tmp_path / "ref" / "summary.json")
    assert "per_robot[0].final_position_error" in doc["non_finite"]
    assert doc["per_robot"][0]["final_position_error"] is None
    assert sorted(p.name for p in (tmp_path / "ref").iterdir()) == ["scenario.toml", "summary.json", "trace.npz"]


def test_docs_give_every_range():
    from swarmcore.scenario import RANGES

    doc = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    for key, allowed in RANGES.items():
        table, _, name = key.rpartition(".")
        shown = allowed.describe().removeprefix("a number in ").removeprefix("an integer in ")
        assert f"`{key}`" in doc or f"`{name}`" in doc, key
        assert shown in doc, (key, shown)


# ---------------------------------------------------------------- output trouble

@pytest.fixture
def small_disk(tmp_path):
    """Mounts a tmpfs of the size asked for (root only); unmounted after the test."""
    import os

    if os.geteuid() != 0:
        pytest.skip("mounting a small file system needs root")
    mounts = []

    def mount(size: str, *, read_only: bool = False):
        where = tmp_path / f"disk{len(mounts)}"
        where.mkdir()
        options = f"size={size}" + (",ro" if read_only else "")
        subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], check=True)
        mounts.append(where)
        return where

    yield mount
    for where in reversed(mounts):
        subprocess.run(["umount", "-l", str(where)], check=False)


def test_a_full_disk_leaves_no_temporary_file_and_the_old_file_intact(small_disk):
    from swarmcore.atomic import write_atomic, write_text_atomic
    from swarmcore.errors import OutputError

    disk = small_disk("1m")
    write_text_atomic(disk / "summary.json", '{"ok": true}\n')
    with pytest.raises(OutputError, match=r"cannot write .*summary.json: No space left on device"):
        write_atomic(disk / "summary.json", lambda f: f.write(b"x" * 2**21))
    assert sorted(p.name for p in disk.iterdir()) == ["summary.json"]
    assert load_strict_json(disk / "summary.json") == {"ok": True}


def test_read_only_and_full_output_directories_are_refused_before_the_run(tmp_path, capsys, small_disk):
    path = tmp_path / "s.toml"
    path.write_text(GOOD)
    read_only = small_disk("1m", read_only=True)
    refused(capsys, ["run", path, "--out", read_only / "run"], "(read-only file system); choose another --out")
    refused(capsys, ["run", path, "--out", read_only, "--force"], "(read-only file system); choose another --out")
    full = small_disk("2m")
    refused(capsys, ["run", path, "--out", full / "run"], "MB are free; free some space or choose another --out")
    a_file = tmp_path / "file"
    a_file.write_text("x")
    refused(capsys, ["run", path, "--out", a_file / "run"], "Not a directory")
    assert not (full / "run").exists() and list(read_only.iterdir()) == []


def test_the_event_rate_limit_is_a_token_bucket_per_sender():
    from swarmcore.rejects import RateLimit

    limit = RateLimit(rate_per_s=50.0, burst=200)
    assert sum(limit.allow("agent/2", now=0.0) for _ in range(1000)) == 200  # the burst
    assert sum(limit.allow("agent/2", now=1.0) for _ in range(1000)) == 50  # a second's refill
    assert limit.allow("agent/3", now=1.0)  # another sender has its own bucket
    assert sum(limit.allow("agent/2", now=100.0) for _ in range(1000)) == 200  # never more than the burst


SECRET_FLAGS = [  # (process flags after --run abc, environment secret, the error)
    (["agent", "--index", "2"], None, "no run secret: the orchestrator passes it in SWARM_RUN_SECRET"),
    (["plant"], "0" * 63, "SWARM_RUN_SECRET: the run secret must be 64 hex digits"),
    (["recorder"], "xy" * 32, "SWARM_RUN_SECRET: the run secret must be 64 hex digits"),
    (["agent", "--index", "2", "--secret-file", "/nonexistent/run.key"], None, "/nonexistent/run.key: cannot read it"),
    (["agent", "--index", "2", "--secret-file", "/dev/null"], "ab" * 32, "--secret-file /dev/null: the run secret must be"),
]


@pytest.mark.parametrize("argv,secret,needle", SECRET_FLAGS, ids=[c[2][:40] for c in SECRET_FLAGS])
def test_a_process_without_the_runs_secret_stops_with_one_line(monkeypatch, capsys, argv, secret, needle):
    from swarmcore.seal import SECRET_ENV

    if secret is None:
        monkeypatch.delenv(SECRET_ENV, raising=False)
    else:
        monkeypatch.setenv(SECRET_ENV, secret)
    refused(capsys, [*argv, "--run", "abc"], needle)


def forged_control_plane():
    """The issue's control-plane messages and their decoders: (name, key, decoder, payload), each payload
    well formed, so that only its seal decides."""
    import json
    import struct

    from swarmcore.codec import (decode_event, decode_event_ack, decode_go, decode_progress, decode_recording,
                                 decode_summary, decode_tick)

    n, k = 5, 400
    return [
        ("go", "swarm/r/go", lambda d, s, key: decode_go(d, ticks=k, robots=n, seal=s, key=key),
         b'{"tick": 116, "gone": [5], "ready": []}'),
        ("hold", "swarm/r/hold", lambda d, s, key: decode_tick(d, ticks=k, seal=s, key=key), struct.pack("<I", 116)),
        ("nudge", "swarm/r/nudge", lambda d, s, key: decode_tick(d, ticks=k, seal=s, key=key), struct.pack("<I", 7)),
        ("progress", "swarm/r/progress", lambda d, s, key: decode_progress(d, ticks=k, seal=s, key=key),
         struct.pack("<Id", 300, 1.0)),
        ("event", "swarm/r/event/agent/2",
         lambda d, s, key: decode_event(d, robots=n, ticks=k, source="agent/2", seal=s, key=key),
         b'{"kind": "lost", "robot": 2, "tick": 5}'),
        ("eventlog", "swarm/r/eventlog", lambda d, s, key: decode_event(d, robots=n, ticks=k, seal=s, key=key),
         b'{"kind": "fault", "tick": 3}'),
        ("summary", "swarm/r/summary", lambda d, s, key: decode_summary(d, robots=n, ticks=k, seal=s, key=key),
         json.dumps({"status": "completed", "events": []}).encode()),
        ("recording", "swarm/r/recording", lambda d, s, key: decode_recording(d, ticks=k, seal=s, key=key),
         b'{"missing": [], "ticks": 400, "path": "x"}'),
        ("event-ack", "swarm/r/event-ack/plant", lambda d, s, key: decode_event_ack(d, seal=s, key=key),
         struct.pack("<QI", 1, 2)),
    ]


@pytest.mark.parametrize("case", forged_control_plane(), ids=lambda c: c[0] if isinstance(c, tuple) else str(c))
def test_forged_altered_moved_and_replayed_control_messages_are_refused(case):
    from swarmcore.codec import DecodeError
    from swarmcore.seal import RunSecret, Seal

    _, key, decoder, payload = case
    secret = RunSecret.generate()
    sender, receiver = Seal(secret), Seal(secret)

    def reason(data: bytes, on: str = key) -> str:
        try:
            decoder(data, receiver, on)
        except DecodeError as exc:
            return exc.reason
        return "taken"

    assert reason(payload) == "tag"  # as the issue sent it: no seal
    assert reason(Seal(RunSecret.generate()).seal(payload, key=key)) == "tag"  # a guessed secret
    seen = sender.seal(payload, key=key)
    altered = bytearray(seen)
    altered[0] ^= 0x01
    assert reason(bytes(altered)) == "tag"  # a seen message changed in one byte
    elsewhere = "swarm/r/nudge" if key == "swarm/r/hold" else "swarm/r/hold"
    assert reason(sender.seal(payload, key=elsewhere)) == "tag"  # a seen message put on another key
    assert reason(seen) == "taken"  # the run's own
    assert reason(seen) == "replay"  # ... once
