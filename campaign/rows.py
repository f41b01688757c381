"""Result-row helpers every campaign module shares: a leaf (imports nothing of the project).

:data:`TIMING_COLUMNS` (the columns that depend on where and when a row ran),
:func:`package_version` (the installed package's version, in every row and the table's
metadata) and :func:`flatten` (a nested dict as one row's ``{dotted name: scalar}``).
:mod:`campaign.runs`, :mod:`campaign.analysis`, :mod:`campaign.batch` and
:mod:`campaign.engine` import them from here.
"""

from __future__ import annotations

import json
from importlib.metadata import PackageNotFoundError, version

__all__ = ["TIMING_COLUMNS", "flatten", "package_version"]

#: Columns whose values depend on where and when a run ran, not on its row.
TIMING_COLUMNS = ("wall_s", "worker")


def package_version() -> str:
    """The installed ``heli-sitl`` version (``"unknown"`` from a bare source tree)."""
    try:
        return version("heli-sitl")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "unknown"


def flatten(prefix: str, d, out: dict) -> dict:
    """``{prefix + dotted key: scalar}`` from a nested dict; lists and other objects as JSON text."""
    if isinstance(d, dict):
        for k, v in d.items():
            flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif d is None or isinstance(d, (bool, int, float, str)):
        out[prefix] = float(d) if isinstance(d, int) and not isinstance(d, bool) else d
    else:
        try:
            out[prefix] = json.dumps(d, default=str)
        except (TypeError, ValueError):
            out[prefix] = str(d)
    return out
