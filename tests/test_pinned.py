"""Definitions pinned one by one: wire bytes, non-finite fields, the lock-step rule, metrics, fault ticks.

Each test here fails when the one definition it names is changed (a swapped field, an off-by-one
tick, the wrong coupling in a metric), whatever the rest of the code does.
"""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest

from agents.core import NEXT, PREV, AgentCore
from agents.receive import ReceiveFaults, ReceiveFilter
from orchestrator.faults import receive_windows, schedule
from swarmcore.batchcodec import Frame, decode_frame, encode_frame
from swarmcore.codec import ControlMsg, CoupledMsg, DecodeError, Kind, StateMsg, decode, encode, run_tag
from swarmcore.control import ReferenceSample
from swarmcore.faults import Delay, Freeze, Garbage, Kill, Loss, Restart
from swarmcore.formation import Reference
from swarmcore.laws.sync import SyncLaw
from swarmcore.metrics import error_series, first_largest, robot_metrics, worst_robot
from swarmcore.ring import FRESH
from swarmcore.scenario import Disturbance, parse_scenario
from swarmcore.simulation import disturbance_acceleration, formation_references

# ------------------------------------------------------------------ golden bytes

TAG = run_tag("golden")
HEADER_HEX = "5357" "01"  # magic "SW", version 1


def f64(*values: float) -> str:
    """Little-endian IEEE doubles, spelled out (not struct): the bytes a reader on any machine expects."""
    spelled = {1.0: "000000000000f03f", -2.0: "00000000000000c0", 0.5: "000000000000e03f", 0.25: "000000000000d03f",
               3.0: "0000000000000840", -0.125: "000000000000c0bf", 2.0: "0000000000000040", 4.0: "0000000000001040",
               5.0: "0000000000001440", 6.0: "0000000000001840", -1.0: "000000000000f0bf"}
    return "".join(spelled[v] for v in values)


def header(kind: str, index: str, tick: str) -> str:
    return HEADER_HEX + kind + index + "2786ff33" + tick + "0000"  # run tag CRC-32("golden") = 0x33ff8627


def test_run_tag_is_crc32_of_the_run_id():
    assert TAG == 0x33FF8627 == zlib.crc32(b"golden") and run_tag("abc123") == zlib.crc32(b"abc123")


@pytest.mark.parametrize("msg,golden", [
    (StateMsg(index=3, tick=258, q=(1.0, -2.0), v=(0.5, 0.25), prev=2, next=4, flags=17),
     header("01", "0300", "02010000") + f64(1.0, -2.0, 0.5, 0.25) + "0200" "0400" "11" "000000"),
    (CoupledMsg(index=3, tick=258, values=((1.0, 0.5, 3.0), (-2.0, 0.25, -0.125))),  # the paper's law: w, dw, E
     header("02", "0300", "02010000") + f64(1.0, 0.5, 3.0, -2.0, 0.25, -0.125)),  # every x value, then every y
    (ControlMsg(index=3, tick=258, tau=(1.0, -2.0), eps=(0.5, 0.25), E=(3.0, -0.125)),
     header("03", "0300", "02010000") + f64(1.0, -2.0, 0.5, 0.25, 3.0, -0.125)),
], ids=["state", "coupled", "control"])
def test_golden_bytes_of_every_message_kind(msg, golden):
    """Field order and widths as docs/protocol.md gives them; decoding the golden bytes gives the message back."""
    assert encode(msg, tag=TAG).hex() == golden
    kind = {StateMsg: Kind.STATE, CoupledMsg: Kind.COUPLED, ControlMsg: Kind.CONTROL}[type(msg)]
    assert decode(bytes.fromhex(golden), kind=kind, index=3, tag=TAG, width=3) == msg


def golden_frame() -> tuple[Frame, str]:
    frame = Frame(tick=7, controlled=np.array([True, False, True]), alive=np.array([True, True, False]),
                  q=np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]), v=np.full((3, 2), 0.5), tau=np.full((3, 2), -1.0),
                  eps=np.full((3, 2), 2.0), E=np.full((3, 2), 0.25))
    status = "03" "02" "01"  # per robot: controlled | alive << 1
    body = f64(1.0, 2.0, 3.0, 4.0, 5.0, 6.0) + f64(*[0.5] * 6) + f64(*[-1.0] * 6) + f64(*[2.0] * 6) + f64(*[0.25] * 6)
    return frame, header("04", "0300", "07000000") + status + body  # a frame's index field holds n


