"""The ``heli-sitl`` console script (layer 6): every subcommand a thin wrapper over a library function."""

__all__ = ["bench", "cli"]
