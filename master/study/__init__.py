"""Parameter studies on top of the solvers: sweeps of one parameter (sweep),
the paper's parameter study as a report (report, built on sweep) and the
mode-count ladder (modes)."""
