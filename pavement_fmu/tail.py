"""The static tail: what the truncated modes add to the deflection at the tires
(issue 12, docs/MODEL.md section 10).

The modes above the cut-off vibrate far above anything that drives them, so
they follow the tire forces quasi-statically; their share of the deflection
at tire i is

    w_tail_i(t) = sum_j R_ij F_j(t) + w_memory_i(t)

**Instantaneous part.** R is the static flexibility of the plate on its
foundation at the asphalt's instantaneous modulus E1 (the modulus of K1)
that the retained modes leave out: Levy's single series (exact over every
n) minus the retained double series, both as strip sums S(a_m) of
:mod:`pavement_fmu.flexibility`. With (2/L) sin(a x) sin(a xi) =
(cos(a (x - xi)) - cos(a (x + xi))) / L,

    R(x, y; xi, eta) = T(x - xi) - T(x + xi),   T(d) = (1/L) sum_m S_tail(a_m) cos(a_m d),

one even, 2L-periodic function of one variable per pair of tracks (y, eta),
edges included. T is tabulated once by one real FFT (exact at the grid
points, linear in between, spacing ``2L / N``) and looked up at the tires'
offsets every step.

**Contact patches** (issue 15; docs/MODEL.md section 11.1). With a patch
a x b on a tire the deflection it sees is the patch mean under the other
tires' uniform loads: T's coefficients become sinc_im sinc_jm S_ij(a_m),
S_ij the strip sum with sinc_in sinc_jn inside, which has no closed form
and is summed term by term (truncated_strip_sums); the tables are then per
pair of tire classes (track, a, b). Point loads keep Levy's closed form.

**Memory (the asphalt's relaxation).** Each truncated mode is a quasi-static
Burgers mode: K1 U + X1 + X2 = R with eq. (14), so its compliance is

    U = R / K1 * [1 + sum_k r_k / (s + lambda_k)]

with -lambda_k the roots of P(s) = s^2 + s (alpha + beta - q (A alpha + B
beta) / E1) + alpha beta (1 - q) and r_k the residues; q = A1 E1 / K1, the
asphalt's share of that mode's stiffness. The tail takes one q for all its
modes (the share-weighted mean over the strips n > NN at a -> 0, where the
memory sits; q varies by 1 / (1 + c^4) across the tail). Under a load that
moves at speed v, a mode's memory reaches tire i through the kernel along
the path behind it, R_ii(x_i, x_i - v tau). Its Laplace transform along the
path, G(sigma) = int e^{-sigma tau} T(v tau) dtau =
(1/(vL)) sum_m S_tail(a_m) kappa / (kappa^2 + a_m^2), kappa = sigma / v, is
exact; the tail replaces the kernel, for rate k, by W e^{-mu_k tau} with
the kernel's value under the tire, W = R_ii, and mu_k from G(lambda_k) =
W / (lambda_k + mu_k): exact at the first instant and for a steady load
(v = 0 gives mu = 0 exactly). Then

    w_memory_i = e_i sum_k r_k W_ik Y_ik,   dY_ik/dt = -(lambda_k + mu_ik) Y_ik + F_i,

e_i = R_ii(x) / T(0) the edges' factor. Y is advanced over each step with
the force at its start held (exact for a held force), like X1, X2 with U_n
held. Left out, and measured in docs/MODEL.md: the memory between different
tires, the spread of q, the tail's inertia and damping, its nonlinear terms
(K2, K3), and its rate in vzc (the tail is quasi-static: its rate would
enter the tire damper only through dF/dt).
"""
import numpy as np

from .flexibility import coincident_rest, retained_strip_flexibility, strip_flexibility
from .patch import patch_factors

#: the m series of T runs until a_m = TAIL_REACH k, k = (K/D)^(1/4); the rest at
#: a coincident point, about (k / a_M)^2 / pi of the static deflection, is added
#: from the series' asymptotic term. Measured against Levy's series summed pair
#: by pair: 3e-7 of R's largest entry at 100 (0.14 s for the paper's four
#: tracks), 2e-8 at 400 (0.7 s), 6e-6 at 50
TAIL_REACH = 100.0
#: the strips n > NN that set the tail's asphalt share q: this many terms
SHARE_TERMS = 200_000
#: with contact patches the strip sums have no closed form and are summed term
#: by term to b_n = PATCH_REACH k (the patch factors make the terms fall like
#: b^-6; measured in docs/MODEL.md section 11.1)
PATCH_REACH = 40.0
#: rows m of a term-by-term strip sum handled at once (memory: BLOCK x N floats)
BLOCK = 2048
#: the tables are built for the tracks rounded to this many decimals of a metre
#: (a micrometre), the memory for the speeds to this many of a m/s: a track or
#: a speed that a master extrapolates keeps its tables and fit, and a real
#: change (a lane change, braking) rebuilds them (0.14 s for the tables on
#: the paper's plate, a few ms for the fit)
TRACK_DIGITS = 6
SPEED_DIGITS = 6


