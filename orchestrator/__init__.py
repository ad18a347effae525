"""Loads scenarios, launches and supervises the processes, owns the command line.

>>> from orchestrator import run
>>> result = run("scenarios/paper.toml", out="runs/paper")   # doctest: +SKIP
"""

from orchestrator.runner import RunInterrupted, RunResult, run

__all__ = ["run", "RunResult", "RunInterrupted"]
