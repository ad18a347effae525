"""Counting rejected messages (what every process logs about garbage it refused) and the per-sender
token bucket, rule by rule: the counts per reason, kind and sender, one warning per reason per
interval with its exact text, the closing summary line."""

from __future__ import annotations

import logging

import pytest

from swarmcore.codec import DecodeError
from swarmcore.rejects import RateLimit, RejectCounter

LOG = logging.getLogger("tests.rejects")


def _refuse(data: bytes, *, width: int) -> bytes:
    if len(data) != width:
        raise DecodeError("size", f"{len(data)} bytes")
    return data


def test_counts_per_reason_kind_and_sender(caplog):
    rejects = RejectCounter(LOG, where="plant", interval_s=3600.0)
    with caplog.at_level(logging.INFO, logger=LOG.name):
        rejects.count("size", what="hold", sender="hold/agent/3")
        rejects.count("size", what="hold", sender="hold/agent/4")
        rejects.count("tag", sender="hold/agent/3")
        rejects.flush()
    assert rejects.counts == {"size": 2, "tag": 1}
    assert rejects.by_kind == {"hold": 2} and rejects.by_sender == {"hold/agent/3": 2, "hold/agent/4": 1}
    assert [(r.levelname, r.getMessage()) for r in caplog.records] == [
        ("WARNING", "plant: rejected message (size), 1 so far"),  # once per reason per hour here
        ("WARNING", "plant: rejected message (tag), 1 so far"),
        ("INFO", "plant: rejected messages by reason: {'size': 2, 'tag': 1}")]


def test_with_no_interval_every_rejection_is_logged_and_nothing_rejected_logs_nothing(caplog):
    rejects = RejectCounter(LOG, where="agent 2", interval_s=0.0)
    with caplog.at_level(logging.INFO, logger=LOG.name):
        rejects.flush()
        for _ in range(3):
            rejects.count("tick")
    assert [r.getMessage() for r in caplog.records] == [f"agent 2: rejected message (tick), {n} so far"
                                                       for n in (1, 2, 3)]


def test_the_default_interval_is_a_second(caplog):
    rejects = RejectCounter(LOG, where="recorder")
    assert rejects.interval_s == 1.0
    with caplog.at_level(logging.WARNING, logger=LOG.name):
        rejects.count("schema")
        rejects.count("schema")  # within the same second
    assert len(caplog.records) == 1


def test_decoded_hands_back_the_message_or_counts_why_not():
    rejects = RejectCounter(LOG, where="orchestrator", interval_s=3600.0)
    assert rejects.decoded(_refuse, b"abcd", width=4) == b"abcd"
    assert rejects.decoded(_refuse, b"abc", what="event", sender="event/agent/1", width=4) is None
    assert rejects.decoded(_refuse, b"ab", width=4) is None
    assert rejects.counts == {"size": 2} and rejects.by_kind == {"event": 1}
    assert rejects.by_sender == {"event/agent/1": 1}
    with pytest.raises(ValueError):  # only a DecodeError is a rejection: anything else is a bug, raised
        rejects.decoded(lambda data: int(data), b"x")


def test_the_token_bucket_allows_a_burst_then_the_rate_per_sender():
    limit = RateLimit(rate_per_s=10.0, burst=3)
    assert [limit.allow("a", now=100.0) for _ in range(4)] == [True, True, True, False]
    assert limit.allow("b", now=100.0)  # another sender's bucket is full
    assert not limit.allow("a", now=100.05) and limit.allow("a", now=100.15)  # 0.1 s: one token back
    slow = RateLimit(rate_per_s=1e-3, burst=3)
    assert [slow.allow("c") for _ in range(4)] == [True, True, True, False]  # on the monotonic clock
