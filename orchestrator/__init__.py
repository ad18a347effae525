"""Loads scenarios, launches and supervises the processes, owns the command line.

>>> from orchestrator import run
>>> result = run("scenarios/paper.toml", out="runs/paper")   # doctest: +SKIP
"""

from orchestrator.ending import RunFailed
from orchestrator.interrupt import RunInterrupted
from orchestrator.runner import RunResult, run
from swarmcore.faults import Delay, Freeze, Garbage, Kill, Loss, Policy, Restart

__all__ = ["run", "RunResult", "RunInterrupted", "RunFailed", "Kill", "Freeze", "Restart", "Loss", "Delay", "Garbage",
           "Policy"]
