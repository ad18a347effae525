"""The run's secret and the seal of the control plane: tags, replays, how a process gets the secret."""

from __future__ import annotations

import os
import stat
import struct

import pytest

from swarmcore.codec import DecodeError
from swarmcore.errors import ConfigError
from swarmcore.seal import REPLAY_WINDOW_NS, SECRET_ENV, RunSecret, Seal, secret_from

SECRET = RunSecret(b"\x07" * 32)
KEY = "swarm/run1/hold"


def reason(seal: Seal, data: bytes, key: str = KEY) -> str | bytes:
    try:
        return seal.open(data, key=key)
    except DecodeError as exc:
        return exc.reason


def test_a_sealed_message_opens_once_with_its_payload():
    sender, receiver = Seal(SECRET), Seal(SECRET)
    data = sender.seal(b"\x05\x00\x00\x00", key=KEY)
    assert len(data) == 4 + 24
    assert receiver.open(data, key=KEY) == b"\x05\x00\x00\x00"
    assert reason(receiver, data) == "replay"
    assert Seal(SECRET).open(data, key=KEY) == b"\x05\x00\x00\x00"  # another receiver has not seen it


@pytest.mark.parametrize("position", [0, 3, 4, 11, 12, 27])  # payload, sequence number, tag
def test_any_altered_byte_breaks_the_tag(position):
    data = bytearray(Seal(SECRET).seal(b"\x05\x00\x00\x00", key=KEY))
    data[position] ^= 0x01
    assert reason(Seal(SECRET), bytes(data)) == "tag"


def test_without_the_secret_nothing_opens():
    data = Seal(SECRET).seal(b"x", key=KEY)
    assert reason(Seal(RunSecret(b"\x08" * 32)), data) == "tag"  # another secret
    assert reason(Seal(SECRET), data, key="swarm/run1/nudge") == "tag"  # another key
    assert reason(Seal(SECRET), data, key="swarm/run2/hold") == "tag"  # another run's key
    for short in (b"", b"x", data[:-1], data[1:]):
        assert reason(Seal(SECRET), short) == "tag"


def test_out_of_order_within_the_window_passes_once_and_older_is_refused():
    sender, receiver = Seal(SECRET, first_sequence=10**11), Seal(SECRET)
    messages = [sender.seal(bytes([i]), key=KEY) for i in range(5)]
    for i in (2, 0, 4, 1, 3):  # two threads of one sender may put out of order
        assert receiver.open(messages[i], key=KEY) == bytes([i])
    assert [reason(receiver, m) for m in messages] == ["replay"] * 5
    inside = Seal(SECRET, first_sequence=10**11 + 5 - REPLAY_WINDOW_NS).seal(b"late", key=KEY)  # just inside
    assert receiver.open(inside, key=KEY) == b"late"
    late = Seal(SECRET, first_sequence=10**11 + 4 - REPLAY_WINDOW_NS).seal(b"old", key=KEY)  # as old as the window
    assert reason(receiver, late) == "replay"


def test_the_taken_numbers_stay_bounded_and_none_passes_twice():
    sender, receiver = Seal(SECRET, first_sequence=REPLAY_WINDOW_NS), Seal(SECRET)
    step = Seal(SECRET, first_sequence=0)
    first = sender.seal(b"0", key=KEY)
    receiver.open(first, key=KEY)
    for k in range(1, 5000):  # a message every 10 ms of sequence numbers: the window holds 1000 of them
        step._last = REPLAY_WINDOW_NS + k * 10**7 - 1
        receiver.open(step.seal(b"n", key=KEY), key=KEY)
    assert len(receiver._windows[KEY].taken) <= 2 * 1000 + 1024
    assert reason(receiver, first) == "replay"  # long pruned, still refused: below the window


def test_a_restarted_sender_and_a_second_sender_pass():
    """Sequence numbers follow the nanosecond clock: a restarted agent's events pass, and so do two
    senders of one key (two ``swarm ctl``) whose messages arrive in either order."""
    receiver = Seal(SECRET)
    first = Seal(SECRET)
    for _ in range(100):
        receiver.open(first.seal(b"e", key=KEY), key=KEY)
    assert receiver.open(Seal(SECRET).seal(b"again", key=KEY), key=KEY) == b"again"
    a, b = Seal(SECRET), Seal(SECRET)
    early, later = a.seal(b"a", key=KEY), b.seal(b"b", key=KEY)
    assert receiver.open(later, key=KEY) == b"b" and receiver.open(early, key=KEY) == b"a"


def test_the_tag_covers_exactly_key_sequence_and_payload():
    import hashlib
    import hmac

    data = Seal(SECRET, first_sequence=7).seal(b"payload", key=KEY)
    sequence, tag = struct.unpack("<Q16s", data[-24:])
    assert sequence == 7 and data[:-24] == b"payload"
    assert tag == hmac.new(SECRET.key, KEY.encode() + b"\x00" + (7).to_bytes(8, "little") + b"payload",
                           hashlib.sha256).digest()[:16]


def test_the_secret_comes_from_the_environment_or_a_file(tmp_path):
    secret = RunSecret.generate()
    assert secret != RunSecret.generate() and len(secret.key) == 32
    assert secret.to_hex() not in repr(secret)
    assert secret_from(secret_file=None, environ={SECRET_ENV: secret.to_hex()}) == secret
    path = tmp_path / "run.key"
    secret.write(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert secret_from(secret_file=path, environ={}) == secret
    with pytest.raises(FileExistsError):
        secret.write(path)  # never over another file


@pytest.mark.parametrize("secret_file,environ,says", [
    (None, {}, "no run secret"),
    (None, {SECRET_ENV: "abc"}, "64 hex digits"),
    (None, {SECRET_ENV: "zz" * 32}, "64 hex digits"),
    ("missing", {}, "cannot read it"),
])
def test_a_missing_or_malformed_secret_is_one_line(tmp_path, secret_file, environ, says):
    with pytest.raises(ConfigError) as info:
        secret_from(secret_file=None if secret_file is None else tmp_path / secret_file, environ=environ)
    assert says in str(info.value) and "\n" not in str(info.value)
