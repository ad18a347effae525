from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def paper_path() -> Path:
    return ROOT / "scenarios" / "paper.toml"


def small_scenario_text(*, robots: int = 5, duration: float = 0.5, mode: str = "sync", extra: str = "") -> str:
    """A small scenario document for runtime tests."""
    return f"""
[swarm]
robots = {robots}
dt = 0.005
duration = {duration}
seed = 3
[formation]
shape = "ellipse"
a0 = 4.0
af = 2.0
b0 = 2.0
bf = 3.0
angle_offset = 9.0
[control]
mode = "{mode}"
[initial]
position_noise = 0.05
{extra}
"""
