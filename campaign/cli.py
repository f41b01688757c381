"""``heli-sitl campaign SPEC.toml`` and ``heli-sitl batch identify|discrepancy LOGS``: thin wrappers.

The handlers parse arguments and call :func:`main_campaign` / :func:`main_batch`,
which tests call directly; the work is :mod:`campaign.engine`,
:mod:`campaign.summary` and :mod:`campaign.batch`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from flightlog.cli import add_read_options, read_options


def main_campaign(spec_path, out=None, scheduler=None, workers=None, resume=False, runs=None, as_json=False,
                  client=None, stream=None) -> dict:
    """Run a campaign and write its summary; returns ``{"run": engine report, "summary": summary}``."""
    from campaign.engine import run_campaign  # start-up time
    from campaign.spec import load_spec  # start-up time
    from campaign.summary import write_summary  # start-up time

    stream = stream or sys.stdout
    spec = load_spec(spec_path)
    if runs is not None:
        spec = spec.with_runs(runs)
    out_dir = Path(out) if out else Path(f"{Path(spec_path).stem}_campaign")
    report = run_campaign(spec, out_dir, scheduler=scheduler, workers=workers, resume=resume, client=client,
                          progress=not as_json and sys.stderr.isatty())
    summary = write_summary(report["table"], out_dir)
    if as_json:
        print(json.dumps({"run": report, "summary": summary}, indent=2), file=stream)
    else:
        lo, hi = summary["pass_rate_ci95"]
        print(f"{summary['runs']} runs: {summary['passed']} passed, {summary['failed']} failed, {summary['errors']} "
              f"errors; pass rate {summary['pass_rate']:.1%} (95 % CI {lo:.1%} - {hi:.1%})", file=stream)
        for e in summary["sensitivity"][:5]:
            rho = e["failure"]
            print(f"  {e['parameter']:36s} rank correlation with failure {'-' if rho is None else f'{rho:+.2f}'}",
                  file=stream)
        print(f"wrote {report['table']} and {out_dir / 'summary.html'}", file=stream)
    return {"run": report, "summary": summary}


def main_batch(kind, logs, out=None, scheduler=None, workers=None, resume=False, as_json=False, params=None,
               client=None, stream=None, **options) -> dict:
    """Analyse several logs into one table (:func:`campaign.batch.analyse_logs`).

    ``options`` go to each log's analysis (:func:`campaign.batch.analyse_one`): the read options
    ``sysid``, ``input``, ``channels``, and the analysis' own keyword arguments.
    """
    from campaign.batch import analyse_logs  # start-up time

    stream = stream or sys.stdout
    out_dir = Path(out) if out else Path(f"batch_{kind}")
    rep = analyse_logs(logs, kind, out_dir=out_dir, params=params, scheduler=scheduler, workers=workers,
                       client=client, resume=resume, progress=not as_json and sys.stderr.isatty(), **options)
    if as_json:
        print(json.dumps(rep, indent=2), file=stream)
    else:
        print(f"{kind}: {rep['logs']} logs, {rep['errors']} errors; wrote {rep['table']}", file=stream)
    return rep


def _engine_args(p) -> None:
    p.add_argument("--out", metavar="DIR", help="output directory")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://HOST:8786 (default: a local "
                                                           "cluster, one process per core)")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes of the local cluster")
    p.add_argument("--resume", action="store_true", help="skip what DIR/results already holds")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def register(sub) -> None:
    p = sub.add_parser("campaign", help="Monte Carlo campaign of a spec on Dask (Parquet results, summary)")
    p.add_argument("spec", metavar="SPEC.toml", help="campaign spec (docs/campaigns.md)")
    p.add_argument("--runs", type=int, metavar="N", help="override the spec's number of runs")
    _engine_args(p)
    p.set_defaults(func=lambda a: main_campaign(a.spec, out=a.out, scheduler=a.scheduler, workers=a.workers,
                                                resume=a.resume, runs=a.runs, as_json=a.json) and 0)
    b = sub.add_parser("batch", help="identify or discrepancy over many logs on Dask, one table")
    b.add_argument("kind", choices=("identify", "discrepancy"))
    b.add_argument("logs", nargs="+", metavar="GLOB_OR_DIR", help="tlogs: files, globs or directories")
    b.add_argument("--params", metavar="F", help="model parameter file (default: the shipped one)")
    add_read_options(b)
    _engine_args(b)
    b.set_defaults(func=lambda a: main_batch(a.kind, a.logs, out=a.out, scheduler=a.scheduler, workers=a.workers,
                                             resume=a.resume, as_json=a.json, params=a.params,
                                             **read_options(a)) and 0)
