"""The wire codec: round trips, and every malformed input rejected with a reason, never an exception."""

import math
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, strategies as st

from swarmcore.batchcodec import STATE_RECORD, Frame, StateBatch, decode_frame, encode_frame, frame_size
from swarmcore.codec import (
    SIZES, ControlMsg, CoupledMsg, DecodeError, Kind, StateMsg, check_header, coupled_size, decode, encode,
    run_tag,
)
from swarmcore.formation import Reference
from swarmcore.trajectory import FIELDS, pack_reference, unpack_reference

TAG = run_tag("abc123")
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
vec = st.tuples(finite, finite)
index = st.integers(1, 65535)
tick = st.integers(0, 2**32 - 1)

messages = st.one_of(
    st.builds(StateMsg, index=index, tick=tick, q=vec, v=vec, prev=st.integers(0, 65535),
              next=st.integers(0, 65535), flags=st.integers(0, 255)),
    st.integers(1, 8).flatmap(lambda m: st.builds(
        CoupledMsg, index=index, tick=tick,
        values=st.tuples(st.tuples(*[finite] * m), st.tuples(*[finite] * m)))),
    st.builds(ControlMsg, index=index, tick=tick, tau=vec, eps=vec, E=vec),
)
KIND = {StateMsg: Kind.STATE, CoupledMsg: Kind.COUPLED, ControlMsg: Kind.CONTROL}


def width(msg) -> int:
    """Numbers per axis of a coupled message (its law's ``published``); 0 for the fixed layouts."""
    return len(msg.values[0]) if type(msg) is CoupledMsg else 0


@given(messages)
def test_round_trip(msg):
    data = encode(msg, tag=TAG)
    assert len(data) == (16 + 16 * width(msg) if width(msg) else SIZES[KIND[type(msg)]])
    assert not width(msg) or coupled_size(width(msg)) == len(data)
    assert decode(data, kind=KIND[type(msg)], index=msg.index, tag=TAG, width=width(msg)) == msg


REASONS = {"size", "magic", "version", "kind", "index", "run", "nonfinite"}


@given(st.binary(max_size=300), st.sampled_from(list(KIND.values())), index, st.integers(1, 8))
def test_random_bytes_are_rejected_with_a_reason(data, kind, i, m):
    """Random bytes never decode (a valid message needs "SW", version, kind, this run's 32-bit tag and the index)."""
    with pytest.raises(DecodeError) as info:
        decode(data, kind=kind, index=i, tag=TAG, width=m)
    assert info.value.reason in REASONS


@given(messages, st.data())
def test_a_corrupted_message_is_rejected_or_decodes_to_exactly_its_bytes(msg, data):
    """Flip bytes of a valid message: it is rejected with a reason, or it is a valid message whose fields are those bytes."""
    raw = bytearray(encode(msg, tag=TAG))
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    kind = KIND[type(msg)]
    magic, version, got_kind, got_index, got_tag, _, _ = struct.unpack_from("<2sBBHIIH", raw)
    floats = struct.unpack_from("<4d" if kind == Kind.STATE else f"<{2 * width(msg) or 6}d", raw, 16)
    valid = (magic, version, got_kind, got_index, got_tag) == (b"SW", 1, kind, msg.index, TAG) and \
        all(math.isfinite(x) for x in floats)
    if not valid:
        with pytest.raises(DecodeError) as info:
            decode(bytes(raw), kind=kind, index=msg.index, tag=TAG, width=width(msg))
        assert info.value.reason in REASONS
        return
    back = decode(bytes(raw), kind=kind, index=msg.index, tag=TAG, width=width(msg))
    again = bytearray(encode(back, tag=TAG))
    for skip in (14, 15) if kind != Kind.STATE else (14, 15, 53, 54, 55):  # reserved and padding bytes
        again[skip] = raw[skip]
    assert again == raw


@given(messages, st.integers(1, 20))
def test_truncated_and_over_long_payloads(msg, cut):
    data = encode(msg, tag=TAG)
    for bad in (data[:-cut], data + b"\0" * cut):
        with pytest.raises(DecodeError) as info:
            decode(bad, kind=KIND[type(msg)], index=msg.index, tag=TAG, width=width(msg))
        assert info.value.reason == "size"


def corrupt(data: bytes, offset: int, fmt: str, value) -> bytes:
    out = bytearray(data)
    struct.pack_into(fmt, out, offset, value)
    return bytes(out)


