"""Result records: one structured array with a ``time`` column, the paper's
two responses, and CSV output. Shared by the reference solver and the
co-simulation observer, so both write the same columns.
"""
import numpy as np

TIRES = range(1, 5)
#: recorded columns, in order; units in COLUMN_UNITS
COLUMNS = (["time", "zb", "theta", "phi"] + [f"zt{i}" for i in TIRES] + ["ab"]
           + [f"Ft{i}" for i in TIRES] + [f"w{i}" for i in TIRES] + [f"zc{i}" for i in TIRES])
COLUMN_UNITS = dict(time="s", zb="m", theta="rad", phi="rad", ab="m/s2",
                    **{f"zt{i}": "m" for i in TIRES}, **{f"Ft{i}": "N" for i in TIRES},
                    **{f"w{i}": "m" for i in TIRES}, **{f"zc{i}": "m" for i in TIRES})
DTYPE = np.dtype([(name, float) for name in COLUMNS])


class Recorder:
    """Preallocated rows of COLUMNS; ``rows()`` returns what is filled so far."""

    def __init__(self, capacity):
        self.data = np.zeros(capacity, dtype=DTYPE)
        #: the same memory as a (capacity, len(COLUMNS)) float table
        self._table = self.data.view(float).reshape(capacity, len(COLUMNS))
        self.count = 0

    def append(self, **values):
        row = self.data[self.count]
        for name, value in values.items():
            row[name] = value
        self.count += 1

    def append_row(self, row):
        """Append a full row given as a float sequence in COLUMNS order."""
        self._table[self.count] = row
        self.count += 1

    def rows(self):
        return self.data[:self.count]


def responses(result, run_in=0.0):
    """The paper's responses over the window t >= run_in (s).

    MA1 (m/s^2): max |ab|, the body's vertical acceleration at its centre of
    mass. MZr (mm): max |w_i| over the four tires, the pavement deflection
    under the wheels. Returns a dict.
    """
    window = result[result["time"] >= run_in - 1e-12]
    if window.size == 0:
        raise ValueError("no recorded rows in the measurement window")
    w = np.column_stack([window[f"w{i}"] for i in TIRES])
    return dict(MA1=float(np.max(np.abs(window["ab"]))), MZr=float(np.max(np.abs(w)) * 1e3))


def write_csv(path, result):
    """Write the structured array as CSV with a header of column names."""
    header = ",".join(result.dtype.names)
    np.savetxt(path, result.view((float, len(result.dtype.names))) if result.size else
               np.zeros((0, len(result.dtype.names))), delimiter=",", header=header,
               comments="", fmt="%.17g")


def read_csv(path):
    """Read a CSV written by write_csv back into a structured array."""
    return np.genfromtxt(path, delimiter=",", names=True, dtype=float)
