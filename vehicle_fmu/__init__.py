"""The 7-DOF nonlinear heavy vehicle of Li, Lu & Li (2011), plain numpy.

:class:`VehicleParams` holds the parameters (paper's symbols, SI units),
:class:`Vehicle` the equations of motion and the state.
"""
from .params import VehicleParams
from .model import Vehicle, tire_force, suspension_spring_force, damper_force
# imported with the package (numba only when first used): see vrcommon/__init__.py
from . import kernels  # noqa: F401

__all__ = ["VehicleParams", "Vehicle", "tire_force", "suspension_spring_force",
           "damper_force"]
