"""What every swarm-sync process agrees on: the paper's math, scenarios and the wire protocol."""
