"""Fused numba kernels of the pavement's modal update: one pass over the modes per step.

The numpy path of :class:`pavement_fmu.model.Pavement` takes a step in three
calls, each a few passes over the (NM, NN) arrays::

    predict(dt)         Zhai: X <- keep X + gain G(U_n) (RK4 of eq. 14, U held),
                        then U, U' (eq. 19); exponential: U, U' exactly, then X
                        exactly with G linear between U_n and U_{n+1}
    contact(x, y, vx)   w, dw/dt at the tires from the predicted U, U'
    accept(F, x, y)     U'' = (R + restoring force) / M (eq. 15), or the
                        explicit force f = R + nonlinear force (exponential)

:class:`FusedModes` does the same in **one pass over the modes per step**.
The pass runs when the contact is asked for (then the positions at t_{n+1}
are known and the sines at them do not depend on the force) and carries the
accept of the *previous* step with it: each mode first forms
U''_n = (R_n + S_n) / M, S_n its restoring force (everything of eq. 15 but
inertia and load) computed from its state U, U', X1, X2 at t_n, and the
modal load R_n = sum_s F_s sin(a_m x_s) sin(b_n y_s) rebuilt from its
separable factors. The state is interleaved by rows, Y[m, slot, n] (U, U',
S, U''_{n-1} or f_{n-1}, X1, X2; the slot S holds U''_n (f_n) only when an
accept was completed apart, see below), and the coefficients K1..K3,
A1..A3 are recomputed per mode from row and column factors, so a step
reads and writes five values per mode and nothing else (the exponential
pass also reads five propagator coefficients): recomputing S costs a few
flops, storing it for the next pass 16 bytes of memory traffic a mode.
Reading the state between steps (``Pavement.state``, ``get_state``) first
completes the pending accept into the slot S with a light pass
(:meth:`FusedModes.sync`).

**The physics is written once.** The kernels compile the per-mode laws of
:mod:`pavement_fmu.laws` (``modal_coefficients``, ``cubic_force``,
``restoring_force``, ``nonlinear_force``, ``modal_force``,
``modal_acceleration``) and of
:mod:`vrcommon.integrators` (``exponential_update``,
``propagator_velocity_row``, ``oscillator_acceleration``) with numba,
unchanged; the Zhai weights, RK4 and relaxation coefficients and the
oscillator propagator come from the same Python code as the numpy path. No
fastmath: the per-mode arithmetic is the numpy path's operation for
operation, so a mode's update is bit-identical given the same inputs; what
differs is the order of the sums over the tires (the load) and over the
modes (the contact), i.e. round-off. What guards the equivalence is
``tests/test_kernels.py::test_fused_kernel_equals_the_numpy_path_*``
(coupled reference runs, both integrators, through the FMU too).

**Threads.** The modes are taken in fixed blocks of rows (about BLOCK_MODES
modes each); each block sums its own share of the contact, and the shares
are added in block order after the parallel loop. The partition does not
depend on the number of threads, so the parallel kernel is bit-identical to
the serial one.

**Cache.** ``cache=True``. numba only watches this file, so the kernels close
over a fingerprint of the law functions' code: editing a law recompiles.
"""
import hashlib
import logging
import multiprocessing

import numpy as np

from vrcommon import integrators
from vrcommon.errors import SimulationError
from vrcommon.integrators import ExponentialState, ZhaiState
from . import laws
from .params import PARALLEL_MIN_MODES

log = logging.getLogger(__name__)

try:
    import numba
    _IMPORT_ERROR = None
except Exception as exc:                      # not installed, or a broken install
    numba = None
    _IMPORT_ERROR = exc

#: about this many modes per block of rows (the unit of the parallel loop and
#: of the contact's partial sums)
BLOCK_MODES = 4096

#: the Python functions the kernels compile: their code is in the cache key
LAWS = (laws.cubic_force, laws.restoring_force, laws.nonlinear_force, laws.modal_force,
        laws.modal_acceleration, laws.modal_coefficients, integrators.zhai_update,
        integrators.exponential_update, integrators.propagator_velocity_row,
        integrators.rk4_affine_update, integrators.relaxation_update,
        integrators.oscillator_acceleration)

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


