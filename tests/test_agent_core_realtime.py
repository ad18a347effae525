"""The realtime agent's step length at its first control (agents.core.AgentCore.try_control).

On the realtime clock an agent steps its law over the ticks since its last control (the plant held
that control meanwhile). Before its first control there is no such control: whatever tick its first
state is of (a slow start skips ticks), it steps one tick, as a lock-step agent does.
"""

from __future__ import annotations

import pytest

from tests.test_cores import agent, integral, step


@pytest.mark.parametrize("first", [0, 3], ids=["tick0", "tick3"])
def test_a_realtime_agents_first_control_steps_one_tick_whatever_tick_it_starts_at(first):
    core = agent(realtime=True, ticks=20)
    out = step(core, first)
    # own w = 0.5, neighbours 0: eps - eps_prev = 0.5 - (0 - 0.5) = 1.0, over one tick of 0.01 s
    assert out.tick == first and integral(core) == pytest.approx([0.01 * 1.0] * 2)
