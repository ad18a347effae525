"""Experiments and benchmarks: the in-process reference, sync vs non-sync, the bench and the bare barrier."""
