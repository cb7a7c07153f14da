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

    def powers(self, exchanged, applied):
        """(force side, velocity side) power per bond (W), shape (len(bonds),)
        each: sign * F_out * v_in and sign * F_in * v_out."""
        force_side = np.empty(len(self.bonds))
        velocity_side = np.empty(len(self.bonds))
        for fs, vs, where, sign, f_out, v_in, v_out, f_in in self._groups:
            force_side[where] = sign * exchanged[fs][f_out] * applied[fs][v_in]
            velocity_side[where] = sign * applied[vs][f_in] * exchanged[vs][v_out]
        return force_side, velocity_side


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
        self.energy = {side: np.zeros(n) for side in ("force", "velocity")}
        self.residual = np.zeros(n)
        self.throughput = np.zeros(n)
        self.indicator_max = 0.0
        self._largest = np.full(n, floor)       # the largest |power| per bond (W)
        self._last = None

    def _track(self, force, velocity):
        np.maximum(self._largest, np.abs(force), out=self._largest)
        np.maximum(self._largest, np.abs(velocity), out=self._largest)

    def start(self, t, exchanged, applied):
        """The first communication point (s)."""
        self._last = (t, *self.powers.powers(exchanged, applied))
        self._track(*self._last[1:])

    def add(self, t, exchanged, applied):
        """The next communication point (s); returns the step's indicator."""
        t0, force0, velocity0 = self._last
        force1, velocity1 = self.powers.powers(exchanged, applied)
        h = t - t0
        e_force = 0.5 * h * (force0 + force1)
        e_velocity = 0.5 * h * (velocity0 + velocity1)
        self.energy["force"] += e_force
        self.energy["velocity"] += e_velocity
        self.residual += e_force - e_velocity
        self.throughput += 0.5 * h * (np.abs(force0) + np.abs(force1))
        self._last = (t, force1, velocity1)
        self._track(force1, velocity1)
        indicator = float(np.max(np.abs(e_force - e_velocity) / (h * self._largest)))
        self.indicator_max = max(self.indicator_max, indicator)
        return indicator
