"""``swarm ctl RUN pause|resume|step [N]``: steer a running swarm from another terminal.

It reads ``RUN/ctl.json`` (the orchestrator's endpoint and the run id) and the run's secret
``RUN/run.key`` (readable by the run's owner only), opens a Zenoh client session to the
orchestrator, sends one sealed request and waits for the sealed answer
(orchestrator/steering.py). An answer not sealed with the run's secret, or for another request,
is ignored.
"""

from __future__ import annotations

import logging
import secrets
import threading
from pathlib import Path

from orchestrator.steering import CtlFile
from swarmcore.codec import DecodeError, Steer, SteerReply, decode_steer_reply, encode_steer
from swarmcore.errors import ConfigError, RunError
from swarmcore.keys import Keys
from swarmcore.seal import SECRET_FILE, RunSecret, Seal
from swarmcore.transport import Transport, open_session

log = logging.getLogger(__name__)


def steer_run(run_dir: Path, *, command: str, ticks: int = 0, reach_s: float = 5.0,
              answer_s: float = 60.0) -> SteerReply:
    """Ask the orchestrator of the run in ``run_dir`` to pause, resume or step ``ticks`` ticks.

    Parameters
    ----------
    run_dir : the run directory ``swarm run`` writes into (it holds ``ctl.json`` while the run lasts).
    command : "pause", "resume" or "step".
    ticks : step: how many ticks (>= 1); 0 otherwise.
    reach_s : longest wait for the orchestrator to be reachable [s].
    answer_s : longest wait for its answer (it answers once the plant did what it was told) [s].

    Raises
    ------
    ConfigError : not a running run's directory, or a --secure run.
    RunError : the orchestrator is not reachable, or did not answer.
    """
    ctl = CtlFile.read(run_dir)
    if ctl.secure:
        raise ConfigError(f"{run_dir}: a --secure run admits only processes with its certificates; steer it "
                          "with the keys in the terminal running it (docs/recording.md)")
    seal, key = Seal(_secret(run_dir)), Keys(ctl.run_id).ctl()
    nonce = secrets.token_hex(16)
    request = encode_steer(Steer(command=command, ticks=ticks, nonce=nonce), to_plant=False, seal=seal, key=key)
    transport = Transport(mode="client", connect=(ctl.connect,), listen=(), gossip=False)
    try:
        session = open_session(transport)
    except ConfigError:
        raise RunError(f"{run_dir}: nothing listens at {ctl.connect}: the run is not running") from None
    with session:
        querier = session.declare_querier(key, timeout=answer_s)
        reachable = threading.Event()
        listener = querier.declare_matching_listener(lambda status: reachable.set() if status.matching else None)
        try:
            if not (querier.matching_status.matching or reachable.wait(reach_s)):
                raise RunError(f"{run_dir}: the orchestrator at {ctl.connect} did not answer within {reach_s:g} s")
            for reply in querier.get(payload=request):
                if reply.ok is None:
                    continue
                try:
                    return decode_steer_reply(reply.ok.payload.to_bytes(), nonce=nonce, seal=seal, key=key)
                except DecodeError as exc:
                    log.warning("swarm ctl: ignored an answer that is not the orchestrator's (%s)", exc.reason)
        finally:
            listener.undeclare()
            querier.undeclare()
    raise RunError(f"{run_dir}: no valid answer from the orchestrator (waited at most {answer_s:g} s)")


def _secret(run_dir: Path) -> RunSecret:
    """The run's secret from RUN/run.key; one line if it cannot be read."""
    path = run_dir / SECRET_FILE
    try:
        text = path.read_text(encoding="ascii")
    except PermissionError:
        raise ConfigError(f"{path}: permission denied (only the user who started the run may steer it)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the run's secret ({getattr(exc, 'strerror', None) or exc})") \
            from None
    return RunSecret.from_hex(text, source=str(path))
