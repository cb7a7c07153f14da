"""The co-simulation of Vehicle.fmu and Pavement.fmu: coupling algorithms
(algorithms), FMU slaves (slaves), observers, the run loop (run) and its
verification against the reference solver (verify). What the two FMUs
exchange is master.coupling, shared with the reference solver.
"""
from .run import run_cosim

__all__ = ["run_cosim"]
