"""Parameters of the pavement, with units and allowed ranges (SI units).

Defaults are the paper's section IV (moduli in Pa, viscosities in Pa s);
A_r, NM and NN are not given by the paper: see docs/MODEL.md.
"""
from dataclasses import dataclass

from vrcommon.errors import ParameterError
from vrcommon.params import spec, validate
from .road import ROAD_NAMES, SINE, check_road

POS = dict(low=0.0, low_open=True)
NONNEG = dict(low=0.0)
POISSON = dict(low=-1.0, high=0.5, low_open=True, high_open=True)

#: values of ``integrator``
ZHAI, EXPONENTIAL = 0, 1
#: with ``threads = 0`` the fused kernel runs on several threads from this
#: many modes on (below it a parallel region costs more than it saves)
PARALLEL_MIN_MODES = 20000


def check_strain_line(p):
    """The line of strain output points lies on the plate, from x0 to x1 > x0,
    and the strain depth within the plate; ParameterError naming the problem."""
    if p.strain_depth > p.h1 + p.h2:
        raise ParameterError(f"parameter strain_depth={p.strain_depth!r} m is below the plate "
                             f"(h1 + h2 = {p.h1 + p.h2:g} m)")
    if p.strain_points == 0:
        return
    if not p.strain:
        raise ParameterError(f"parameter strain_points={p.strain_points!r}: a line of strain "
                             f"output points needs strain = true")
    if not p.strain_x0 < p.strain_x1 <= p.L:
        raise ParameterError(f"parameters strain_x0={p.strain_x0!r}, strain_x1={p.strain_x1!r} "
                             f"m: the line of strain points must have 0 <= strain_x0 < "
                             f"strain_x1 <= L = {p.L:g} m")
    if p.strain_y > p.B:
        raise ParameterError(f"parameter strain_y={p.strain_y!r} m is off the plate "
                             f"(B = {p.B:g} m)")


