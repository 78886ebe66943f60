"""Building parts from a config: worlds, networks, acting policies, agent nodes, optimiser."""
