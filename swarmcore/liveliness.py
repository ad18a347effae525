"""Who is alive in a run: a thread-safe view fed by a Zenoh liveliness subscriber."""

from __future__ import annotations

import threading
from collections.abc import Callable

from swarmcore.keys import Keys

Member = tuple[str, int | None]  # (role, index)


class Presence:
    """Members of a run currently holding a liveliness token, with change callbacks."""

    def __init__(self, keys: Keys, on_change: Callable[[Member, bool], None] | None = None, *,
                 pattern: str | None = None, parse: Callable[[str], Member | None] | None = None) -> None:
        self.keys = keys
        self.pattern = pattern or keys.all_alive()
        self.parse = parse or keys.role_of_alive
        self.present: set[Member] = set()
        self.ever: set[Member] = set()
        self.changed = threading.Condition()
        self.on_change = on_change

    def subscribe(self, session):
        """Declare the liveliness subscriber (history: tokens declared before us count)."""
        return session.liveliness().declare_subscriber(self.pattern, self._on_sample, history=True)

    def _on_sample(self, sample) -> None:
        import zenoh

        member = self.parse(str(sample.key_expr))
        if member is None:
            return
        up = sample.kind == zenoh.SampleKind.PUT
        with self.changed:
            if up:
                self.present.add(member)
                self.ever.add(member)
            else:
                self.present.discard(member)
            self.changed.notify_all()
        if self.on_change is not None:
            self.on_change(member, up)

    @classmethod
    def ready_agents(cls, keys: Keys) -> Presence:
        """Agents holding a ready token (members ("agent", i))."""
        return cls(keys, pattern=keys.all_ready(),
                   parse=lambda key: ("agent", i) if (i := keys.robot_index(key)) is not None else None)

    def has(self, member: Member) -> bool:
        with self.changed:
            return member in self.present

    def indices(self, role: str) -> set[int]:
        """The indices of the ``role`` members present now: a copy taken under the lock (Zenoh's thread
        changes ``present`` while another thread reads it; iterating it unlocked can raise)."""
        with self.changed:
            return {j for r, j in self.present if r == role}

    def wait_for(self, members: set[Member], timeout: float, stop: threading.Event | None = None) -> set[Member]:
        """Block until every member is present (or timeout / stop); returns those still missing."""
        import time

        deadline = time.monotonic() + timeout
        with self.changed:
            while True:
                missing = members - self.present
                left = deadline - time.monotonic()
                if not missing or left <= 0 or (stop is not None and stop.is_set()):
                    return missing
                self.changed.wait(min(left, 0.05))
