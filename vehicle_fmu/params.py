"""Parameters of the 7-DOF vehicle, with units and allowed ranges.

Defaults are the paper's section IV. Wheel i: 1 front-left, 2 rear-left,
3 front-right, 4 rear-right.
"""
from dataclasses import dataclass

from vrcommon.params import spec, validate

POS = dict(low=0.0, low_open=True)
NONNEG = dict(low=0.0)


@dataclass(frozen=True)
class VehicleParams:
    m1: float = spec(15280.0, "kg", "body mass", **POS)
    m2: float = spec(3.0e5, "kg.m2", "body pitch moment of inertia", **POS)
    m3: float = spec(0.6e5, "kg.m2", "body roll moment of inertia", **POS)
    mt1: float = spec(190.0, "kg", "wheel 1 (front-left) unsprung mass", **POS)
    mt2: float = spec(380.0, "kg", "wheel 2 (rear-left) unsprung mass", **POS)
    mt3: float = spec(190.0, "kg", "wheel 3 (front-right) unsprung mass", **POS)
    mt4: float = spec(380.0, "kg", "wheel 4 (rear-right) unsprung mass", **POS)
    ksl1: float = spec(370e3, "N/m", "suspension 1 linear stiffness", **POS)
    ksl2: float = spec(920e3, "N/m", "suspension 2 linear stiffness", **POS)
    ksl3: float = spec(370e3, "N/m", "suspension 3 linear stiffness", **POS)
    ksl4: float = spec(920e3, "N/m", "suspension 4 linear stiffness", **POS)
    csl1: float = spec(12000.0, "N.(s/m)^p", "damper 1 coefficient (p = damper_exponent)", **NONNEG)
    csl2: float = spec(30000.0, "N.(s/m)^p", "damper 2 coefficient", **NONNEG)
    csl3: float = spec(12000.0, "N.(s/m)^p", "damper 3 coefficient", **NONNEG)
    csl4: float = spec(30000.0, "N.(s/m)^p", "damper 4 coefficient", **NONNEG)
    kt1: float = spec(0.73e6, "N/m", "tire 1 linear stiffness", **POS)
    kt2: float = spec(1.46e6, "N/m", "tire 2 linear stiffness", **POS)
    kt3: float = spec(0.73e6, "N/m", "tire 3 linear stiffness", **POS)
    kt4: float = spec(1.46e6, "N/m", "tire 4 linear stiffness", **POS)
    ct1: float = spec(600.0, "N.s/m", "tire 1 damping", **NONNEG)
    ct2: float = spec(900.0, "N.s/m", "tire 2 damping", **NONNEG)
    ct3: float = spec(600.0, "N.s/m", "tire 3 damping", **NONNEG)
    ct4: float = spec(900.0, "N.s/m", "tire 4 damping", **NONNEG)
    l1: float = spec(3.29, "m", "front axle ahead of the centre of mass", **POS)
    l2: float = spec(1.48, "m", "rear axle behind the centre of mass", **POS)
    df: float = spec(1.90, "m", "front half track", **POS)
    dr: float = spec(1.80, "m", "rear half track", **POS)
    beta1: float = spec(0.01, "1/m", "tire square stiffness coefficient, eq. (1)")
    beta2: float = spec(0.1, "1/m", "suspension square stiffness coefficient, eq. (2)")
    beta3: float = spec(0.6, "1/m2", "suspension cubic stiffness coefficient, eq. (2)", **NONNEG)
    beta4: float = spec(1.0 / 3.0, "1", "damper asymmetry, eq. (3): > 0 stiffens rebound "
                        "(extension), < 0 stiffens compression", low=-1.0, high=1.0,
                        low_open=True, high_open=True)
    damper_exponent: float = spec(1.25, "1", "damper velocity exponent p, F ~ |v|^p "
                                  "(1.25 paper, 1 linear)", low=0.0, low_open=True, high=3.0)
    v: float = spec(10.0, "m/s", "forward speed", low=0.0)
    x0: float = spec(280.0, "m", "centre of mass position along the plate at t = 0")
    y0: float = spec(12.0, "m", "lateral position of the vehicle centre line on the plate")
    g: float = spec(9.81, "m/s2", "gravitational acceleration", **NONNEG)
    static_loads: bool = spec(False, "", "tire force outputs include the static wheel loads "
                              "(false: dynamic part only, as the paper's equations)", kind=bool)

    def __post_init__(self):
        validate(self)
