"""Fused numba kernels of the pavement's modal update: one pass over the modes per step.

The numpy path (:class:`pavement_fmu.model.NumpyModes`) takes a step in
three calls, each a few passes over the (NM, NN) arrays::

    predict(dt)         Zhai: X <- keep X + gain G(U_n) (RK4 of eq. 14, U held),
                        then U, U' (eq. 19); exponential: U, U' exactly, then X
                        exactly with G linear between U_n and U_{n+1}
    contact(x, y)       w, dw/dt at the tires from the predicted U, U'
    accept(F, x, y)     U'' = (R + restoring force) / M (eq. 15), or the
                        explicit force f = R + nonlinear force (exponential)

:class:`FusedModes`, the other stepper of the contract
:class:`pavement_fmu.model.ModeStepper`, does the same in **one pass over
the modes per step**. The pass runs when the contact is asked for (then the
positions at t_{n+1} are known and the sines at them do not depend on the
force) and carries the accept of the *previous* step with it: each mode
first forms U''_n = (R_n + S_n) / M, S_n its restoring force (everything of
eq. 15 but inertia and load) computed from its state U, U', X1, X2 at t_n,
and the modal load R_n = sum_s F_s sin(a_m x_s) sin(b_n y_s) rebuilt from
its separable factors. The state is FusedModes' own, interleaved by rows,
Y[m, slot, n] (U, U', S, U''_{n-1} or f_{n-1}, X1, X2; the slot S holds
U''_n (f_n) only when an accept was completed apart, see below), and the
coefficients K1..K3, A1..A3 are recomputed per mode from row and column
factors, so a step reads and writes five values per mode and nothing else
(the exponential pass also reads five propagator coefficients): recomputing
S costs a few flops, storing it for the next pass 16 bytes of memory
traffic a mode. Reading the state between steps (``Pavement.state``,
``get_state``) first completes the pending accept into the slot S with a
light pass (:meth:`FusedModes.sync`) and then sees views of Y.

**One loop nest.** Every pass is :func:`_build_pass`'s loop over blocks of
rows, rows and modes, with the contact's partial sums per block. What it
does to a mode is chosen by constants of its closure: the integrator (its
accept, :func:`_zhai_accept` or :func:`_exponential_accept`, and its step,
:func:`_zhai_step` or :func:`_exponential_step`) and what the pass does
(PENDING: complete the pending accept, then step; COMPLETED: step from the
slot S; ACCEPT: only complete the pending accept, for :meth:`FusedModes.sync`).
Each of the six variants compiles with its own branch only. A PENDING pass
takes as many steps as it is given loads, each step's accept pending for
the next (:meth:`FusedModes.roll`: a co-simulation slave's sub-steps whose
contact is not read, in one call).

**The physics is written once.** The kernels compile the per-mode laws of
:mod:`pavement_fmu.laws` (``modal_coefficients``, ``cubic_force``,
``restoring_force``, ``nonlinear_force``, ``modal_force``,
``modal_acceleration``) and the per-mode updates of
:mod:`vrcommon.integrators` (``zhai_update``, ``exponential_update``,
``propagator_velocity_row``, ``rk4_affine_update``, ``relaxation_update``)
with numba, unchanged; the Zhai weights (``zhai_weights``), RK4 and
relaxation coefficients and the oscillator propagator come from the same
Python code as the numpy path. No fastmath: the per-mode arithmetic is the
numpy path's operation for operation, so a mode's update is bit-identical
given the same inputs; what differs is the order of the sums over the tires
(the load) and over the modes (the contact), i.e. round-off. What guards
the equivalence is
``tests/test_kernels.py::test_fused_kernel_equals_the_numpy_path_*``
(coupled reference runs, both integrators, through the FMU too). This
module does not import :mod:`pavement_fmu.model` (which imports it when
``fast_kernel`` is set): it is given the Pavement and reads it.

**Threads.** The modes are taken in fixed blocks of rows (about BLOCK_MODES
modes each); each block sums its own share of the contact, and the shares
are added in block order after the parallel loop. The partition does not
depend on the number of threads, so the parallel kernel is bit-identical to
the serial one.

**Cache.** ``cache=True``. numba only watches this file, so the kernels close
over a fingerprint of the law functions' code: editing a law recompiles.
"""
import logging
import math
import multiprocessing

