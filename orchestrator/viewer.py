"""Live Rerun viewers: the native viewer a run spawns, the web viewer it serves, one it connects to.

The recorder streams to exactly one gRPC URL besides its file (``RecorderSpec.viewer_url``); this
module starts whatever listens there. The viewer is Rerun's own ``rerun`` executable (rerun-sdk
ships it), started as a process of its own, so a viewer that cannot start, or dies, or is closed,
costs the live view only: the recording is written to the file either way.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import signal
import socket
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from recorder.binary import viewer_binary
from swarmcore.errors import ConfigError, RunError

log = logging.getLogger(__name__)

VIEWERS = ("none", "spawn", "connect", "web")
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"  # where `rerun` (no arguments) listens
LISTEN_TIMEOUT_S = 15.0  # [s] for a started viewer to accept connections
SETTLE_S = 1.0  # [s] a native viewer that cannot open a window exits within ~0.1 s of listening
STOP_TIMEOUT_S = 5.0  # [s] after SIGTERM


@dataclass(frozen=True, slots=True, kw_only=True)
class ViewerOptions:
    """How a run is watched live.

    Attributes
    ----------
    mode : "none", "spawn" (a native viewer window), "connect" (to ``url``), "web" (a web viewer served
        on ``bind``, which stays up after the run until it is stopped).
    url : connect: the viewer's gRPC URL (default: a ``rerun`` started with no arguments on this machine).
    bind : web: the address the web viewer and its data server listen on.
    web_port : web: the web viewer's HTTP port (default: a free one).
    """

    mode: str = "none"
    url: str | None = None
    bind: str = "127.0.0.1"
    web_port: int | None = None

    def check(self) -> None:
        """ConfigError (one line) for a mode, URL, address or port that cannot work."""
        if self.mode not in VIEWERS:
            raise ConfigError(f"--viewer {self.mode!r}: must be one of {', '.join(VIEWERS)}")
        if self.url is not None and self.mode != "connect":
            raise ConfigError(f"--viewer-url is for --viewer connect, not --viewer {self.mode}")
        if self.mode == "connect":
            url = self.url or DEFAULT_URL
            if not url.startswith(("rerun://", "rerun+http://", "rerun+https://")) or not url.endswith("/proxy"):
                raise ConfigError(f"--viewer-url {url!r}: must look like rerun+http://HOST:PORT/proxy")
        if self.mode != "web" and (self.bind != "127.0.0.1" or self.web_port is not None):
            raise ConfigError(f"--viewer-bind and --web-port are for --viewer web, not --viewer {self.mode}")
        try:
            ipaddress.ip_address(self.bind)
        except ValueError:
            raise ConfigError(f"--viewer-bind {self.bind!r}: must be an IP address, e.g. 127.0.0.1 or 0.0.0.0") \
                from None
        if self.web_port is not None and not 1 <= self.web_port <= 65535:
            raise ConfigError(f"--web-port {self.web_port}: must be 1..65535")


@dataclass
class ViewerProcess:
    """A viewer (or web viewer server) started for a run; it is not one of the run's children."""

    mode: str  # "spawn" | "web"
    popen: subprocess.Popen
    grpc_url: str  # what the recorder streams to
    web_url: str | None  # web: what to open in a browser
    log_path: Path

    @property
    def pid(self) -> int:
        return self.popen.pid

    def running(self) -> bool:
        return self.popen.poll() is None

    def stop(self) -> None:
        """SIGTERM, then SIGKILL after STOP_TIMEOUT_S; reaps the process."""
        if self.popen.poll() is None:
            self.popen.terminate()
            try:
                self.popen.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()

    def serve_until_interrupted(self, *, announce: str) -> None:
        """Print ``announce`` (it tells the user to press Ctrl-C), block until SIGINT/SIGTERM (or the server
        exits), then stop it (the web viewer after a run). The handlers are in place before the line is
        printed: a Ctrl-C right after it is the normal end, not an interruption (status 130: once, on a
        loaded machine, a test's SIGINT came between the line and the handlers)."""
        stop = threading.Event()
        previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            print(announce, flush=True)
            while not stop.is_set() and self.running():
                stop.wait(0.2)
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
            self.stop()


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("WAYLAND_SOCKET"))


def _connect_host(bind: str) -> str:
    return "127.0.0.1" if ipaddress.ip_address(bind).is_unspecified else bind


def _public_host(bind: str) -> str:
    return socket.gethostname() if ipaddress.ip_address(bind).is_unspecified else bind


def _listening(host: str, port: int) -> bool:
    try:
        socket.create_connection((host, port), timeout=0.2).close()
        return True
    except OSError:
        return False


def _tail(path: Path) -> str:
    try:
        lines = [line for line in path.read_text(errors="replace").splitlines() if "Error" in line or "ERROR" in line]
    except OSError:
        return ""
    return lines[-1].strip()[:200] if lines else ""


