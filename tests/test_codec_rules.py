"""The codec's rules one by one, written from docs/protocol.md: every refusal's reason and full text, every
boundary on both sides, the steering messages decoded, the coupled layout of every width.

A receiver takes each sealed sequence number once, so each decode below opens with a fresh receiver.
"""

from __future__ import annotations

import json
import math
import struct

import pytest

from swarmcore import codec
from swarmcore.codec import (
    MAX_EVENT_BYTES,
    MAX_TICK,
    DecodeError,
    Go,
    Kind,
    Progress,
    RecordingReport,
    Steer,
    SteerReply,
    CoupledMsg,
    coupled_layout,
    decode,
    decode_coupled,
    decode_event,
    decode_go,
    decode_progress,
    decode_recording,
    decode_steer,
    decode_steer_reply,
    decode_summary,
    decode_tick,
    encode,
    encode_event,
    encode_steer,
    parse_event,
)
from swarmcore.seal import RunSecret, Seal

ROBOTS, TICKS = 6, 1200
SECRET = RunSecret(bytes(range(32)))
SENDER = Seal(SECRET)
KEY = "swarm/r/any"
NONCE = "0123456789abcdef" * 2


def sealed(payload: bytes | str) -> bytes:
    return SENDER.seal(payload.encode() if isinstance(payload, str) else payload, key=KEY)


def opened_by(decoder):
    """``decoder`` on a payload as the run's sender seals it, opened by a fresh receiver."""
    return lambda payload: decoder(sealed(payload), seal=Seal(SECRET), key=KEY)


def progress(p):
    return opened_by(lambda d, **kw: decode_progress(d, ticks=TICKS, **kw))(p)


def tick(p):
    return opened_by(lambda d, **kw: decode_tick(d, ticks=TICKS, **kw))(p)


def go(p):
    return opened_by(lambda d, **kw: decode_go(d, ticks=TICKS, robots=ROBOTS, **kw))(p)


def event(p, source="agent/3"):
    return opened_by(lambda d, **kw: decode_event(d, robots=ROBOTS, ticks=TICKS, source=source, **kw))(p)


def summary(p):
    return opened_by(lambda d, **kw: decode_summary(d, robots=ROBOTS, ticks=TICKS, **kw))(p)


def recording(p):
    return opened_by(lambda d, **kw: decode_recording(d, ticks=TICKS, **kw))(p)


def request(p):
    return opened_by(lambda d, **kw: decode_steer(d, ticks=TICKS, to_plant=False, **kw))(p)


def command(p):
    return opened_by(lambda d, **kw: decode_steer(d, ticks=TICKS, to_plant=True, **kw))(p)


def reply(p):
    return opened_by(lambda d, **kw: decode_steer_reply(d, nonce=NONCE, **kw))(p)


def refused(decoder, payload) -> tuple[str, str]:
    """The DecodeError's (reason, text) of ``decoder`` (one of the functions above) on ``payload``."""
    with pytest.raises(DecodeError) as err:
        decoder(payload)
    return err.value.reason, str(err.value)


def doc(**fields) -> str:
    return json.dumps(fields)


# ------------------------------------------------------------------ the small structs


def test_progress_and_tick_sizes_and_their_last_tick():
    assert progress(struct.pack("<Id", TICKS, 2.5)) == Progress(tick=TICKS, wall=2.5)
    assert refused(progress, struct.pack("<Id", TICKS + 1, 2.5)) == ("tick", "tick: 1201 > 1200")
    assert refused(progress, b"\x00" * 11) == ("size", "size: 11 bytes, expected 12")
    assert refused(progress, struct.pack("<Id", 1, math.inf)) == ("nonfinite", "nonfinite")
    assert tick(struct.pack("<I", TICKS)) == TICKS
    assert refused(tick, struct.pack("<I", TICKS + 1)) == ("tick", "tick: 1201 > 1200")
    assert refused(tick, b"\x00" * 3) == ("size", "size: 3 bytes, expected 4")


def test_a_sealed_message_over_its_kinds_limit_is_refused_by_size_before_its_seal_is_opened():
    data = sealed(b"\x00" * 13)  # progress: 12 bytes and the 24 of the seal at most
    with pytest.raises(DecodeError) as err:
        decode_progress(data, ticks=TICKS, seal=Seal(SECRET), key=KEY)
    assert (err.value.reason, str(err.value)) == ("size", "size: 37 bytes, at most 36")


