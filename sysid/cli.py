"""``heli-sitl identify``: the paper's identification on a flight log (thin wrapper over :mod:`sysid.identify`)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from flightlog.cli import add_read_options, read_options
from sitl.errors import HeliSitlError
from sysid.errors import IdentificationError


def _order(text: str):
    try:
        na, nb = (int(v) for v in text.split(","))
    except ValueError:
        raise IdentificationError(f"--order must be NA,NB (two integers), got {text!r}") from None
    return na, nb


def _window(text: str):
    try:
        t0, t1 = (float(v) for v in text.split(","))
    except ValueError:
        raise IdentificationError(f"--window must be T0,T1 in seconds, got {text!r}") from None
    return t0, t1


def format_result(result) -> str:
    """A readable table of an :class:`sysid.result.Identification` (or its JSON document): per axis the transfer
    functions, the parameters (value +- std, or why withheld), RMS and fit."""
    from sysid.diagnose import STRUCTURAL  # start-up time
    from sysid.result import Identification  # start-up time: numpy

    if isinstance(result, dict):
        result = Identification.from_dict(result)
    lines = []
    a = result.assessment
    if a:  # what the log is (flightlog.capability.assess, as log info prints it)
        lines.append(f"vehicle: {a['vehicle']['text']}")
        inp = a.get("input") or {}
        if inp.get("message"):
            lines.append(f"input: {inp['message']} ({inp.get('kind')})" + (f": {inp['reason']}" if inp.get("reason")
                                                                            else ""))
        if result.window:
            w = result.window
            lines.append(f"window: {w['s'][0]:.2f}-{w['s'][1]:.2f} s, {w['reason']}")
        if a.get("physical_blocks"):
            lines.append("physical parameters withheld: " + "; ".join(b["reason"] for b in a["physical_blocks"]))
    for axis, res in result.axes.items():
        r = res.to_dict()  # the transfer functions, checks and data report: the JSON record's entries
        unit = res.rms_error_unit
        lines.append(f"== {axis} ==")
        d = r["discrete"]
        lines.append(f"  H(z) ARX({d['na']},{d['nb']}, nk={d['nk']}): num {_poly(d['num'])}  den {_poly(d['den'])}")
        c = r["continuous"]
        if "error" in c:
            lines.append(f"  H(s): {c['error']}")
        else:
            lines.append(f"  H(s) (matrix log, ZOH): num {_poly(c['num'])}  den {_poly(c['den'])}")
        s = r["simplified"]
        if any(f["code"] in STRUCTURAL for f in r.get("findings", [])):
            lines.append("  paper's simplification: not a result (the structure does not hold, see below)")
        elif s.get("withheld"):
            lines.append(f"  paper's simplification: withheld: {s['withheld']}")
        elif "error" not in s:
            coef = ", ".join(f"{k} = {_num(s[k], '.4g', 'withheld')}" for k in ("K", "a", "K1", "K2", "K5", "K6")
                             if k in s)
            lines.append(f"  paper's simplification {s['form']}: {coef}")
        else:
            lines.append(f"  paper's simplification: {s['error']}")
        con = r["constrained"]
        structural = [f for f in r.get("findings", []) if f["code"] in STRUCTURAL]
        if structural:
            lines.append(f"  constrained fit {con['form']}: not a result ({structural[0]['code'].replace('_', ' ')}, "
                         "see below)")
        elif con.get("withheld") and all(v is None for v in con["coefficients"].values()):
            lines.append(f"  constrained fit {con['form']}: withheld: {next(iter(con['withheld'].values()))}")
        else:
            coef = ", ".join(f"{k} = withheld" if v is None else f"{k} = {v:.4g} +- {_num(con['std'][k], '.2g')}"
                             for k, v in con["coefficients"].items())
            lines.append(f"  constrained fit {con['form']} (delay {res.delay_samples} samples): {coef}")
        lines.append(f"  {'parameter':44s} {'mean':>12s} {'std':>12s}")
        for name, p in res.parameters.items():
            if not p.estimated:
                lines.append(f"  {name:44s} withheld: {p.reason}")
            else:
                lines.append(f"  {name:44s} {_num(p.value, '12.5g')} {_num(p.std, '12.3g')}")
        lines.append("  " + _rms_line(r, unit))
        val = r.get("validation")
        if val:
            fits = val["fit_percent"]
            names = {"constrained": "physical structure", "arx_paper": "paper's H(z)",
                     "arx_baseline": f"plain {val['baseline']['form']}"}
            parts = [f"{names.get(k, k)} {_num(v, '.1f')} %" + (" (unstable)" if k in val.get("reasons", {}) else "")
                     for k, v in fits.items()]
            lines.append(f"  held-out fit: {', '.join(parts)}")
            lines.append(f"    ({val['split']})")
            best = r.get("best_model") or {}
            if best and best.get("name") is None:
                lines.append(f"  best model on the held-out stretch: none: {best.get('reason')}")
            elif best:
                lines.append(f"  best model on the held-out stretch: {names.get(best['name'], best['name'])}"
                             f" ({best.get('form', '')}), {_num(best['held_out_fit_percent'], '.1f')} %"
                             + (f": num {_poly(best['num'])}  den {_poly(best['den'])}"
                                if best["name"] != "constrained" else ""))
        if "heave_sensors" in r:
            acc = r.get("accel")
            if acc:
                lines.append(f"  sensors: height and vertical acceleration (joint fit); acceleration RMS error "
                             f"{acc['rms_error']:.3g} m/s^2, fit {acc['fit_percent']:.1f} %")
                ho = r.get("parameters_height_only", {})
                if ho:
                    lines.append("  height only (the paper's experiment): " + ", ".join(
                        f"{n.rsplit('.', 1)[-1]} = withheld" if v.get("withheld") else
                        f"{n.rsplit('.', 1)[-1]} = {_num(v['mean'], '.4g')} +- {_num(v['std'], '.2g')}"
                        for n, v in ho.items()))
            else:
                why = r["data"].get("accel_missing")
                lines.append("  sensors: height only" + (f" ({why})" if why else " (as asked)"))
        fc = r.get("frequency_check") or {}
        if fc.get("applies") is False:
            lines.append(f"  frequency check: does not apply: {fc['reason']}")
        elif fc.get("band_hz"):
            lines.append(f"  frequency check: coherence >= {fc['coherence_min']} over {fc['band_hz'][0]:.2f}-"
                         f"{fc['band_hz'][1]:.2f} Hz; model vs data there: max {fc['max_magnitude_error_db']:.2f} dB, "
                         f"{fc['max_phase_error_deg']:.1f} deg")
        elif fc:
            lines.append(f"  frequency check: no band with coherence >= {fc['coherence_min']}")
        for w in res.warnings:
            lines.append(f"  WARNING: {w}")
        if len(res.sessions) > 1:
            lines.append(f"  {'session':>8s} {'t0 s':>8s} {'t1 s':>8s} {'RMS ' + unit:>10s} {'fit %':>7s}")
            for ss in res.sessions:
                lines.append(f"  {ss.index:8d} {ss.t_s[0]:8.1f} {ss.t_s[1]:8.1f} {_num(ss.rms_error, '10.3g')} "
                             f"{_num(ss.fit_percent, '7.1f')}")
        data = r["data"]
        for key in ("input", "output", "accel"):
            st = data.get(key)
            if not st:
                continue
            notes = [f"{st[k]} {k.replace('_', ' ')}" for k in ("duplicates", "out_of_order", "gaps", "non_finite")
                     if st.get(k)]
            lines.append(f"  data {key} {st['stream']}: {st['samples']} samples"
                         + (f" ({', '.join(notes)}; longest gap {st['longest_gap_s']:.3g} s)" if notes else "")
                         + (f"; not used: {st['unused']}" if st.get("unused") else ""))
    return "\n".join(lines)


def _rms_line(r: dict, unit: str) -> str:
    """Table 1's RMS error and fit, or why a model's simulation is not a result."""
    if r.get("rms_error") is None:
        text = f"RMS error: not reported: {r.get('rms_error_reason', 'no stable model')}"
    else:
        text = f"RMS error {r['rms_error']:.3g} {unit}"
    if r.get("rms_error_arx") is None:
        text += f" (H(z): not reported: {r.get('rms_error_arx_reason', 'unstable')})"
    else:
        text += f" (H(z): {r['rms_error_arx']:.3g} {unit})"
    if r.get("fit_percent") is not None:
        text += f", fit {r['fit_percent']:.1f} %"
    return text


def _num(v, fmt: str, none: str = "undetermined") -> str:
    """A number, or ``none`` ("undetermined") where the JSON has null (an infinite std: parameter at a bound)."""
    if v is None:
        width = "".join(ch for ch in fmt.split(".")[0] if ch.isdigit())
        return f"{none:>{width}s}" if width else none
    return format(v, fmt)


def check_output_dir(path, option: str) -> None:
    """Raise IdentificationError (exit 2) unless ``path`` is, or can be made, a writable directory."""
    d = Path(path)
    if d.exists() and not d.is_dir():
        raise IdentificationError(f"{option} {str(d)!r} exists and is not a directory")
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=d, prefix=".write_check_")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise IdentificationError(f"{option}: cannot write to the directory {str(d)!r}: "
                                  f"{exc.strerror or exc}") from None


def _poly(c) -> str:
    return "[" + ", ".join(f"{v:.5g}" for v in c) + "]"


def _identify(args) -> int:
    from sysid import identify  # start-up time

    params = None
    if args.params:
        from sitl.params import load_params  # start-up time

        params = load_params(args.params)
    if args.sessions < 1:
        raise IdentificationError(f"--sessions must be >= 1, got {args.sessions}")
    order = _order(args.order) if args.order else None
    window = _window(args.window) if args.window else None
    keep = bool(args.plot)
    if args.plot:
        check_output_dir(args.plot, "--plot")

    if params is None:
        from sitl.params import load_params  # start-up time

        params = load_params()
    args.log = one_log(args.log)
    log = identify.read_log(args.log, params=params, **read_options(args))  # once, for whichever analysis
    if args.graybox:
        from sysid.graybox import GrayBoxFit  # start-up time

        names = tuple(n.strip() for n in args.graybox.split(",") if n.strip())
        unknown = [n for n in names if n not in params.names()]
        if unknown:
            raise IdentificationError(f"--graybox: unknown parameter(s) {unknown}")
        g = GrayBoxFit(names=names, params=params, window_s=window, stand=args.stand).fit(log)
        if args.json:
            print(json.dumps({"graybox": {"values": g.values_, "std": g.std_, "ci95": g.ci95_,
                                          "residual_rms_deg": g.residual_rms_deg_, "segments": g.n_segments_,
                                          "warnings": g.warnings_}},
                             indent=2))
        else:
            print(g.describe())
        return 0
    if args.apply:
        try:
            with open(args.apply) as fh:
                models = json.load(fh)
        except (OSError, json.JSONDecodeError) as exc:
            raise IdentificationError(f"cannot read models from {args.apply}: {exc}") from None
        models = models.get("axes", models)
        applied = identify.apply_models(models, log, params=params, window_s=window)
        if args.plot:
            from sysid.plots import plot_applied  # start-up time

            plot_applied(applied, args.plot)
        out = identify.public({"applied": applied})
        if args.json:
            print(json.dumps(out, indent=2))
        else:
            for ax, r in out["applied"].items():
                if r["rms_error"] is None:
                    print(f"{ax}: {r['reason']}")
                else:
                    print(f"{ax}: RMS error {r['rms_error']:.3g} {r['rms_error_unit']}, fit {r['fit_percent']:.1f} %")
        return 0
    prefilters = None
    if args.filter_input is not None or args.filter_output is not None:
        from sysid.prefilter import PAPER_PREFILTERS, PrefilterSpec, parse_filter  # start-up time

        prefilters = {}
        for ax in ("roll", "pitch", "yaw", "heave"):
            d = PAPER_PREFILTERS[ax]
            prefilters[ax] = PrefilterSpec(
                input=parse_filter(args.filter_input) if args.filter_input is not None else d.input,
                output=parse_filter(args.filter_output) if args.filter_output is not None else d.output)
    result = identify.identify_log(log, axis=args.axis, sessions=args.sessions, params=params, order=order,
                                   keep_signals=keep, prefilter_mode=args.prefilter_mode, delay=args.delay,
                                   window_s=window, prefilters=prefilters, heave_sensors=args.heave_sensors)
    if args.plot:
        from sysid.plots import plot_axis  # start-up time

        for r in result.axes.values():
            plot_axis(r, args.plot)
    if args.json:
        print(json.dumps(dict(result.to_dict(), log=str(args.log)), indent=2))
    else:
        print(format_result(result))
    return 0


def one_log(log):
    """The one log of a command given ``LOG...``; several are a batch, which the ``heli-sitl`` script runs
    on the campaign engine (layer 5) before this handler is reached."""
    if isinstance(log, (list, tuple)):
        if len(log) != 1:
            raise HeliSitlError(f"several logs ({' '.join(map(str, log))}) are a batch: run them with the heli-sitl "
                                "command (the campaign engine)")
        return log[0]
    return log


def register(sub) -> None:
    p = sub.add_parser("identify", help="identify transfer functions and physical parameters from a flight log "
                                        "(paper sec. 4)")
    p.add_argument("log", metavar="LOG", nargs="+",
                   help="flight log: tlog, DataFlash .bin/.log, ULog .ulg or CSV (docs/logs.md), with stick input "
                        "and attitude / position; several logs, a directory or a glob: a batch into one table "
                        "(--out DIR)")
    add_read_options(p)
    p.add_argument("--axis", default="auto", choices=["roll", "pitch", "yaw", "heave", "auto"],
                   help="axis to identify (auto: every axis whose stick moves)")
    p.add_argument("--sessions", type=int, default=1, metavar="N",
                   help="split the record into N sessions; report mean +- std (Table 2) and per-session RMS (Table 1)")
    p.add_argument("--order", metavar="NA,NB", help="ARX order (default 2,2 for roll/pitch/yaw, 4,4 for heave)")
    p.add_argument("--delay", type=int, default=None, metavar="SAMPLES",
                   help="input delay in samples for the constrained fit (default: chosen by output error)")
    p.add_argument("--prefilter-mode", default="consistent", choices=["consistent", "paper", "none"],
                   help="consistent: the paper's Butterworth filters on input and output alike (default); "
                        "paper: only on the signal the paper names (biased, for comparison)")
    p.add_argument("--filter-input", metavar="ORDER@HZ[,...]",
                   help="Butterworth pre-filter(s) of the input instead of the paper's (e.g. 3@5; none)")
    p.add_argument("--filter-output", metavar="ORDER@HZ[,...]",
                   help="Butterworth pre-filter(s) of the output instead of the paper's (e.g. 1@1.5; none)")
    p.add_argument("--window", metavar="T0,T1", help="use only this part of the log (vehicle time, s)")
    p.add_argument("--heave-sensors", default="auto", choices=["auto", "height", "height+accel"],
                   help="heave: fit the height only (the paper's tracker experiment), or height and the IMU's "
                        "vertical acceleration jointly (HIGHRES_IMU/SCALED_IMU; identifies the collective "
                        "compliance K5, K6); auto (default): the acceleration when the log has it")
    p.add_argument("--params", metavar="FILE.toml", help="parameter file (alphas, geometry, stick mapping)")
    p.add_argument("--apply", metavar="MODELS.json",
                   help="instead of identifying, apply models from a previous --json run to this log (Table 1)")
    p.add_argument("--graybox", metavar="NAMES",
                   help="instead: fit these parameters (comma-separated dotted names) of the nonlinear model to a "
                        "free-flight log by multiple shooting, with 95 %% confidence intervals (use --window to "
                        "skip take-off)")
    p.add_argument("--stand", default="free", choices=["free", "roll", "pitch", "yaw"],
                   help="for --graybox: the stand the log was flown on (default free flight)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", metavar="DIR", help="write PNG figures like the paper's Figs. 12 and 13")
    p.set_defaults(func=_identify)