import numpy as np

from vrcommon import integrators
from vrcommon.compiled import code_fingerprint, import_numba
from vrcommon.errors import SimulationError
from vrcommon.integrators import oscillator_propagator, zhai_weights
from . import laws
from .params import PARALLEL_MIN_MODES

log = logging.getLogger(__name__)

numba, _IMPORT_ERROR = import_numba()

#: about this many modes per block of rows (the unit of the parallel loop and
#: of the contact's partial sums)
BLOCK_MODES = 4096

#: the Python functions the kernels compile: their code is in the cache key
LAWS = (laws.cubic_force, laws.restoring_force, laws.nonlinear_force, laws.modal_force,
        laws.modal_acceleration, laws.modal_coefficients, integrators.zhai_update,
        integrators.exponential_update, integrators.propagator_velocity_row,
        integrators.rk4_affine_update, integrators.relaxation_update)

_warned = False


def available():
    """True when numba imports."""
    return numba is not None


def warn_unavailable():
    """Log, once per process, that the fused kernel falls back to numpy."""
    global _warned
    if not _warned:
        log.warning("fast_kernel: numba does not import (%s); the pavement uses the plain "
                    "numpy path", _IMPORT_ERROR)
        _warned = True


def max_threads():
    """Threads numba can run (1 without numba)."""
    return numba.config.NUMBA_NUM_THREADS if numba is not None else 1


def resolve_threads(setting, modes):
    """Threads for the ``threads`` parameter: n >= 1 at most n; 0 automatic:
    all of numba's threads from PARALLEL_MIN_MODES modes on, else 1, and 1 in
    a worker process of a process pool (a parallel sweep already uses the
    cores; GNU OpenMP is not fork-safe either)."""
    if setting == 0:
        if multiprocessing.parent_process() is not None:
            return 1
        return max_threads() if modes >= PARALLEL_MIN_MODES else 1
    return max(1, min(int(setting), max_threads()))


#: rows computed before their share of the contact is added (the block's
#: partial sums are read and written once per ROWS rows)
ROWS = 4
#: the rows of a pass's load factors (F_s sx_s, sy_s): one vehicle's tires,
#: or the distinct wheel tracks of several (load_by_track)
LOAD_ROWS = 4
#: slots of a mode in the interleaved state (NM, SLOTS, NN)
U_, V_, S_, H_, X1_, X2_ = range(6)
SLOTS = 6
#: what a pass does to each mode: complete the pending accept, then step
#: (PENDING); step from U''_n (f_n) in the slot S (COMPLETED: the accept was
#: completed apart); only complete the pending accept into S (ACCEPT)
PENDING, COMPLETED, ACCEPT = range(3)
#: length of a pass's array of step scalars (see _zhai_step, _exponential_step)
STEP_SCALARS = 11