def laws_fingerprint():
    """A hash of the law functions' code (bytecode, constants, names): not of
    their source, which a module loaded from an FMU's deleted temporary
    folder no longer has."""
    h = hashlib.sha256()
    for f in LAWS:
        code = f.__code__
        h.update(code.co_code)
        h.update(repr((code.co_consts, code.co_names, code.co_varnames)).encode())
    return h.hexdigest()


#: rows computed before their share of the contact is added (the block's
#: partial sums are read and written once per ROWS rows)
ROWS = 4
#: slots of a mode in the interleaved state (NM, SLOTS, NN)
U_, V_, S_, H_, X1_, X2_ = range(6)
SLOTS = 6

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
    _oscillator_acceleration = numba.njit(integrators.oscillator_acceleration)

    @numba.njit
    def _load(f0, f1, f2, f3, sy, n):
        """R_mn = sum_s F_s sin(a_m x_s) sin(b_n y_s), with f_s = F_s sin(a_m x_s)."""
        return ((f0 * sy[0, n] + f1 * sy[1, n]) + f2 * sy[2, n]) + f3 * sy[3, n]

    @numba.njit
    def _constants(c):
        return (c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10])

    @numba.njit
    def _add_contact(acc, Y, sx, first, nx, m0, count):
        """acc[k] += sum_j sx[first[k], m0 + j] U[m0 + j], acc[4 + k] likewise
        with U', over the ``count`` (<= ROWS) rows from m0, for the nx
        distinct contact abscissae k (tire first[k] at each)."""
        NN = acc.shape[1]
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
                acc[k, n] += ((c0 * y0[0, n] + c1 * y1[0, n]) + c2 * y2[0, n]) + c3 * y3[0, n]
                acc[4 + k, n] += (((c0 * y0[1, n] + c1 * y1[1, n]) + c2 * y2[1, n])
                                  + c3 * y3[1, n])

    @numba.njit(cache=True)
    def _reduce(T, syc, tire_x, nx, out):
        """out[s] = sum_n syc[s, n] sum_b T[b, k(s), n] (rates: 4 + k(s)), k(s) =
        tire_x[s] the distinct abscissa of tire s; a fixed order."""
        out[:] = 0.0
        if nx == 0:
            return
        nblocks, _, NN = T.shape
        for s in range(4):
            k = tire_x[s]
            for n in range(NN):
                tu = 0.0
                tv = 0.0
                for b in range(nblocks):
                    tu += T[b, k, n]
                    tv += T[b, 4 + k, n]
                out[s] += tu * syc[s, n]
                out[4 + s] += tv * syc[s, n]


