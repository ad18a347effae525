"""Every `--viewer` mode, and `swarm view`: the live view never costs the recording or the summary.

Each test runs a real swarm and a real Rerun viewer (headless under Xvfb where one needs a display),
then checks that recording.rrd holds every tick and the summary, and that summary.json is written.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import urllib.request

import pytest

from orchestrator import run
from orchestrator.results import summary_as_recorded
from orchestrator.deploy.ports import reserve_ports
from recorder.binary import viewer_binary
from recorder.inspect import inspect_recording
from tests.conftest import ROOT, load_strict_json, small_scenario_text
from tests.procs import wait_until

pytestmark = pytest.mark.integration
ROBOTS = 4
VIEWER_WARNING = "did not take the whole run"  # the recorder's line when a live viewer missed data
needs_xvfb = pytest.mark.skipif(shutil.which("Xvfb") is None,
                                reason="Xvfb is not installed (apt-get install xvfb mesa-vulkan-drivers)")


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(small_scenario_text(robots=ROBOTS, duration=0.3))
    return path


@pytest.fixture
def port():
    """A loopback port held for the test (``reserve_ports``): no other test's run picks it; a viewer can bind it."""
    with reserve_ports(1) as reserved:
        yield reserved.ports[0]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """Two recorded runs of the small scenario without a viewer ("a" and "b"), made once for the module."""
    base = tmp_path_factory.mktemp("finished")
    path = base / "small.toml"
    path.write_text(small_scenario_text(robots=ROBOTS, duration=0.3))
    return {name: run(path, out=base / name, progress=False, viewer="none") for name in ("a", "b")}


def headless_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")}


def assert_complete(out, *, recording=None):
    """summary.json is written and the recording (default out/recording.rrd) holds every tick and it."""
    summary = json.loads((out / "summary.json").read_text())
    ins = inspect_recording(recording or out / "recording.rrd")
    assert ins.ticks == summary["ticks"] + 1 and ins.missing_ticks() == {}
    if recording is None:
        # the recording holds summary.json as it was before the orchestrator added what it learns once
        # the recorder has closed the file (missing ticks, restarts, the recorder's CPU)
        assert ins.summary == summary_as_recorded(summary)
        assert ins.summary_difference() == 0.0 and summary["recording"]["missing_ticks"] == ""
        verify = subprocess.run([str(viewer_binary()), "rrd", "verify", str(out / "recording.rrd")],
                                capture_output=True, text=True, timeout=120)
        assert verify.returncode == 0, verify.stderr
    else:  # what the viewer received: the same ticks and, at the end, the summary
        assert ins.summary is not None and ins.summary["run_id"] == summary["run_id"]
    return summary


def recorder_log(out) -> str:
    return (out / "logs" / "recorder.log").read_text()


def swarm_cli(*args, env=None, **kw):
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *map(str, args)], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def ctrl_c(proc) -> int:
    """SIGINT to a process that serves until Ctrl-C; its exit status (it must exit within 30 s)."""
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=30)
    return proc.returncode


def read_until(stream, needle: str, *, seen: list[str]) -> str:
    """Lines of ``stream`` until one holds ``needle`` (the process prints it when it is there)."""
    for line in stream:
        seen.append(line)
        if needle in line:
            return line
    raise AssertionError(f"{needle!r} never printed: {seen}")


def http_status(url: str) -> int:
    with urllib.request.urlopen(url, timeout=10) as response:
        return response.status


