"""Control laws as plugins: the interface (:mod:`.base`), the built-ins and how a name finds its law.

``[control] law`` names a law one of three ways (docs/laws.md):

- a built-in: ``"sync"`` (the paper's law) or ``"nonsync"`` (its baseline);
- an entry point in the ``swarm_sync.laws`` group (``"consensus"`` is one, registered by this package);
- ``"package.module:Name"``: a :class:`~swarmcore.laws.base.Law` subclass importable from the path.
"""

from __future__ import annotations

import importlib

from swarmcore.laws.base import Law, LawError
from swarmcore.laws.sync import NonSyncLaw, SyncLaw

ENTRY_POINT_GROUP = "swarm_sync.laws"
BUILTINS: dict[str, type[Law]] = {"sync": SyncLaw, "nonsync": NonSyncLaw}


def entry_points(*, group: str, **match):
    """``importlib.metadata.entry_points``, imported only when a name is not a built-in: the package's
    metadata machinery cost every agent and plant process about 20-40 ms of CPU at start (its imports),
    and a run with a built-in law never needs it."""
    from importlib.metadata import entry_points as found

    return found(group=group, **match)


def registered_names() -> list[str]:
    """Built-ins, then entry-point names, for error messages."""
    plugins = sorted({ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)} - set(BUILTINS))
    return [*BUILTINS, *plugins]


def law_class(name: str) -> type[Law]:
    """The law class ``name`` refers to; a one-line :class:`LawError` naming it if there is none."""
    if name in BUILTINS:
        return BUILTINS[name]
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            module = importlib.import_module(module_name)
        except Exception as exc:  # a plugin's import may raise anything: report it in one line
            raise LawError(f'law "{name}": cannot import {module_name} ({type(exc).__name__}: {exc})') from None
        found = getattr(module, attr, None)
        if found is None:
            raise LawError(f'law "{name}": module {module_name} has no attribute {attr!r}')
        return _checked(name, found)
    for ep in entry_points(group=ENTRY_POINT_GROUP, name=name):
        try:
            found = ep.load()
        except Exception as exc:
            raise LawError(f'law "{name}": cannot load entry point {ep.value} ({type(exc).__name__}: {exc})') from None
        return _checked(name, found)
    raise LawError(f'law "{name}" is not known: it {allowed_laws()}')


def allowed_laws() -> str:
    """What ``[control] law`` may be, for one-line errors."""
    return ("must be one of " + ", ".join(f'"{n}"' for n in registered_names())
            + f' (built-in or an entry point of {ENTRY_POINT_GROUP}) or "package.module:Name"')


def is_known(name: str) -> bool:
    """Does ``name`` name a law without importing anything? (a path "package.module:Name" always may)"""
    return name in BUILTINS or ":" in name or name in registered_names()


def _checked(name: str, found: object) -> type[Law]:
    if not (isinstance(found, type) and issubclass(found, Law)):
        raise LawError(f'law "{name}": {found!r} is not a subclass of swarmcore.laws.base.Law')
    if not (isinstance(found.published, int) and found.published >= 1):
        raise LawError(f'law "{name}": published = {found.published!r}: must be an integer >= 1 '
                       "(numbers per axis sent to the neighbours)")
    if not (isinstance(found.state_size, int) and found.state_size >= 0):
        raise LawError(f'law "{name}": state_size = {found.state_size!r}: must be an integer >= 0')
    return found


def law_from_parameters(name: str, params: dict) -> Law:
    """The law ``name`` with ``params`` (an agent's spec), validated as in a scenario."""
    return law_class(name).from_parameters(params)