def _build_passes(fingerprint, parallel, pending):
    """The Zhai and exponential passes, serial or parallel, for a pending
    accept (U''_n from the state and the load) or a completed one (U''_n
    read from the slot S). ``pending`` is a constant of the closure, so each
    variant compiles without the branch in its loop (a branch there, even on
    a loop constant, kept LLVM from vectorizing: 228 against 264 M
    mode-steps/s); the closure is part of numba's cache key.
    """
    prange = numba.prange

    @numba.njit(cache=True, parallel=parallel)
    def zhai_pass(Y, rowf, colf, const, fsx, sy, step, sxc, first, nx, syc, tire_x, rows, T,
                  out):
        """One step of Zhai's method for every mode, the pending accept first.

        pending: U''_n = (R_n + restoring force of the state) / M (scale =
        1/M, fsx = F_s sx_s at t_n), the restoring force recomputed from U,
        U', X1, X2 as they are; else Y[:, S_] holds U''_n (sync). step = (C,
        scale, dt, cu, cup, cv, cvp, keep1, gain1, keep2, gain2). On return
        U, U', X are at t_{n+1}, H holds U''_n (S is not touched: the next
        pass recomputes the restoring force, which is cheaper than streaming
        it), and out the deflection (0:4) and its rate (4:8) at the tires
        (shapes sxc, syc; nx distinct abscissae, tires first[k], tire s at
        tire_x[s]); nx = 0: no contact.
        """
        _key = len(fingerprint) + int(parallel) + int(pending)    # noqa: F841
        NM, _, NN = Y.shape
        nblocks = T.shape[0]
        c = _constants(const)
        damping, scale, dt, cu, cup, cv, cvp = (step[0], step[1], step[2], step[3],
                                                  step[4], step[5], step[6])
        keep1, gain1, keep2, gain2 = step[7], step[8], step[9], step[10]
        for b in prange(nblocks):
            acc = T[b]
            acc[:, :] = 0.0
            m_end = min(NM, (b + 1) * rows)
            for m0 in range(b * rows, m_end, ROWS):
                count = min(ROWS, m_end - m0)
                for m in range(m0, m0 + count):
                    f0, f1, f2, f3 = fsx[0, m], fsx[1, m], fsx[2, m], fsx[3, m]
                    a2, s3x = rowf[0, m], rowf[1, m]
                    y = Y[m]
                    for n in range(NN):
                        K1, K2, K3, A1, A2, A3 = _coefficients(a2, colf[0, n], s3x,
                                                               colf[1, n], c)
                        u = y[0, n]
                        v = y[1, n]
                        x1 = y[4, n]
                        x2 = y[5, n]
                        if pending:
                            a = _acceleration(_load(f0, f1, f2, f3, sy, n),
                                              _restoring(u, v, x1 + x2, damping, K1, K2, K3),
                                              scale)
                        else:
                            a = y[2, n]
                        ap = y[3, n]
                        g = _cubic(u, A1, A2, A3)
                        y[0, n], y[1, n] = _zhai_update(u, v, a, ap, dt, cu, cup, cv, cvp)
                        y[3, n] = a
                        y[4, n] = _rk4_affine_update(x1, keep1, gain1, g)
                        y[5, n] = _rk4_affine_update(x2, keep2, gain2, g)
                _add_contact(acc, Y, sxc, first, nx, m0, count)
        _reduce(T, syc, tire_x, nx, out)

    @numba.njit(cache=True, parallel=parallel)
    def exponential_pass(Y, rowf, colf, const, P, fsx, sy, step, sxc, first, nx, syc, tire_x,
                         rows, T, out):
        """One exponential (ETD2) step for every mode, the pending accept first.

        pending: f_n = R_n + the nonlinear force of the state (fsx = F_s sx_s
        at t_n), recomputed from U, X1, X2 as they are; else Y[:, S_] holds
        the explicit force f_n itself (sync); H holds f_{n-1}; P[m, :, n] the
        propagator's rows 0, 1, 2, 3, 7 (4, 5, 6 follow from 0, 1:
        propagator_velocity_row); step = (hold, E1, W01, W11, E2, W02, W12,
        1/M, C/M), hold = 0 on the first step (force held), else 1, and
        X <- E X + W0 G(U_n) + W1 G(U_{n+1}) (Pavement._relaxation_coefficients).
        On return H holds f_n (S is not touched); out as zhai_pass.
        """
        _key = len(fingerprint) + int(parallel) + int(pending)    # noqa: F841
        NM, _, NN = Y.shape
        nblocks = T.shape[0]
        c = _constants(const)
        hold, e1, w01, w11, e2, w02, w12 = (step[0], step[1], step[2], step[3], step[4],
                                            step[5], step[6])
        inverse_mass, damping_rate = step[7], step[8]
        for b in prange(nblocks):
            acc = T[b]
            acc[:, :] = 0.0
            m_end = min(NM, (b + 1) * rows)
            for m0 in range(b * rows, m_end, ROWS):
                count = min(ROWS, m_end - m0)
                for m in range(m0, m0 + count):
                    f0, f1, f2, f3 = fsx[0, m], fsx[1, m], fsx[2, m], fsx[3, m]
                    a2, s3x = rowf[0, m], rowf[1, m]
                    y = Y[m]
                    p = P[m]
                    for n in range(NN):
                        K1, K2, K3, A1, A2, A3 = _coefficients(a2, colf[0, n], s3x,
                                                               colf[1, n], c)
                        u = y[0, n]
                        x1 = y[4, n]
                        x2 = y[5, n]
                        if pending:
                            f = _modal_force(_load(f0, f1, f2, f3, sy, n),
                                             _nonlinear(u, x1 + x2, K2, K3))
                        else:
                            f = y[2, n]
                        g0 = _cubic(u, A1, A2, A3)
                        p0, p1 = p[0, n], p[1, n]
                        p4, p5, p6 = _velocity_row(p0, p1, K1, inverse_mass, damping_rate)
                        u1, v1 = _exponential_update(u, y[1, n], f, y[3, n], hold, p0, p1,
                                                     p[2, n], p[3, n], p4, p5, p6, p[4, n])
                        g1 = _cubic(u1, A1, A2, A3)
                        y[0, n] = u1
                        y[1, n] = v1
                        y[3, n] = f
                        y[4, n] = _relaxation_update(x1, e1, w01, w11, g0, g1)
                        y[5, n] = _relaxation_update(x2, e2, w02, w12, g0, g1)
                _add_contact(acc, Y, sxc, first, nx, m0, count)
        _reduce(T, syc, tire_x, nx, out)

    return zhai_pass, exponential_pass


