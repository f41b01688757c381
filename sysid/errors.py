"""The identification layer's error, in a module of its own: the command line's argument parsing raises it, and
importing it must not import scipy (``heli-sitl`` builds every subcommand's parser at start)."""

from __future__ import annotations

from sitl.errors import HeliSitlError

__all__ = ["IdentificationError"]


class IdentificationError(HeliSitlError, ValueError):
    """The data cannot support the requested identification (message says why)."""