# ------------------------------------------------------------------ JSON objects


def test_json_objects_only_and_the_event_size_limit_on_both_sides():
    assert refused(go, "[1]") == ("schema", "schema: not a JSON object")
    assert refused(go, "{") == ("json", "json")
    base = {"kind": "x", "pad": ""}
    base["pad"] = "a" * (MAX_EVENT_BYTES - len(json.dumps(base)))
    payload = json.dumps(base).encode()
    assert len(payload) == MAX_EVENT_BYTES
    assert parse_event(payload, robots=ROBOTS, ticks=TICKS) == base
    with pytest.raises(DecodeError) as err:
        parse_event(payload[:-2] + b'a"}', robots=ROBOTS, ticks=TICKS)
    assert (err.value.reason, str(err.value)) == ("size", "size: 16385 bytes, at most 16384")


def test_go_rules():
    assert go(doc(tick=0)) == Go(tick=0, gone=(), ready=())  # gone and ready may be absent
    assert go(doc(tick=TICKS, gone=[1, 6], ready=[1, 2, 3, 4, 5, 6])) == Go(tick=TICKS, gone=(1, 6),
                                                                            ready=(1, 2, 3, 4, 5, 6))
    assert refused(go, doc(tick=1, other=1)) == ("schema", "schema: unknown keys")
    assert refused(go, doc(gone=[])) == ("schema", "schema: tick must be an integer")
    assert refused(go, doc(tick=True)) == ("schema", "schema: tick must be an integer")
    assert refused(go, doc(tick=-1)) == ("tick", "tick: -1 outside 0..1200")
    assert refused(go, doc(tick=TICKS + 1)) == ("tick", "tick: 1201 outside 0..1200")
    assert refused(go, doc(tick=1, gone=[1] * 7)) == ("schema", "schema: gone must be a list of at most 6 robots")
    assert refused(go, doc(tick=1, gone=3)) == ("schema", "schema: gone must be a list of at most 6 robots")
    assert refused(go, doc(tick=1, gone=[0])) == ("robot", "robot: gone names a robot outside 1..6")
    assert refused(go, doc(tick=1, ready=[7])) == ("robot", "robot: ready names a robot outside 1..6")
    assert refused(go, doc(tick=1, ready=[True])) == ("robot", "robot: ready names a robot outside 1..6")


def test_event_rules():
    ok = {"kind": "k", "tick": TICKS, "robot": 3, "wall_s": 1, "source": "x", "v": [1, "a", None, 0.5, True]}
    assert event(json.dumps(ok)) == ok
    assert event(doc(kind="k" * 64, tick=None, **{"k" * 64: 1})) == {"kind": "k" * 64, "tick": None, "k" * 64: 1}
    assert refused(event, doc(kind="k", **{"k" * 65: 1})) == ("schema", "schema: a key is too long")
    assert refused(event, doc(kind="k", v={"a": 1})) == ("schema", "schema: v must be a number, string or list of them")
    assert refused(event, doc(kind="k", v=[[1]])) == ("schema", "schema: v must be a number, string or list of them")
    assert refused(event, doc(kind="k", wall_s="1")) == ("schema", "schema: wall_s must be a number")
    assert refused(event, doc(kind="k", wall_s=True)) == ("schema", "schema: wall_s must be a number")
    assert refused(event, doc(kind="k", source=3)) == ("schema", "schema: source must be a string")
    assert refused(event, doc(kind="")) == ("schema", "schema: kind must be a short string")
    assert refused(event, doc(kind="k" * 65)) == ("schema", "schema: kind must be a short string")
    assert refused(event, doc(kind=3)) == ("schema", "schema: kind must be a short string")
    assert refused(event, doc(kind="k", tick=-1)) == ("tick", "tick: -1 outside 0..1200")
    assert refused(event, doc(kind="k", tick=TICKS + 1)) == ("tick", "tick: 1201 outside 0..1200")
    assert refused(event, doc(kind="k", tick="3")) == ("tick", "tick: '3' outside 0..1200")
    assert refused(event, doc(kind="k", robot=0)) == ("robot", "robot: 0 outside 1..6")
    assert refused(event, doc(kind="k", robot=7)) == ("robot", "robot: 7 outside 1..6")
    assert refused(event, doc(kind="k", robot=4)) == ("speaker", "speaker: agent/3 spoke for robot 4")
    assert event(doc(kind="k", robot=4), source="plant") == {"kind": "k", "robot": 4}  # the plant speaks for any


