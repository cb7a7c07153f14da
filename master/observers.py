"""Observers: called by the run loop at every communication point, apart
from the algorithms (they read slaves, never step them)."""
from .results import COLUMNS, Recorder

#: where each recorded column comes from
COLUMN_SOURCE = {name: ("pavement" if name[:1] == "w" or name.startswith("zc") else "vehicle")
                 for name in COLUMNS if name != "time"}


class RecordingObserver:
    """Records COLUMNS (the reference solver's columns).

    ``outputs`` ({slave: [output, ...]}) is what it needs; the algorithm reads
    those together with the exchanged outputs, in one call per slave and
    step, and hands them over as {slave: {output: value}}.
    """

    def __init__(self, capacity):
        self.recorder = Recorder(capacity)
        self.outputs = {src: [c for c in COLUMNS[1:] if COLUMN_SOURCE[c] == src]
                        for src in ("vehicle", "pavement")}

    def observe(self, t, values):
        row = {"time": t}
        for source, names in self.outputs.items():
            row.update((name, values[source][name]) for name in names)
        self.recorder.append(**row)

    def rows(self):
        return self.recorder.rows()
