"""Horizontal strain in the plate at a depth (issue 15, item 2; docs/MODEL.md
section 11.2): at the centres of the tires' contact patches and along a line
of output points, from the modal curvatures and, for the truncated modes, a
static tail of its own.

Kirchhoff plate, zeta the distance below the neutral plane (m, positive
down): eps_x = -zeta w_xx, eps_y = -zeta w_yy. With w = sum U_mn sin(a_m x)
sin(b_n y) (m, down positive),

    eps_x = zeta sum_mn a_m^2 U_mn sin(a_m x) sin(b_n y)
    eps_y = zeta sum_mn b_n^2 U_mn sin(a_m x) sin(b_n y)

(m/m, tension positive). At the bottom of the asphalt (depth h1) zeta = h1 - z0;
for the paper's section the neutral plane lies in the base (z0 = 0.118 m >
h1 = 0.09 m), so zeta < 0 there: that fibre is in compression under a
wheel and in tension beside it, where the basin hogs.

**Static tail of the strain.** A mode's static share of the strain at
(x, y) under a uniform patch load F at (xi, eta) is zeta F (4 / (L B))
a_m^2 sinc_m sinc_n sin(a_m x) sin(a_m xi) sin(b_n y) sin(b_n eta) / (D k^4 + K)
(b_n^2 for eps_y; sinc the patch factors of pavement_fmu.patch). Summed
over the modes that are not retained (m > NM or n > NN) up to a reach and
written, like the deflection's tail (pavement_fmu.tail), as

    eps_tail(x, y) = zeta sum_j F_j [T_j(x - xi_j) - T_j(x + xi_j)],
    T_j(d) = (1/L) sum_m c_jm cos(a_m d),

c_jm = a_m^2 sinc_jm S_jm (eps_x), sinc_jm S'_jm (eps_y), with the strip sums
S_jm = (2/B) sum_n sin(b_n y) sin(b_n eta_j) sinc_jn / (D (a_m^2 + b_n^2)^2 + K)
(b_n^2 inside for S') summed term by term to n = N (no closed form with the
patch factor), one table per pair of an output track y and a tire j by one
real FFT, at E1. **Relaxation** (docs/MODEL.md section 11.2): with one
asphalt share q for the tail's modes, the line's fixed points carry the
memory sum_k r_k Z_k, dZ_k/dt = -lambda_k Z_k + eps_tail (exact for that q),
and the tires the memory of their own load along their paths
(StrainTail.path_memory, the deflection tail's kernel fit). For a point load
(a = b = 0) the strain under the load is infinite and the reported value is
that of the reach.
"""
import numpy as np

from .model import _mode_sines
from .patch import patch_factors
from .tail import (BLOCK, SPEED_DIGITS, _next_power_of_two, burgers_mode_memory,
                   interpolate_table, round_track, truncated_strip_sums)

#: the strain tail's double series runs to wavenumbers STRAIN_REACH k in both
#: directions, k = (K/D)^(1/4); measured in docs/MODEL.md section 11.3 (the
#: rest then about 0.2 % of the strain under a truck tire's patch)
STRAIN_REACH = 40.0


def filtered(state, rates, dt, start, end):
    """Z after dt (s) of dZ/dt = -rates Z + u, u linear from ``start`` to
    ``end`` over the step: exact (rates in 1/s, broadcast with Z)."""
    decay = np.exp(-rates * dt)
    held = (1.0 - decay) / rates
    return decay * state + held * start + (dt - held) / (rates * dt) * (end - start)


