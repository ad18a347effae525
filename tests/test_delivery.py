"""Events delivered at least once (swarmcore.delivery): numbered by the sender, logged once by the
orchestrator, confirmed, re-sent until they are.

The first tests drive :class:`EventDelivery` through a wire that is a list (what was put, in order);
the last ones put through real Zenoh into the orchestrator's own ``on_event``.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
import tomllib

import pytest

from orchestrator.deploy.layout import Layout
from orchestrator.supervisor import Supervisor
from swarmcore.codec import MAX_EVENT_BYTES, decode_event_ack, encode_event, parse_event
from swarmcore.delivery import EventDelivery, Receipts
from swarmcore.scenario import parse_scenario
from tests.conftest import small_scenario_text

BOOT = 1_700_000_000_000_000_000


class Wire:
    """What an EventDelivery put, in order; ``seen`` is set at each put."""

    def __init__(self) -> None:
        self.puts: list[dict] = []
        self.seen = threading.Event()

    def put(self, event: dict) -> None:
        self.puts.append(event)
        self.seen.set()


def test_events_are_numbered_from_zero_in_posting_order_and_put_once():
    wire = Wire()
    delivery = EventDelivery(put=wire.put, boot=BOOT)
    delivery.post({"kind": "lost", "robot": 3, "tick": 7})
    delivery.post({"kind": "rejoined", "robot": 3, "tick": 9})
    assert wire.puts == [{"kind": "lost", "robot": 3, "tick": 7, "boot": BOOT, "seq": 0},
                         {"kind": "rejoined", "robot": 3, "tick": 9, "boot": BOOT, "seq": 1}]
    assert [e["seq"] for e in delivery.unconfirmed()] == [0, 1]


def test_a_confirmation_covers_every_event_up_to_its_number_of_its_own_boot_only():
    delivery = EventDelivery(put=Wire().put, boot=BOOT)
    for k in range(4):
        delivery.post({"kind": "nudge", "tick": k})
    delivery.confirm(boot=BOOT - 1, upto=3)  # a predecessor's (a restarted agent's): not these
    assert [e["seq"] for e in delivery.unconfirmed()] == [0, 1, 2, 3]
    delivery.confirm(boot=BOOT, upto=1)
    assert [e["seq"] for e in delivery.unconfirmed()] == [2, 3]
    delivery.confirm(boot=BOOT, upto=0)  # an old confirmation, late: nothing comes back
    assert [e["seq"] for e in delivery.unconfirmed()] == [2, 3]
    delivery.confirm(boot=BOOT, upto=3)
    assert delivery.unconfirmed() == []


def test_a_resend_puts_the_oldest_unconfirmed_events_again_a_bounded_number_at_a_time():
    wire = Wire()
    delivery = EventDelivery(put=wire.put, boot=BOOT, resend_max=3)
    for k in range(5):
        delivery.post({"kind": "nudge", "tick": k})
    delivery.confirm(boot=BOOT, upto=0)
    wire.puts.clear()
    assert delivery.resend() == 3
    assert [(e["seq"], e["tick"], e["resent"]) for e in wire.puts] == [(1, 1, True), (2, 2, True), (3, 3, True)]
    delivery.confirm(boot=BOOT, upto=4)
    assert delivery.resend() == 0


def test_the_resend_thread_puts_again_what_is_not_confirmed():
    wire = Wire()
    delivery = EventDelivery(put=wire.put, boot=BOOT, period_s=0.01)
    delivery.post({"kind": "lost", "robot": 2, "tick": 5})
    wire.seen.clear()
    delivery.start()
    try:
        assert wire.seen.wait(10.0)  # an event: the thread's first re-send
        assert wire.puts[-1] == {"kind": "lost", "robot": 2, "tick": 5, "boot": BOOT, "seq": 0, "resent": True}
    finally:
        delivery.close()


class ConfirmingWire(Wire):
    """A wire whose far end confirms each event the ``answer_at``-th time it sees it."""

    def __init__(self, delivery_of, answer_at: int) -> None:
        super().__init__()
        self.delivery_of, self.answer_at = delivery_of, answer_at

    def put(self, event: dict) -> None:
        super().put(event)
        if sum(e["seq"] == event["seq"] for e in self.puts) == self.answer_at:
            self.delivery_of().confirm(boot=event["boot"], upto=event["seq"])


def test_the_flush_re_sends_until_everything_is_confirmed():
    deliveries: list[EventDelivery] = []
    wire = ConfirmingWire(lambda: deliveries[0], answer_at=3)  # lost twice, then heard
    deliveries.append(EventDelivery(put=wire.put, boot=BOOT, period_s=0.01))
    deliveries[0].post({"kind": "lost", "robot": 2, "tick": 5})
    assert deliveries[0].flush(stop=threading.Event(), timeout_s=30.0) == []
    assert [e.get("resent", False) for e in wire.puts] == [False, True, True]


def test_the_flush_gives_up_at_its_timeout_and_names_what_is_left(caplog):
    delivery = EventDelivery(put=Wire().put, boot=BOOT, period_s=0.01)
    delivery.post({"kind": "lost", "robot": 2, "tick": 5})
    started = time.monotonic()
    left = delivery.flush(stop=threading.Event(), timeout_s=0.2)
    assert 0.2 <= time.monotonic() - started < 5.0
    assert [e["seq"] for e in left] == [0]
    assert "1 event(s) not confirmed by the orchestrator at the close (seq [0])" in caplog.text


def test_a_stopping_process_flushes_for_a_short_while_only():
    """The orchestrator SIGKILLs 1.5 s after its SIGTERM: a stopped plant must still write its trace."""
    delivery = EventDelivery(put=Wire().put, boot=BOOT, period_s=0.01)
    delivery.post({"kind": "lost", "robot": 2, "tick": 5})
    stop = threading.Event()
    stop.set()
    started = time.monotonic()
    left = delivery.flush(stop=stop, timeout_s=60.0, stopping_s=0.1)
    assert time.monotonic() - started < 30.0 and len(left) == 1


def test_a_stop_that_comes_during_the_flush_ends_it_within_the_stopping_time():
    """The SIGTERM comes while the flush waits for a confirmation (the plant's close, its orchestrator
    stopping it): the flush must end ``stopping_s`` after it, not once the period's wait has run out
    too. Before, it waited the rest of the period first: up to 1.0 s of the 1.5 s before the SIGKILL,
    not the 0.5 s it is allowed (here: the 5 s period, then the 0.1 s)."""
    delivery = EventDelivery(put=Wire().put, boot=BOOT, period_s=5.0)
    delivery.post({"kind": "lost", "robot": 2, "tick": 5})
    stop = threading.Event()
    timer = threading.Timer(0.2, stop.set)
    started = time.monotonic()
    timer.start()
    try:
        left = delivery.flush(stop=stop, timeout_s=60.0, stopping_s=0.1)
    finally:
        timer.cancel()
    assert len(left) == 1
    assert time.monotonic() - started < 3.0  # 0.3 s and a little; before: 5.1 s


def test_receipts_take_each_number_once_and_confirm_up_to_the_first_gap():
    receipts = Receipts()
    assert receipts.upto("plant", boot=BOOT) == -1
    assert receipts.take("plant", boot=BOOT, seq=1)  # 0 lost on the way
    assert receipts.upto("plant", boot=BOOT) == -1
    assert receipts.take("plant", boot=BOOT, seq=2)
    assert not receipts.take("plant", boot=BOOT, seq=1)  # a copy
    assert receipts.take("plant", boot=BOOT, seq=0)  # re-sent: the gap closes
    assert receipts.upto("plant", boot=BOOT) == 2
    assert not receipts.take("plant", boot=BOOT, seq=0)
    assert receipts.take("plant", boot=BOOT + 1, seq=0)  # a new process of the same name numbers afresh
    assert receipts.take("agent/3", boot=BOOT, seq=0)  # and another sender is another count
    assert (receipts.upto("plant", boot=BOOT + 1), receipts.upto("agent/3", boot=BOOT)) == (0, 0)


# ---------------------------------------------------------------- through real Zenoh, into the orchestrator


@pytest.fixture
def job(tmp_path):
    import zenoh

    scenario = parse_scenario(tomllib.loads(small_scenario_text(robots=5)), name="small")
    job = Supervisor(scenario=scenario, out_dir=tmp_path, layout=Layout.local(5, ports=range(30000, 30010)),
                     record=False, viewer_url=None, show_progress=False, tick_deadline_s=5.0, pace=None,
                     startup_timeout_s=30.0, stop=threading.Event(), run_id="0123abcd")
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    with zenoh.open(conf) as session:
        job.session = session
        yield job


class PlantSide:
    """The plant's end of the delivery on the job's session: its event publisher, an EventDelivery
    putting through it, and the subscriber of its confirmations (``confirmed`` notified on each)."""

    def __init__(self, job: Supervisor, *, period_s: float) -> None:
        self.job, self.keys = job, job.keys
        self.confirmed = threading.Condition()
        self.publisher = job.session.declare_publisher(self.keys.event("plant"))
        self.delivery = EventDelivery(put=self.put, period_s=period_s)
        self.acks = job.session.declare_subscriber(self.keys.event_ack("plant"), self.on_ack)

    def put(self, event: dict) -> None:
        self.publisher.put(encode_event(event, seal=self.job.seal, key=self.keys.event("plant")))

    def on_ack(self, sample) -> None:
        ack = decode_event_ack(sample.payload.to_bytes(), seal=self.job.seal, key=self.keys.event_ack("plant"))
        self.delivery.confirm(boot=ack.boot, upto=ack.upto)
        with self.confirmed:
            self.confirmed.notify_all()

    def close(self) -> None:
        self.delivery.close()
        self.job.stop_confirming()  # as the orchestrator does before its session closes
        self.acks.undeclare()
        self.publisher.undeclare()


@contextlib.contextmanager
def listening(job: Supervisor):
    """The orchestrator's own ``on_event`` subscribed to every event key, for the block."""
    events = job.session.declare_subscriber(job.keys.all_events(), job.on_event)
    try:
        yield
    finally:
        job.stop_confirming()  # before the subscriber goes: no confirmation in flight
        events.undeclare()


