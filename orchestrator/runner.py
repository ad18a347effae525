"""`swarm run`: launch the plant and one process per robot, supervise, summarize.

The orchestrator is the only process that reads the scenario. :func:`run` checks the options and prepares
the run directory; :class:`~orchestrator.supervisor.Supervisor` serves each process its spec over a Zenoh
queryable, watches liveliness, shows progress, and turns the plant's trace into summary.json.
"""

from __future__ import annotations

import secrets
import shlex
import shutil
import sys
import logging
import threading
from dataclasses import replace
from pathlib import Path

from orchestrator.capacity import check_capacity, check_output_space, output_bytes
from orchestrator.deploy.hosts import HostPlan, load_hosts
from orchestrator.deploy.layout import Layout, check_port_free
from orchestrator.deploy.ports import PortReservation, reserve_ports
from orchestrator.deploy.secure import RunSecrets
from orchestrator.ending import RealtimeBounds
from orchestrator.interrupt import RunInterrupted, StopSignals
from orchestrator.outdir import default_out_dir, prepare_out_dir
from orchestrator.results import RunResult
from orchestrator.supervisor import Supervisor
from orchestrator.viewer import DEFAULT_URL, VIEWERS, ViewerOptions, ViewerProcess, start_viewer
from orchestrator.viewer import warn_if_unreachable
from swarmcore.atomic import write_text_atomic
from swarmcore.errors import ConfigError, OutputError, RunError
from swarmcore.laws.preflight import preflight
from swarmcore.faults import Fault, Policy, ProcessFault
from swarmcore.keys import Keys, check_run_id
from swarmcore.scenario import Scenario, load_scenario, scenario_to_toml
from swarmcore.seal import SECRET_FILE, RunSecret
from swarmcore.tomltable import Range, check_flag

log = logging.getLogger(__name__)
__all__ = ["run", "RunResult", "RunInterrupted", "VIEWERS", "PACE_RANGE"]
PACE_RANGE = Range(low=0.01, high=100.0, unit="x real time")  # --pace: slow motion to fast forward


