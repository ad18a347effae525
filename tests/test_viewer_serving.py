"""The web viewer served until Ctrl-C: a Ctrl-C right after the line that asks for it is the normal end.

Once, beside two busy loops, ``swarm view --web`` exited 130 (interrupted) on the SIGINT the test sent on
reading "Ctrl-C to stop": the line was printed before the handlers that make Ctrl-C the normal end were
in place. Here the SIGINT comes while the line is being written, the earliest a user could press it.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.viewer import ViewerProcess


class CtrlCOnWrite(io.StringIO):
    """A terminal whose user presses Ctrl-C as soon as anything is written to it."""

    def write(self, text: str) -> int:
        written = super().write(text)
        os.kill(os.getpid(), signal.SIGINT)
        return written


def test_a_ctrl_c_as_the_line_asking_for_it_is_printed_ends_the_serving_normally(tmp_path: Path):
    server = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])  # stands in for the viewer
    viewer = ViewerProcess(mode="web", popen=server, grpc_url="", web_url="http://127.0.0.1:1/",
                           log_path=tmp_path / "viewer.log")
    before = signal.getsignal(signal.SIGINT)
    terminal = CtrlCOnWrite()
    try:
        with contextlib.redirect_stdout(terminal):
            viewer.serve_until_interrupted(announce="web viewer: http://127.0.0.1:1/ (Ctrl-C to stop)")
    except KeyboardInterrupt:  # what `swarm` turns into status 130 (interrupted)
        pytest.fail("the Ctrl-C asked for interrupted the serving instead of ending it")
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
    assert "Ctrl-C to stop" in terminal.getvalue()
    assert server.returncode == -signal.SIGTERM  # stopped by the serving's own end, not left running
    assert signal.getsignal(signal.SIGINT) is before  # the handlers given back
