"""`python -m orchestrator`: the same as the `swarm` command."""

from orchestrator.cli import main

raise SystemExit(main())