@pytest.mark.parametrize("where,fmt,value,reason", [
    (0, "<2s", b"XX", "magic"), (2, "<B", 9, "version"), (3, "<B", 2, "kind"), (4, "<H", 4, "index"),
    (6, "<I", run_tag("other-run"), "run"), (16, "<d", math.nan, "nonfinite"), (24, "<d", math.inf, "nonfinite"),
])
def test_each_defect_has_its_reason(where, fmt, value, reason):
    data = encode(ControlMsg(index=3, tick=7, tau=(1.0, 2.0), eps=(0.0, 0.0), E=(0.0, 0.0)), tag=TAG)
    with pytest.raises(DecodeError) as info:
        decode(corrupt(data, where, fmt, value), kind=Kind.CONTROL, index=3, tag=TAG)
    assert info.value.reason == reason


def test_state_record_is_the_wire_layout():
    assert STATE_RECORD.itemsize == SIZES[Kind.STATE]


@given(st.lists(st.tuples(st.integers(1, 65535), vec, vec, st.integers(0, 65535), st.integers(0, 65535),
                          st.integers(0, 255)), min_size=1, max_size=8, unique_by=lambda r: r[0]), tick)
def test_state_batch_writes_the_bytes_of_encode(rows, k):
    """Every robot's state at once (the plant's path) = encode() of each robot's StateMsg."""
    n = max(r[0] for r in rows)
    q, v = np.zeros((n, 2)), np.zeros((n, 2))
    for i, qi, vi, *_ in rows:
        q[i - 1], v[i - 1] = qi, vi
    batch = StateBatch(ring={i: (p, nx, f) for i, _, _, p, nx, f in rows}, tag=TAG)
    got = batch.encode(tick=k, q=q, v=v)
    assert got == [encode(StateMsg(i, k, qi, vi, p, nx, f), tag=TAG) for i, qi, vi, p, nx, f in rows]
    assert batch.index == [r[0] for r in rows]


def test_frame_round_trip_and_rejects():
    n = 4
    rng = np.random.default_rng(0)
    frame = Frame(tick=5, controlled=np.array([1, 0, 1, 1], bool), alive=np.array([1, 1, 0, 1], bool),
                  q=rng.normal(size=(n, 2)), v=rng.normal(size=(n, 2)), tau=rng.normal(size=(n, 2)),
                  eps=rng.normal(size=(n, 2)), E=rng.normal(size=(n, 2)))
    data = encode_frame(frame, tag=TAG)
    assert len(data) == frame_size(n)
    back = decode_frame(data, robots=n, tag=TAG)
    assert back.tick == 5 and np.array_equal(back.controlled, frame.controlled)
    assert np.array_equal(back.alive, frame.alive) and np.array_equal(back.q, frame.q)
    for bad, reason in ((data[:-1], "size"), (corrupt(data, 6, "<I", 1), "run"),
                        (corrupt(data, len(data) - 8, "<d", math.nan), "nonfinite")):
        with pytest.raises(DecodeError) as info:
            decode_frame(bad, robots=n, tag=TAG)
        assert info.value.reason == reason


@given(st.binary(max_size=2000), st.integers(3, 30))
def test_random_frames_are_rejected_with_a_reason(data, n):
    with pytest.raises(DecodeError) as info:
        decode_frame(data, robots=n, tag=TAG)
    assert info.value.reason in {"size", "magic", "version", "kind", "run", "nonfinite"}