def test_golden_bytes_of_a_frame():
    frame, golden = golden_frame()
    assert encode_frame(frame, tag=TAG).hex() == golden
    back = decode_frame(bytes.fromhex(golden), robots=3, tag=TAG)
    assert back.tick == 7 and back.controlled.tolist() == [True, False, True] and back.alive.tolist() == [True, True, False]
    for name in ("q", "v", "tau", "eps", "E"):
        assert np.array_equal(getattr(back, name), getattr(frame, name)), name


# ------------------------------------------------------------------ non-finite numbers, every field

SAMPLES = {
    Kind.STATE: StateMsg(index=3, tick=5, q=(1.0, 2.0), v=(3.0, 4.0), prev=2, next=4),
    Kind.COUPLED: CoupledMsg(index=3, tick=5, values=((1.0, 3.0, 5.0), (2.0, 4.0, 6.0))),
    Kind.CONTROL: ControlMsg(index=3, tick=5, tau=(1.0, 2.0), eps=(3.0, 4.0), E=(5.0, 6.0)),
}
FLOAT_FIELDS = {Kind.STATE: 4, Kind.COUPLED: 6, Kind.CONTROL: 6}  # float64s after the 16-byte header
BAD_NUMBERS = [math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("kind", list(SAMPLES), ids=lambda k: k.name.lower())
@pytest.mark.parametrize("bad", BAD_NUMBERS, ids=["nan", "inf", "-inf"])
def test_a_non_finite_number_in_any_field_is_rejected(kind, bad):
    data = encode(SAMPLES[kind], tag=TAG)
    assert decode(data, kind=kind, index=3, tag=TAG, width=3) == SAMPLES[kind]
    for field in range(FLOAT_FIELDS[kind]):
        out = bytearray(data)
        struct.pack_into("<d", out, 16 + 8 * field, bad)
        with pytest.raises(DecodeError) as info:
            decode(bytes(out), kind=kind, index=3, tag=TAG, width=3)
        assert info.value.reason == "nonfinite", f"field {field}"


@pytest.mark.parametrize("bad", BAD_NUMBERS, ids=["nan", "inf", "-inf"])
def test_a_non_finite_number_anywhere_in_a_frame_is_rejected(bad):
    frame, golden = golden_frame()
    data = bytes.fromhex(golden)
    body = 16 + 3
    for j in range((len(data) - body) // 8):
        out = bytearray(data)
        struct.pack_into("<d", out, body + 8 * j, bad)
        with pytest.raises(DecodeError) as info:
            decode_frame(bytes(out), robots=3, tag=TAG)
        assert info.value.reason == "nonfinite", f"double {j}"


# ------------------------------------------------------------------ the lock-step acceptance rule

def agent(*, ticks: int = 10, realtime: bool = False) -> AgentCore:
    """Robot 2 of 3 with a reference at rest (q^d = 1, c = 1): what it computes is not the point here."""
    sample = ReferenceSample(q_d=1.0, dq_d=0.0, ddq_d=0.0, c=1.0, dc=0.0, ddc=0.0)
    return AgentCore(index=2, robots=3, samples=[(sample, sample)] * (ticks + 1),
                     law=SyncLaw(lam=20.0, k_r=100.0, k_eps=1.0, beta=0.5), dt=0.01, realtime=realtime)


def state(k: int, flags: int = 0) -> StateMsg:
    return StateMsg(index=2, tick=k, q=(0.5, 0.5), v=(0.0, 0.0), prev=1, next=3, flags=flags)


def coupled(j: int, k: int, w: float = 0.0) -> CoupledMsg:
    return CoupledMsg(index=j, tick=k, values=((w, 0.0, 0.0), (w, 0.0, 0.0)))


def complete_tick(core: AgentCore, k: int) -> ControlMsg:
    assert core.on_state(state(k)) is not None
    core.on_coupled(coupled(1, k))
    core.on_coupled(coupled(3, k))
    control = core.try_control()
    assert control is not None and control.tick == k
    return control


def test_lock_step_accepts_exactly_the_next_tick():
    core = agent()
    assert core.expects_state(state(0)) and not core.expects_state(state(1))
    complete_tick(core, 0)
    complete_tick(core, 1)
    assert core.expects_state(state(2))
    for later in (3, 4, 9):
        assert not core.expects_state(state(later)), later
        assert core.on_state(state(later)) is None, later
    for earlier in (0, 1):
        assert not core.expects_state(state(earlier)) and core.on_state(state(earlier)) is None
    assert core.tick == 1 and core.last_control_tick == 1  # nothing of the rejected states was taken


def test_lock_step_waits_for_both_neighbours_of_this_tick():
    core = agent()
    core.on_state(state(0))
    assert core.try_control() is None and core.waiting_on() == {1, 3}
    core.on_coupled(coupled(1, 0))
    assert core.try_control() is None and core.waiting_on() == {3}
    core.on_coupled(coupled(3, 1))  # the next tick's message is not this tick's
    assert core.try_control() is None
    core.on_coupled(coupled(3, 0))
    assert core.try_control().tick == 0 and core.waiting_on() == set()
    assert core.try_control() is None  # one control per tick


def test_the_final_state_is_not_controlled():
    core = agent(ticks=3)
    for k in range(3):
        complete_tick(core, k)
    assert core.is_final(state(3)) and core.on_state(state(3)) is None
    assert not core.is_final(state(2))


def test_a_fresh_start_accepts_a_later_tick_but_not_the_last():
    core = agent(ticks=10)
    assert core.expects_state(state(6, FRESH)) and not core.expects_state(state(10, FRESH))
    assert core.on_state(state(6, FRESH)) is not None and core.last_control_tick == 5
    assert not core.expects_state(state(8))


def test_realtime_accepts_any_newer_tick_up_to_the_last():
    core = agent(ticks=10, realtime=True)
    assert core.expects_state(state(4)) and core.expects_state(state(10)) and not core.expects_state(state(11))


def test_implausible_neighbour_ticks_are_never_stored():
    core = agent()
    complete_tick(core, 0)
    core.on_state(state(1))
    assert core.on_coupled(coupled(1, 3)) and not core.on_coupled(coupled(1, 4))  # current + 2 is the edge
    assert not core.on_coupled(coupled(2, 1))  # its own index


def test_control_uses_the_neighbours_of_its_tick():
    """tau for tick 1 uses the tick-1 coupled messages, not the tick-0 ones still held."""
    a, b = agent(), agent()
    complete_tick(a, 0)
    complete_tick(b, 0)
    for core, w in ((a, 0.0), (b, 0.3)):
        core.on_state(state(1))
        core.on_coupled(coupled(1, 1, w))
        core.on_coupled(coupled(3, 1))
    assert a.try_control().tau != b.try_control().tau


# ------------------------------------------------------------------ metrics

def reference(c: np.ndarray, q_d: np.ndarray) -> Reference:
    zeros = np.zeros_like(q_d)
    return Reference(q_d=q_d, dq_d=zeros, ddq_d=zeros, c=c, dc=zeros, ddc=zeros)


def test_metrics_definitions():
    """3 robots, 4 ticks; errors chosen so each metric's coupling, ticks and final tick give distinct numbers."""
    K, n = 3, 3
    q_d = np.zeros((K + 1, n, 2))
    q = np.zeros((K + 1, n, 2))
    q[0, 0] = [-3.0, 0.0]  # e_1 = (3, 0) at k = 0
    q[K - 1, 1] = [0.0, -2.0]  # e_2 = (0, 2) at k = K-1 only
    q[K, 2] = [-1.0, 0.0]  # e_3 = (1, 0) at k = K
    v = np.arange((K + 1) * n * 2, dtype=float).reshape(K + 1, n, 2)
    formation = reference(np.full((K + 1, n, 2), 0.5), q_d)
    controller = reference(np.ones((K + 1, n, 2)), q_d)
    m = robot_metrics(q=q, v=v, controller=controller, formation=formation)
    assert [r.index for r in m] == [1, 2, 3]
    assert [r.max_position_error for r in m] == [3.0, 2.0, 1.0]  # max over k = 0..K, both ends included
    assert [r.final_position_error for r in m] == [0.0, 0.0, 1.0]  # at k = K
    # eps_i = w_i - w_{i+1}: with c = 1, eps_1 = (3,0) at k=0, eps_3 = -(3,0) at k=0 (robot 3's next is 1)
    assert [r.max_sync_error for r in m] == [3.0, 2.0, 3.0]
    assert [r.max_formation_error for r in m] == [1.5, 1.0, 1.5]  # the formation's c = 0.5
    assert m[2].final_position == (-1.0, 0.0) and m[1].final_velocity == (20.0, 21.0)
    s = error_series(q=q, controller=controller, formation=formation)
    assert s.position.shape == (K + 1, n) and s.sync[K].tolist() == [0.0, 1.0, 1.0]
    assert s.formation[K - 1].tolist() == [1.0, 1.0, 0.0]


def test_the_worst_robot_is_the_lowest_index_among_ties_of_round_off():
    """The paper scenario's four-way tie of integrated errors, 1e-12 apart (relative), names one robot."""
    assert worst_robot(np.array([1.0, 3.0, 2.0])) == 2  # 1-based
    tied = np.array([6.6e-5, 6.638592447318886e-05, 4.4e-5, 6.638592447326322e-05, 6.638592447323417e-05])
    assert worst_robot(tied) == 2  # not 4, the plain argmax
    assert worst_robot(np.array([1.0, 1.0 - 2e-9, 1.0 + 2e-9])) == 3  # 2e-9 apart is a difference
    assert worst_robot(np.array([1.0 - 5e-10, 1.0])) == 1  # 5e-10 apart is a tie
    assert worst_robot(np.array([1.0, np.nan, np.inf])) == 2  # a diverged robot is the worst, the first
    assert worst_robot(np.array([1.0, -np.inf])) == 1 and worst_robot(np.array([-np.inf, np.inf])) == 2  # -inf least
    assert worst_robot(np.array([-np.inf, -np.inf])) == 1
    assert worst_robot(np.zeros(3)) == 1
    assert first_largest(np.array([-3.0, -1.0 - 5e-10, -1.0])) == 1  # negative values: within 1e-9 of |max|
    assert first_largest(np.array([[0.0, 2.0], [2.0 + 1e-12, 1.0]])) == 1  # row-major: (0, 1) before (1, 0)


# ------------------------------------------------------------------ the tick at which each fault acts

DT = 0.01


def faults_scenario(*faults):
    scenario = parse_scenario({"swarm": {"robots": 5, "dt": DT, "duration": 2.0}, "formation": {"angle_offset": 10.0}})
    return scenario.with_faults(list(faults))


def test_process_faults_act_at_round_at_over_dt():
    plan = schedule(faults_scenario(Kill(robot=1, at=0.254), Freeze(robot=2, at=0.3, duration=0.2),
                                    Restart(robot=3, at=0.456, after=0.25), Garbage(robot=4, at=0.5, rate=100.0,
                                                                                    duration=0.1)))
    acts = {(k, a.kind, a.fault.robot) for k, actions in plan.items() for a in actions}
    assert acts == {(25, "kill", 1), (30, "stop", 2), (50, "cont", 2), (46, "kill", 3), (71, "respawn", 3),
                    (50, "garbage", 4)}


def test_receive_faults_have_their_tick_windows():
    scenario = faults_scenario(Loss(robot=2, at=0.1, probability=0.5, duration=0.2),
                               Delay(robot=3, at=0.304, ticks=2, duration=0.1))
    assert receive_windows(scenario, 2) == ([10, 30, 0.5], None)
    assert receive_windows(scenario, 3) == (None, [30, 40, 2])
    assert receive_windows(scenario, 1) == (None, None)


def test_loss_acts_from_its_first_tick_to_before_its_end():
    faults = ReceiveFaults.build(loss=(10, 30, 1.0), delay=None, seed=0, index=2)
    assert [k for k in range(40) if faults.dropped(k, PREV)] == list(range(10, 30))
    assert [k for k in range(40) if faults.dropped(k, NEXT)] == list(range(10, 30))
    none = ReceiveFaults.build(loss=(10, 30, 0.0), delay=None, seed=0, index=2)
    assert not any(none.dropped(k, side) for k in range(40) for side in (PREV, NEXT))


def test_loss_draws_are_seeded_per_robot():
    a = ReceiveFaults.build(loss=(0, 200, 0.5), delay=None, seed=3, index=2)
    assert a == ReceiveFaults.build(loss=(0, 200, 0.5), delay=None, seed=3, index=2)
    assert a.loss_mask != ReceiveFaults.build(loss=(0, 200, 0.5), delay=None, seed=3, index=4).loss_mask
    assert 150 < sum(sum(m) for m in a.loss_mask) < 250  # about half of 2 x 200


def test_delay_acts_from_its_first_tick_to_before_its_end():
    faults = ReceiveFaults.build(loss=None, delay=(5, 8, 2), seed=0, index=2)
    assert [faults.lag(k) for k in range(10)] == [0, 0, 0, 0, 0, 2, 2, 2, 0, 0]


def test_a_delayed_agent_uses_the_message_of_k_minus_lag():
    """Delay 2 ticks from tick 3: at tick 3 the control uses the neighbours' tick-1 values."""
    delayed, plain = agent(), agent()
    filters = {id(delayed): ReceiveFilter(index=2, faults=ReceiveFaults.build(loss=None, delay=(3, 6, 2), seed=0,
                                                                             index=2)),
               id(plain): ReceiveFilter(index=2)}

    def deliver(core: AgentCore, msg: CoupledMsg) -> None:  # as the agent shell does
        for m in filters[id(core)].admit(msg):
            core.on_coupled(m)

    def new_state(core: AgentCore, k: int) -> None:
        core.on_state(state(k))
        for m in filters[id(core)].follow(tick=k, links=core.links):
            core.on_coupled(m)

    for core in (delayed, plain):
        for k in range(3):
            new_state(core, k)
            deliver(core, coupled(1, k, w=0.1 * k))
            deliver(core, coupled(3, k))
            assert core.try_control() is not None
    outs = []
    for core in (delayed, plain):
        new_state(core, 3)
        deliver(core, coupled(1, 3, w=0.3))
        deliver(core, coupled(3, 3))
        outs.append(core.try_control())
    reference_core = agent()  # what tick 3 gives with the tick-1 value of robot 1 (w = 0.1)
    for k in range(3):
        reference_core.on_state(state(k))
        reference_core.on_coupled(coupled(1, k, w=0.1 * k))
        reference_core.on_coupled(coupled(3, k))
        reference_core.try_control()
    reference_core.on_state(state(3))
    reference_core.on_coupled(coupled(1, 3, w=0.1))
    reference_core.on_coupled(coupled(3, 3))
    assert outs[0].tau == reference_core.try_control().tau
    assert outs[0].tau != outs[1].tau and filters[id(delayed)].stats["late"] == 2


def test_final_position_and_velocity_are_those_of_the_last_tick():
    rng = np.random.default_rng(1)
    q, v = rng.normal(size=(5, 4, 2)), rng.normal(size=(5, 4, 2))
    ref = reference(np.ones((5, 4, 2)), np.zeros((5, 4, 2)))
    for i, m in enumerate(robot_metrics(q=q, v=v, controller=ref, formation=ref)):
        assert m.final_position == tuple(q[-1, i]) and m.final_velocity == tuple(v[-1, i])


def test_overlapping_disturbances_on_one_robot_add_up():
    pushes = (Disturbance(robot=2, start=0.0, duration=1.0, force=(1.0, 2.0)),
              Disturbance(robot=2, start=0.5, duration=1.0, force=(10.0, 20.0)),
              Disturbance(robot=3, start=0.5, duration=0.1, force=(-1.0, 0.0)))
    at = lambda t: disturbance_acceleration(disturbances=pushes, t=t, robots=3).tolist()  # noqa: E731
    assert at(0.25) == [[0.0, 0.0], [1.0, 2.0], [0.0, 0.0]]
    assert at(0.5) == [[0.0, 0.0], [11.0, 22.0], [-1.0, 0.0]]
    assert at(1.0) == [[0.0, 0.0], [10.0, 20.0], [0.0, 0.0]] and at(1.5) == [[0.0, 0.0]] * 3


def test_formation_references_of_some_robots_are_their_rows_of_all():
    scenario = parse_scenario({"swarm": {"robots": 6, "dt": 0.01, "duration": 0.3}, "formation": {"angle_offset": 10.0}})
    every, some = formation_references(scenario), formation_references(scenario, np.array([2, 5]))
    for name in ("q_d", "dq_d", "ddq_d", "c", "dc", "ddc"):
        assert np.array_equal(getattr(some, name), getattr(every, name)[:, [1, 4]]), name
