"""The recorder process: bridges the run's Zenoh traffic into one Rerun recording."""