def test_events_put_while_nobody_listens_reach_the_log_once_confirmed(job):
    """The plant's side and the orchestrator's on one real Zenoh session. Two events put before the
    orchestrator subscribes are lost, as they are while a link is down; the re-sends bring them, each
    is logged once however often it comes, the confirmations come back, and the flush ends at once."""
    plant = PlantSide(job, period_s=0.02)
    delivery = plant.delivery
    try:
        delivery.post({"kind": "lost", "robot": 3, "tick": 10, "detected_by": "plant",
                       "how": "liveliness token gone"})
        delivery.post({"kind": "rejoined", "robot": 3, "tick": 40})
        assert job.events.items == []  # nobody heard them
        with listening(job):
            delivery.start()
            with plant.confirmed:
                assert plant.confirmed.wait_for(lambda: not delivery.unconfirmed(), timeout=30.0)
            assert [(e["kind"], e["tick"], e["source"], e["resent"]) for e in job.events.items] == [
                ("lost", 10, "plant", True), ("rejoined", 40, "plant", True)]
            assert all("seq" not in e and "boot" not in e for e in job.events.items)
            delivery.post({"kind": "finished", "robot": 1, "tick": 100})
            assert delivery.flush(stop=threading.Event(), timeout_s=30.0) == []
            assert [e["kind"] for e in job.events.items] == ["lost", "rejoined", "finished"]
            assert "resent" not in job.events.items[-1]  # heard the first time
    finally:
        plant.close()


