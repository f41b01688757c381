"""Exceptions that carry a message meant for the user.

Every layer raises a subclass of :class:`HeliSitlError` for bad input (a malformed
file, an impossible parameter, a log without the needed messages). The console
script prints the message and exits with status 2; it never shows a traceback for
these.
"""


class HeliSitlError(Exception):
    """Base class of errors whose message is meant for the user."""


class ParamError(HeliSitlError, ValueError):
    """A parameter file or value is invalid; the message names the key."""


class SimulationError(HeliSitlError, RuntimeError):
    """The physics produced a non-finite state or a solver failed."""