def test_an_event_is_written_as_strict_json():
    with pytest.raises(ValueError):
        encode_event({"kind": "k", "v": math.nan}, seal=SENDER, key=KEY)


def test_summary_rules():
    events = [{"kind": "lost", "robot": 6, "tick": TICKS}]
    assert summary(json.dumps({"status": "completed", "events": events})) == {"status": "completed", "events": events}
    assert summary(doc(status="failed")) == {"status": "failed"}  # no events: none
    assert refused(summary, doc(events={})) == ("schema", "schema: events must be a list of objects")
    assert refused(summary, doc(events=[1])) == ("schema", "schema: events must be a list of objects")
    assert refused(summary, doc(events=[{"kind": "k", "robot": 7}])) == ("robot", "robot: 7 outside 1..6")
    assert refused(summary, doc(events=[{"kind": "k", "tick": TICKS + 1}])) == ("tick", "tick: 1201 outside 0..1200")


def test_recording_report_rules():
    assert recording(doc(missing=[0, TICKS])) == RecordingReport(missing=(0, TICKS), path="", resent=())
    text = "schema: missing and resent must be lists of ticks and path a string"
    assert refused(recording, doc(path="r")) == ("schema", text)
    assert refused(recording, doc(missing=[], path=3)) == ("schema", text)
    assert refused(recording, doc(missing=[], resent=[1.0])) == ("schema", text)
    assert refused(recording, doc(missing=[-1])) == ("tick", "tick: a missing or resent tick outside 0..1200")
    assert refused(recording, doc(missing=[], resent=[TICKS + 1])) == (
        "tick", "tick: a missing or resent tick outside 0..1200")


# ------------------------------------------------------------------ steering (swarm ctl)


def test_requests_and_commands_decode_to_what_was_sent():
    assert request(doc(command="step", ticks=5, nonce=NONCE)) == Steer(command="step", ticks=5, seq=0, nonce=NONCE)
    assert request(doc(command="pause", ticks=0, nonce=NONCE)) == Steer(command="pause", ticks=0, nonce=NONCE)
    assert command(doc(command="resume", ticks=0, seq=3)) == Steer(command="resume", ticks=0, seq=3, nonce="")
    assert command(doc(command="step", ticks=TICKS, seq=MAX_TICK)) == Steer(command="step", ticks=TICKS,
                                                                             seq=MAX_TICK)
    for steer, to_plant, decoder in ((Steer(command="step", ticks=1, nonce=NONCE), False, request),
                                     (Steer(command="pause", seq=1), True, command)):
        payload = encode_steer(steer, to_plant=to_plant, seal=SENDER, key=KEY)
        assert decode_steer(payload, ticks=TICKS, to_plant=to_plant, seal=Seal(SECRET), key=KEY) == steer


def test_request_and_command_rules():
    keys_request, keys_command = "schema: keys must be command, ticks and nonce", "schema: keys must be command, ticks and seq"
    assert refused(request, doc(command="step", ticks=1)) == ("schema", keys_request)
    assert refused(request, doc(command="step", ticks=1, seq=1)) == ("schema", keys_request)
    assert refused(command, doc(command="step", ticks=1, nonce=NONCE)) == ("schema", keys_command)
    assert refused(command, doc(command="step", ticks=1, seq=1, x=1)) == ("schema", keys_command)
    assert refused(request, doc(command="stop", ticks=0, nonce=NONCE)) == (
        "schema", "schema: command must be pause, resume, step")
    step_text = "tick: ticks {}: a step is 1..1200 ticks, pause and resume 0"
    assert request(doc(command="step", ticks=1, nonce=NONCE)).ticks == 1
    assert request(doc(command="step", ticks=TICKS, nonce=NONCE)).ticks == TICKS
    for command_, n in (("step", 0), ("step", TICKS + 1), ("step", True), ("step", "1"), ("pause", 1),
                        ("resume", -1)):
        assert refused(request, doc(command=command_, ticks=n, nonce=NONCE)) == ("tick", step_text.format(repr(n)))
    seq_text = "schema: seq must be a positive integer"
    for seq in (0, MAX_TICK + 1, "1", True):
        assert refused(command, doc(command="pause", ticks=0, seq=seq)) == ("schema", seq_text), seq
    assert command(doc(command="pause", ticks=0, seq=1)).seq == 1
    nonce_text = "schema: nonce must be 32 lower-case hex digits"
    for nonce in (NONCE[:-1], NONCE + "0", NONCE.upper(), "g" + NONCE[1:], "X" + NONCE[1:], 5):
        assert refused(request, doc(command="pause", ticks=0, nonce=nonce)) == ("schema", nonce_text), nonce
    assert request(doc(command="pause", ticks=0, nonce="abcdef0123456789" * 2)).nonce == "abcdef0123456789" * 2