if numba is not None:
    _cubic = numba.njit(laws.cubic_force)
    _restoring = numba.njit(laws.restoring_force)
    _nonlinear = numba.njit(laws.nonlinear_force)
    _modal_force = numba.njit(laws.modal_force)
    _acceleration = numba.njit(laws.modal_acceleration)
    _coefficients = numba.njit(laws.modal_coefficients)
    _zhai_update = numba.njit(integrators.zhai_update)
    _exponential_update = numba.njit(integrators.exponential_update)
    _rk4_affine_update = numba.njit(integrators.rk4_affine_update)
    _relaxation_update = numba.njit(integrators.relaxation_update)
    _velocity_row = numba.njit(integrators.propagator_velocity_row)

    @numba.njit
    def _load(f0, f1, f2, f3, sy, n):
        """R_mn = sum_s F_s sin(a_m x_s) sin(b_n y_s), with f_s = F_s sin(a_m x_s)."""
        return ((f0 * sy[0, n] + f1 * sy[1, n]) + f2 * sy[2, n]) + f3 * sy[3, n]

    @numba.njit
    def _constants(c):
        """The 11 scalars of an array, as a tuple (coefficient constants, step scalars)."""
        return (c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10])

    # -- the per-mode updates: y = Y[m], n the column, k = modal_coefficients of
    # the mode (K1, K2, K3, A1, A2, A3), s the step scalars. An accept gives
    # U''_n (f_n) from the mode's state at t_n and its load R_n; a step
    # advances the mode from it.
    @numba.njit
    def _zhai_accept(y, n, k, load, s):
        """U''_n = (R_n + S_n) / M, S_n the restoring force of U, U', X1, X2
        (eq. 15); s[0] = C, s[1] = 1/M."""
        return _acceleration(load, _restoring(y[U_, n], y[V_, n], y[X1_, n] + y[X2_, n], s[0],
                                              k[0], k[1], k[2]), s[1])

    @numba.njit
    def _zhai_step(y, p, n, a, k, s):
        """Zhai from U''_n = a: X by RK4 with U held at U_n (eq. 20), U, U' by
        eq. (19), a into H. s = (C, 1/M, dt, cz, cz_prev, cv, cv_prev, keep1,
        gain1, keep2, gain2) (zhai_weights, Pavement.internal_rk4_coefficients);
        p unused."""
        u = y[U_, n]
        g = _cubic(u, k[3], k[4], k[5])
        y[U_, n], y[V_, n] = _zhai_update(u, y[V_, n], a, y[H_, n], s[2], s[3], s[4], s[5], s[6])
        y[H_, n] = a
        y[X1_, n] = _rk4_affine_update(y[X1_, n], s[7], s[8], g)
        y[X2_, n] = _rk4_affine_update(y[X2_, n], s[9], s[10], g)

    @numba.njit
    def _exponential_accept(y, n, k, load, s):
        """f_n = R_n + the nonlinear force of U, X1, X2; s unused."""
        return _modal_force(load, _nonlinear(y[U_, n], y[X1_, n] + y[X2_, n], k[1], k[2]))

    @numba.njit
    def _exponential_step(y, p, n, f, k, s):
        """ETD2 from f_n = f: U, U' exactly through f_n, f_{n-1} (slot H), X
        exactly with the strain linear between U_n and U_{n+1}, f into H.
        p = P[m]: the propagator's rows 0, 1, 2, 3, 7 (4, 5, 6 from 0, 1:
        propagator_velocity_row); s = (hold, E1, W01, W11, E2, W02, W12, 1/M,
        C/M, -, -), hold = 0 on the first step, else 1
        (Pavement.internal_exact_coefficients)."""
        u = y[U_, n]
        p0, p1 = p[0, n], p[1, n]
        p4, p5, p6 = _velocity_row(p0, p1, k[0], s[7], s[8])
        u1, v1 = _exponential_update(u, y[V_, n], f, y[H_, n], s[0], p0, p1, p[2, n], p[3, n],
                                     p4, p5, p6, p[4, n])
        g0 = _cubic(u, k[3], k[4], k[5])
        g1 = _cubic(u1, k[3], k[4], k[5])
        y[U_, n] = u1
        y[V_, n] = v1
        y[H_, n] = f
        y[X1_, n] = _relaxation_update(y[X1_, n], s[1], s[2], s[3], g0, g1)
        y[X2_, n] = _relaxation_update(y[X2_, n], s[4], s[5], s[6], g0, g1)

    @numba.njit
    def _add_contact(acc, Y, sx, first, nx, m0, count):
        """acc[k] += sum_j sx[first[k], m0 + j] U[m0 + j], acc[tires + k]
        likewise with U', over the ``count`` (<= ROWS) rows from m0, for the nx
        distinct contact abscissae k (tire first[k] at each); acc has 2 rows
        per tire."""
        NN = acc.shape[1]
        rates = acc.shape[0] // 2
        y0 = Y[m0]
        y1 = Y[m0 + 1 if count > 1 else m0]
        y2 = Y[m0 + 2 if count > 2 else m0]
        y3 = Y[m0 + 3 if count > 3 else m0]
        for k in range(nx):
            i = first[k]
            c0 = sx[i, m0]
            c1 = sx[i, m0 + 1] if count > 1 else 0.0
            c2 = sx[i, m0 + 2] if count > 2 else 0.0
            c3 = sx[i, m0 + 3] if count > 3 else 0.0
            for n in range(NN):
                acc[k, n] += (((c0 * y0[U_, n] + c1 * y1[U_, n]) + c2 * y2[U_, n])
                              + c3 * y3[U_, n])
                acc[rates + k, n] += (((c0 * y0[V_, n] + c1 * y1[V_, n]) + c2 * y2[V_, n])
                                      + c3 * y3[V_, n])

    @numba.njit(cache=True)
    def _reduce(T, syc, tire_x, nx, out):
        """out[s] = sum_n syc[s, n] sum_b T[b, k(s), n] (rates: tires + k(s)),
        k(s) = tire_x[s] the distinct abscissa of tire s; a fixed order."""
        out[:] = 0.0
        if nx == 0:
            return
        nblocks, _, NN = T.shape
        tires = tire_x.size
        for s in range(tires):
            k = tire_x[s]
            for n in range(NN):
                tu = 0.0
                tv = 0.0
                for b in range(nblocks):
                    tu += T[b, k, n]
                    tv += T[b, tires + k, n]
                out[s] += tu * syc[s, n]
                out[tires + s] += tv * syc[s, n]


