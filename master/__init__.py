"""Co-simulation master, monolithic reference solver, configuration and CLI."""
