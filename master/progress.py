"""Progress of one long run on stderr: how much simulated time is done.

On a terminal it is a tqdm bar of simulated time (s), as the sweeps have a
bar of runs. When stderr is not a terminal (a log file, a CI job) it is a
plain line now and then, and only for a run that lasts: nothing in the
first ``QUIET_S`` of wall time, then a line at each further tenth of the
simulated time. Its lines never start with ``vrcosim:``, which is the
command's own outcome line.

The run loops call ``update(t)`` once per step; it returns at once unless
``INTERVAL_S`` of wall time has passed, so it costs a clock read a step.
"""
import shutil
import sys
import time

from tqdm import tqdm


class RunProgress:
    """Simulated time of one run, shown as it goes.

    Parameters
    ----------
    duration_s : float
        The run's simulated time (s).
    label : str
        What runs ("reference", "co-simulation").
    stream : file, optional
        Where to show it (default sys.stderr).
    """

    #: wall seconds between two looks at the clock that draw anything
    INTERVAL_S = 0.25
    #: wall seconds before a plain line is printed at all
    QUIET_S = 5.0

    def __init__(self, duration_s, label, stream=None):
        self.duration_s = float(duration_s)
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self._start = self._last = time.monotonic()
        self._shown = self._t = 0.0     # simulated time last drawn, last reached (s)
        self._next_line = 0.1       # fraction of the duration for the next plain line
        isatty = getattr(self.stream, "isatty", None)
        # a terminal that reports no size (a bare pty) would hide the bar
        size = shutil.get_terminal_size()
        self._bar = (tqdm(total=self.duration_s, desc=label, unit="s", file=self.stream,
                          ncols=size.columns, nrows=size.lines,
                          bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.4g} of "
                                     "{total:.4g} s [{elapsed}<{remaining}]")
                     if isatty is not None and isatty() else None)

    def update(self, t_s):
        """The run has reached simulated time ``t_s`` (s)."""
        self._t = t_s
        now = time.monotonic()
        if now - self._last < self.INTERVAL_S:
            return
        self._last = now
        if self._bar is not None:
            self._bar.update(t_s - self._shown)
            self._shown = t_s
            return
        fraction = t_s / self.duration_s if self.duration_s > 0 else 1.0
        if now - self._start >= self.QUIET_S and fraction >= self._next_line:
            print(f"{self.label}: t = {t_s:.4g} of {self.duration_s:.4g} s "
                  f"({100 * fraction:.0f} %, wall {now - self._start:.0f} s)",
                  file=self.stream, flush=True)
            self._next_line = (int(fraction * 10) + 1) / 10

    def close(self):
        """Remove the bar (the outcome line follows); idempotent."""
        if self._bar is not None:
            self._bar.update(self._t - self._shown)     # where the run ended
            self._bar.close()
            self._bar = None
