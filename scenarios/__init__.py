"""The scenario files that ship with swarm-sync (``swarm scenarios`` lists them; ``swarm run paper`` runs one)."""