def test_an_agent_process_never_imports_numpy():
    """Agents get their reference as floats (swarmcore.trajectory): numpy's memory and start-up stay out."""
    code = ("import sys\n"
            "class NoNumpy:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'numpy':\n"
            "            raise ImportError('numpy imported by an agent')\n"
            "sys.meta_path.insert(0, NoNumpy())\n"
            "import zenoh, agents.__main__, agents.runtime\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


@given(st.lists(st.tuples(*[finite] * 12), min_size=2, max_size=6))
def test_reference_pack_round_trip(rows):
    """pack_reference (orchestrator, numpy) -> unpack_reference (agent, floats): the same values, bit for bit."""
    table = np.array(rows).reshape(len(rows), 6, 2)  # (ticks+1, field, axis) of one robot
    ref = Reference(*(table[:, None, f, :] for f in range(6)))  # fields (ticks+1, 1 robot, 2)
    samples = unpack_reference(pack_reference(ref, row=0), ticks=len(rows) - 1)
    for k, (x, y) in enumerate(samples):
        for f, name in enumerate(FIELDS):
            assert (getattr(x, name), getattr(y, name)) == (table[k, f, 0], table[k, f, 1])
    with pytest.raises(ValueError):
        unpack_reference(pack_reference(ref, row=0), ticks=len(rows))


@pytest.mark.parametrize("kind", list(KIND.values()), ids=lambda k: k.name.lower())
@pytest.mark.parametrize("where,fmt,value,reason,message", [
    (0, "<2s", b"XX", "magic", "magic"),
    (2, "<B", 9, "version", "version: 9, expected 1"),
    (4, "<H", 4, "index", "index: 4 on the key of robot 3"),
    (6, "<I", run_tag("other-run"), "run", "run: message of another run"),
])
def test_every_kind_rejects_each_header_defect_with_its_message(kind, where, fmt, value, reason, message):
    msg = {Kind.STATE: StateMsg(3, 7, (1.0, 2.0), (3.0, 4.0), 2, 4, 0),
           Kind.COUPLED: CoupledMsg(3, 7, ((1.0, 3.0, 5.0), (2.0, 4.0, 6.0))),
           Kind.CONTROL: ControlMsg(3, 7, (1.0, 2.0), (3.0, 4.0), (5.0, 6.0))}[kind]
    with pytest.raises(DecodeError) as info:
        decode(corrupt(encode(msg, tag=TAG), where, fmt, value), kind=kind, index=3, tag=TAG, width=3)
    assert (info.value.reason, str(info.value)) == (reason, message)


def test_size_and_kind_defects_name_what_was_expected():
    data = encode(ControlMsg(index=3, tick=7, tau=(1.0, 2.0), eps=(0.0, 0.0), E=(0.0, 0.0)), tag=TAG)
    with pytest.raises(DecodeError, match=r"^size: 63 bytes, expected 64$"):
        decode(data[:-1], kind=Kind.CONTROL, index=3, tag=TAG)
    with pytest.raises(DecodeError, match=r"^kind: 3, expected 2$"):
        decode(data, kind=Kind.COUPLED, index=3, tag=TAG, width=3)
    with pytest.raises(DecodeError, match=r"^size: 10 bytes, expected 64$"):
        check_header(data[:10], size=64, kind=Kind.CONTROL, tag=TAG)
    assert str(DecodeError("nonfinite")) == "nonfinite" and DecodeError("nonfinite").reason == "nonfinite"
    with pytest.raises(TypeError, match="^cannot encode Frame$"):
        encode(Frame(0, *[np.zeros(1)] * 2, *[np.zeros((1, 2))] * 5), tag=TAG)


def test_a_message_of_another_run_is_rejected_whatever_its_tick():
    """Even a tick that happens to equal this run's tag (the header is checked field by field)."""
    other = run_tag("other-run")
    for k in (0, TAG, other):
        data = encode(CoupledMsg(index=3, tick=k, values=((1.0, 3.0, 5.0), (2.0, 4.0, 6.0))), tag=other)
        with pytest.raises(DecodeError) as info:
            decode(data, kind=Kind.COUPLED, index=3, tag=TAG, width=3)
        assert info.value.reason == "run"


def test_a_state_batch_keeps_its_ring_for_the_plant_to_reuse_it():
    ring = {2: (1, 3, 0), 3: (2, 5, 2), 5: (3, 2, 16)}
    batch = StateBatch(ring=ring, tag=TAG)
    assert batch.ring is ring  # the plant rebuilds the batch only when its ring is another object
    assert batch.rows.tolist() == [1, 2, 4] and batch.rows.dtype == np.intp


def test_a_frame_of_another_swarm_size_is_refused_naming_both_sizes():
    frame = Frame(tick=1, controlled=np.ones(4, bool), alive=np.ones(4, bool),
                  **{f: np.zeros((4, 2)) for f in ("q", "v", "tau", "eps", "E")})
    data = encode_frame(frame, tag=TAG)
    three = data[:16] + data[16:19] + data[20:20 + 3 * 2 * 5 * 8]  # the header says 4, the size is 3 robots'
    assert len(three) == frame_size(3)
    with pytest.raises(DecodeError) as info:
        decode_frame(three, robots=3, tag=TAG)
    assert info.value.reason == "kind" and str(info.value) == "kind: frame of 4 robots, expected 3"
    back = decode_frame(data, robots=4, tag=TAG)
    assert back.controlled.dtype == bool and back.alive.dtype == bool
    assert all(getattr(back, f).dtype == np.float64 for f in ("q", "v", "tau", "eps", "E"))
