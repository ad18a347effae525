"""The control plane's decoders (progress, hold, nudge, go, events, summary, the recorder's report, steering):
golden values, and whatever bytes or well-formed-but-wrong documents arrive, sealed with the run's secret or not, a
DecodeError with a reason, never anything else."""

from __future__ import annotations

import hashlib
import hmac
import json
import struct

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from swarmcore.codec import (
    MAX_EVENT_BYTES,
    DecodeError,
    EventAck,
    Go,
    Progress,
    RecordingReport,
    Steer,
    SteerReply,
    decode_event,
    decode_event_ack,
    decode_go,
    decode_progress,
    decode_recording,
    decode_steer,
    decode_steer_reply,
    decode_summary,
    decode_tick,
    encode_event,
    encode_event_ack,
    encode_go,
    encode_progress,
    encode_recording,
    encode_steer,
    encode_steer_reply,
    encode_summary,
    encode_tick,
    event_number,
)
from swarmcore.seal import RunSecret, Seal

ROBOTS, TICKS = 6, 1200
SECRET = RunSecret(bytes(range(32)))
KEYS = ["swarm/r/progress", "swarm/r/hold", "swarm/r/go", "swarm/r/event/agent/3", "swarm/r/event/plant",
        "swarm/r/summary", "swarm/r/recording", "swarm/r/event-ack/plant"]  # the key each decoder below listens on


def decoders(receiver: Seal | None = None):
    """Every control-plane decoder, with this test run's expectations, opening seals with ``receiver``."""
    seal = receiver or Seal(SECRET)
    return [
        lambda b: decode_progress(b, ticks=TICKS, seal=seal, key=KEYS[0]),
        lambda b: decode_tick(b, ticks=TICKS, seal=seal, key=KEYS[1]),
        lambda b: decode_go(b, ticks=TICKS, robots=ROBOTS, seal=seal, key=KEYS[2]),
        lambda b: decode_event(b, robots=ROBOTS, ticks=TICKS, source="agent/3", seal=seal, key=KEYS[3]),
        lambda b: decode_event(b, robots=ROBOTS, ticks=TICKS, source="plant", seal=seal, key=KEYS[4]),
        lambda b: decode_summary(b, robots=ROBOTS, ticks=TICKS, seal=seal, key=KEYS[5]),
        lambda b: decode_recording(b, ticks=TICKS, seal=seal, key=KEYS[6]),
        lambda b: decode_event_ack(b, seal=seal, key=KEYS[7]),
    ]


SENDER = Seal(SECRET)


def sealed(data: bytes, which: int) -> bytes:
    """``data`` as the run's own sender would put it on decoder ``which``'s key."""
    return SENDER.seal(data, key=KEYS[which])


def pinned_tag(payload: bytes, *, key: str, sequence: int) -> bytes:
    """The tag as docs/security.md defines it, computed here with hashlib alone."""
    message = key.encode() + b"\x00" + struct.pack("<Q", sequence) + payload
    return hmac.new(SECRET.key, message, hashlib.sha256).digest()[:16]


def test_golden_bytes():
    seal = Seal(SECRET, first_sequence=41)
    assert seal.seal(b"", key="k") == struct.pack("<Q", 41) + pinned_tag(b"", key="k", sequence=41)
    assert encode_progress(tick=7, wall=1.5, seal=seal, key=KEYS[0]) == (
        struct.pack("<Id", 7, 1.5) + struct.pack("<Q", 42)
        + pinned_tag(struct.pack("<Id", 7, 1.5), key=KEYS[0], sequence=42))
    assert encode_tick(116, seal=seal, key=KEYS[1])[:-24] == b"\x74\x00\x00\x00"
    assert encode_go(Go(tick=3, gone=(2,), ready=()), seal=seal, key=KEYS[2])[:-24] == (
        b'{"tick": 3, "gone": [2], "ready": []}')
    assert encode_event_ack(EventAck(boot=0x0102030405060708, upto=9), seal=seal, key=KEYS[7])[:-24] == (
        b"\x08\x07\x06\x05\x04\x03\x02\x01\x09\x00\x00\x00")  # boot u64, then upto u32, little-endian
    assert pinned_tag(b"", key="k", sequence=41).hex() == "f55c7e02ce4b8eb2807e12f6773f9768"  # pinned once


