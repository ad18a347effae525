"""Rerun's own ``rerun`` executable (viewer, web viewer server, ``rrd`` tools), as rerun-sdk ships it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from swarmcore.errors import ConfigError


def viewer_binary() -> Path:
    """The ``rerun`` executable inside rerun-sdk (its ``rerun`` console script is a wrapper around it).

    Raises
    ------
    ConfigError : rerun-sdk's ``rerun_cli`` is not installed.
    """
    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or spec.origin is None:
        raise ConfigError("the Rerun viewer (rerun-sdk's rerun_cli) is not installed: pip install rerun-sdk")
    return Path(spec.origin).with_name("rerun")
