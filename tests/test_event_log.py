"""The orchestrator's event log against a real Zenoh publisher, recorded into from other threads (as
Zenoh's callback threads do) while the run ends."""

from __future__ import annotations

import threading

import pytest

from orchestrator.events import EventLog
from swarmcore.seal import RunSecret, Seal

pytestmark = pytest.mark.integration


def test_the_publisher_can_be_undeclared_while_other_threads_record_events():
    """Undeclaring a publisher while another thread is in its ``put`` raises ``RuntimeError: Already
    borrowed``; it ended a run under an event flood. ``stop_publishing`` waits for that put."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    with zenoh.open(conf) as session:
        for _ in range(50):
            publisher = session.declare_publisher("swarm/test/eventlog")
            events = EventLog(publish=publisher.put, seal=Seal(RunSecret.generate()), key="swarm/test/eventlog")
            stop = threading.Event()
            errors: list[BaseException] = []

            def flood():
                try:
                    while not stop.is_set():
                        events.add("flood", robot=2)
                except BaseException as exc:  # noqa: BLE001  (asserted below)
                    errors.append(exc)

            thread = threading.Thread(target=flood)
            thread.start()
            try:
                events.stop_publishing()
                publisher.undeclare()  # raised "Already borrowed" here, with a put in flight
            finally:
                stop.set()
                thread.join()
            assert not errors, errors
            assert events.items and events.publish is None