@pytest.fixture
def xvfb():
    """A private X display (Xvfb picks a free number and writes it to -displayfd)."""
    read_fd, write_fd = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(write_fd), "-screen", "0", "1600x1000x24", "-nolisten", "tcp"],
                            pass_fds=(write_fd,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    os.close(write_fd)
    with os.fdopen(read_fd) as f:
        number = f.readline().strip()  # written once the display accepts connections
    yield f":{number}"
    proc.terminate()
    proc.wait(timeout=10)


def test_none(finished):
    result = finished["a"]
    assert result.viewer is None
    assert_complete(result.out)
    load_strict_json(result.summary_path)


def test_spawn_without_display_warns_and_records(scenario, tmp_path):
    out = tmp_path / "run"
    with swarm_cli("run", scenario, "--out", out, "--no-progress", "--viewer", "spawn", env=headless_env()) as proc:
        _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    warnings = [line for line in stderr.splitlines() if line.startswith("WARNING")]
    assert len(warnings) == 1 and "--viewer spawn: no display" in warnings[0], stderr
    assert_complete(out)


@needs_xvfb
def test_spawn_opens_a_viewer_that_takes_the_whole_run(scenario, tmp_path, xvfb, monkeypatch):
    monkeypatch.setenv("DISPLAY", xvfb)
    result = run(scenario, out=tmp_path / "run", progress=False, viewer="spawn")
    try:
        assert result.viewer is not None and result.viewer.running()  # outlives the run, like rr.spawn's
        assert "wgpu adapter" in result.viewer.log_path.read_text()  # it opened a window and a renderer
        log = recorder_log(result.out)
        assert VIEWER_WARNING not in log, log  # the gRPC stream was flushed into the viewer
    finally:
        if result.viewer is not None:
            result.viewer.stop()
    assert_complete(result.out)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # `rerun --save` writes none
def test_connect_streams_everything_to_a_running_viewer(scenario, tmp_path, port):
    """`rerun --save` stands in for a viewer someone started: what it received is the whole run."""
    received = tmp_path / "received.rrd"
    sink = subprocess.Popen([str(viewer_binary()), "--port", str(port), "--bind", "127.0.0.1", "--save",
                             str(received)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        wait_until(lambda: _accepts(port), 15, "the viewer to listen")
        result = run(scenario, out=tmp_path / "run", progress=False, viewer="connect", viewer_url=url)
        assert VIEWER_WARNING not in recorder_log(result.out)
    finally:
        sink.send_signal(signal.SIGINT)
        try:
            sink.wait(timeout=60)  # a generous deadline: on a loaded machine `rerun --save` once took over 15 s
        finally:
            if sink.poll() is None:  # failed: leave no viewer behind for the tests after this one
                sink.kill()
                sink.wait()
    assert_complete(result.out)
    assert_complete(result.out, recording=received)


def test_connect_to_nothing_warns_and_records(scenario, tmp_path, caplog, port):
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    with caplog.at_level("WARNING", logger="orchestrator.viewer"):
        result = run(scenario, out=tmp_path / "run", progress=False, viewer="connect", viewer_url=url)
    assert any(f"nothing listens at {url}" in r.getMessage() for r in caplog.records)
    assert VIEWER_WARNING in recorder_log(result.out)  # said once, in the recorder's log
    assert_complete(result.out)


def test_web_serves_after_the_run_until_ctrl_c(scenario, tmp_path, port):
    out = tmp_path / "run"
    web_port = port
    with swarm_cli("run", scenario, "--out", out, "--no-progress", "--viewer", "web", "--web-port", web_port) as proc:
        try:
            line = read_until(proc.stdout, "serving until Ctrl-C", seen=[])
            assert f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp" in line
            summary = assert_complete(out)  # the run is over and complete ...
            assert http_status(f"http://127.0.0.1:{web_port}/") == 200  # ... and the web viewer is still up
            assert proc.poll() is None
            assert ctrl_c(proc) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
    assert not _accepts(web_port)  # the server went with it
    assert summary["ticks"] == 60


def test_view_serves_finished_runs_on_the_web(finished, port):
    runs = [finished[name].out for name in ("a", "b")]
    web_port = port
    with swarm_cli("view", *runs, "--web", "--web-port", web_port) as proc:
        try:
            read_until(proc.stdout, "Ctrl-C to stop", seen=[])
            assert http_status(f"http://127.0.0.1:{web_port}/") == 200
            assert ctrl_c(proc) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
    names = {inspect_recording(path).recording_name for path in runs}
    assert names == {"a (small, sync)", "b (small, sync)"}  # told apart in one viewer


def test_view_without_display_is_one_line(finished):
    with swarm_cli("view", finished["a"].out, env=headless_env()) as proc:
        _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2 and len(stderr.strip().splitlines()) == 1 and "use --web" in stderr, stderr


def _accepts(port: int) -> bool:
    import socket

    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
        return True
    except OSError:
        return False
