"""The project's exceptions, all in one place."""


class VrcosimError(Exception):
    """Base of every error this project raises on purpose."""


class ParameterError(VrcosimError, ValueError):
    """A parameter is unknown, of the wrong type, or outside its physical range.

    The message names the parameter and the allowed range.
    """


class ConfigError(VrcosimError):
    """A configuration file is missing, unreadable or malformed."""


class SimulationError(VrcosimError):
    """A run failed: non-finite input, divergence, or an FMU call that failed.

    ``time`` is the simulation time (s) at which it happened, when known.
    """

    def __init__(self, message, time=None):
        super().__init__(message)
        self.time = time