def _build(fingerprint, parallel):
    """The three kernels, serial or parallel; the closure over (fingerprint,
    parallel) is part of numba's cache key.

    The state of a mode is interleaved by rows, Y[m, slot, n] (one stream
    per row; LLVM vectorizes the loop over n without runtime alias checks
    between a dozen arrays), the coefficients come from modal_coefficients
    per mode (no coefficient arrays to stream). The elastic case and the
    first step are flags in the arithmetic (keep = 1, gain = 0; hold = 0),
    not branches in the loop.
    """
    prange = numba.prange

    @numba.njit(cache=True, parallel=parallel)
    def complete_accept(Y, rowf, colf, const, exponential, damping, fsx, sy, scale, rows,
                        nblocks):
        """The pending accept alone: Y[:, S_] <- (R + S) * scale, S the
        restoring force of the state (Zhai, scale = 1/M: U''), or its
        nonlinear force (exponential, scale = 1: f)."""
        _key = len(fingerprint) + int(parallel)    # noqa: F841 (in the cache key)
        NM, _, NN = Y.shape
        c = _constants(const)
        for b in prange(nblocks):
            for m in range(b * rows, min(NM, (b + 1) * rows)):
                f0, f1, f2, f3 = fsx[0, m], fsx[1, m], fsx[2, m], fsx[3, m]
                a2, s3x = rowf[0, m], rowf[1, m]
                y = Y[m]
                for n in range(NN):
                    K1, K2, K3, A1, A2, A3 = _coefficients(a2, colf[0, n], s3x, colf[1, n], c)
                    if exponential:
                        r = _nonlinear(y[0, n], y[4, n] + y[5, n], K2, K3)
                    else:
                        r = _restoring(y[0, n], y[1, n], y[4, n] + y[5, n], damping, K1, K2,
                                       K3)
                    y[2, n] = _acceleration(_load(f0, f1, f2, f3, sy, n), r, scale)

    @numba.njit(cache=True, parallel=parallel)
    def exponential_acceleration(Y, fsx, sy, rowf, colf, const, pending, mass, damping, rows,
                                 nblocks, out):
        """Complete a pending accept (pending: Y[:, S_] <- f = R + the nonlinear
        force of the state, fsx = F_s sx_s) and out <- (f - C U' - K1 U) / M
        (ExponentialState.a), in one pass."""
        _key = len(fingerprint) + int(parallel)    # noqa: F841 (in the cache key)
        NM, _, NN = Y.shape
        c = _constants(const)
        for b in prange(nblocks):
            for m in range(b * rows, min(NM, (b + 1) * rows)):
                f0, f1, f2, f3 = fsx[0, m], fsx[1, m], fsx[2, m], fsx[3, m]
                a2, s3x = rowf[0, m], rowf[1, m]
                y = Y[m]
                for n in range(NN):
                    K1, K2, K3, A1, A2, A3 = _coefficients(a2, colf[0, n], s3x, colf[1, n], c)
                    if pending:
                        y[2, n] = _modal_force(_load(f0, f1, f2, f3, sy, n),
                                               _nonlinear(y[0, n], y[4, n] + y[5, n], K2, K3))
                    out[m, n] = _oscillator_acceleration(y[0, n], y[1, n], y[2, n], mass,
                                                         damping, K1)

    passes = {pending: _build_passes(fingerprint, parallel, pending) for pending in (True, False)}
    return passes, complete_accept, exponential_acceleration


_KERNELS = {}


def kernels(parallel):
    """({pending: (zhai_pass, exponential_pass)}, complete_accept,
    exponential_acceleration), built once per process (compiled on first use)."""
    parallel = bool(parallel)
    if parallel not in _KERNELS:
        _KERNELS[parallel] = _build(laws_fingerprint(), parallel)
    return _KERNELS[parallel]


