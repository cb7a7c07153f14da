"""Ctrl-C and SIGTERM as an exception the run loops raise between steps.

Python runs a signal handler between any two bytecodes, and the FMUs'
pythonfmu slaves run their Python code in this interpreter: a
KeyboardInterrupt raised there comes back as a failed FMI call
("doStep failed: KeyboardInterrupt"), and one raised while rows are written
or temporary folders are removed leaves them half done. So once
:func:`install` has run, a signal arriving inside :func:`deferred` is only
noted, and the run loop raises :class:`Interrupted` at its next
:func:`check`, with the recorded rows and the slaves in a known state.
Outside ``deferred`` (e.g. while the FMUs are built) it is raised at once.
Without ``install`` (the library used on its own) nothing changes.
"""
import contextlib
import signal

_HANDLED = (signal.SIGINT, signal.SIGTERM)
_pending = None
_deferring = 0


class Interrupted(KeyboardInterrupt):
    """The run was stopped by SIGINT or SIGTERM; ``exit_status`` is the
    shell's convention for it, 128 + the signal number."""

    def __init__(self, signum):
        self.signum = signum
        self.exit_status = 128 + signum
        self.signal_name = signal.Signals(signum).name
        self.time = None
        super().__init__(self.signal_name)

    def describe(self):
        what = "interrupted" if self.signum == signal.SIGINT else f"stopped by {self.signal_name}"
        return what if self.time is None else f"{what} at t = {self.time:.6g} s"


def _on_signal(signum, _frame):
    global _pending
    if _deferring:
        _pending = signum
    else:
        raise Interrupted(signum)


def install():
    """Handle SIGINT and SIGTERM as described in the module docstring."""
    for signum in _HANDLED:
        signal.signal(signum, _on_signal)


def check():
    """Raise Interrupted if a signal arrived since the last check."""
    global _pending
    if _pending is not None:
        signum, _pending = _pending, None
        raise Interrupted(signum)


@contextlib.contextmanager
def deferred():
    """Note signals instead of raising them; one noted but never checked is
    raised on leaving, so it is never lost."""
    global _deferring
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1
    if not _deferring:
        check()
