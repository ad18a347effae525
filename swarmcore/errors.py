"""The project's exceptions: each subclasses the builtin it refines."""


class SwarmError(Exception):
    """Base of every error swarm-sync raises on purpose."""


class ConfigError(SwarmError, ValueError):
    """A scenario file, a fault list or a command line is invalid; the message is one line."""


class RunError(SwarmError, RuntimeError):
    """A distributed run failed (a process died, a deadline passed, a peer never joined)."""


class OutputError(RunError):
    """An output file could not be written (a full disk, a read-only directory); the message names it."""


def report(exc: SwarmError, *, program: str) -> int:
    """Print ``program: error: <one line>`` to stderr; the exit status: 2 for bad input, 1 otherwise."""
    import sys

    print(f"{program}: error: {exc}", file=sys.stderr)
    return 2 if isinstance(exc, ConfigError) else 1
