"""The recorder's report reaches an orchestrator that was out of its sight when the report was ready.

A completed run once ended with ``recording.missing_ticks: null``: the recorder had every tick, but
its link to the orchestrator was down (a starved machine under a connection flood) when it put its
report, and it gave up as soon as it saw the orchestrator's token gone. A lapsed link looks just like
that. Here the recorder's session has no link to the orchestrator at all when delivery starts; the
orchestrator's session comes up seconds later on the endpoint the recorder dials, and must still get
the report, exactly as sent, and confirm it.
"""

from __future__ import annotations

import threading
import time

import pytest

from orchestrator.deploy.ports import reserve_ports
from recorder.runtime import REPORT_REPEAT_S, deliver_report
from swarmcore.codec import RecordingReport, decode_recording
from swarmcore.keys import Keys
from swarmcore.seal import RunSecret, Seal
from swarmcore.transport import Transport, open_session

pytestmark = pytest.mark.integration
TICKS = 400
OUT_OF_SIGHT_S = 3 * REPORT_REPEAT_S  # [s] the orchestrator unreachable for three of the recorder's puts


def test_a_report_put_while_the_orchestrator_is_out_of_sight_arrives_once_it_is_back():
    keys, seal = Keys("report-test"), Seal(RunSecret.generate())
    sent = RecordingReport(missing=(7, 8, 9), path="/runs/x/recording.rrd", resent=(100, 101))
    got: list[RecordingReport] = []
    arrived = threading.Event()
    taken, stop = threading.Event(), threading.Event()
    outcome: list[bool] = []

    def on_report(sample) -> None:
        got.append(decode_recording(sample.payload.to_bytes(), ticks=TICKS, seal=seal, key=keys.recording()))
        arrived.set()

    def on_taken(sample) -> None:
        taken.set()

    with reserve_ports(1) as reserved:
        endpoint = f"tcp/127.0.0.1:{reserved.ports[0]}"
        recorder = open_session(Transport(connect=(endpoint,), listen=(), gossip=False))
        try:
            watch = recorder.liveliness().declare_subscriber(keys.report_taken(), on_taken, history=True)
            delivery = threading.Thread(target=lambda: outcome.append(deliver_report(
                recorder, keys=keys, report=sent, ticks=TICKS, seal=seal, taken=taken, stop=stop)))
            started = time.monotonic()
            delivery.start()
            time.sleep(OUT_OF_SIGHT_S)  # what is under test is that nothing the recorder does now loses the report
            reserved.close()  # the orchestrator's session binds the port now
            with open_session(Transport(listen=(endpoint,), gossip=False)) as orchestrator:
                orchestrator.declare_subscriber(keys.recording(), on_report)
                assert arrived.wait(30.0), "the report never arrived"
                token = orchestrator.liveliness().declare_token(keys.report_taken())
                delivery.join(timeout=30.0)
                token.undeclare()
            waited = time.monotonic() - started
            watch.undeclare()
        finally:
            stop.set()
            recorder.close()
    assert outcome == [True], "the recorder gave up on its report"
    assert got[0] == sent, got
    assert waited >= OUT_OF_SIGHT_S, waited  # delivery outlived the time the orchestrator was out of sight
