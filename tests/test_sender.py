"""swarmcore.process.Sender: puts outside the state lock; close waits for those in flight, and none follow it."""

import threading

from swarmcore.process import Sender


class Gate:
    """A publisher whose put holds until the test opens the gate (a put waiting for room in Zenoh's queue)."""

    def __init__(self) -> None:
        self.entered = threading.Event()
        self.release = threading.Event()
        self.payloads: list[bytes] = []

    def put(self, data: bytes) -> None:
        self.entered.set()
        assert self.release.wait(10)
        self.payloads.append(data)


def test_close_waits_for_the_put_in_flight_and_no_put_follows():
    sender, gate = Sender(), Gate()
    putting = threading.Thread(target=sender.send, args=([(gate, b"a"), (gate, b"b")],))
    putting.start()
    assert gate.entered.wait(10)
    closed = threading.Event()
    closing = threading.Thread(target=lambda: (sender.close(timeout_s=10), closed.set()))
    closing.start()
    assert not closed.wait(0.2)  # the put is still in flight: close is waiting for it
    gate.release.set()
    assert closed.wait(10)
    putting.join(10)
    closing.join(10)
    assert gate.payloads == [b"a", b"b"]  # both items of the send that was under way
    sender.send([(gate, b"c")])
    assert gate.payloads == [b"a", b"b"]  # after close: nothing


def test_close_with_nothing_in_flight_returns_at_once_and_sends_nothing_after():
    sender, gate = Sender(), Gate()
    gate.release.set()
    sender.send([(gate, b"a")])
    sender.send([])
    done = threading.Event()
    threading.Thread(target=lambda: (sender.close(timeout_s=10), done.set())).start()
    assert done.wait(5)
    sender.send([(gate, b"b")])
    assert gate.payloads == [b"a"]
