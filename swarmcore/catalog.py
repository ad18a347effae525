"""The scenario files that ship with swarm-sync, and how a scenario argument names a file.

A scenario argument is a path to a TOML file; if no such file exists, a bare name (``paper``) or a
path under ``scenarios/`` (``scenarios/paper.toml``, as the documentation writes it) names a shipped
scenario, so both work from any directory.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from swarmcore.errors import ConfigError

SHIPPED_PACKAGE = "swarmcore.scenarios"
SHIPPED_DIR = "scenarios"  # where the shipped files live in a checkout, and how the docs name them


def shipped_dir() -> Path:
    """The directory holding the shipped scenario files."""
    return Path(str(files(SHIPPED_PACKAGE)))


def shipped_scenarios() -> dict[str, Path]:
    """Shipped scenario name -> file, sorted by name."""
    return {p.stem: p for p in sorted(shipped_dir().glob("*.toml"))}


def scenario_file(name_or_path: str | Path) -> Path:
    """The scenario file an argument names: an existing path, else a shipped scenario.

    Raises
    ------
    ConfigError : neither a file nor a shipped scenario; the message lists the shipped names.
    """
    path = Path(name_or_path)
    if path.exists():
        return path
    shipped = shipped_scenarios()
    if len(path.parts) == 1 and path.suffix == "" and path.name in shipped:
        return shipped[path.name]
    if path.parts[:-1] == (SHIPPED_DIR,) and path.suffix == ".toml" and path.stem in shipped:
        return shipped[path.stem]
    raise ConfigError(f"{name_or_path}: no such scenario file; give a path to a .toml file or a shipped scenario: "
                      + ", ".join(shipped))


def description(path: Path) -> str:
    """The first line of the file's leading comment (empty if it has none)."""
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
        if line.strip():
            break
    return ""