class StrainTail:
    """The truncated modes' quasi-static strain at points of given tracks from
    the four tire forces: at the instantaneous modulus (curvature_sums), and
    the asphalt's relaxation (``memory``, path_memory).

    Parameters
    ----------
    pavement : pavement_fmu.model.Pavement
    reach : float
        The double series runs to a_m, b_n <= reach (K/D)^(1/4).
    """

    def __init__(self, pavement, reach=STRAIN_REACH):
        p = pavement.params
        self.D, self.K = pavement.section.bending_stiffness, p.K
        self.L, self.B, self.NM, self.NN = p.L, p.B, p.NM, p.NN
        wavenumber = (self.K / self.D) ** 0.25
        self.count_x = max(int(np.ceil(reach * wavenumber * p.L / np.pi)), p.NM + 1)
        self.count_y = max(int(np.ceil(reach * wavenumber * p.B / np.pi)), p.NN + 1)
        self.size = _next_power_of_two(2 * self.count_x + 2)
        self.spacing = 2.0 * p.L / self.size
        self.patch_a, self.patch_b = pavement.patch_size
        #: the compiled twin of interpolate_table (the pavement's, with the
        #: fused kernel), or None: numpy
        self.lookup_kernel = pavement.table_kernel
        self.tables_key = None
        self._raw_tracks = None             # the unrounded tracks of the last ensure
        #: the asphalt's relaxation of the truncated modes (Burgers asphalt):
        #: rates lambda_k (1/s), residues r_k (1/s), shape (2,); None: elastic
        self.memory = None
        if p.viscoelastic:
            b = pavement.burgers
            self.share = self._asphalt_share(pavement.section.d_asphalt)
            self.memory = burgers_mode_memory(self.share, p.E1, b["A"], b["alpha"], b["B"],
                                              b["beta"])

    def _asphalt_share(self, d_asphalt):
        """q of the tail's modes, D_asphalt s^4 / (D s^4 + K), averaged with
        the weights of their strain under the tires' own patches, |(a^2 +
        b^2) sinc_m sinc_n| / (D s^4 + K) (the modes that carry the strain
        near the loads; absolute values keep the mean within q's range)."""
        a = np.arange(1, self.count_x + 1) * np.pi / self.L
        b = np.arange(1, self.count_y + 1) * np.pi / self.B
        sinc = np.abs(patch_factors(b, self.patch_b)).sum(axis=0)                  # (N,)
        sinc_x = np.abs(patch_factors(a, self.patch_a)).sum(axis=0)                # (M,)
        total = weighted = 0.0
        for start in range(0, len(a), BLOCK):
            rows = a[start:start + BLOCK, None]
            s4 = (rows ** 2 + b[None, :] ** 2) ** 2
            w = np.sqrt(s4) * sinc_x[start:start + BLOCK, None] * sinc / (self.D * s4 + self.K)
            kept = max(0, min(self.NM - start, len(rows)))
            w[:kept, :self.NN] = 0.0                                   # the retained modes
            total += w.sum()
            weighted += (w * d_asphalt * s4 / (self.D * s4 + self.K)).sum()
        return float(weighted / total)

    def _build(self, tracks, eta):
        """Tables T, shape (E, 4, 2, size/2 + 2): output track e, tire j,
        component (x, y), at the output tracks (E,) and the tires' tracks (4,)."""
        a = np.arange(1, self.count_x + 1) * np.pi / self.L
        b = np.arange(1, self.count_y + 1) * np.pi / self.B
        sinc_x = patch_factors(a, self.patch_a)                      # (4, M)
        sinc_y = patch_factors(b, self.patch_b)                      # (4, N)
        # W[n, e, j, c] = (2/B) sin(b y_e) sin(b eta_j) sinc_jn (b_n^2 for c = y)
        base = (2.0 / self.B) * np.sin(np.outer(b, tracks))[:, :, None] \
            * (np.sin(np.outer(b, eta)) * sinc_y.T)[:, None, :]
        W = np.stack([base, base * (b ** 2)[:, None, None]], axis=-1)
        E = len(tracks)
        S = truncated_strip_sums(self.D, self.K, self.NM, self.NN, a, b,
                                 W.reshape(self.count_y, -1)).reshape(self.count_x, E, 4, 2)
        coefficient = S * sinc_x.T[:, None, :, None]
        coefficient[..., 0] *= (a ** 2)[:, None, None]
        #: T's coefficients c_m (M, E, 4, 2) and their a -> 0 limit (E, 4, 2)
        #: (eps_x's is 0), for the memory along the tires' paths
        self.coefficients = coefficient
        self.coefficient0 = truncated_strip_sums(self.D, self.K, self.NM, self.NN, np.zeros(1),
                                                 b, W.reshape(self.count_y, -1))[0].reshape(E, 4, 2)
        self.coefficient0[..., 0] = 0.0
        padded = np.zeros((self.size, E, 4, 2))
        padded[1:self.count_x + 1] = coefficient
        half = self.size // 2
        tables = np.empty((E, 4, 2, half + 2))
        T = np.fft.rfft(padded, axis=0).real / self.L                 # (half + 1, E, 4, 2)
        tables[..., :half + 1] = np.moveaxis(T, 0, -1)
        tables[..., half + 1] = tables[..., half - 1]                # T is even about L
        return tables

    def ensure(self, tracks, eta):
        """Build the tables for output tracks ``tracks`` (m) and tire tracks
        ``eta`` (m) unless they are those of the last build (to the micrometre)."""
        tracks, eta = np.asarray(tracks, dtype=float), np.asarray(eta, dtype=float)
        raw = tracks.tobytes() + eta.tobytes()
        if raw == self._raw_tracks:         # the same bytes as last time: nothing to do
            return
        self._raw_tracks = raw
        tracks = round_track(tracks, self.B)
        eta = round_track(eta, self.B)
        key = tracks.tobytes() + eta.tobytes()
        if key != self.tables_key:
            self.tables = self._build(tracks, eta)
            self.tables_key = key

    def path_memory(self, speeds):
        """(nu, amplitude), shape (2 rates, 2 components, 4 tires): the strain
        memory under each tire, r_k A Y with dY/dt = -nu Y + F (1/s, m/m per N
        s per m of zeta), at the tires' speeds (m/s) and the tracks of the
        last ``ensure`` (the tires' tracks first among its output tracks).
        The kernel along tire i's own path, K(tau) = T_ii(v tau) + c_0 / (2L)
        (the image's constant away from the edges), is replaced by
        A e^(-(nu - lambda) tau) with the same transform at lambda,
        G = (1/(vL)) sum_m c_m kappa / (kappa^2 + a_m^2) + c_0 / (2 L lambda),
        kappa = lambda / v: A = K(0) where that fits (G K(0) > 0 and
        K(0) / G >= lambda, as the deflection tail), else the decay over the
        plate's length scale, nu = lambda + v k, and A = G nu. Exact for a
        steady load either way; the memory between tires is left out."""
        rates = self.memory[0]
        a2 = (np.arange(1, self.count_x + 1) * np.pi / self.L) ** 2
        wavenumber = (self.K / self.D) ** 0.25
        nu = np.empty((2, 2, 4))
        amplitude = np.empty((2, 2, 4))
        for i, v in enumerate(speeds):
            c = self.coefficients[:, i, i, :]                                    # (M, 2)
            c0 = self.coefficient0[i, i, :]
            at_tire = c.sum(axis=0) / self.L + c0 / (2.0 * self.L)               # K(0), (2,)
            for k, lam in enumerate(rates):
                if v == 0.0:
                    nu[k, :, i], amplitude[k, :, i] = lam, at_tire
                    continue
                kappa = lam / v
                G = (kappa / (kappa ** 2 + a2)) @ c / (v * self.L) + c0 / (2.0 * self.L * lam)
                fits = (G * at_tire > 0.0) & (at_tire >= lam * G)
                safe = np.where(fits, G, 1.0)
                nu[k, :, i] = np.where(fits, at_tire / safe, lam + v * wavenumber)
                amplitude[k, :, i] = np.where(fits, at_tire, G * (lam + v * wavenumber))
        return nu, amplitude

    def curvature_sums(self, track_index, x, xi, force):
        """sum_j F_j [T_j(x - xi_j) - T_j(x + xi_j)] for both components at
        the points x (m, shape (P,)) of output track ``track_index`` (int, or
        an array (P,) of them): shape (2, P) (m/m per m of zeta), T linear
        between its grid points."""
        x = np.asarray(x, dtype=float)
        xi = np.asarray(xi, dtype=float)
        flat = self.tables.reshape(-1)
        width = self.tables.shape[-1]
        # flat offset of row (e, j, c): ((e * 4 + j) * 2 + c) * width
        e = np.broadcast_to(np.asarray(track_index), x.shape)
        row = ((e[:, None, None] * 4 + np.arange(4)[None, :, None]) * 2
               + np.arange(2)[None, None, :]) * width                # (P, 4, 2)
        total = 0.0
        for sign, d in ((1.0, x[:, None] - xi[None, :]), (-1.0, x[:, None] + xi[None, :])):
            d = np.broadcast_to(d[:, :, None], row.shape)
            total = total + sign * interpolate_table(flat, row, d, 2.0 * self.L, self.spacing,
                                                     self.lookup_kernel)
        return np.einsum("pjc,j->cp", total, np.asarray(force, dtype=float))