def test_an_event_the_orchestrator_refuses_does_not_hold_up_the_confirmation_of_the_next(job):
    """A numbered event its own sender put, sealed, that the orchestrator refuses (here a pad over
    MAX_EVENT_BYTES) is counted as refused and confirmed all the same: else the confirmation of its
    sender's events stopped below it for good (it says "every event up to seq"), and the sender put it
    and the ones after it again for the rest of the run, then waited its whole flush (review of
    ff17696: 435 ``rate`` refusals and 7 of 386 later events lost in 20 s)."""
    plant = PlantSide(job, period_s=0.05)
    try:
        with listening(job):
            plant.delivery.post({"kind": "x", "tick": 10, "pad": "a" * MAX_EVENT_BYTES})
            plant.delivery.post({"kind": "rejoined", "robot": 5, "tick": 40})
            assert plant.delivery.flush(stop=threading.Event(), timeout_s=30.0) == []
            assert [e["kind"] for e in job.events.items] == ["rejoined"]
            assert job.rejects.counts["size"] >= 1
    finally:
        plant.close()


def test_the_biggest_ring_s_ring_revision_and_nudge_fit_in_an_event():
    """1000 robots (the scenario's limit): a ring-revised naming all but one as live, and a nudge waiting
    for all of them, numbered and marked re-sent, are events the orchestrator takes (4096 bytes, the
    limit before, refused them from about 820 robots: review of ff17696)."""
    numbers = {"boot": 2**64 - 1, "seq": 2**32 - 1, "resent": True}
    for event in ({"kind": "ring-revised", "tick": 2**32 - 1, "robots": [999, 1000], "live": list(range(1, 1000))},
                  {"kind": "nudge", "tick": 2**32 - 1, "waiting_for": list(range(1, 1001))}):
        payload = json.dumps({**event, **numbers}).encode()
        assert len(payload) <= MAX_EVENT_BYTES
        assert parse_event(payload, robots=1000, ticks=2**32 - 1) == {**event, **numbers}