def test_round_trips():
    progress, tick, go, agent_event, _, summary_of, recording, ack = decoders()
    assert ack(encode_event_ack(EventAck(boot=2**64 - 1, upto=2**32 - 1), seal=SENDER, key=KEYS[7])) == EventAck(
        boot=2**64 - 1, upto=2**32 - 1)
    numbered = {"kind": "lost", "robot": 3, "tick": 10, "boot": 2**64 - 1, "seq": 2**32 - 1, "resent": True}
    assert agent_event(encode_event(numbered, seal=SENDER, key=KEYS[3])) == numbered
    assert progress(encode_progress(tick=TICKS, wall=2.0, seal=SENDER, key=KEYS[0])) == Progress(tick=TICKS, wall=2.0)
    assert tick(encode_tick(0, seal=SENDER, key=KEYS[1])) == 0
    g = Go(tick=116, gone=(6,), ready=(1, 2))
    assert go(encode_go(g, seal=SENDER, key=KEYS[2])) == g
    event = {"kind": "rewired", "robot": 3, "lost": 4, "to": 5, "tick": 10, "absorbed": [0.5, -0.25]}
    assert agent_event(encode_event(event, seal=SENDER, key=KEYS[3])) == event
    summary = {"robots": ROBOTS, "events": [{"kind": "launch", "tick": None, "wall_s": 0.1, "source": "x"}]}
    assert summary_of(encode_summary(summary, seal=SENDER, key=KEYS[5])) == summary
    report = RecordingReport(missing=(3, 4, TICKS), path="run/recording.rrd", resent=(0, 7, 8))
    assert recording(encode_recording(report, ticks=TICKS, seal=SENDER, key=KEYS[6])) == report
    # a report without "resent" (what a recorder before that field sent) names none
    old = SENDER.seal(b'{"missing": [3], "ticks": %d, "path": "r.rrd"}' % TICKS, key=KEYS[6])
    assert recording(old) == RecordingReport(missing=(3,), path="r.rrd", resent=())
    for bad in ([-1], [TICKS + 1], ["3"], 3):
        with pytest.raises(DecodeError):
            recording(SENDER.seal(json.dumps({"missing": [], "path": "r.rrd", "resent": bad}).encode(), key=KEYS[6]))


def test_unsealed_altered_moved_or_replayed_messages_are_refused():
    """The issue's messages without a seal; a seen message altered, put on another key, or again."""
    progress, tick, go, agent_event, plant_event, summary_of, recording, ack = decoders()
    for decoder, data in [(recording, b'{"missing": []}'), (summary_of, b"1"), (go, b'{"tick": 3, "gone": []}'),
                          (ack, struct.pack("<QI", 1, 2)),
                          (tick, struct.pack("<I", 3)), (progress, struct.pack("<Id", 3, 1.0)),
                          (agent_event, b'{"kind": "lost", "robot": 3}'), (plant_event, b"")]:
        assert outcome(decoder, data) == "tag"
    hold = encode_tick(5, seal=SENDER, key=KEYS[1])
    assert tick(hold) == 5
    assert outcome(tick, hold) == "replay"  # seen before
    altered = bytearray(encode_tick(6, seal=SENDER, key=KEYS[1]))
    altered[0] = 7  # tick 6 -> 7, the tag left as it was
    assert outcome(tick, bytes(altered)) == "tag"
    nudge = encode_tick(8, seal=SENDER, key="swarm/r/nudge")  # a nudge put on the hold key
    assert outcome(tick, nudge) == "tag"
    stranger = Seal(RunSecret(bytes(32)))  # another run's (or a guessed) secret
    assert outcome(tick, encode_tick(9, seal=stranger, key=KEYS[1])) == "tag"


