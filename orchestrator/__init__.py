"""Loads scenarios, launches and supervises the processes, owns the command line."""
