"""Power bonds at the co-simulation interface (Sadjina et al. 2017, "Energy
conservation and power bonds in co-simulations", Eng. Comput. 33: 607-620).

Across a bond (master.coupling.PowerBond) each side computes the power it
exchanges from what it holds at a communication point: the side that
outputs the force F uses its own F and the velocity v it was given as
input; the other side its own v and the F it was given. Exactly coupled,
the two agree; extrapolated inputs make them differ, and the energy
residual, the time integral of the difference, measures the coupling
error in energy (J), with no rollback and no extra step.
"""
import numpy as np


class BondPowers:
    """Index arrays that turn a communication point's exchanged outputs and
    applied inputs into the power each side sees, per bond.

    Parameters
    ----------
    bonds : sequence of master.coupling.PowerBond
    outputs_of : {slave: [output, ...]}, the exchanged outputs' order
        (master.cosim.algorithms.Algorithm.outputs_of)
    input_names : {slave: (input, ...)}, the applied inputs' order
        (Algorithm.input_names)
    """

    def __init__(self, bonds, outputs_of, input_names):
        self.bonds = tuple(bonds)
        self.labels = tuple(f"{b.force}/{b.velocity}" for b in self.bonds)
        groups = {}
        for position, b in enumerate(self.bonds):
            groups.setdefault((b.force_source, b.velocity_source), []).append((position, b))
        self._groups = []
        for (fs, vs), members in groups.items():
            index = lambda names, wanted: np.array([list(names).index(w) for w in wanted],
                                                   dtype=np.intp)
            forces = [b.force for _, b in members]
            velocities = [b.velocity for _, b in members]
            # where each arrives (the same names, but across a convoy's ports)
            forces_in = [b.force_input or b.force for _, b in members]
            velocities_in = [b.velocity_input or b.velocity for _, b in members]
            self._groups.append((fs, vs, np.array([p for p, _ in members], dtype=np.intp),
                                 np.array([b.sign for _, b in members]),
                                 index(outputs_of[fs], forces),
                                 index(input_names[fs], velocities_in),
                                 index(outputs_of[vs], velocities),
                                 index(input_names[vs], forces_in)))
        self.sides = tuple(dict.fromkeys(side for g in self._groups for side in g[:2]))
        # a group holding every bond in order is written as a whole row
        self._groups = [(fs, vs, slice(None) if len(where) == len(self.bonds) and
                         (where == np.arange(len(self.bonds))).all() else where, *rest)
                        for fs, vs, where, *rest in self._groups]

    def powers(self, exchanged, applied):
        """The power per bond (W), shape (..., 2, len(bonds)): the force
        side's sign * F_out * v_in, then the velocity side's sign * F_in *
        v_out; ``exchanged`` and ``applied`` hold one point's arrays, or
        points stacked along a first axis (the same products, element by
        element)."""
        lead = np.shape(next(iter(exchanged.values())))[:-1]
        out = np.empty(lead + (2, len(self.bonds)))
        for fs, vs, where, sign, f_out, v_in, v_out, f_in in self._groups:
            out[..., 0, where] = sign * exchanged[fs][..., f_out] * applied[fs][..., v_in]
            out[..., 1, where] = sign * applied[vs][..., f_in] * exchanged[vs][..., v_out]
        return out


def step_energy(h, before, after):
    """The energy (J) of a power (W) linear over a step of h (s), by the
    trapezoidal rule: h / 2 (before + after); h may be an array (one step
    per row) broadcast against the powers."""
    return (0.5 * h) * (before + after)


def step_indicator(mismatch, h, largest):
    """The error indicator of a step: |mismatch| (J) / (h * largest), the
    largest over the bonds (last axis); mismatch: the force side's step
    energy less the velocity side's, largest: |power| scale per bond (W)."""
    return (np.abs(mismatch) / (h * largest)).max(axis=-1)


def integrate(times, powers, floor=1e-12):
    """EnergyLedger over a whole run at once: ``times`` (k,) (s), ``powers``
    (k, 2, n) (W; BondPowers.powers at each point). Returns (energy (k, 2,
    n), residual (k, n), throughput (k, n), cumulative, J, from 0 at the
    first point; indicator (k - 1,), per step), the same numbers as
    EnergyLedger fed the points one by one (the same operations, sums
    accumulated in order)."""
    h = np.diff(times)
    size = np.abs(powers)
    e = step_energy(h[:, None, None], powers[:-1], powers[1:])
    zero = np.zeros((1,) + powers.shape[1:])
    energy = np.add.accumulate(np.concatenate([zero, e]), axis=0)
    mismatch = e[:, 0] - e[:, 1]
    residual = np.add.accumulate(np.concatenate([zero[:, 0], mismatch]), axis=0)
    throughput = np.add.accumulate(np.concatenate(
        [zero[:, 0], step_energy(h[:, None], size[:-1, 0], size[1:, 0])]), axis=0)
    largest = np.maximum.accumulate(np.maximum(size.max(axis=1), floor), axis=0)
    return energy, residual, throughput, step_indicator(mismatch, h[:, None], largest[1:])


class EnergyLedger:
    """The energy each side exchanged across each bond, and the residual,
    summed over the communication points it is given (trapezoidal rule
    between successive points: the FMUs' inputs are linear in between).

    ``add`` returns the step's error indicator: the largest over the bonds
    of |residual of the step| / (h * P_b), P_b the largest |power| either
    side saw on that bond so far (W, at least ``floor``): the mean power
    mismatch over the step relative to the power the bond carries,
    dimensionless, comparable with a relative error of the exchanged
    signals.

    Attributes (per bond, J): ``energy`` {side: array}, ``residual`` (force
    side minus velocity side), ``throughput`` (the integral of |power| the
    force side sees); ``indicator_max`` the largest indicator so far.
    """

    def __init__(self, powers, floor=1e-12):
        self.powers = powers
        n = len(powers.bonds)
        # both sides' energies in one array (fewer numpy calls per step)
        self._energy = np.zeros((2, n))
        self.energy = {"force": self._energy[0], "velocity": self._energy[1]}
        self.residual = np.zeros(n)
        self.throughput = np.zeros(n)
        self.indicator_max = 0.0
        self._largest = np.full(n, floor)       # the largest |power| per bond (W)
        self._last = None                       # (t, powers, |powers|)

    def _point(self, t, exchanged, applied):
        power = self.powers.powers(exchanged, applied)
        size = np.abs(power)
        np.maximum(self._largest, size.max(axis=0), out=self._largest)
        return t, power, size

    def start(self, t, exchanged, applied):
        """The first communication point (s)."""
        self._last = self._point(t, exchanged, applied)

    def add(self, t, exchanged, applied):
        """The next communication point (s); returns the step's indicator."""
        t0, power0, size0 = self._last
        self._last = t, power1, size1 = self._point(t, exchanged, applied)
        h = t - t0
        e = step_energy(h, power0, power1)      # (force side, velocity side)
        self._energy += e
        mismatch = e[0] - e[1]
        self.residual += mismatch
        self.throughput += step_energy(h, size0[0], size1[0])
        indicator = float(step_indicator(mismatch, h, self._largest))
        self.indicator_max = max(self.indicator_max, indicator)
        return indicator