def round_track(y, width):
    """Tracks y (m) to TRACK_DIGITS, rounded as distances from the plate's
    centre line y = width / 2 (m): two tracks mirrored about it stay mirrored
    (rounding y itself moved them by up to half a micrometre in opposite
    senses, and the tail then rolled a symmetric vehicle by 1e-9 of its
    pitch; tests/test_robustness.py)."""
    half = 0.5 * width
    return np.round(np.asarray(y, dtype=float) - half, TRACK_DIGITS) + half


def interpolate_table(flat, row, d, period, spacing, kernel=None):
    """T(d), linear between the grid points, for tables T even about 0 and
    periodic with ``period`` (m), tabulated every ``spacing`` (m) over half a
    period in rows of ``flat`` starting at the flat offsets ``row`` (same
    shape as d): the deflection tail's and the strain tail's lookups.
    ``kernel``: the compiled twin (pavement_fmu.kernels.table_lookup, the
    same operations: tested bit-identical), else numpy."""
    d = np.asarray(d, float)
    inverse_spacing = 1.0 / spacing
    if kernel is not None:
        out = np.empty(d.shape)
        kernel(flat, np.ascontiguousarray(row), np.ascontiguousarray(d), period,
               inverse_spacing, out)
        return out
    u = np.abs(d) % period
    u = np.minimum(u, period - u) * inverse_spacing
    i = u.astype(np.intp)
    at = row + i
    low = flat[at]
    return low + (u - i) * (flat[at + 1] - low)


def truncated_strip_sums(D, K, NM, NN, a, b, weights):
    """sum_n weights[n, k] / (D (a_m^2 + b_n^2)^2 + K) over the modes that are
    not retained, shape (M, K): the strip sums of the patch tails (deflection
    and strain). D (N m), K (N/m^3), a (M,) and b (N,) wavenumbers (1/m),
    a's first NM entries and b's first NN the retained m and n (a = [0] is
    counted as a retained m, the a -> 0 limit of the retained strips);
    weights (N, K) in any unit, the result in that unit times m^2/N."""
    S = np.empty((len(a), weights.shape[1]))
    for start in range(0, len(a), BLOCK):
        rows = a[start:start + BLOCK]
        G = 1.0 / (D * (rows[:, None] ** 2 + b[None, :] ** 2) ** 2 + K)
        kept = max(0, min(NM - start, len(rows)))
        G[:kept, :NN] = 0.0                                          # the retained modes
        S[start:start + len(rows)] = G @ weights
    return S


def _next_power_of_two(n):
    return 1 << int(np.ceil(np.log2(max(n, 2))))


def burgers_mode_memory(q, E1, A, alpha, B, beta):
    """Rates lambda_k (1/s) and residues r_k (1/s), shape (2,), of a quasi-static
    Burgers mode whose stiffness is the share q of the asphalt's: its compliance
    is (1/K1) [1 + sum_k r_k / (s + lambda_k)]. A, B (Pa), alpha, beta (1/s)
    from pavement_fmu.plate.burgers_relaxation, E1 = A + B (Pa)."""
    b = alpha + beta - q * (A * alpha + B * beta) / E1
    c = alpha * beta * (1.0 - q)
    root = np.sqrt(b * b - 4.0 * c)
    poles = np.array([(-b + root) / 2.0, (-b - root) / 2.0])        # roots of P, < 0
    numerator = (q / E1) * (A * alpha * (poles + beta) + B * beta * (poles + alpha))
    return -poles, numerator / (2.0 * poles + b)