WRONG = [  # (decoder index, bytes, reason): the messages first
    (5, b"1", "schema"),  # b"1" on the event log crashed the recorder
    (3, b"1", "schema"),
    (2, b'{"tick": 3000, "gone": 5}', "tick"),  # crashed the plant
    (2, b'{"tick": 30, "gone": 5}', "schema"),
    (2, b'{"tick": 30, "gone": [7]}', "robot"),
    (2, b'{"tick": 30, "gone": [true]}', "robot"),
    (2, b'{"tick": "30"}', "schema"),
    (2, b'{"tick": 30, "extra": 1}', "schema"),
    (2, b'{"tick": -1}', "tick"),
    (1, struct.pack("<I", 3000), "tick"),  # a hold past the end
    (1, b"\x00\x00\x00", "size"),
    (0, struct.pack("<Id", 5, float("nan")), "nonfinite"),
    (0, struct.pack("<Id", 2**32 - 1, 1.0), "tick"),
    (3, b'{"kind": "lost", "robot": 4}', "speaker"),  # agent 3 speaking for robot 4
    (3, b'{"kind": "lost", "robot": 99}', "robot"),
    (3, b'{"kind": "lost", "tick": 99999}', "tick"),
    (3, b'{"kind": 5}', "schema"),
    (3, b'{"kind": "x", "wall_s": [1]}', "schema"),
    (3, b'{"kind": "x", "nested": {"a": 1}}', "schema"),
    (3, b'{"kind": "x", "v": NaN}', "json"),
    (3, b'{"kind": "x", "v": Infinity}', "json"),
    (3, b"[" * 17000, "size"),
    (3, b"[" * 4000, "json"),
    (3, b'{"kind": "' + b"x" * MAX_EVENT_BYTES + b'"}', "size"),
    (3, b"\xff\xfe", "json"),
    (5, b'{"events": [1]}', "schema"),
    (5, b'{"events": [{"kind": "x", "wall_s": {}}]}', "schema"),
    (5, b'{"events": {}}', "schema"),
]


WRONG += [  # an event's delivery numbers (swarmcore.delivery), and their confirmation
    (3, b'{"kind": "x", "boot": 1, "seq": -1}', "schema"),
    (3, b'{"kind": "x", "boot": 1, "seq": 4294967296}', "schema"),
    (3, b'{"kind": "x", "boot": 1, "seq": 2.0}', "schema"),
    (3, b'{"kind": "x", "boot": 1, "seq": true}', "schema"),
    (3, b'{"kind": "x", "boot": -1, "seq": 0}', "schema"),
    (3, b'{"kind": "x", "boot": 18446744073709551616, "seq": 0}', "schema"),
    (3, b'{"kind": "x", "boot": "1", "seq": 0}', "schema"),
    (3, b'{"kind": "x", "seq": 0}', "schema"),  # one without the other
    (4, b'{"kind": "x", "boot": 1}', "schema"),
    (7, b"\x00" * 11, "size"),
    (7, b"\x00" * 13, "size"),
    (7, b"", "size"),
]


WRONG += [
    (6, b'{"missing": [1, -1]}', "tick"),
    (6, b'{"missing": [1, 2.5]}', "schema"),
    (6, b'{"missing": "all"}', "schema"),
    (6, b'{"missing": [], "path": 3}', "schema"),
]


@pytest.mark.parametrize("which,data,reason", WRONG, ids=[f"{k}-{reason}" for k, (_, _, reason) in enumerate(WRONG)])
def test_wrong_messages_are_refused_with_a_reason(which, data, reason):
    """Sealed by the run's own sender (so the seal passes): the decoder's own check refuses them."""
    with pytest.raises(DecodeError) as info:
        decoders()[which](sealed(data, which))
    assert info.value.reason == reason


def outcome(decoder, data):
    """What a decoder makes of ``data``: a value, or the DecodeError's reason; any other exception escapes."""
    try:
        return decoder(data)
    except DecodeError as exc:
        return exc.reason


@given(data=st.binary(max_size=300))
@settings(max_examples=300, deadline=None)
def test_random_bytes_never_raise_anything_but_decode_error(data):
    for which, decoder in enumerate(decoders()):
        assert outcome(decoder, data) in ("tag", "size")  # unsealed: refused before anything reads it
        outcome(decoder, sealed(data, which))  # sealed: the decoder's own checks


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(min_value=-2**70, max_value=2**70) | st.floats() | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=8)


