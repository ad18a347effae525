"""The project's exceptions: each subclasses the builtin it refines."""


class SwarmError(Exception):
    """Base of every error swarm-sync raises on purpose."""


class ConfigError(SwarmError, ValueError):
    """A scenario file, a fault list or a command line is invalid; the message is one line."""


class RunError(SwarmError, RuntimeError):
    """A distributed run failed (a process died, a deadline passed, a peer never joined)."""
