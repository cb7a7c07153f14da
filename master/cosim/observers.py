"""Observers: called by the run loop at every communication point, apart
from the algorithms (they read slaves, never step them)."""
import numpy as np

from ..coupling import vehicle_slaves
from ..results import COLUMNS, Recorder, result_columns
from .energy import BondPowers, integrate

#: where each recorded column comes from
COLUMN_SOURCE = {name: ("pavement" if name[:1] == "w" or name.startswith(("zc", "eps"))
                         else "vehicle")
                 for name in COLUMNS if name != "time"}


def column_sources(vehicles=1):
    """[(slave, output)] of each recorded column after time
    (master.results.result_columns): for a convoy, vehicle k's columns
    (zb_k, ...) and its tires' forces from its own Vehicle.fmu, the rest
    from Pavement.fmu, each by its own name."""
    if vehicles == 1:
        return [(COLUMN_SOURCE[c], c) for c in COLUMNS[1:]]
    slaves = vehicle_slaves(vehicles)
    out = []
    for column in result_columns(vehicles)[1:]:
        name, _, index = column.partition("_")
        if index:
            out.append((slaves[int(index) - 1], name))
        elif column.startswith("Ft"):
            tire = int(column[2:]) - 1
            out.append((slaves[tire // 4], f"Ft{tire % 4 + 1}"))
        else:
            out.append(("pavement", column))
    return out


class RecordingObserver:
    """Records COLUMNS (the reference solver's columns).

    ``outputs`` ({slave: [output, ...]}) is what it needs; the algorithm reads
    those together with the exchanged outputs, in one call per slave and
    step, and hands them over as {slave: {output: value}}: a
    master.cosim.algorithms.ReadValues, whose joined values give a row
    with one index, or any mapping of mappings (looked up column by column).
    """

    def __init__(self, capacity, sink=None, progress=None, vehicles=1):
        self.recorder = Recorder(capacity, sink, progress, vehicles)
        #: (slave, output) of each column after time
        self.sources = column_sources(vehicles)
        self.outputs = {src: [n for s, n in self.sources if s == src]
                        for src in vehicle_slaves(vehicles) + ["pavement"]}
        self._layout = self._gather = None

    def observe(self, t, values):
        joined = getattr(values, "joined", None)
        if joined is None:
            self.recorder.append_row([t] + [values[src][name] for src, name in self.sources])
            return
        if values.layout is not self._layout:
            self._layout, self._gather = values.layout, self._gather_index(values.layout)
        self.recorder.append_at(t, joined[self._gather])

    def _gather_index(self, layout):
        """Positions of the columns after time in the joined values read
        (``layout``: {slave: names read}, in the order joined)."""
        offset, position = 0, {}
        for src, names in layout.items():
            position.update({(src, n): offset + i for i, n in enumerate(names)})
            offset += len(names)
        return np.array([position[source] for source in self.sources], dtype=np.intp)

    def rows(self):
        return self.recorder.rows()

    def drain(self):
        """Hand every recorded row to the sink (master.results.Recorder)."""
        self.recorder.drain()


class EnergyObserver:
    """The interface energy of a run (master/cosim/energy.py): at every
    communication point, per bond, the energy each side has exchanged so
    far and the cumulative residual, in ``history`` (rows: time (s), then
    per bond the force side's energy, the velocity side's, the residual,
    J; ``columns`` names them).

    ``start(point)`` with the first communication point, ``observe(point)``
    with each next one (master.cosim.adaptive.Point: the exchanged outputs
    and the inputs the step ended with). At the start the inputs are the
    outputs they are connected to (the start is consistent).
    """

    def __init__(self, bonds, algorithm, capacity):
        self.powers = BondPowers(bonds, algorithm.outputs_of, algorithm.input_names)
        bond = self.powers.bonds[0]
        self.sides = (bond.force_source, bond.velocity_source)
        self.columns = ("time",) + tuple(f"E_{side}_{label}" for side in self.sides
                                         for label in self.powers.labels) + tuple(
            f"residual_{label}" for label in self.powers.labels)
        # per point only the bonds' sides' exchanged outputs and applied
        # inputs are kept; the powers and energies are computed for the
        # whole run when asked for (BondPowers.powers on the stacked points,
        # energy.integrate: the same numbers as a ledger fed point by point,
        # with two row copies per slave and step)
        self.capacity = capacity
        self._times = np.zeros(capacity)
        self._exchanged = self._applied = None
        self.count = 0

    def observe(self, point):
        if self._exchanged is None:
            self._exchanged, self._applied = (
                {slave: np.zeros((self.capacity, len(values[slave])))
                 for slave in self.powers.sides}
                for values in (point.exchanged, point.applied))
        count = self.count
        self._times[count] = point.time
        for slave in self.powers.sides:
            self._exchanged[slave][count] = point.exchanged[slave]
            self._applied[slave][count] = point.applied[slave]
        self.count = count + 1

    start = observe

    def _integrated(self):
        k = self.count
        if self._exchanged is None:
            powers = np.zeros((0, 2, len(self.powers.bonds)))
        else:
            powers = self.powers.powers({s: a[:k] for s, a in self._exchanged.items()},
                                        {s: a[:k] for s, a in self._applied.items()})
        return integrate(self._times[:k], powers)

    def history(self):
        energy, residual, _, _ = self._integrated()
        return np.column_stack([self._times[:self.count], energy[:, 0], energy[:, 1],
                                residual])

    def summary(self):
        """The run's interface energy for its summary (J; per bond lists in
        the order of the bonds): what each side exchanged, the residual per
        bond, energy_residual_J = sum of |residual|, energy_exchanged_J =
        the sum of the integrals of |power| the force side saw, their ratio,
        and the largest step indicator (EnergyLedger)."""
        energy, residual, throughput, indicator = self._integrated()
        total = float(np.abs(residual[-1]).sum())
        exchanged = float(throughput[-1].sum())
        force_side, velocity_side = self.sides
        return {f"energy_{force_side}_J": energy[-1, 0].tolist(),
                f"energy_{velocity_side}_J": energy[-1, 1].tolist(),
                "energy_residual_bonds_J": residual[-1].tolist(),
                "energy_bonds": list(self.powers.labels),
                "energy_residual_J": total, "energy_exchanged_J": exchanged,
                "energy_residual_ratio": total / exchanged if exchanged > 0 else 0.0,
                "energy_indicator_max": float(indicator.max(initial=0.0))}