def start_viewer(options: ViewerOptions, *, grpc_port: int, web_port: int, log_dir: Path,
                 recordings: tuple[Path, ...] = ()) -> ViewerProcess | None:
    """Start the viewer ``options.mode`` asks for ("spawn" or "web"); None if a native viewer cannot open.

    ``recordings`` (.rrd files) are loaded into it at once (``swarm view``); a run streams in instead.

    A native viewer needs a display: without one (or if it exits at once) a one-line warning is
    logged and None returned, and the run goes on recording to its file.

    Raises
    ------
    ConfigError : the web viewer's port is taken, or the viewer binary is missing.
    RunError : the web viewer did not start listening within LISTEN_TIMEOUT_S.
    """
    if options.mode == "spawn" and not _has_display():
        log.warning("--viewer spawn: no display (DISPLAY is not set); recording to the file only")
        return None
    host = _connect_host(options.bind)
    binary = viewer_binary()
    if options.mode == "web":
        web_port = options.web_port or web_port
        for port in (web_port, grpc_port):
            if _listening(host, port):
                raise ConfigError(f"--viewer web: port {port} on {options.bind} is taken; choose --web-port")
        argv = [str(binary), "--serve-web", "--bind", options.bind, "--port", str(grpc_port),
                "--web-viewer-port", str(web_port), *map(str, recordings)]
    else:
        argv = [str(binary), "--port", str(grpc_port), "--bind", "127.0.0.1", "--hide-welcome-screen",
                "--expect-data-soon", *map(str, recordings)]
    log_path = log_dir / ("viewer.log" if options.mode == "spawn" else "web-viewer.log")
    with open(log_path, "ab") as log_file:
        popen = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT,
                                 start_new_session=True, close_fds=True)
    grpc_url = f"rerun+http://{host}:{grpc_port}/proxy"
    web_url = None
    if options.mode == "web":
        public = _public_host(options.bind)
        web_url = f"http://{public}:{web_port}/?url=" + quote(f"rerun+http://{public}:{grpc_port}/proxy", safe="")
    viewer = ViewerProcess(mode=options.mode, popen=popen, grpc_url=grpc_url, web_url=web_url, log_path=log_path)
    try:
        deadline = time.monotonic() + LISTEN_TIMEOUT_S
        while viewer.running() and not _listening(host, grpc_port) and time.monotonic() < deadline:
            time.sleep(0.05)  # polling a socket the viewer opens, no message to wait on
        if options.mode == "spawn" and viewer.running():
            try:
                popen.wait(timeout=SETTLE_S)  # a viewer without a usable display exits right after listening
            except subprocess.TimeoutExpired:
                pass
    except BaseException:  # a Ctrl-C meanwhile: the viewer is in a session of its own, and would outlive us
        viewer.stop()
        raise
    if viewer.running() and _listening(host, grpc_port):
        return viewer
    viewer.stop()
    reason = _tail(log_path) or f"see {log_path}"
    if options.mode == "spawn":
        log.warning("--viewer spawn: the Rerun viewer did not open (%s); recording to the file only", reason)
        return None
    raise RunError(f"--viewer web: the web viewer did not start ({reason})")


def nothing_listens_at(url: str) -> bool:
    """True if a connect URL names a host and port and nothing accepts a connection there now."""
    from urllib.parse import urlsplit

    parts = urlsplit(url.replace("rerun://", "rerun+http://", 1))
    return bool(parts.hostname and parts.port) and not _listening(parts.hostname, parts.port)


def warn_if_unreachable(url: str) -> None:
    """A one-line warning when nothing listens at a connect URL (the run still records to its file)."""
    if nothing_listens_at(url):
        log.warning("--viewer connect: nothing listens at %s (start a viewer with `rerun`); "
                    "recording to the file only", url)


def view_recordings(recordings: list[Path], *, options: ViewerOptions) -> int:
    """``swarm view``: open finished runs together, in a native viewer (blocks until it is closed) or a
    web viewer (served until Ctrl-C). Recordings of one application share its default blueprint.

    Raises
    ------
    ConfigError : no display for the native viewer, or a web port is taken.
    """
    import tempfile

    options.check()
    if options.mode == "web":
        from orchestrator.deploy.ports import reserve_ports

        # held while the viewer serves: no run started meanwhile picks them (the viewer can bind them)
        with reserve_ports(2) as reserved, tempfile.TemporaryDirectory(prefix="swarm-view-") as tmp:
            grpc_port, web_port = reserved.ports
            viewer = start_viewer(options, grpc_port=grpc_port, web_port=web_port, log_dir=Path(tmp),
                                  recordings=tuple(recordings))
            try:
                viewer.serve_until_interrupted(announce=f"web viewer: {viewer.web_url} (Ctrl-C to stop)")
            finally:  # stopped by the serving's end too; here also if a Ctrl-C came before its handlers
                viewer.stop()
        return 0
    if not _has_display():
        raise ConfigError("swarm view: no display (DISPLAY is not set); use --web to serve a web viewer instead")
    return subprocess.run([str(viewer_binary()), *map(str, recordings)], stdin=subprocess.DEVNULL).returncode