class StrainGauge:
    """eps_x, eps_y (m/m) at depth ``strain_depth`` (0: h1) of a Pavement:
    at the tires' patch centres and at the line of output points, retained
    modes plus, with ``static_tail``, the strain tail (:class:`StrainTail`).

    The line's history (one sample per accepted step) is kept for the
    fatigue damage (pavement_fmu.fatigue): ``history()``.
    """

    def __init__(self, pavement):
        p, section = pavement.params, pavement.section
        depth = p.strain_depth if p.strain_depth > 0 else p.h1
        #: distance below the neutral plane (m), negative above it
        self.zeta = depth - section.z0
        self.depth = depth
        self.a2 = pavement.wavenumber_x ** 2
        self.b2 = pavement.wavenumber_y ** 2
        self.L, self.B, self.NM, self.NN = p.L, p.B, p.NM, p.NN
        self.line_x = (np.linspace(p.strain_x0, p.strain_x1, p.strain_points)
                       if p.strain_points else np.zeros(0))
        self.line_y = p.strain_y
        self._line_sx = (_mode_sines(self.line_x, np.pi / p.L, p.NM)
                         if p.strain_points else np.zeros((0, p.NM)))
        sy = np.sin(pavement.wavenumber_y * p.strain_y)
        self._line_sy = np.array([sy, sy * self.b2]).T               # (NN, 2)
        self.tail = StrainTail(pavement) if p.static_tail else None
        #: the line's memory of the truncated modes (docs/MODEL.md section
        #: 11.2): (rates, residues) of the strain tail, or None (elastic)
        self.memory = None if self.tail is None else self.tail.memory
        self.pavement = pavement
        self.clear()

    def clear(self):
        """Forget the line's history: no strain before now (as X1 = X2 = 0)."""
        self._samples = []
        #: Z_k, shape (2 rates, 2 components, P) (m/m s): the line's elastic
        #: tail strain filtered by e^{-lambda_k t}; and that strain at the
        #: last sample (2, P), None before the first
        self.line_memory = np.zeros((2, 2, self.line_x.size))
        self.line_tail = None
        #: Y, shape (2 rates, 2 components, 4 tires) (N s): the memory along
        #: the tires' paths (StrainTail.path_memory); the force of the last
        #: sample (N), None before the first
        self.tire_memory = np.zeros((2, 2, 4))
        self.tire_force = None
        self._path_fit = (None, None)

    def _tail_tables(self, y):
        self.tail.ensure(np.append(np.asarray(y, dtype=float), self.line_y), y)

    def at_tires(self, U, x, y, force):
        """(eps_x, eps_y) (m/m), shape (4,) each, under the centres of the tires
        at (x, y) (m), modal amplitudes U (m, (NM, NN)), tire forces (N)."""
        sx, sy = self.pavement.point_shapes(x, y)
        # one product for both curvatures; U may be a strided view of the
        # fused kernel's state, which the product copies once
        both = np.concatenate([sx * self.a2, sx]) @ U                  # (8, NN)
        eps_x = self.zeta * (both[:4] * sy).sum(axis=1)
        eps_y = self.zeta * (both[4:] * (sy * self.b2)).sum(axis=1)
        if self.tail is not None:
            self._tail_tables(y)
            tail = self.zeta * self.tail.curvature_sums(np.arange(4), x, x, force)
            if self.memory is not None and self.tire_force is not None:
                _, amplitude = self._path_coefficients()
                tail = tail + self.zeta * np.einsum("k,kci,kci->ci", self.memory[1], amplitude,
                                                    self.tire_memory)
            eps_x, eps_y = eps_x + tail[0], eps_y + tail[1]
        return eps_x, eps_y

    def _path_coefficients(self):
        """StrainTail.path_memory at the speeds the deflection tail was last
        given (to its rounding) and the current tables; fitted again when
        either changed."""
        speeds = np.round(np.abs(self.pavement.tail.speed), SPEED_DIGITS)
        key = speeds.tobytes() + self.tail.tables_key
        if key != self._path_fit[0]:
            self._path_fit = (key, self.tail.path_memory(speeds.tolist()))
        return self._path_fit[1]

    def _relax_tires(self, y, force, dt):
        """Advance the tires' path memory over dt (s) with the force linear
        from the last sample's to ``force`` (N): exact for that force (the
        strains are outputs, recorded at the step's end)."""
        force = np.asarray(force, dtype=float)
        if self.tire_force is not None and dt > 0.0:
            self._tail_tables(y)
            nu, _ = self._path_coefficients()
            self.tire_memory = filtered(self.tire_memory, nu, dt, self.tire_force, force)
        self.tire_force = force.copy()

    def on_line(self, U, x, y, force):
        """(retained, tail) strains (eps_x, eps_y) (m/m), shape (2, P) each, at
        the line's points, the tires at (x, y) (m) with forces ``force`` (N);
        the tail elastic (0 without ``static_tail``)."""
        along = U @ self._line_sy                                     # (NM, 2)
        retained = self.zeta * np.array([self._line_sx @ (self.a2 * along[:, 0]),
                                         self._line_sx @ along[:, 1]])
        if self.tail is None:
            return retained, np.zeros_like(retained)
        self._tail_tables(y)
        return retained, self.zeta * self.tail.curvature_sums(4, self.line_x, x, force)

    def _relax(self, tail, dt):
        """Advance the line's memory over dt (s) with the elastic tail strain
        linear from the last sample's to ``tail``: exact (the line's strains
        are outputs: the step's end is known when they are recorded)."""
        if self.line_tail is not None and dt > 0.0:
            self.line_memory = filtered(self.line_memory, self.memory[0][:, None, None], dt,
                                        self.line_tail, tail)
        self.line_tail = tail

    def record(self, U, x, y, force, dt=0.0):
        """Append the line's strains at this instant, dt (s) after the last
        sample (0: the first), to the history: retained modes, the elastic
        tail and its relaxation, sum_k r_k Z_k."""
        if self.memory is not None:
            self._relax_tires(y, force, dt)
        if self.line_x.size == 0:
            return
        retained, tail = self.on_line(U, x, y, force)
        sample = retained + tail
        if self.memory is not None:
            self._relax(tail, dt)
            sample = sample + np.tensordot(self.memory[1], self.line_memory, axes=1)
        self._samples.append(sample)

    def memory_state(self):
        def copy(value):
            return None if value is None else value.copy()
        return {"line_memory": self.line_memory.copy(), "line_tail": copy(self.line_tail),
                "tire_memory": self.tire_memory.copy(), "tire_force": copy(self.tire_force)}

    def set_memory_state(self, state):
        self.line_memory = np.array(state["line_memory"], dtype=float).reshape(
            self.line_memory.shape)
        tail = state["line_tail"]
        self.line_tail = None if tail is None else np.array(tail, dtype=float).reshape(
            2, self.line_x.size)
        self.tire_memory = np.array(state["tire_memory"], dtype=float).reshape(2, 2, 4)
        force = state["tire_force"]
        self.tire_force = None if force is None else np.array(force, dtype=float).reshape(4)

    @property
    def samples(self):
        """Number of samples in the history."""
        return len(self._samples)

    def truncate(self, count):
        """Keep the first ``count`` samples (a restored state's)."""
        del self._samples[count:]

    def history(self):
        """The line's strain history (m/m), shape (2, samples, P): eps_x, eps_y."""
        if not self._samples:
            return np.zeros((2, 0, self.line_x.size))
        return np.stack(self._samples, axis=1)


def strain_microstrain(eps_x, eps_y):
    """The strain outputs (microstrain) in the order of the CSV columns and
    Pavement.fmu's outputs: epsx1..4, epsy1..4 and eps1..4 = max(epsx, epsy),
    from strains eps_x, eps_y (m/m), shape (4,) each."""
    ex, ey = np.asarray(eps_x) * 1e6, np.asarray(eps_y) * 1e6
    return np.concatenate([ex, ey, np.maximum(ex, ey)])
