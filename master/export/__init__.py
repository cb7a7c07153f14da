"""What leaves the project for other tools: the FMU build (build) and the
exports to other FMI tool chains, SSP and container FMU (toolchains)."""