@given(doc=st.dictionaries(st.sampled_from(["kind", "tick", "robot", "gone", "ready", "wall_s", "source", "events",
                                            "x"]), json_values, max_size=6))
@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow], deadline=None)
def test_well_formed_but_wrong_documents_never_raise_anything_but_decode_error(doc):
    data = json.dumps(doc).encode()  # NaN and Infinity included: json.dumps writes them
    for which, decoder in enumerate(decoders()):
        result = outcome(decoder, sealed(data, which))
        if which in (3, 4) and isinstance(result, dict) and "robot" in result:  # an event passed: within the run
            assert 1 <= result["robot"] <= ROBOTS
        if isinstance(result, Go):
            assert 0 <= result.tick <= TICKS and all(1 <= i <= ROBOTS for i in result.gone + result.ready)


@given(tick=st.integers(min_value=0, max_value=2**32 - 1), robot=st.integers(min_value=-5, max_value=20),
       speaker=st.integers(min_value=1, max_value=ROBOTS))
def test_a_robot_speaks_only_for_itself_and_ticks_stay_in_the_run(tick, robot, speaker):
    key = f"swarm/r/event/agent/{speaker}"
    data = encode_event({"kind": "lost", "robot": robot, "tick": tick}, seal=SENDER, key=key)
    receiver = Seal(SECRET)
    result = outcome(lambda b: decode_event(b, robots=ROBOTS, ticks=TICKS, source=f"agent/{speaker}", seal=receiver,
                                            key=key), data)
    ok = robot == speaker and tick <= TICKS
    assert (result == {"kind": "lost", "robot": robot, "tick": tick}) == ok
    assert outcome(decoders(receiver)[1], encode_tick(tick, seal=SENDER, key=KEYS[1])) == (
        tick if tick <= TICKS else "tick")


NONCE = "0123456789abcdef" * 2


def test_golden_bytes_of_the_json_kinds():
    """The payload (before the 24-byte seal) of every JSON kind, key order included, spelled out."""
    seal = Seal(SECRET)
    event = encode_event({"kind": "lost", "robot": 3, "tick": 10, "wall_s": 0.5}, seal=seal, key=KEYS[3])
    assert event[:-24] == b'{"kind": "lost", "robot": 3, "tick": 10, "wall_s": 0.5}'
    numbered = encode_event({"kind": "lost", "robot": 3, "boot": 7, "seq": 2}, seal=seal, key=KEYS[3])
    assert numbered[:-24] == b'{"kind": "lost", "robot": 3, "boot": 7, "seq": 2}'
    summary = encode_summary({"status": "completed", "events": []}, seal=seal, key=KEYS[5])
    assert summary[:-24] == b'{"status": "completed", "events": []}'
    report = encode_recording(RecordingReport(missing=(4, 7), path="r.rrd"), ticks=9, seal=seal, key=KEYS[6])
    assert report[:-24] == b'{"missing": [4, 7], "ticks": 9, "path": "r.rrd"}'
    report = encode_recording(RecordingReport(missing=(), path="r.rrd", resent=(2, 3)), ticks=9, seal=seal,
                              key=KEYS[6])
    assert report[:-24] == b'{"missing": [], "ticks": 9, "path": "r.rrd", "resent": [2, 3]}'
    request = encode_steer(Steer(command="step", ticks=5, nonce=NONCE), to_plant=False, seal=seal, key="c")
    assert request[:-24] == b'{"command": "step", "ticks": 5, "nonce": "' + NONCE.encode() + b'"}'
    command = encode_steer(Steer(command="pause", seq=3, nonce=NONCE), to_plant=True, seal=seal, key="s")
    assert command[:-24] == b'{"command": "pause", "ticks": 0, "seq": 3}'
    reply = encode_steer_reply(SteerReply(ok=False, message="ended", state="ended", tick=None, nonce=NONCE),
                               seal=seal, key="c")
    assert reply[:-24] == b'{"ok": false, "message": "ended", "state": "ended", "tick": null, "nonce": "' + (
        NONCE.encode() + b'"}')


