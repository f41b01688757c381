"""One log through the discrepancy workflow, its files written: the library entry behind ``heli-sitl discrepancy``.

:func:`analyse_log` checks the log and the output directory, reads the flight
(:func:`~sysid.discrepancy.data.from_log`), runs :func:`~sysid.discrepancy.workflow.run` on a thread pool
and writes the report (:func:`~sysid.discrepancy.report.write_outputs`). It prints nothing; the command
(:mod:`sysid.discrepancy.cli`) and batch analysis (:mod:`campaign.analysis`) both call it.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from sitl.params import load_params
from sysid.discrepancy.data import DiscrepancyError, from_log
from sysid.discrepancy.propose import check_plan_path, write_proposals
from sysid.discrepancy.propose import propose_flight as propose
from sysid.discrepancy.report import check_outputs, check_writable, write_outputs
from sysid.discrepancy.workflow import run

__all__ = ["analyse_log"]


def analyse_log(log, params=None, out=None, *, max_effects: int = 3, workers: int = 2, read_options=None,
                progress=None, propose_flight=None) -> dict:
    """Discrepancy analysis of the log file ``log``; returns :func:`~sysid.discrepancy.report.write_outputs`'s dict.

    ``params``: a parameter file (default: the shipped one), never modified; ``out``: the output directory
    (default ``LOG_discrepancy``); ``workers``: threads for the candidate fits; ``read_options``: keyword
    arguments of :func:`~sysid.discrepancy.data.from_log` (``sysid``, ``input``, ``channels``);
    ``progress``: a callable taking one status line, or None; ``propose_flight``: a plan file to write the
    designed flights for what the log could not show into (:mod:`~sysid.discrepancy.propose`; JSON key
    ``proposals``), or None.
    """
    log = Path(log)
    if not log.exists():
        raise DiscrepancyError(f"no such log file: {log}")
    if log.is_dir():
        raise DiscrepancyError(f"{log} is a directory, not a log file")
    if max_effects < 0 or max_effects > 9:
        raise DiscrepancyError("--max-effects must be between 0 and 9")
    p = load_params(params) if params else load_params()
    out_dir = Path(out) if out else Path(f"{log.stem}_discrepancy")
    check_outputs(out_dir, inputs=(log, params))
    check_writable(out_dir)  # before the analysis, not after it
    if propose_flight is not None:
        check_plan_path(propose_flight, inputs=(log, params))
    data = from_log(log, p, **(read_options or {}))
    with ThreadPoolExecutor(max_workers=max(1, int(workers))) as ex:
        res = run(data, p, max_effects=max_effects, executor=ex, progress=progress)
        if propose_flight is not None:
            props = propose(res, data, executor=ex, progress=progress)
            write_proposals(props, propose_flight)
            res.proposals = [q.to_dict() for q in props]
    return write_outputs(res, out_dir, inputs=(log, params))
