"""Strict reading of TOML tables: known keys, right types, checked values, one-line errors.

Shared by the scenario file and the host file.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from swarmcore.errors import ConfigError

Check = Callable[[Any], str | None]  # returns what is allowed when the value is wrong


def positive(x: Any) -> str | None:
    return None if x > 0 else "must be > 0"


def non_negative(x: Any) -> str | None:
    return None if x >= 0 else "must be >= 0"


@dataclass(frozen=True, slots=True, kw_only=True)
class Range:
    """An allowed interval for one number: ``low <= x <= high`` (``<`` where open); used as a check."""

    low: float
    high: float
    low_open: bool = False
    high_open: bool = False
    unit: str = ""  # e.g. "s", "m", "1/s"; "" for a plain number
    integer: bool = False

    def __call__(self, x: Any) -> str | None:
        low_ok = x > self.low if self.low_open else x >= self.low
        high_ok = x < self.high if self.high_open else x <= self.high
        return None if (low_ok and high_ok) else f"must be {self.describe()}"

    def describe(self) -> str:
        """The range as a reader sees it, e.g. ``a number in (0, 3600] s``."""
        if self.integer:
            text = f"an integer in {self.low}..{self.high}"
        else:
            text = (f"a number in {'(' if self.low_open else '['}{self.low:g}, "
                    f"{self.high:g}{')' if self.high_open else ']'}")
        return text + (f" [{self.unit}]" if self.unit else "")


def check_flag(flag: str, value: Any, allowed: Range) -> None:
    """A one-line ConfigError naming a command-line ``flag``, its value and ``allowed`` (NaN is never allowed)."""
    if allowed(value) is not None:
        raise ConfigError(f"{flag} {value!r}: must be {allowed.describe()}")


def one_of(choices: tuple[str, ...]) -> Check:
    return lambda x: None if x in choices else "must be one of " + ", ".join(f'"{c}"' for c in choices)


class Table:
    """Reads one TOML table strictly: known keys, right types, checked values."""

    def __init__(self, raw: Any, *, name: str, source: str) -> None:
        self.name, self.source = name, source
        if not isinstance(raw, dict):
            self.fail(None, raw, "must be a table")
        self.raw = dict(raw)
        self.seen: set[str] = set()

    def fail(self, key: str | None, value: Any, allowed: str) -> None:
        where = f"[{self.name}]" + (f" {key}" if key else "")
        raise ConfigError(f"{self.source}: {where} = {show(value)}: {allowed}")

    def get(self, key: str, kind: type, default: Any = ..., check: Check | None = None) -> Any:
        self.seen.add(key)
        if key not in self.raw:
            if default is ...:
                raise ConfigError(f"{self.source}: [{self.name}] {key} is missing: it is required")
            return default
        value = self.raw[key]
        if kind is bool:
            ok = isinstance(value, bool)
        elif kind is float:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            value = float(value) if ok else value
        else:
            ok = isinstance(value, kind) and not isinstance(value, bool)
        if not ok:
            self.fail(key, value, f"must be {_KIND_NAMES[kind]}")
        if kind is float and not math.isfinite(value):
            self.fail(key, value, "must be a finite number")
        if check is not None and (allowed := check(value)) is not None:
            self.fail(key, value, allowed)
        return value

    def done(self) -> None:
        unknown = sorted(set(self.raw) - self.seen)
        if unknown:
            key = unknown[0]
            allowed = ", ".join(sorted(self.seen))
            raise ConfigError(f"{self.source}: [{self.name}] unknown key {key!r}: allowed keys are {allowed}")


_KIND_NAMES = {int: "an integer", float: "a number", str: "a string", bool: "true or false", list: "an array"}


def show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, dict):
        return "{...}"
    return repr(value)


def read_toml(path: str | Path, *, what: str) -> dict[str, Any]:
    """The parsed document at ``path``; a one-line ConfigError naming ``what`` if it cannot be read."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what}") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the {what} ({exc.__class__.__name__})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