def run(scenario: Scenario | str | Path, *, out: Path | str | None = None, force: bool = False,
        port: int | None = None, progress: bool = True, record: bool = True, viewer: str = "none",
        viewer_url: str | None = None, viewer_bind: str = "127.0.0.1", web_port: int | None = None, faults: list[Fault] | tuple[Fault, ...] | None = None,
        policy: Policy | None = None, tick_deadline_s: float | None = None, startup_timeout_s: float = 60.0,
        hosts: HostPlan | str | Path | None = None, secure: bool = False, run_id: str | None = None,
        command: str | None = None, realtime_bounds: RealtimeBounds = RealtimeBounds(),
        pace: float | None = None) -> RunResult:
    """Run a scenario distributed: one plant process and one process per robot.

    Parameters
    ----------
    scenario : a :class:`Scenario`, the path of a scenario file or a shipped scenario's name ("paper").
    out : the run directory (default ``runs/<name>-<time>``); must be new or empty unless ``force``.
    port : loopback port the orchestrator listens on (default: a free one).
    progress : show progress on stderr.
    record : write ``out/recording.rrd`` through a recorder process.
    viewer : also stream live: "none", "spawn" (a native viewer window; without a display a warning,
        and the run records to its file only), "connect" (to ``viewer_url``, default a viewer started
        with ``rerun``), "web" (a web viewer on ``viewer_bind``:``web_port``). A spawned viewer or web
        viewer server outlives the run: ``RunResult.viewer`` (stop a web viewer with ``.stop()``).
    viewer_url : connect: the viewer's gRPC URL, ``rerun+http://HOST:PORT/proxy``.
    viewer_bind, web_port : web: the address and HTTP port the web viewer listens on (default a free port).
    faults : the run's faults (``swarmcore.faults.Kill(robot=3, at=1.0)``, ...), replacing the scenario's own
        ``[[faults]]``; ``[]`` runs without faults; default (None): the scenario's.
    policy : lost-neighbour / uncontrolled-robot policy (default: the scenario's).
    tick_deadline_s : longest the plant waits for one tick's controls before failing the run [s]
        (default 5, or twice the lease plus 1 s with ``hosts``).
    startup_timeout_s : longest wait for every process to join [s].
    hosts : a host file (or :class:`~orchestrator.deploy.hosts.HostPlan`) placing the processes on several
        machines or network namespaces (``docs/multi-host.md``); default: all on this machine.
    secure : TLS with per-process certificates and an access-control policy (``docs/security.md``).
    run_id : the run's id, in every key (default: random); 1-64 letters, digits, '-' or '_'.
    command : how this machine's user starts swarm, for the printed commands of processes started by hand
        (default: this Python with ``-m orchestrator``; the command line passes what the user typed).
    realtime_bounds : on the realtime clock, the figures past which the run ends ``degraded``.
    pace : release the lock-step ticks at ``pace`` x real time (1.0: a simulated second takes a
        wall second), in :data:`PACE_RANGE`; default (None): as fast as they go. The results are the
        same bit for bit (docs/recording.md, "Watching live").

    Returns
    -------
    RunResult : a run that reached its last tick; ``summary["status"]`` is ``completed`` or
        ``degraded`` (then ``summary["warnings"]`` says why).

    Raises
    ------
    ConfigError : bad scenario, option or output directory (nothing is started).
    RunInterrupted : SIGINT/SIGTERM arrived; every child was stopped; summary.json says ``interrupted``.
    RunFailed : a process died or a deadline passed; the message names it; summary.json says ``failed``
        and holds the ticks that ran (``.result``).
    """
    watch = ViewerOptions(mode=viewer, url=viewer_url, bind=viewer_bind, web_port=web_port)
    watch.check()
    if viewer != "none" and not record:
        raise ConfigError("--viewer needs the recorder: drop --no-record")
    if run_id is not None:
        check_run_id(run_id, flag="--run-id")
    if pace is not None:
        check_flag("--pace", pace, PACE_RANGE)
    if port is not None and hosts is not None:
        raise ConfigError("--port and --hosts: give one (the host file's [orchestrator] port sets the port)")
    if port is not None:
        check_port_free(port)
    if hosts is not None and not isinstance(hosts, HostPlan):
        hosts = load_hosts(hosts)
    source = scenario.name if isinstance(scenario, Scenario) else str(scenario)
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if faults is not None or policy is not None:
        kept = scenario.faults if faults is None else ()
        scenario = replace(scenario, faults=()).with_faults((*kept, *(faults or ())), policy=policy)
    if pace is not None and scenario.swarm.clock == "realtime":
        raise ConfigError('--pace paces the lock-step clock; this scenario has clock = "realtime", which '
                          "steps at real time already")
    n = scenario.swarm.robots
    # the ports stay held until the run is over: no other run picks them, even while an agent restarts
    with reserve_ports(n + 5) if hosts is None else PortReservation([]) as reserved:
        layout = Layout.local(n, ports=reserved.ports, hub=port) if hosts is None else Layout.from_hosts(hosts, n)
        if hosts is not None:
            _check_manual_faults(scenario, layout)
        check_capacity(scenario, source=source)
        stability = preflight(scenario)  # a broken law fails here, before any process starts
        if tick_deadline_s is None:  # a cut-off host is noticed only after the lease: wait longer than that
            tick_deadline_s = max(5.0, 2 * layout.lease_ms / 1000 + 1.0)
        check_output_space(Path(out) if out is not None else Path("runs"), need_bytes=output_bytes(scenario))
        made = out is None or not Path(out).exists()
        out_dir = prepare_out_dir(Path(out) if out is not None else default_out_dir(scenario.name), force=force)
        secret = RunSecret.generate()  # seals the control plane (docs/security.md); the children get it in their environment
        try:
            write_text_atomic(out_dir / "scenario.toml", scenario_to_toml(scenario))
            (out_dir / "logs").mkdir(exist_ok=True)
            (out_dir / SECRET_FILE).unlink(missing_ok=True)  # --force: a previous run's
            secret.write(out_dir / SECRET_FILE)  # 0600, for a process started by hand
        except (OutputError, OSError) as exc:
            if made:  # leave no half-made run directory behind
                shutil.rmtree(out_dir, ignore_errors=True)
            raise ConfigError(f"--out {out_dir}: {exc if isinstance(exc, OutputError) else exc.strerror}") from None
        live: ViewerProcess | None = None
        if viewer in ("spawn", "web"):
            live = start_viewer(watch, grpc_port=layout.viewer, web_port=layout.web, log_dir=out_dir / "logs")
            if live is not None and live.web_url is not None:
                log.info("web viewer: %s", live.web_url)
        url = live.grpc_url if live is not None else (watch.url or DEFAULT_URL) if viewer == "connect" else None
        if viewer == "connect":
            warn_if_unreachable(url)
        stop = threading.Event()
        signals = StopSignals(stop=stop)
        restore = signals.install()
        try:
            run_id = run_id or secrets.token_hex(4)
            vault = None
            if secure:
                layout = layout.secured()
                vault = RunSecrets(out_dir / "secrets", root=Keys(run_id).root, robots=n)
            job = Supervisor(run_id=run_id, vault=vault, secret=secret, scenario=scenario, stability=stability, out_dir=out_dir,
                       layout=layout, record=record, viewer_url=url, show_progress=progress,
                       tick_deadline_s=tick_deadline_s, pace=pace, startup_timeout_s=startup_timeout_s, stop=stop,
                       command=command or shlex.join([sys.executable, "-m", "orchestrator"]), signals=signals,
                       realtime_bounds=realtime_bounds)
            return replace(job.execute(), viewer=live)
        except BaseException as exc:
            if live is not None and live.mode == "web":
                live.stop()  # nothing to serve for a run that did not finish; the .rrd holds what was recorded
            if isinstance(exc, RunError) and signals.signum is not None:
                raise RunInterrupted(signals.signum) from None
            raise
        finally:
            restore()


def _check_manual_faults(scenario: Scenario, layout: Layout) -> None:
    """Process faults need the process: refuse them on robots started by hand (one line, before anything)."""
    for fault in scenario.faults:
        robot = getattr(fault, "robot", None)
        if isinstance(fault, ProcessFault) and robot is not None \
                and layout.agents[robot - 1].launcher is None:
            raise ConfigError(f"[[faults]] {fault.kind} robot {robot}: that robot runs on host "
                              f"{layout.agents[robot - 1].host!r}, started by hand; the orchestrator cannot "
                              "signal it (loss and delay faults work anywhere)")