@dataclass(frozen=True)
class PavementParams:
    L: float = spec(600.0, "m", "plate length along the road (x)", **POS)
    B: float = spec(24.0, "m", "plate width (y)", **POS)
    h1: float = spec(0.09, "m", "upper (asphalt) layer thickness", **POS)
    h2: float = spec(0.2, "m", "lower (base) layer thickness", **POS)
    E1: float = spec(2400e6, "Pa", "asphalt instantaneous modulus (Burgers Maxwell spring)", **POS)
    E2: float = spec(1100e6, "Pa", "base layer elastic modulus", **POS)
    E3: float = spec(2400e6, "Pa", "asphalt Burgers Kelvin spring modulus", **POS)
    eta2: float = spec(3159.32e6, "Pa.s", "asphalt Burgers Maxwell dashpot viscosity", **POS)
    eta3: float = spec(509.61e6, "Pa.s", "asphalt Burgers Kelvin dashpot viscosity", **POS)
    nu1: float = spec(0.35, "1", "asphalt Poisson ratio", **POISSON)
    nu2: float = spec(0.35, "1", "base Poisson ratio", **POISSON)
    rho1: float = spec(2613.0, "kg/m3", "asphalt density", **POS)
    rho2: float = spec(2083.0, "kg/m3", "base density", **POS)
    K: float = spec(48e6, "N/m3", "foundation modulus (Kelvin spring)", **POS)
    C: float = spec(0.3e4, "N.s/m3", "foundation damping (Kelvin dashpot)", **NONNEG)
    beta5: float = spec(0.1, "1", "asphalt square strain coefficient, eq. (4)")
    beta6: float = spec(0.1, "1", "asphalt cubic strain coefficient, eq. (4)", **NONNEG)
    beta7: float = spec(0.01, "1/m2", "foundation cubic coefficient, eq. (6)", **NONNEG)
    A_r: float = spec(3.4e-3, "m", "road roughness amplitude (not in the paper)", **NONNEG)
    L0: float = spec(2.3, "m", "road roughness wavelength", **POS)
    road: int = spec(SINE, "", "road profile: 0 (sine) the paper's sinusoid A_r sin(2 pi x / "
                     "L0), 1 (iso8608) an ISO 8608 random profile (road_class or road_Gd0, "
                     "road_waviness, road_n_min..road_n_max, road_seed), 2 (file) a measured "
                     "profile from road_file", low=0, high=2, kind=int, names=ROAD_NAMES)
    road_class: int = spec(3, "", "ISO 8608 class 1..8 for A..H (Gd(n0) the class's geometric "
                           "mean: 16e-6 m3 for A, times 4 a class); road = 1",
                           low=1, high=8, kind=int)
    road_Gd0: float = spec(0.0, "m3", "ISO 8608 level Gd(n0) at n0 = 0.1 cycles/m (0: that of "
                           "road_class); road = 1", **NONNEG)
    road_waviness: float = spec(2.0, "1", "ISO 8608 waviness w of Gd(n) = Gd(n0) (n/n0)^-w; "
                                "road = 1", **POS)
    road_n_min: float = spec(0.01, "1/m", "lowest spatial frequency of the ISO profile "
                             "(cycles/m, wavelength 100 m); road = 1", **POS)
    road_n_max: float = spec(3.0, "1/m", "highest spatial frequency of the ISO profile "
                             "(cycles/m, wavelength 0.33 m, about a tire's contact length); "
                             "road = 1", **POS)
    road_seed: int = spec(1, "", "seed of the ISO profile's random phases (numpy PCG64); "
                          "road = 1", low=0, kind=int)
    road_period: float = spec(1200.0, "m", "length after which the ISO profile repeats "
                              "(1 / its frequency step; twice the plate); road = 1", **POS)
    road_independent_tracks: bool = spec(True, "", "the two wheel tracks (tires 1-2, 3-4) "
                                         "have independent phases (false: the same profile); "
                                         "road = 1", kind=bool)
    road_file: str = spec("", "", "measured profile, road = 2: a CSV file with the header "
                          "'x [m],left [m],right [m]' (units m or mm; one elevation column for "
                          "both tracks), x increasing; an absolute path, or relative: to the "
                          "working folder (in Pavement.fmu: to its resources/roads folder)",
                          kind=str)
    road_file_max_spacing: float = spec(0.25, "m", "largest spacing of road_file's x; a larger "
                                        "one is a gap, refused; road = 2", **POS)
    patch_a1: float = spec(0.0, "m", "contact patch length (along x) of tire 1 (front left); "
                           "0 with patch_b1 = 0: a point load (the paper's); truck tires: "
                           "pavement_fmu.patch.truck_tire_patch, docs/MODEL.md section 11.1",
                           **NONNEG)
    patch_a2: float = spec(0.0, "m", "contact patch length (along x) of tire 2 (rear left)",
                           **NONNEG)
    patch_a3: float = spec(0.0, "m", "contact patch length (along x) of tire 3 (front right)",
                           **NONNEG)
    patch_a4: float = spec(0.0, "m", "contact patch length (along x) of tire 4 (rear right)",
                           **NONNEG)
    patch_b1: float = spec(0.0, "m", "contact patch width (across, y) of tire 1 (front left)",
                           **NONNEG)
    patch_b2: float = spec(0.0, "m", "contact patch width (across, y) of tire 2 (rear left)",
                           **NONNEG)
    patch_b3: float = spec(0.0, "m", "contact patch width (across, y) of tire 3 (front right)",
                           **NONNEG)
    patch_b4: float = spec(0.0, "m", "contact patch width (across, y) of tire 4 (rear right)",
                           **NONNEG)
    strain: bool = spec(False, "", "compute the strains at depth strain_depth under the "
                        "tires and along the line of output points, and the fatigue damage "
                        "(docs/MODEL.md section 11; off by default: it costs about as much as "
                        "the rest of a step)", kind=bool)
    strain_depth: float = spec(0.0, "m", "depth below the surface where the strains eps are "
                               "taken (0: the bottom of the asphalt layer, h1)", **NONNEG)
    strain_points: int = spec(0, "", "number of strain output points on the line from "
                              "(strain_x0, strain_y) to (strain_x1, strain_y), for the fatigue "
                              "damage (0: none)", low=0, kind=int)
    strain_x0: float = spec(0.0, "m", "start of the line of strain output points (x)", **NONNEG)
    strain_x1: float = spec(0.0, "m", "end of the line of strain output points (x)", **NONNEG)
    strain_y: float = spec(0.0, "m", "track (y) of the line of strain output points", **NONNEG)
    fatigue_k1: float = spec(0.0796, "1", "fatigue transfer function N_f = k1 eps^-k2 "
                             "E^-k3 (eps in m/m, E in psi): k1 (Asphalt Institute: 0.0796)",
                             **POS)
    fatigue_k2: float = spec(3.291, "1", "fatigue transfer function exponent k2 of the "
                             "tensile strain (Asphalt Institute: 3.291)", **POS)
    fatigue_k3: float = spec(0.854, "1", "fatigue transfer function exponent k3 of the "
                             "asphalt modulus in psi (Asphalt Institute: 0.854)", **NONNEG)
    fatigue_modulus: float = spec(0.0, "Pa", "asphalt modulus E of the fatigue transfer "
                                  "function (0: E1)", **NONNEG)
    NM: int = spec(729, "", "number of sine modes along x (with the static tail, c = 2 of "
                   "docs/MODEL.md section 7: MZr within 0.1 % of converged)", low=1, kind=int)
    NN: int = spec(29, "", "number of sine modes along y", low=1, kind=int)
    static_tail: bool = spec(True, "", "add the truncated modes' quasi-static response at the "
                             "tires (the static tail, docs/MODEL.md section 10): the exact static "
                             "flexibility less the retained modes', with the asphalt's relaxation "
                             "under the moving load; false: the retained modes alone",
                             kind=bool)
    viscoelastic: bool = spec(True, "", "asphalt is Burgers-viscoelastic (false: elastic "
                              "with modulus E1)", kind=bool)
    paper_phase: bool = spec(False, "", "rear tires see the roughness l1+l2 ahead of the "
                             "front ones, as the paper's formula (false: the road profile "
                             "at each tire's own position)", kind=bool)
    integrator: int = spec(ZHAI, "", "time integrator of the modal oscillators: 0 Zhai's "
                           "explicit method (the paper's, step limited by the highest mode), "
                           "1 exponential (each linear modal oscillator integrated exactly over "
                           "the step, nonlinear, hereditary and load forces explicit; no step "
                           "limit from the plate modes); the vehicle always uses Zhai",
                           low=0, high=1, kind=int)
    fast_kernel: bool = spec(True, "", "advance the modes with the fused numba kernel, one pass "
                             "over the modes per step (false: the plain numpy path, the readable "
                             "reference; the fused kernel falls back to it with a warning when "
                             "numba does not import)", kind=bool)
    threads: int = spec(0, "", "threads of the fused kernel: 0 automatic (numba's threads from "
                        f"{PARALLEL_MIN_MODES} modes on, else 1; 1 in a process-pool worker), "
                        "1 serial, n > 1 at most n; the results do not depend on it",
                        low=0, kind=int)

    def __post_init__(self):
        validate(self)
        check_road(self)
        check_strain_line(self)