NUMERIC_FIELDS = [  # (decoder index or steering kind, a document with a number field "@" to spoil)
    (2, '{"tick": @}'), (2, '{"tick": 3, "gone": [@]}'), (2, '{"tick": 3, "ready": [@]}'),
    (3, '{"kind": "lost", "robot": @}'), (3, '{"kind": "x", "tick": @}'), (3, '{"kind": "x", "wall_s": @}'),
    (3, '{"kind": "x", "absorbed": [0.5, @]}'), (4, '{"kind": "x", "value": @}'),
    (4, '{"kind": "x", "boot": 1, "seq": @}'), (4, '{"kind": "x", "boot": @, "seq": 1}'),
    (5, '{"events": [], "errors": {"final": @}}'), (5, '{"events": [{"kind": "x", "wall_s": @}]}'),
    (6, '{"missing": [@], "path": ""}'),
    ("request", '{"command": "step", "ticks": @, "nonce": "' + NONCE + '"}'),
    ("command", '{"command": "step", "ticks": 1, "seq": @}'),
    ("reply", '{"ok": true, "message": "", "state": "paused", "tick": @, "nonce": "' + NONCE + '"}'),
]


def steering(which: str, data: bytes):
    seal = Seal(SECRET)
    sealed_ = SENDER.seal(data, key="swarm/r/ctl")
    if which == "request":
        return decode_steer(sealed_, ticks=TICKS, to_plant=False, seal=seal, key="swarm/r/ctl")
    if which == "command":
        return decode_steer(sealed_, ticks=TICKS, to_plant=True, seal=seal, key="swarm/r/ctl")
    return decode_steer_reply(sealed_, nonce=NONCE, seal=seal, key="swarm/r/ctl")


@pytest.mark.parametrize("which,template", NUMERIC_FIELDS, ids=[f"{k}-{w}" for k, (w, _) in enumerate(NUMERIC_FIELDS)])
def test_a_non_finite_number_in_any_field_of_a_json_kind_is_refused(which, template):
    """NaN, Infinity and -Infinity (not JSON, but json.dumps writes them) and 1e999 (JSON, but inf as a float):
    in every numeric field of every JSON kind, refused as not strict JSON; the same document with a finite
    number is not refused for that reason."""
    def decode(data: bytes):
        if isinstance(which, str):
            return outcome(lambda b: steering(which, b), data)
        return outcome(decoders()[which], sealed(data, which))

    for bad in ("NaN", "Infinity", "-Infinity", "1e999", "-1e999"):
        assert decode(template.replace("@", bad).encode()) == "json", bad
    assert decode(template.replace("@", "1").encode()) != "json"


def test_the_number_of_a_refused_event_is_read_when_it_can_be():
    """The orchestrator confirms a sealed event it refuses (too big, a wrong field) by its number, so
    that its sender stops putting it (swarmcore.delivery); what has no readable number gives None."""
    big = json.dumps({"kind": "x", "pad": "a" * 20000, "boot": 7, "seq": 3}).encode()
    assert outcome(decoders()[4], sealed(big, 4)) == "size"
    assert event_number(big) == (7, 3)
    assert event_number(b'{"kind": "lost", "robot": 99, "boot": 2, "seq": 0}') == (2, 0)  # refused as "robot"
    for payload in (b"", b"[1]", b"{", b'{"boot": 1}', b'{"seq": 1}', b'{"boot": 1, "seq": -1}',
                    b'{"boot": -1, "seq": 1}', b'{"boot": 1, "seq": 4294967296}', b'{"boot": true, "seq": 1}',
                    b'{"boot": 1, "seq": 1.0}', b'{"boot": 1, "seq": NaN}', b'{"boot": 18446744073709551616, "seq": 1}',
                    json.dumps({"pad": "a" * 70000, "boot": 1, "seq": 1}).encode()):  # past MAX_REFUSED_EVENT_BYTES
        assert event_number(payload) is None, payload[:40]
