"""Road roughness: a property of the road surface, sampled at each tire."""
import numpy as np


class RoadProfile:
    """Sinusoidal profile r(x) = A_r sin(2 pi x / L0) (m, up positive).

    Parameters
    ----------
    A_r : amplitude (m); L0 : wavelength (m)
    paper_phase : rear tires (2 and 4) sample the profile l1 + l2 *ahead* of
        their front tire (1 and 3), as the paper's r2 = A sin(2 pi (v t + l1 +
        l2) / L0) does; False samples each tire's own position.
    """

    def __init__(self, A_r, L0, paper_phase=False):
        self.amplitude = A_r
        self.wavenumber = 2.0 * np.pi / L0
        self.paper_phase = paper_phase

    @classmethod
    def from_params(cls, params):
        return cls(params.A_r, params.L0, params.paper_phase)

    def sample_positions(self, x):
        """Where each of the four tires samples the profile (m)."""
        x = np.asarray(x, dtype=float)
        if not self.paper_phase:
            return x
        xs = x.copy()
        xs[[1, 3]] = 2.0 * x[[0, 2]] - x[[1, 3]]
        return xs

    def elevation(self, x):
        """r at the tires (m)."""
        return self.amplitude * np.sin(self.wavenumber * self.sample_positions(x))

    def slope(self, x):
        """dr/dx at the tires (1)."""
        return self.amplitude * self.wavenumber * np.cos(self.wavenumber * self.sample_positions(x))

    def rigid_surface(self, x, vx):
        """Surface of the undeformed road at the tires: r (m) and dr/dt (m/s)
        for tires moving at vx (m/s)."""
        return self.elevation(x), self.slope(x) * np.asarray(vx, dtype=float)
