"""Run directories: created fresh, never overwritten silently."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

from swarmcore.errors import ConfigError


def default_out_dir(name: str, kind: str = "") -> Path:
    """A new directory ``runs/<name>[-kind]-<UTC timestamp>[-N]``, created here so no two runs share it.

    The timestamp has one-second resolution; a run started in the same second as another gets the
    first free suffix -2, -3, ... (``mkdir`` decides, so two processes never pick the same one).
    """
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    base = Path("runs") / f"{name}{'-' + kind if kind else ''}-{stamp}"
    try:
        base.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: cannot create {base.parent} for the default run directory ({exc.strerror}); "
                          "pass --out") from None
    for suffix in itertools.count(1):
        path = base if suffix == 1 else base.with_name(f"{base.name}-{suffix}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        except OSError as exc:
            raise ConfigError(f"--out: cannot create the default run directory {path} ({exc.strerror}); "
                              "pass --out") from None
        return path
    raise AssertionError("unreachable")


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
