"""One log's analysis as a row's figures: identify or discrepancy, through the public entry points of ``sysid``.

:func:`analyse_one` is what a campaign run (:mod:`campaign.runs`, ``analysis = ...``) and batch
analysis (:mod:`campaign.batch`) call per log: :func:`sysid.identify.identify_log`, or
:func:`sysid.discrepancy.pipeline.analyse_log` (which writes its per-log report under
``DIR/discrepancy/<log stem>/``). Its figures are a flat ``{dotted name: scalar}``
(:func:`figures`). It imports only :mod:`campaign.rows` of the campaign package, so the
modules that use it form no import circle.
"""

from __future__ import annotations

import os
from pathlib import Path

from campaign.rows import flatten
from sitl.errors import HeliSitlError
from sitl.params import load_params

__all__ = ["KINDS", "READ_OPTIONS", "BatchError", "analyse_one", "figures"]

#: The analyses a log can get.
KINDS = ("identify", "discrepancy")

#: Options of how a log is read (:func:`flightlog.read_log`), taken by both analyses.
READ_OPTIONS = ("sysid", "input", "channels")


class BatchError(HeliSitlError):
    """No logs matched, or an unknown analysis; the message says which."""


def figures(doc) -> dict:
    """Scalar figures of an analysis result (lists, signals and texts longer than 200 characters dropped)."""
    flat = flatten("", doc, {})
    return {k: v for k, v in flat.items() if not k.split(".")[-1].startswith("_") and
            (not isinstance(v, str) or len(v) <= 200) and not (isinstance(v, str) and v.startswith("["))}


def analyse_one(path, kind: str = "identify", params=None, out_dir=None, **options) -> dict:
    """Figures (flat ``{dotted name: scalar}``) of one log's identification or discrepancy analysis.

    ``params``: a parameter file or (identify) :class:`sitl.params.Params`; ``options``: the read
    options (:data:`READ_OPTIONS`) and keyword arguments of :func:`sysid.identify.identify_log`
    or :func:`sysid.discrepancy.pipeline.analyse_log` (``max_effects``).
    """
    if kind == "identify":
        from sysid.identify import identify_log  # deferred: the sysid stack is heavy and a campaign may not analyse

        if isinstance(params, (str, os.PathLike)):
            params = load_params(params)
        return figures(identify_log(str(path), params=params, **options).to_dict())
    if kind == "discrepancy":
        from sysid.discrepancy.pipeline import analyse_log  # deferred: as above

        read = {k: options.pop(k) for k in READ_OPTIONS if k in options}
        base = Path(out_dir) if out_dir else Path(path).parent
        target = base / "discrepancy" / Path(path).stem
        outs = analyse_log(str(path), params=params if isinstance(params, (str, os.PathLike)) else None,
                           out=str(target), workers=1, read_options=read, **options)
        return figures(outs.get("doc", {}))
    raise BatchError(f"unknown analysis {kind!r}; choose from {', '.join(KINDS)}")
