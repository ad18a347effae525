"""Presence: its view of who is alive, read by one thread while Zenoh's thread changes it."""

from __future__ import annotations

import threading

import zenoh

from swarmcore.keys import Keys
from swarmcore.liveliness import Presence


class _Sample:
    """What Presence's liveliness callback reads of a Zenoh sample: its key and kind."""

    def __init__(self, key: str, kind) -> None:
        self.key_expr, self.kind = key, kind


def test_indices_is_a_copy_of_the_present_members_of_a_role():
    keys = Keys("r1")
    presence = Presence(keys)
    for role, i in (("agent", 1), ("agent", 4), ("plant", None)):
        presence._on_sample(_Sample(keys.alive(role, i), zenoh.SampleKind.PUT))
    got = presence.indices("agent")
    assert got == {1, 4}
    presence._on_sample(_Sample(keys.alive("agent", 4), zenoh.SampleKind.DELETE))
    assert got == {1, 4} and presence.indices("agent") == {1}


def test_indices_waits_for_a_change_in_progress():
    """The copy is taken under the lock the callback changes the set under: never mid-change."""
    keys = Keys("r1")
    presence = Presence(keys)
    presence._on_sample(_Sample(keys.alive("agent", 2), zenoh.SampleKind.PUT))
    result: list[set[int]] = []
    with presence.changed:  # as the callback holds it while it adds or discards
        reader = threading.Thread(target=lambda: result.append(presence.indices("agent")))
        reader.start()
        reader.join(timeout=0.3)
        assert reader.is_alive() and not result  # blocked on the lock
        presence.present.add(("agent", 3))
    reader.join(timeout=10)
    assert result == [{2, 3}]


def test_indices_under_a_stream_of_joins_and_leaves():
    """Many members coming and going on another thread while the main thread copies (the agent's main
    loop against the liveliness callback, as at the end of a run when every agent leaves)."""
    keys = Keys("r1")
    presence = Presence(keys)
    samples = [_Sample(keys.alive("agent", i), kind) for _ in range(200)
               for kind in (zenoh.SampleKind.PUT, zenoh.SampleKind.DELETE) for i in range(1, 101)]
    writer = threading.Thread(target=lambda: [presence._on_sample(s) for s in samples])
    writer.start()
    copies = 0
    while writer.is_alive():
        assert presence.indices("agent") <= set(range(1, 101))
        copies += 1
    writer.join()
    assert presence.indices("agent") == set() and copies > 0
