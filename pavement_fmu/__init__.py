"""The double-layer viscoelastic plate on a nonlinear Kelvin foundation of
Li, Lu & Li (2011), Galerkin-discretised on simply supported sine modes.

:class:`PavementParams` holds the parameters (SI units), :mod:`.plate` the
derived section and Burgers coefficients, :class:`Pavement` the modal
equations of motion, the road roughness and the state.
"""
from .params import PavementParams
from .plate import PlateSection, burgers_relaxation, plate_section
from .model import Pavement
from .road import IsoRoad, RoadProfile, make_road

__all__ = ["PavementParams", "PlateSection", "burgers_relaxation", "plate_section", "Pavement",
           "IsoRoad", "RoadProfile", "make_road"]