def test_reply_rules():
    for state in ("starting", "running", "paused", "ended"):
        for tick_ in (None, 0, MAX_TICK):
            assert reply(doc(ok=True, message="m", state=state, tick=tick_, nonce=NONCE)) == SteerReply(
                ok=True, message="m", state=state, tick=tick_, nonce=NONCE)
    assert refused(reply, doc(ok=True, message="m", state="paused", tick=1)) == (
        "schema", "schema: keys must be ok, message, state, tick and nonce")
    assert refused(reply, doc(ok=True, message="m", state="paused", tick=1, nonce="f" * 32)) == (
        "replay", "replay: the answer to another request")
    text = ("schema: ok a boolean, message a string, state starting, running, paused, ended, tick an integer "
            "or null")
    for bad in ({"ok": 1}, {"message": 3}, {"state": "gone"}, {"tick": -1}, {"tick": MAX_TICK + 1}, {"tick": "1"},
                {"tick": False}):
        fields = {"ok": False, "message": "", "state": "ended", "tick": None, "nonce": NONCE, **bad}
        assert refused(reply, json.dumps(fields)) == ("schema", text), bad


# ------------------------------------------------------------------ the data plane


def test_the_coupled_layout_of_every_width_built_afresh(monkeypatch):
    monkeypatch.setattr(codec, "_COUPLED", {})  # no width cached by an earlier test
    for width in range(1, 65):
        assert coupled_layout(width).size == 16 + 16 * width  # the 16-byte header, then x and y values
    for width in (0, 65):
        with pytest.raises(ValueError) as err:
            coupled_layout(width)
        assert str(err.value) == f"coupled width {width}: must be 1..64 numbers per axis"


def test_a_coupled_message_of_a_width_never_seen_decodes(monkeypatch):
    monkeypatch.setattr(codec, "_COUPLED", {})
    values = [float(v) for v in range(1, 11)]  # width 5: x then y values
    data = struct.pack("<2sBBHIIH10d", b"SW", 1, 2, 4, 77, 9, 0, *values)  # written from docs/protocol.md
    assert decode_coupled(data, index=4, tag=77, width=5) == CoupledMsg(index=4, tick=9, values=(
        (1.0, 2.0, 3.0, 4.0, 5.0), (6.0, 7.0, 8.0, 9.0, 10.0)))


def test_what_encode_and_decode_refuse_to_do():
    with pytest.raises(ValueError) as err:
        encode(CoupledMsg(index=2, tick=0, values=((1.0, 2.0, 3.0), (1.0, 2.0))), tag=1)
    assert str(err.value) == "coupled message of robot 2: 3 x values but 2 y values"
    data = encode(CoupledMsg(index=2, tick=0, values=((1.0,), (2.0,))), tag=1)
    with pytest.raises(ValueError) as err:
        decode(data, kind=Kind.COUPLED, index=2, tag=1)  # a coupled message needs its law's width
    assert str(err.value) == "coupled width 0: must be 1..64 numbers per axis"
    assert decode(data, kind=Kind.COUPLED, index=2, tag=1, width=1) == CoupledMsg(index=2, tick=0,
                                                                                   values=((1.0,), (2.0,)))
    with pytest.raises(ValueError) as err:
        decode(data, kind=Kind.FRAME, index=2, tag=1)
    assert str(err.value) == "no decoder for message kind <Kind.FRAME: 4> here (frames: swarmcore.batchcodec)"
