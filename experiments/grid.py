"""A sweep's grid: scenario files times the values of any scenario keys, one cell per combination.

``--set control.beta=0.5,5,20`` is a list, ``--set swarm.seed=0:10`` the integers 0..9 (``a:b:step``
also takes numbers), ``--set control.mode=nonsync`` a single value every cell shares.
"""

from __future__ import annotations

import hashlib
import itertools
import re
from dataclasses import dataclass
from pathlib import Path

from swarmcore.catalog import scenario_file
from swarmcore.errors import ConfigError
from swarmcore.overrides import Override, parse_override

MAX_CELLS = 100_000
RANGE_FORMS = "a:b (integers a..b-1) or a:b:step"


@dataclass(frozen=True, slots=True)
class Axis:
    """One swept key and the values it takes, as text (typed by the schema when applied)."""

    key: str
    values: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Cell:
    """One run of a sweep: a scenario file and one value per key."""

    scenario: Path
    overrides: tuple[Override, ...]

    @property
    def values(self) -> dict[str, str]:
        return {o.key: o.text for o in self.overrides}

    @property
    def name(self) -> str:
        """A directory name: readable, and unique by a hash of everything that defines the cell."""
        parts = [self.scenario.stem, *(f"{o.key.rsplit('.', 1)[-1]}={o.text}" for o in self.overrides)]
        readable = re.sub(r"[^A-Za-z0-9_.=+-]+", "_", "-".join(parts))[:80]
        digest = hashlib.sha256(repr((str(self.scenario.resolve()), self.values)).encode()).hexdigest()[:8]
        return f"{readable}-{digest}"


def parse_axis(text: str) -> Axis:
    """``key=v1,v2``, ``key=a:b[:step]`` or ``key=v`` into an :class:`Axis`."""
    o = parse_override(text)
    if o.text.startswith("["):  # one TOML array: a single value
        return Axis(key=o.key, values=(o.text,))
    values: list[str] = []
    for part in (p.strip() for p in o.text.split(",")):
        if not part:
            raise ConfigError(f"{o.flag}: an empty value in the list; write values as v1,v2,v3")
        values += _range(part, o) if ":" in part else [part]
    if len(set(values)) < len(values):
        raise ConfigError(f"{o.flag}: a value is listed twice")
    return Axis(key=o.key, values=tuple(values))


def _range(part: str, o: Override) -> list[str]:
    fields = part.split(":")
    if len(fields) not in (2, 3):
        raise ConfigError(f"{o.flag}: {part!r} is not a range; ranges are {RANGE_FORMS}")
    if all(_is_int(f) for f in fields):
        start, stop, step = (*(int(f) for f in fields), 1)[:3]
        if step == 0:
            raise ConfigError(f"{o.flag}: {part!r}: the step must not be 0")
        numbers: list[int | float] = list(range(start, stop, step))[: MAX_CELLS + 1]
    else:
        try:
            start_f, stop_f, step_f = (float(f) for f in fields) if len(fields) == 3 else (0.0, 0.0, 0.0)
        except ValueError:
            raise ConfigError(f"{o.flag}: {part!r} is not a range of numbers; ranges are {RANGE_FORMS}") from None
        if not step_f > 0 or (stop_f - start_f) / step_f > MAX_CELLS:
            raise ConfigError(f"{o.flag}: {part!r}: a range of non-integers needs a:b:step with a step > 0 "
                              f"and at most {MAX_CELLS} values")
        numbers = []
        while (x := start_f + len(numbers) * step_f) < stop_f - 1e-9 * step_f:
            numbers.append(round(x, 12))
    if not numbers:
        raise ConfigError(f"{o.flag}: the range {part!r} is empty")
    return [str(x) for x in numbers]


def _is_int(text: str) -> bool:
    return re.fullmatch(r"[+-]?\d+", text.strip()) is not None


def grid(*, scenarios: list[str | Path], axes: list[Axis]) -> list[Cell]:
    """Every combination, scenario-major, in the order the keys were given."""
    keys = [a.key for a in axes]
    if len(set(keys)) < len(keys):
        twice = next(k for k in keys if keys.count(k) > 1)
        raise ConfigError(f"--set {twice}: given twice; give one --set per key (values comma-separated)")
    files = [scenario_file(s) for s in scenarios]
    count = len(files)
    for a in axes:
        count *= len(a.values)
    if count > MAX_CELLS:
        raise ConfigError(f"the grid has {count} cells: at most {MAX_CELLS}; sweep fewer values")
    return [Cell(scenario=f, overrides=tuple(Override(key=k, text=v) for k, v in zip(keys, combo)))
            for f in files for combo in itertools.product(*(a.values for a in axes))]