class StaticTail:
    """The truncated modes' quasi-static share of w at the tires.

    Parameters
    ----------
    pavement : pavement_fmu.model.Pavement
        Its parameters, section, mode counts and Burgers constants.

    The kernel tables are built for the tires' tracks (y) when they are first
    asked for, and again if the tracks change (0.14 s on the paper's
    plate). State: Y (2 rates x the tires, N s), the force of the last step and
    the tracks and speeds of the last contact.
    """

    def __init__(self, pavement):
        p = pavement.params
        s = pavement.section
        self.D, self.K = s.bending_stiffness, p.K
        self.L, self.B, self.NM, self.NN = p.L, p.B, p.NM, p.NN
        wavenumber = (self.K / self.D) ** 0.25
        self.count = max(int(np.ceil(TAIL_REACH * wavenumber * p.L / np.pi)), self.NM + 1)
        self.size = _next_power_of_two(2 * self.count + 2)      # FFT length over 2L
        self.spacing = 2.0 * p.L / self.size                    # grid of T (m)
        self.wavenumbers = np.arange(1, self.count + 1) * np.pi / p.L
        #: contact patches a x b (m), shape (tires,) each (0: point loads,
        #: the closed-form strip sums)
        self.patch_a, self.patch_b = pavement.patch_size
        self.count_y = max(int(np.ceil(PATCH_REACH * wavenumber * p.B / np.pi)), self.NN + 1)
        self.viscoelastic = p.viscoelastic
        if p.viscoelastic:
            b = pavement.burgers
            self.share = self._asphalt_share(s.d_asphalt)
            self.rates, self.residues = burgers_mode_memory(
                self.share, p.E1, b["A"], b["alpha"], b["B"], b["beta"])
        self._tire_classes = None
        self._track_key = None
        self._raw_track = None
        self._raw_memory = None
        self._fit_key = None
        self._memory_fit = None
        #: the tires (4 per vehicle)
        self.tires = pavement.tire_count
        #: tracks (y, m) and speeds (m/s) of the last contact
        self.track = np.zeros(self.tires)
        self.speed = np.zeros(self.tires)
        self._step = None                   # (dt, decay, held, ramp) of the last step
        #: the compiled twin of interpolate_table (the pavement's, with the
        #: fused kernel), or None: numpy
        self.lookup_kernel = pavement.table_kernel
        self.start(np.zeros(self.tires), self.track)

    # -- the kernel ---------------------------------------------------------------
    def _asphalt_share(self, d_asphalt):
        """q of the strips n > NN at a -> 0, weighted by their flexibility."""
        b = np.arange(self.NN + 1, self.NN + SHARE_TERMS + 1) * np.pi / self.B
        bend = self.D * b ** 4
        weight = 1.0 / (bend + self.K)
        return float(np.sum(weight * d_asphalt * b ** 4 * weight) / np.sum(weight))

    def _strip_tail(self, a, y, eta):
        """S_tail(a) (m^2/N) at wavenumbers a (1/m): every n but the retained
        ones (n <= NN) where a is a retained m's (index below NM)."""
        S = strip_flexibility(self.D, self.K, a, y, eta, self.B)
        kept = min(self.NM, len(a))
        S[:kept] -= retained_strip_flexibility(self.D, self.K, a[:kept], self.NN, y, eta,
                                               self.B)
        return S

    def _classes(self, y):
        """Each tire's (track (m), patch a, patch b (m)): the tables are per
        pair of these."""
        return [(float(v), float(a), float(b)) for v, a, b in zip(y, self.patch_a, self.patch_b)]

    def _patch_strips(self, pairs):
        """c_m = sinc_i(a_m) sinc_j(a_m) S_ij(a_m) (m^2/N) at the tail's
        wavenumbers and at a = 0, for pairs of tire classes (one of them with
        a patch): S_ij the strip sum (2/B) sum_n sin(b_n y_i) sin(b_n y_j)
        sinc_i(b_n) sinc_j(b_n) / (D (a^2 + b^2)^2 + K) over the modes not
        retained, term by term to PATCH_REACH k. Shapes (M, P), (P,)."""
        b = np.arange(1, self.count_y + 1) * np.pi / self.B
        first, second = zip(*pairs)

        def factors(classes):
            y, size_a, size_b = (np.array(v) for v in zip(*classes))
            return y, size_a, patch_factors(b, size_b).T                # (N, P)
        y1, a1, sinc1 = factors(first)
        y2, a2, sinc2 = factors(second)
        weights = (2.0 / self.B) * np.sin(np.outer(b, y1)) * np.sin(np.outer(b, y2)) \
            * sinc1 * sinc2
        S = truncated_strip_sums(self.D, self.K, self.NM, self.NN, self.wavenumbers, b, weights)
        S *= (patch_factors(self.wavenumbers, a1) * patch_factors(self.wavenumbers, a2)).T
        S0 = truncated_strip_sums(self.D, self.K, self.NM, self.NN, np.zeros(1), b, weights)[0]
        return S, S0

    def _build(self, y):
        """T tables for every pair of the tires' classes (track y (m) and patch),
        shape (pairs, size/2 + 2)."""
        classes = self._classes(y)
        kinds = sorted(set(classes))
        pairs = [(a, b) for i, a in enumerate(kinds) for b in kinds[i:]]
        self._pair_of = np.array([[pairs.index((min(a, b), max(a, b))) for b in classes]
                                  for a in classes])
        half = self.size // 2
        self.tables = np.empty((len(pairs), half + 2))
        self.strips = {}
        padded = np.zeros(self.size)
        M = self.count
        rest = coincident_rest(self.D, self.L, M)
        point = (0.0, 0.0)                                   # (patch a, patch b) of a point load
        patched = [k for k, (a, b) in enumerate(pairs) if a[1:] != point or b[1:] != point]
        if patched:
            patch_S, patch_S0 = self._patch_strips([pairs[k] for k in patched])
        for k, (a, b) in enumerate(pairs):
            if k in patched:
                # the patch factors make the m series converge: no rest to add
                column = patched.index(k)
                S, S0, coincident = patch_S[:, column], patch_S0[column], 0.0
            else:
                S = self._strip_tail(self.wavenumbers, a[0], b[0])
                S0 = float(self._strip_tail(np.zeros(1), a[0], b[0])[0]) if a == b else None
                coincident = rest
            if a == b:
                self.strips[(a, b)] = (S, S0)
            padded[1:M + 1] = S
            T = np.fft.rfft(padded).real / self.L
            if a == b:
                T[0] += coincident
            self.tables[k, :half + 1] = T
            self.tables[k, half + 1] = T[half - 1]          # T is even about L
        self._tire_classes = classes
        self._flat = self.tables.ravel()
        #: flat offset of each tire pair's row in the tables
        self._row = self._pair_of * self.tables.shape[1]
        self._flexibility = (None, None)
        self._direct = (None, None)
        self._memory_fit = None
        #: R_ii away from the edges (m/N): T(0) less the image's constant
        self._interior = np.array([self.tables[self._pair_of[i, i], 0]
                                   + self.strips[(v, v)][1] / (2.0 * self.L)
                                   for i, v in enumerate(self._tire_classes)])

    def _ensure(self, y):
        y = np.asarray(y, dtype=float)
        raw = y.tobytes()
        if raw == self._raw_track:          # the same bytes as last time: nothing to do
            return
        self._raw_track = raw
        # to the micrometre: a master's extrapolation of a constant track
        # (Lagrange weights that sum to 1 up to round-off) must not rebuild
        y = round_track(y, self.B)
        key = y.tobytes()
        if key != self._track_key:
            self._build(y)
            self._track_key = key

    def _lookup(self, row, d):
        """T at offsets d (m) in the rows starting at flat offsets ``row``."""
        return interpolate_table(self._flat, row, d, 2.0 * self.L, self.spacing,
                                 self.lookup_kernel)

    def flexibility(self, x, y):
        """R (m/N), shape (tires, tires): the tail's deflection at tire i under a unit
        force at tire j, instantaneous modulus: T(x_i - x_j) - T(x_i + x_j)."""
        self._ensure(y)
        x = np.asarray(x, float)
        key = x.tobytes()
        if key == self._flexibility[0]:
            return self._flexibility[1]
        offsets = x[:, None] - x[None, :]
        # the tires' offsets do not change on a rigid vehicle: T there once
        okey = offsets.tobytes()
        if okey != self._direct[0]:
            self._direct = (okey, self._lookup(self._row, offsets))
        R = self._direct[1] - self._lookup(self._row, x[:, None] + x[None, :])
        self._flexibility = (key, R)
        return R

    # -- memory -----------------------------------------------------------------
    def _fit(self, speeds):
        """(nu, weight), shape (2, tires) each: the decay rates lambda_k + mu_ik (1/s)
        and r_k W_ik (m/(N s)) of the memory at the tires' speeds (m/s)."""
        nu = np.empty((2, self.tires))
        weight = np.empty((2, self.tires))
        a2 = self.wavenumbers ** 2
        for i, v in enumerate(speeds):
            S, S0 = self.strips[(self._tire_classes[i], self._tire_classes[i])]
            interior = self._interior[i]
            for k, lam in enumerate(self.rates):
                if v == 0.0:
                    G = interior / lam
                else:
                    # the image -T(2x - v tau) is the constant S(0) / (2L) away from
                    # the edges (T's missing m = 0 term): it adds S(0) / (2 L sigma)
                    kappa = lam / v
                    G = S0 / (2.0 * self.L * lam) + \
                        np.sum(S * kappa / (kappa ** 2 + a2)) / (v * self.L)
                # W e^{-mu tau} with the kernel's own value at tau = 0 and its
                # transform at lambda: W = R_ii, W / (lambda + mu) = G. G <= W / lambda
                # holds for a kernel that peaks under the tire; G <= 0 (the sidelobes
                # of a coarse truncation outweighing the peak) leaves no memory
                if G > 0.0:
                    nu[k, i] = max(interior / G, lam)
                    weight[k, i] = self.residues[k] * interior
                else:
                    nu[k, i], weight[k, i] = lam, 0.0
        return nu, weight

    def _memory_key(self, y, vx):
        return (round_track(y, self.B).tobytes()
                + np.round(np.abs(vx), SPEED_DIGITS).tobytes())

    def _memory_coefficients(self):
        """(nu, weight) at the speeds and tracks of the last contact; fitted
        again only after they changed (memory, start, set_state) or the
        tables were rebuilt."""
        if self._memory_fit is None:
            self._ensure(self.track)
            self._memory_fit = self._fit(np.round(np.abs(self.speed), SPEED_DIGITS).tolist())
            self._fit_key = self._memory_key(self.track, self.speed)
            self._step = None
        return self._memory_fit

    def _use(self, track, speed):
        """The tracks (m) and speeds (m/s) the memory is fitted for; a new fit
        only when they differ from the last fit's at its rounding."""
        self.track, self.speed = track, speed
        if self._memory_key(track, speed) != self._fit_key:
            self._memory_fit = None

    def follow(self, y, vx):
        """Take the tracks y (m) and speeds vx (m/s) for the next step (what
        :meth:`memory` does besides its value: a step whose contact is not
        read calls this alone)."""
        y, vx = np.asarray(y, dtype=float), np.asarray(vx, dtype=float)
        raw = y.tobytes() + vx.tobytes()
        if raw != self._raw_memory:
            self._raw_memory = raw
            self._use(y.copy(), vx.copy())
        return y

    def memory(self, x, y, vx):
        """w_memory (m), shape (tires,): the relaxation of the truncated modes.
        The tracks y (m) and speeds vx (m/s) given here serve the next step too."""
        y = self.follow(y, vx)
        if not self.viscoelastic:
            return np.zeros(self.tires)
        nu, weight = self._memory_coefficients()
        edge = np.diagonal(self.flexibility(x, y)) / self._interior
        return edge * (weight * self.Y).sum(axis=0)

    # -- time stepping ------------------------------------------------------------
    def start(self, force, y):
        """No history before the start: Y = 0 (as X1 = X2 = 0 for the retained
        modes); force (N) at the tracks y (m)."""
        self.Y = np.zeros((2, self.tires))
        self.force = np.array(force, dtype=float)
        self.slope = np.zeros(self.tires)
        self._raw_memory = None
        self._use(np.array(y, dtype=float), self.speed)
        self._dt = 0.0                      # the step being taken (s)

    def predict(self, dt):
        """Advance Y over dt (s), exactly for a force that goes on from the last
        accepted one with the slope of the last step (second order, explicit:
        the force at the step's end is not known yet), at the tracks and speeds
        of the last contact."""
        if not self.viscoelastic:
            return
        nu, _ = self._memory_coefficients()
        # a new fit clears the step's coefficients
        if self._step is None or self._step[0] != dt:
            decay = np.exp(-nu * dt)
            held = (1.0 - decay) / nu
            self._step = (dt, decay, held, (dt - held) / nu)
        decay, held, ramp = self._step[1:]
        self.Y = decay * self.Y + held * self.force + ramp * self.slope
        self._dt = dt

    def accept(self, force):
        force = np.array(force, dtype=float)
        dt = self._dt
        self.slope = (force - self.force) / dt if dt > 0.0 else np.zeros(self.tires)
        self.force = force

    def get_state(self):
        return {"memory": self.Y.copy(), "force": self.force.copy(), "slope": self.slope.copy(),
                "track": self.track.copy(), "speed": self.speed.copy()}

    def set_state(self, state):
        self.Y = np.array(state["memory"], dtype=float).reshape(2, self.tires)
        self._dt = 0.0
        self._raw_memory = None
        self.force, self.slope, track, speed = (
            np.array(state[k], dtype=float).reshape(self.tires)
            for k in ("force", "slope", "track", "speed"))
        self._use(track, speed)