if numba is not None:
    @numba.njit(cache=True)
    def block_sines(theta, multiples, block, out):
        """out[p, k - 1] = sin(k theta_p), k = 1..out.shape[1], by the angle
        addition of pavement_fmu.model._mode_sines operation for operation
        (sin(i B t) cos(j t) + cos(i B t) sin(j t), the angles theta_p
        times ``multiples``: j = 0..B-1, then i B): bit-identical to its
        numpy form (tests/test_kernels.py)."""
        count = out.shape[1]
        blocks = multiples.size - block
        sj = np.empty(block)
        cj = np.empty(block)
        for p in range(theta.size):
            t = theta[p]
            for j in range(block):
                angle = t * multiples[j]
                sj[j] = math.sin(angle)
                cj[j] = math.cos(angle)
            for i in range(blocks):
                angle = t * multiples[block + i]
                si = math.sin(angle)
                ci = math.cos(angle)
                for j in range(block):
                    k = i * block + j
                    if 1 <= k <= count:
                        out[p, k - 1] = si * cj[j] + ci * sj[j]


    @numba.njit(cache=True)
    def table_lookup(flat, row, d, period, inverse_spacing, out):
        """out = T at offsets d (m), linear between the grid points, in the
        rows of the flat tables starting at ``row`` (same shape as d): the
        operations of pavement_fmu.tail.interpolate_table, bit-identical
        (tests/test_kernels.py)."""
        for k in range(d.size):
            u = abs(d.flat[k]) % period
            u = min(u, period - u) * inverse_spacing
            i = int(u)
            at = row.flat[k] + i
            low = flat[at]
            out.flat[k] = low + (u - i) * (flat[at + 1] - low)


