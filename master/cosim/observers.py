"""Observers: called by the run loop at every communication point, apart
from the algorithms (they read slaves, never step them)."""
import numpy as np

from ..results import COLUMNS, Recorder

#: where each recorded column comes from
COLUMN_SOURCE = {name: ("pavement" if name[:1] == "w" or name.startswith("zc") else "vehicle")
                 for name in COLUMNS if name != "time"}


class RecordingObserver:
    """Records COLUMNS (the reference solver's columns).

    ``outputs`` ({slave: [output, ...]}) is what it needs; the algorithm reads
    those together with the exchanged outputs, in one call per slave and
    step, and hands them over as {slave: {output: value}} (a mapping per
    slave; master.cosim.algorithms.OutputValues, whose arrays are gathered here
    without a lookup per column).
    """

    def __init__(self, capacity, sink=None, progress=None):
        self.recorder = Recorder(capacity, sink, progress)
        self.outputs = {src: [c for c in COLUMNS[1:] if COLUMN_SOURCE[c] == src]
                        for src in ("vehicle", "pavement")}
        self._layout = self._gather = None

    def observe(self, t, values):
        layout = tuple(getattr(values[src], "names", None) for src in self.outputs)
        if None in layout:
            row = [t] + [values[COLUMN_SOURCE[c]][c] for c in COLUMNS[1:]]
        else:
            if layout != self._layout:
                self._layout, self._gather = layout, self._gather_index(layout)
            joined = np.concatenate([values[src].values for src in self.outputs])
            row = [t] + joined[self._gather].tolist()
        self.recorder.append_row(row)

    def _gather_index(self, layout):
        """Positions of COLUMNS[1:] in the slaves' read arrays joined in order."""
        offset, position = 0, {}
        for src, names in zip(self.outputs, layout):
            position.update({(src, n): offset + i for i, n in enumerate(names)})
            offset += len(names)
        return np.array([position[COLUMN_SOURCE[c], c] for c in COLUMNS[1:]], dtype=np.intp)

    def rows(self):
        return self.recorder.rows()

    def drain(self):
        """Hand every recorded row to the sink (master.results.Recorder)."""
        self.recorder.drain()
