"""The seal's rules one by one, written from its docstring and docs/security.md: the exact refusals,
the shortest sealed message, a sender whose clock stands still, a key's window after it was pruned,
and the one-line errors of a secret file that cannot be read."""

from __future__ import annotations

import pytest

from swarmcore import seal as seal_module
from swarmcore.codec import DecodeError
from swarmcore.errors import ConfigError
from swarmcore.seal import REPLAY_WINDOW_NS, TRAILER, RunSecret, Seal, secret_from

SECRET, KEY = RunSecret(bytes(range(32))), "swarm/r/event/agent/1"


def _refused(data: bytes, *, opener: Seal) -> str:
    with pytest.raises(DecodeError) as info:
        opener.open(data, key=KEY)
    return str(info.value)


def test_the_refusals_say_exactly_this():
    sender, opener = Seal(SECRET, first_sequence=5), Seal(SECRET)
    assert TRAILER.size == 24
    assert _refused(b"x" * 23, opener=opener) == "tag: 23 bytes: too short to be sealed"
    assert _refused(b"x" * 24, opener=opener) == "tag: not sealed with this run's secret"
    data = sender.seal(b"payload", key=KEY)
    assert opener.open(data, key=KEY) == b"payload"
    assert _refused(data, opener=opener) == f"replay: sequence number 5 on {KEY} was seen before"


def test_an_empty_payload_seals_to_the_trailer_alone_and_opens():
    data = Seal(SECRET).seal(b"", key=KEY)
    assert len(data) == TRAILER.size and Seal(SECRET).open(data, key=KEY) == b""


def test_a_sender_whose_clock_stands_still_counts_up_by_one(monkeypatch):
    monkeypatch.setattr(seal_module.time, "time_ns", lambda: 10**18)
    sender, opener = Seal(SECRET), Seal(SECRET)
    sequences = []
    for _ in range(3):
        data = sender.seal(b"p", key=KEY)
        sequences.append(TRAILER.unpack_from(data, len(data) - TRAILER.size)[0])
        assert opener.open(data, key=KEY) == b"p"  # none refused as a replay of the one before
    assert sequences == [10**18, 10**18 + 1, 10**18 + 2]


def test_after_the_window_is_pruned_a_recent_message_still_passes_only_once():
    sender, opener = Seal(SECRET, first_sequence=1), Seal(SECRET)
    sent = [sender.seal(b"p", key=KEY) for _ in range(3000)]  # past the first prune (1024 taken)
    for data in sent:
        opener.open(data, key=KEY)
    for data in (sent[-1], sent[-500], sent[1500], sent[0]):
        assert _refused(data, opener=opener).startswith("replay: ")
    late = Seal(SECRET, first_sequence=3001 + REPLAY_WINDOW_NS)
    opener.open(late.seal(b"p", key=KEY), key=KEY)  # the window moves on: the old ones are now too old
    assert _refused(sent[-1], opener=opener).startswith("replay: ")


def test_a_secret_file_that_cannot_be_read_is_one_line_naming_why(tmp_path):
    missing = tmp_path / "run.key"
    with pytest.raises(ConfigError) as info:
        secret_from(secret_file=missing, environ={})
    assert str(info.value) == f"--secret-file {missing}: cannot read it (No such file or directory)"
    text = tmp_path / "text.key"
    text.write_text("é" * 64, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        secret_from(secret_file=text, environ={})
    assert str(info.value) == (f"--secret-file {text}: cannot read it ('ascii' codec can't decode byte 0xc3 "
                               f"in position 0: ordinal not in range(128))")