class FusedModes:
    """The fused step of a Pavement's modes; the Pavement delegates predict,
    contact and accept to it when ``fast_kernel`` is set.

    The state is the numpy path's (``pavement._state``, ``pavement._internal``)
    with its arrays made views of one interleaved array Y (NM, 6, NN) the
    kernels update in place; while an accept is pending (after it until the
    next pass) the acceleration (exponential: explicit force) slot is stale,
    and :meth:`sync` completes it when the state is read.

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
        self.passes, self.complete_accept, self.exponential_acceleration = \
            kernels(self.threads > 1)
        self.Y = np.zeros((NM, SLOTS, NN))
        self._T = np.zeros((self.nblocks, 8, NN))
        self._out = np.zeros(8)
        self._zero_x = np.zeros((4, NM))
        self._zero_y = np.zeros((4, NN))
        self._no_tires = np.zeros(4, dtype=np.int64)
        self._constants = np.array(pavement.coefficient_constants, dtype=float)
        self._contact_cache = (None, None)
        self._propagator = (None, None)
        self.reset()

    def reset(self):
        """The pavement's state was set whole (start, set_state): copy it into
        Y, point the state's arrays at Y; nothing pending."""
        pav = self.pav
        st = pav._state
        Y = self.Y
        slots = self._slots(st)
        for k, name in enumerate(slots):
            Y[:, k, :] = getattr(st, name)
        Y[:, X1_, :] = pav._internal[0]
        Y[:, X2_, :] = pav._internal[1]
        for k, name in enumerate(slots):
            setattr(st, name, Y[:, k, :])
        pav._internal = Y[:, X1_:X2_ + 1, :].transpose(1, 0, 2)
        if pav.exponential:
            st.acceleration_hook = self._acceleration
        self._dt = None            # a predict not yet run
        self._load = None          # (F_s sx_s, sy) of an accept not yet completed
        self._predicted = False    # the pass ran, its accept has not come

    def _slots(self, st):
        return ("z", "v", "f", "f_prev") if self.pav.exponential else ("z", "v", "a", "a_prev")

    # -- the step ----------------------------------------------------------------
    def predict(self, dt):
        if self._dt is not None or self._predicted:
            raise SimulationError("Pavement.predict called twice without accept")
        self._dt = float(dt)

    def contact(self, x, y):
        """w, dw/dt at the tires; runs the pending predict with the contact in it."""
        if self._dt is None:
            return self.pav.deflection(x, y)
        self._run(self._contact_shapes(x, y))
        return self._out[:4].copy(), self._out[4:].copy()

    def _contact_shapes(self, x, y):
        """(sx, first, nx, syc, tire_x): the sines at the tires, the nx distinct
        abscissae (tires side by side share one: their partial sums are
        computed once) as rows ``first`` of sx, and each tire's abscissa index."""
        sx, sy = self.pav.mode_shapes(x, y)
        x = np.asarray(x, dtype=float)
        pattern = (x[:, None] == x[None, :]).tobytes()
        if self._contact_cache[0] != pattern:
            tire_x, first = np.zeros(4, dtype=np.int64), []
            for s in range(4):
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
        pav = self.pav
        st = pav._state
        if not self._predicted:
            # an accept without a predict (the numpy path shifts the history
            # and recomputes the acceleration at the same state): exactly so,
            # the pending accept below recomputing it from the state
            self.sync()
            self.Y[:, H_, :] = self.Y[:, S_, :]
        sx, sy = pav.mode_shapes(x, y)
        self._load = (np.asarray(force, dtype=float)[:, None] * sx, sy)
        self._predicted = False
        st.steps += 1

    def _scale(self):
        """What multiplies R + S to complete an accept: 1/M (Zhai), 1 (exponential)."""
        return 1.0 if self.pav.exponential else float(self.pav.inverse_mass)

    def _propagator_rows(self, dt):
        """The exponential propagator's rows 0, 1, 2, 3, 7 interleaved by mode
        rows, (NM, 5, NN) (rows 4, 5, 6 follow from 0 and 1)."""
        if self._propagator[0] != dt:
            st = self.pav._state
            P = st.propagator(dt)
            self._propagator = (dt, np.ascontiguousarray(P[[0, 1, 2, 3, 7]].transpose(1, 0, 2)))
            st._cache = (None, None)           # not kept twice: only the kernel needs it
        return self._propagator[1]

    def _run(self, contact):
        pav = self.pav
        st = pav._state
        dt, self._dt = self._dt, None
        pending = self._load is not None
        if not pending:                    # the accept is complete: S holds U'' (or f)
            fsx, sy, scale = self._zero_x, self._zero_y, 1.0
        else:
            (fsx, sy), scale = self._load, self._scale()
        visco = pav.params.viscoelastic
        # (X stays 0 and X1 + X2 = 0.0, the numpy path's hereditary force,
        # with keep = 1 and gains 0 for an elastic asphalt)
        if contact is None:
            contact = (self._zero_x, self._no_tires, 0, self._zero_y, self._no_tires)
        if self.threads > 1:
            numba.set_num_threads(self.threads)
        first = st.steps == 0
        common = (self.Y, pav.row_factors, pav.col_factors, self._constants)
        zhai_pass, exponential_pass = self.passes[pending]
        if pav.exponential:
            E, W0, W1 = (np.ravel(c) for c in pav._relaxation_coefficients(dt)) if visco else \
                (np.ones(2), np.zeros(2), np.zeros(2))
            # the scalars of oscillator_propagator's identities, the same expressions
            inverse_mass = 1.0 / st.mass
            step = np.array([0.0 if first else 1.0, E[0], W0[0], W1[0], E[1], W0[1], W1[1],
                             inverse_mass, st.damping * inverse_mass])
            exponential_pass(*common, self._propagator_rows(dt), fsx, sy, step, *contact,
                             self.rows, self._T, self._out)
        else:
            keep, gain = (np.ravel(c) for c in pav._rk4_coefficients(dt)) if visco else \
                (np.ones(2), np.zeros(2))
            k1, k2, g1, g2 = keep[0], keep[1], gain[0], gain[1]
            # the weights of ZhaiState.predict
            step = np.array([pav.modal_damping, scale, dt,
                             *integrators.zhai_weights(dt, st.psi, st.phi, first),
                             k1, g1, k2, g2])
            zhai_pass(*common, fsx, sy, step, *contact, self.rows, self._T, self._out)
        self._load = None
        self._predicted = True

    def _acceleration(self):
        """ExponentialState.a of the completed state, by a kernel (the FMU
        checks it after every step); a pending accept is completed in the same pass."""
        if self._dt is not None:
            self._run(None)
        pav = self.pav
        if self._predicted:                   # mid-step: as the view of state() has it
            st = pav._state
            return integrators.oscillator_acceleration(st.z, st.v, st.f_prev, st.mass,
                                                       st.damping, st.stiffness)
        pending = self._load is not None
        fsx, sy = self._load if pending else (self._zero_x, self._zero_y)
        self._load = None
        out = np.empty((pav.params.NM, pav.params.NN))
        if self.threads > 1:
            numba.set_num_threads(self.threads)
        self.exponential_acceleration(self.Y, fsx, sy, pav.row_factors, pav.col_factors,
                                      self._constants, pending, float(pav.modal_mass),
                                      float(pav.modal_damping), self.rows, self.nblocks, out)
        return out

    # -- the state between steps -------------------------------------------------
    def sync(self):
        """Run a pending predict and complete a pending accept, so the
        pavement's arrays hold the numpy path's state."""
        if self._dt is not None:
            self._run(None)
        if self._load is not None:
            fsx, sy = self._load
            if self.threads > 1:
                numba.set_num_threads(self.threads)
            pav = self.pav
            self.complete_accept(self.Y, pav.row_factors, pav.col_factors, self._constants,
                                 pav.exponential, float(pav.modal_damping), fsx, sy,
                                 self._scale(), self.rows, self.nblocks)
            self._load = None

    def state(self):
        """The integrator state as the numpy path has it. Between a contact and
        its accept (mid-step) a view: z, v predicted, a = U''_n (f = f_n) and
        a_prev (f_prev) not kept by the fused pass, NaN."""
        self.sync()
        st = self.pav._state
        if not self._predicted:
            return st
        view = object.__new__(type(st))
        view.__dict__.update(st.__dict__)
        if isinstance(st, ExponentialState):
            view.f, view.f_prev = st.f_prev, np.full(st.f.shape, np.nan)
            view.acceleration_hook = None
        else:
            assert isinstance(st, ZhaiState)
            view.a, view.a_prev = st.a_prev, np.full(st.a.shape, np.nan)
        return view
