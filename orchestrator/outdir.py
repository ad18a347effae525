"""Run directories: created fresh, never overwritten silently."""

from __future__ import annotations

import time
from pathlib import Path

from swarmcore.errors import ConfigError


def default_out_dir(name: str, kind: str = "") -> Path:
    """``runs/<name>[-kind]-<UTC timestamp>``: a new directory for every run."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    return Path("runs") / f"{name}{'-' + kind if kind else ''}-{stamp}"


def prepare_out_dir(path: Path, *, force: bool = False) -> Path:
    """Create ``path``; refuse an existing non-empty directory unless ``force``."""
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--out {path}: exists and is not a directory; choose another --out")
    if path.is_dir() and any(path.iterdir()) and not force:
        raise ConfigError(f"--out {path}: directory exists and is not empty; choose another --out or pass --force")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {path}: cannot create the directory ({exc.strerror})") from None
    return path
