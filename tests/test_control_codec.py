"""The control plane's decoders (progress, hold, nudge, go, events, summary): golden values, and whatever
bytes or well-formed-but-wrong documents arrive, a DecodeError with a reason, never anything else."""

from __future__ import annotations

import json
import struct

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from swarmcore.codec import (
    MAX_EVENT_BYTES,
    DecodeError,
    Go,
    Progress,
    decode_event,
    decode_go,
    decode_progress,
    decode_summary,
    decode_tick,
    encode_event,
    encode_go,
    encode_progress,
    encode_tick,
)

ROBOTS, TICKS = 6, 1200


def decoders():
    """Every control-plane decoder, with this test run's expectations."""
    return [
        lambda b: decode_progress(b, ticks=TICKS),
        lambda b: decode_tick(b, ticks=TICKS),
        lambda b: decode_go(b, ticks=TICKS, robots=ROBOTS),
        lambda b: decode_event(b, robots=ROBOTS, ticks=TICKS, source="agent/3"),
        lambda b: decode_event(b, robots=ROBOTS, ticks=TICKS, source="plant"),
        lambda b: decode_summary(b, robots=ROBOTS, ticks=TICKS),
    ]


def test_golden_bytes():
    assert encode_progress(tick=7, wall=1.5) == struct.pack("<Id", 7, 1.5)
    assert encode_tick(116) == b"\x74\x00\x00\x00"
    assert encode_go(Go(tick=3, gone=(2,), ready=())) == b'{"tick": 3, "gone": [2], "ready": []}'


def test_round_trips():
    assert decode_progress(encode_progress(tick=TICKS, wall=2.0), ticks=TICKS) == Progress(tick=TICKS, wall=2.0)
    assert decode_tick(encode_tick(0), ticks=TICKS) == 0
    go = Go(tick=116, gone=(6,), ready=(1, 2))
    assert decode_go(encode_go(go), ticks=TICKS, robots=ROBOTS) == go
    event = {"kind": "rewired", "robot": 3, "lost": 4, "to": 5, "tick": 10, "absorbed": [0.5, -0.25]}
    assert decode_event(encode_event(event), robots=ROBOTS, ticks=TICKS, source="agent/3") == event
    summary = {"robots": ROBOTS, "events": [{"kind": "launch", "tick": None, "wall_s": 0.1, "source": "x"}]}
    assert decode_summary(json.dumps(summary).encode(), robots=ROBOTS, ticks=TICKS) == summary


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
    (3, b"[" * 5000, "size"),
    (3, b"[" * 4000, "json"),
    (3, b'{"kind": "' + b"x" * MAX_EVENT_BYTES + b'"}', "size"),
    (3, b"\xff\xfe", "json"),
    (5, b'{"events": [1]}', "schema"),
    (5, b'{"events": [{"kind": "x", "wall_s": {}}]}', "schema"),
    (5, b'{"events": {}}', "schema"),
]


@pytest.mark.parametrize("which,data,reason", WRONG, ids=[f"{w}-{d[:24]!r}" for w, d, _ in WRONG])
def test_wrong_messages_are_refused_with_a_reason(which, data, reason):
    with pytest.raises(DecodeError) as info:
        decoders()[which](data)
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
    for decoder in decoders():
        outcome(decoder, data)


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
        result = outcome(decoder, data)
        if which in (3, 4) and isinstance(result, dict) and "robot" in result:  # an event passed: within the run
            assert 1 <= result["robot"] <= ROBOTS
        if isinstance(result, Go):
            assert 0 <= result.tick <= TICKS and all(1 <= i <= ROBOTS for i in result.gone + result.ready)


@given(tick=st.integers(min_value=0, max_value=2**32 - 1), robot=st.integers(min_value=-5, max_value=20),
       speaker=st.integers(min_value=1, max_value=ROBOTS))
def test_a_robot_speaks_only_for_itself_and_ticks_stay_in_the_run(tick, robot, speaker):
    data = encode_event({"kind": "lost", "robot": robot, "tick": tick})
    result = outcome(lambda b: decode_event(b, robots=ROBOTS, ticks=TICKS, source=f"agent/{speaker}"), data)
    ok = robot == speaker and tick <= TICKS
    assert (result == {"kind": "lost", "robot": robot, "tick": tick}) == ok
    assert outcome(lambda b: decode_tick(b, ticks=TICKS), encode_tick(tick)) == (tick if tick <= TICKS else "tick")