def _build_pass(fingerprint, parallel, exponential, what):
    """The pass over the modes for an integrator and what it does (PENDING,
    COMPLETED, ACCEPT), serial or parallel: the one loop nest, with the
    per-mode update chosen by constants of the closure (part of numba's cache
    key), so each variant compiles without the branches of the others (a
    branch in the loop, even on a loop constant, kept LLVM from vectorizing:
    228 against 264 M mode-steps/s). The update functions are plain njit
    functions that LLVM inlines; numba's own inlining (inline="always") lost
    the vectorization (44-61 against 144 M/s, Zhai pass at 1e5 modes, one
    thread), and the closure cannot hold the functions themselves: a
    dispatcher in a closure defeats numba's cache.
    """
    prange = numba.prange

    @numba.njit(cache=True, parallel=parallel)
    def mode_pass(Y, P, rowf, colf, const, fsx, sy, step, sxc, first, nx, syc, tire_x, rows,
                  T, out):
        """Every mode's update, block by block of ``rows`` rows.

        Y (NM, SLOTS, NN) the interleaved state, updated in place; P (NM, 5,
        NN) the exponential propagator's rows (else unused, (NM, 0, NN));
        rowf, colf, const the factors of modal_coefficients (the
        coefficients are recomputed per mode); fsx = F_s sx_s (passes, 4,
        NM) and sy (passes, 4, NN) the separable factors of the pending
        accepts' loads R_n, one pair per pass: a PENDING pass takes as many
        steps as it is given loads (each step's accept pending for the
        next, the same operations as that many passes; COMPLETED and ACCEPT
        take one); step the STEP_SCALARS of the update. The contact: the
        deflection (0:4) and its rate (4:8) at the tires into out, from the
        U, U' of the last step (shapes sxc, syc; nx distinct abscissae,
        tires first[k], tire s at tire_x[s]; nx = 0: none), summed per block
        into T (nblocks, 8, NN) and the blocks added in order; the ACCEPT
        pass has none (out is left as it is).
        """
        _key = len(fingerprint) + int(parallel) + int(exponential) + what    # noqa: F841
        NM, _, NN = Y.shape
        nblocks = T.shape[0]
        c = _constants(const)
        s = _constants(step)
        for j in range(fsx.shape[0]):
            fj, syj = fsx[j], sy[j]
            for b in prange(nblocks):
                acc = T[b]
                acc[:, :] = 0.0
                m_end = min(NM, (b + 1) * rows)
                for m0 in range(b * rows, m_end, ROWS):
                    count = min(ROWS, m_end - m0)
                    for m in range(m0, m0 + count):
                        f0, f1, f2, f3 = fj[0, m], fj[1, m], fj[2, m], fj[3, m]
                        a2, s3x = rowf[0, m], rowf[1, m]
                        y, p = Y[m], P[m]
                        for n in range(NN):
                            k = _coefficients(a2, colf[0, n], s3x, colf[1, n], c)
                            # U''_n (f_n): the pending accept, or completed apart
                            if what == COMPLETED:
                                third = y[S_, n]
                            elif exponential:
                                third = _exponential_accept(y, n, k,
                                                            _load(f0, f1, f2, f3, syj, n), s)
                            else:
                                third = _zhai_accept(y, n, k, _load(f0, f1, f2, f3, syj, n), s)
                            if what == ACCEPT:
                                y[S_, n] = third
                            elif exponential:
                                _exponential_step(y, p, n, third, k, s)
                            else:
                                _zhai_step(y, p, n, third, k, s)
                    if what != ACCEPT:
                        _add_contact(acc, Y, sxc, first, nx, m0, count)
        if what != ACCEPT:
            _reduce(T, syc, tire_x, nx, out)

    return mode_pass


def track_groups(sy):
    """(rows, which): the distinct rows of sy (tires, NN), the sines across the
    plate at the tires' tracks with their patch factors, as indices of a
    first tire on each, and which of them each tire is on. Tires on one
    track with one patch width share a row."""
    _, rows, which = np.unique(sy, axis=0, return_index=True, return_inverse=True)
    return rows, which.ravel()


def load_by_track(force, sx, sy, groups):
    """The load factors (fsx, sy) of a pass, LOAD_ROWS rows each, for more
    tires than that: R_mn = sum_s F_s sx_sm sy_sn = sum_t (sum_{s on t} F_s
    sx_sm) sy_tn over the tracks t of ``groups`` (:func:`track_groups`), so
    that several vehicles in one lane load the plate in the pass of one.
    More distinct tracks than LOAD_ROWS raise SimulationError (the numpy
    path, fast_kernel = false, takes any)."""
    rows, which = groups
    if rows.size > LOAD_ROWS:
        raise SimulationError(f"the fused kernel loads at most {LOAD_ROWS} distinct wheel "
                              f"tracks, the tires are on {rows.size}: put the vehicles in one "
                              "lane with the same track widths, or set fast_kernel = false")
    fsx = np.zeros((LOAD_ROWS, sx.shape[1]))
    np.add.at(fsx, which, force[:, None] * sx)
    track_sines = np.zeros((LOAD_ROWS, sy.shape[1]))
    track_sines[:rows.size] = sy[rows]
    return fsx, track_sines


_KERNELS = {}


def kernels(parallel, exponential):
    """{PENDING, COMPLETED, ACCEPT: the pass} for an integrator, serial or
    parallel, built once per process (each compiled on first use)."""
    key = (bool(parallel), bool(exponential))
    if key not in _KERNELS:
        _KERNELS[key] = {what: _build_pass(code_fingerprint(LAWS), *key, what)
                         for what in (PENDING, COMPLETED, ACCEPT)}
    return _KERNELS[key]


