"""Pieces shared by the vehicle and pavement models: parameter specs, the
project's exceptions and the time integrators (Zhai's explicit method, RK4).

Plain numpy, no FMI; both FMUs carry this package beside their model package.
"""
# every module imported with the package: a package that came from an FMU's
# folder stays in sys.modules after the FMU is freed and its folder deleted,
# and a later FMU of the process that asks for a module not yet imported
# would find nothing there
from . import compiled, errors, finite, integrators, params  # noqa: E402,F401
