"""``--set section.key=value``: changes to a scenario file's document, validated like the file itself.

An override is written into the parsed TOML document before validation, so a bad value gets the
same one-line error as the same value in the file. Values are typed by the scenario schema (the
type the key has in a resolved scenario): ``swarm.robots=7`` is an integer, ``control.beta=5`` a
number, ``control.mode=nonsync`` a string. Keys of arrays of tables take a 1-based index:
``disturbances.1.force=[20.0, 0.0]``, ``faults.1.at=0.8``. See docs/scenarios.md.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmcore.catalog import scenario_file
from swarmcore.errors import ConfigError
from swarmcore.scenario import KEY_ALIASES, Scenario, SwarmConfig, parse_scenario, scenario_to_toml
from swarmcore.tomltable import read_toml

EXAMPLE = "e.g. --set control.beta=5"


@dataclass(frozen=True, slots=True)
class Override:
    """One ``--set``: a key path into the document and the value as typed on the command line."""

    key: str  # "control.beta", "disturbances.1.force"
    text: str  # the value as given, "5"

    @property
    def flag(self) -> str:
        return f"--set {self.key}={self.text}"


def parse_override(text: str) -> Override:
    """``section.key=value`` into an :class:`Override` (the value is typed when applied)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or "." not in key or not value.strip() or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {text}: must be section.key=value, {EXAMPLE}")
    return Override(key=key, text=value.strip())


def schema_types() -> dict[tuple[str, str], type]:
    """(table, key) -> the value's type, for every key of the scenario's plain tables."""
    doc = tomllib.loads(scenario_to_toml(Scenario(swarm=SwarmConfig(robots=3, dt=1.0, duration=1.0))))
    return {(table, key): type(value) for table, keys in doc.items() if isinstance(keys, dict)
            for key, value in keys.items()}


def typed_value(override: Override, kind: type | None) -> Any:
    """The override's value as ``kind`` (a TOML literal when the schema does not say)."""
    text = override.text
    if kind is int:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"{override.flag}: must be an integer") from None
    if kind is float:  # validation names the allowed range (and refuses nan, inf)
        try:
            return float(text)
        except ValueError:
            raise ConfigError(f"{override.flag}: must be a number") from None
    if kind is bool:
        if text not in ("true", "false"):
            raise ConfigError(f"{override.flag}: must be true or false")
        return text == "true"
    if kind is str:
        return text[1:-1] if len(text) >= 2 and text[0] == text[-1] == '"' else text
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(doc: dict[str, Any], overrides: list[Override] | tuple[Override, ...]) -> dict[str, Any]:
    """A copy of the TOML document ``doc`` with each override written in (unvalidated)."""
    doc = copy.deepcopy(doc)
    types = schema_types()
    for o in overrides:
        *parents, last = o.key.split(".")
        node: Any = doc
        for depth, part in enumerate(parents):
            if isinstance(node, list):
                node = _item(node, part, o, ".".join(parents[:depth]))
            else:
                node = node.setdefault(part, {} if not (depth + 1 < len(parents) and parents[depth + 1].isdigit())
                                       else [])
        if isinstance(node, list):
            raise ConfigError(f"{o.flag}: {'.'.join(parents)} is an array of tables; name an item and a key, "
                              f"e.g. {'.'.join(parents)}.1.{last}")
        if not isinstance(node, dict):
            raise ConfigError(f"{o.flag}: {'.'.join(parents)} is not a table")
        kind = types.get((parents[0], last)) if len(parents) == 1 else None
        node[last] = typed_value(o, kind)
        if len(parents) == 1:  # the override replaces the file's value under the key's other name too
            for other in aliases_of(parents[0], last):
                node.pop(other, None)
    return doc


def aliases_of(table: str, key: str) -> list[str]:
    """The other names of ``table.key`` (``control.mode`` and ``control.law``)."""
    return [b for (t, a), b in KEY_ALIASES.items() if t == table and a == key] + \
        [a for (t, a), b in KEY_ALIASES.items() if t == table and b == key]


def _item(items: list, part: str, o: Override, where: str) -> Any:
    if not part.isdigit() or not 1 <= int(part) <= len(items):
        raise ConfigError(f"{o.flag}: the scenario has {len(items)} [[{where}]]; the index must be "
                          + (f"1..{len(items)}" if items else "one that exists (add it in the file)"))
    return items[int(part) - 1]


def load_scenario_with(path: str | Path, overrides: list[Override] | tuple[Override, ...] = ()) -> Scenario:
    """Read a scenario file (or a shipped scenario's name), apply ``overrides`` and validate."""
    path = scenario_file(path)
    raw = read_toml(path, what="scenario file")
    source = str(path) + "".join(f" {o.flag}" for o in overrides)
    return parse_scenario(apply_overrides(raw, overrides), source=source, name=path.stem)