class FusedModes:
    """The fused stepper of a Pavement's modes (a :class:`pavement_fmu.model.ModeStepper`):
    one pass over the modes per step, the Pavement's stepper when
    ``fast_kernel`` is set and numba imports.

    It keeps the state in one interleaved array Y (NM, SLOTS, NN) that the
    passes update in place: per mode U, U', S (U''_n or f_n once an accept is
    completed apart), H (U''_{n-1} or f_{n-1}; after a pass U''_n or f_n),
    X1, X2. A predict is run in the contact, an accept is left pending (its
    load factors) until the next pass; :meth:`state` completes it first
    (:meth:`sync`) and gives the numpy path's state over views of Y.

    Parameters
    ----------
    pavement : pavement_fmu.model.Pavement
    """

    def __init__(self, pavement):
        self.pav = pavement
        p = pavement.params
        NM, NN = p.NM, p.NN
        rows = max(1, -(-BLOCK_MODES // NN))
        self.rows = -(-rows // ROWS) * ROWS
        self.nblocks = -(-NM // self.rows)
        self.threads = resolve_threads(p.threads, NM * NN)
        #: {PENDING, COMPLETED, ACCEPT: the pass} of the pavement's integrator
        self.passes = kernels(self.threads > 1, pavement.exponential)
        self.Y = np.zeros((NM, SLOTS, NN))
        #: the steps taken
        self.steps = 0
        self._names = (("z", "v", "f", "f_prev") if pavement.exponential
                       else ("z", "v", "a", "a_prev"))         # of slots U_, V_, S_, H_
        #: the tires (4 per vehicle); the load's rows stay LOAD_ROWS (accept)
        self.tires = tires = pavement.tire_count
        self._T = np.zeros((self.nblocks, 2 * tires, NN))
        self._out = np.zeros(2 * tires)
        self._zero_x = np.zeros((LOAD_ROWS, NM))
        self._zero_y = np.zeros((LOAD_ROWS, NN))
        self._no_tires = np.zeros(tires, dtype=np.int64)
        self._no_propagator = np.zeros((NM, 0, NN))
        self._constants = np.array(pavement.coefficient_constants, dtype=float)
        self._contact_cache = (None, None)
        #: (y bytes, track_groups) of the tires' last tracks (more than one vehicle)
        self._tracks = (None, None)
        self._propagator = (None, None)
        #: ((dt, first step), the pass's step scalars)
        self._step_scalars = (None, None)
        self._dt = None            # a predict not yet run
        self._load = None          # (F_s sx_s, sy) of an accept not yet completed
        self._predicted = False    # the pass ran, its accept has not come

    def reset(self, saved, internal):
        """Copy the state into Y; nothing pending (ModeStepper.reset)."""
        Y = self.Y
        for k, name in enumerate(self._names):
            Y[:, k, :] = saved[name]
        Y[:, X1_:X2_ + 1, :] = np.asarray(internal, dtype=float).transpose(1, 0, 2)
        self.steps = int(saved["steps"])
        self._dt = None
        self._load = None
        self._predicted = False

    # -- the step ----------------------------------------------------------------
    def predict(self, dt):
        if self._dt is not None or self._predicted:
            raise SimulationError("Pavement.predict called twice without accept")
        self._dt = float(dt)

    def contact(self, x, y):
        """w, dw/dt at the tires; runs the pending predict with the contact in it."""
        if self._dt is None:
            state, _ = self.state()
            return self.pav.deflection(x, y, state.z, state.v)
        self._run(self._contact_shapes(x, y))
        tires = self.tires
        return self._out[:tires].copy(), self._out[tires:].copy()

    def _contact_shapes(self, x, y):
        """(sx, first, nx, syc, tire_x): the sines at the tires, the nx distinct
        abscissae (tires side by side share one: their partial sums are
        computed once) as rows ``first`` of sx, and each tire's abscissa index."""
        sx, sy = self.pav.mode_shapes(x, y)
        x = np.asarray(x, dtype=float)
        pattern = (x[:, None] == x[None, :]).tobytes()
        if self._contact_cache[0] != pattern:
            tire_x, first = np.zeros(self.tires, dtype=np.int64), []
            for s in range(self.tires):
                same = [k for k, j in enumerate(first) if x[j] == x[s]]
                if same:
                    tire_x[s] = same[0]
                else:
                    tire_x[s] = len(first)
                    first.append(s)
            self._contact_cache = (pattern, (np.array(first, dtype=np.int64), tire_x))
        first, tire_x = self._contact_cache[1]
        return sx, first, first.size, sy, tire_x

    def accept(self, force, x, y):
        if self._dt is not None:
            self._run(None)
        if not self._predicted:
            # an accept without a predict (the numpy path shifts the history
            # and recomputes the acceleration at the same state): exactly so,
            # the pending accept below recomputing it from the state
            self.sync()
            self.Y[:, H_, :] = self.Y[:, S_, :]
        sx, sy = self.pav.mode_shapes(x, y)
        force = np.asarray(force, dtype=float)
        if self.tires == LOAD_ROWS:
            self._load = (force[:, None] * sx, sy)
        else:
            # the tracks change rarely (a lane change): grouped once per tracks
            key = np.asarray(y, dtype=float).tobytes()
            if self._tracks[0] != key:
                self._tracks = (key, track_groups(sy))
            self._load = load_by_track(force, sx, sy, self._tracks[1])
        self._predicted = False
        self.steps += 1

    def roll(self, dt, force, x, y):
        """Steps of dt (s) whose contact is not read, one per row of force (N),
        x, y (m) (steps, tires), each ``predict(dt); accept(force, x, y)``:
        the steps after the first in the pass of the first (its loads
        stacked), the same numbers to the bit. After a start or a restore
        without a pending accept, on the first step, or for more tires than
        one vehicle's, step by step."""
        if self._load is None or self.steps == 0 or self.tires != LOAD_ROWS:
            for row in zip(force, x, y):
                self.predict(dt)
                self.accept(*row)
            return
        shapes = [self.pav.mode_shapes(*row) for row in zip(x, y)]
        loads = np.asarray(force, dtype=float)[:, :, None] * np.array([sx for sx, _ in shapes])
        pending = self._load
        # the step j completes the accept of step j - 1; the last accept waits
        fsx = np.concatenate([pending[0][None], loads[:-1]])
        sy = np.array([pending[1]] + [sy for _, sy in shapes[:-1]])
        self.predict(dt)            # the call order checked, as a step's
        self._run(None, (fsx, sy))
        self._load = (loads[-1], shapes[-1][1])
        self._predicted = False
        self.steps += len(shapes)

    def _propagator_rows(self, dt):
        """The exponential propagator's rows 0, 1, 2, 3, 7 interleaved by mode
        rows, (NM, 5, NN) (rows 4, 5, 6 follow from 0 and 1)."""
        if self._propagator[0] != dt:
            pav = self.pav
            P = oscillator_propagator(pav.modal_mass, pav.modal_damping, pav.modal_stiffness, dt)
            self._propagator = (dt, np.ascontiguousarray(P[[0, 1, 2, 3, 7]].transpose(1, 0, 2)))
        return self._propagator[1]

    def _scalars(self, dt, first):
        """The STEP_SCALARS of a pass of ``dt`` (s), the first step or not."""
        pav = self.pav
        visco = pav.params.viscoelastic
        # (X stays 0 and X1 + X2 = 0.0, the numpy path's hereditary force,
        # with keep = 1 and gains 0 for an elastic asphalt)
        if pav.exponential:
            E, W0, W1 = (np.ravel(c) for c in pav.internal_exact_coefficients(dt)) if visco \
                else (np.ones(2), np.zeros(2), np.zeros(2))
            # the scalars of oscillator_propagator's identities, the same expressions
            inverse_mass = 1.0 / pav.modal_mass
            step = [0.0 if first else 1.0, E[0], W0[0], W1[0], E[1], W0[1], W1[1],
                    inverse_mass, pav.modal_damping * inverse_mass, 0.0, 0.0]
        else:
            keep, gain = (np.ravel(c) for c in pav.internal_rk4_coefficients(dt)) if visco else \
                (np.ones(2), np.zeros(2))
            # the weights of ZhaiState.predict
            step = [pav.modal_damping, pav.inverse_mass, dt,
                    *zhai_weights(dt, *pav.zhai_parameters, first=first),
                    keep[0], gain[0], keep[1], gain[1]]
        return np.array(step)

    def _run(self, contact, loads=None):
        """The pass of the pending predict, its contact (or none) in it;
        ``loads``: (fsx, sy) of that many steps, the first the pending
        accept's (:meth:`roll`), instead."""
        pav = self.pav
        dt, self._dt = self._dt, None
        pending = loads is not None or self._load is not None
        if loads is None:
            fsx, sy = self._load if pending else (self._zero_x, self._zero_y)
            loads = fsx[None], sy[None]
        if contact is None:
            contact = (self._zero_x, self._no_tires, 0, self._zero_y, self._no_tires)
        if self.threads > 1:
            numba.set_num_threads(self.threads)
        first = self.steps == 0
        P = self._propagator_rows(dt) if pav.exponential else self._no_propagator
        key = (dt, first)
        if self._step_scalars[0] != key:
            self._step_scalars = (key, self._scalars(dt, first))
        step = self._step_scalars[1]
        self.passes[PENDING if pending else COMPLETED](
            self.Y, P, pav.row_factors, pav.col_factors, self._constants, *loads,
            step, *contact, self.rows, self._T, self._out)
        self._load = None
        self._predicted = True

    # -- the state between steps -------------------------------------------------
    def sync(self):
        """Run a pending predict and complete a pending accept, so Y holds the
        numpy path's state."""
        if self._dt is not None:
            self._run(None)
        if self._load is not None:
            fsx, sy = self._load
            if self.threads > 1:
                numba.set_num_threads(self.threads)
            pav = self.pav
            step = np.zeros(STEP_SCALARS)
            step[:2] = pav.modal_damping, pav.inverse_mass
            self.passes[ACCEPT](self.Y, self._no_propagator, pav.row_factors, pav.col_factors,
                                self._constants, fsx[None], sy[None], step, self._zero_x,
                                self._no_tires, 0, self._zero_y, self._no_tires, self.rows,
                                self._T, self._out)
            self._load = None

    def displacement(self):
        """U (m), (NM, NN), a view of Y: after a contact or an accept the
        predicted amplitudes (a pending accept does not change them)."""
        if self._dt is not None:
            self._run(None)
        return self.Y[:, U_, :]

    def snapshot(self):
        """The stepper's own state as it is between two steps, nothing
        completed and no pass run: {"Y": a copy of Y, "steps", "pending":
        whether an accept waits, "load_x", "load_y": its load factors (zeros
        when none)}; None mid-step (after a predict or a contact, before the
        accept). :meth:`restore` puts it back exactly, so the steps that
        follow are bitwise those that would have followed. :meth:`state`
        costs a pass over the modes (it completes the pending accept; some
        0.2 ms at 21,141 modes); this costs a copy of Y."""
        if self._dt is not None or self._predicted:
            return None
        pending = self._load is not None
        load_x, load_y = self._load if pending else (self._zero_x, self._zero_y)
        return {"Y": self.Y.copy(), "steps": int(self.steps), "pending": pending,
                "load_x": load_x.copy(), "load_y": load_y.copy()}

    def restore(self, snapshot):
        """Put back a :meth:`snapshot` of a stepper of the same Pavement's
        parameters."""
        self.Y[...] = snapshot["Y"]
        self.steps = int(snapshot["steps"])
        self._load = ((snapshot["load_x"].copy(), snapshot["load_y"].copy())
                      if snapshot["pending"] else None)
        self._dt = None
        self._predicted = False

    def state(self):
        """(integrator state, X1 and X2) as the numpy path has them, over views
        of Y (ModeStepper.state). Mid-step (between a contact and its accept):
        z, v predicted, a = U''_n (f = f_n), and a_prev (f_prev), which the
        pass does not keep, NaN."""
        self.sync()
        Y = self.Y
        if self._predicted:
            third, prev = Y[:, H_, :], np.full(Y[:, H_, :].shape, np.nan)
        else:
            third, prev = Y[:, S_, :], Y[:, H_, :]
        state = self.pav.integrator_state(Y[:, U_, :], Y[:, V_, :], third, prev, self.steps,
                                          copy=False)
        return state, Y[:, X1_:X2_ + 1, :].transpose(1, 0, 2)
