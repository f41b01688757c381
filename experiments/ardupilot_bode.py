"""The frequency response of ArduPilot SYSTEMID logs beside the identified model and the simulator's own
linearisation (docs/ardupilot.md's Bode figure).

For each log (one axis's SYSTEMID flight, ``heli-sitl ardupilot sysid``): the input is what reached the
swashplate (RATE's mixer commands through the log's linkage, :mod:`flightlog.actuators`), converted to
the model's command units (delta_phi, delta_theta in m; the tail moment in N m); the output is the
attitude (ANG, 400 Hz). The log's response is the H1 estimate P_uy / P_uu over the chirp's window with
its coherence; the identified model is identify's K / (s (s + a)) on the same log; the linearisation is
:func:`sitl.linearize.transfer_function` of the parameter file.

    python -m experiments.ardupilot_bode OUT.png ROLL.BIN PITCH.BIN YAW.BIN
"""

from __future__ import annotations

import sys

import numpy as np

from flightlog import read_log
from sitl.linearize import transfer_function
from sitl.params import load_params
from sysid.identify import OUTPUT_OF_AXIS, STICK_OF_AXIS, default_converter, identify_log

#: The identified constrained fit's parameters per axis, and the Welch segment length (s).
SEGMENT_S = 10.0


def log_response(path, axis: str, params=None) -> dict:
    """The log's frequency response and coherence, the identified and the linearised models, on one axis."""
    from scipy import signal  # start-up time

    p = params if params is not None else load_params()
    rec = read_log(path, params=p)
    info = rec.meta["systemid"]
    win = (float(info["t_s"][0]), float(info["t_s"][-1]))           # the whole chirp (identify takes to 3 Hz)
    u_sig, y_sig = rec[STICK_OF_AXIS[axis]], rec[OUTPUT_OF_AXIS[axis]]
    m = (u_sig.t_s >= win[0]) & (u_sig.t_s <= win[1])
    t = u_sig.t_s[m]
    u = default_converter(p)(axis, u_sig.values[m])
    y = np.interp(t, y_sig.t_s, np.unwrap(y_sig.values) if axis == "yaw" else y_sig.values)
    fs = 1.0 / float(np.median(np.diff(t)))
    nper = int(SEGMENT_S * fs)
    f, Puy = signal.csd(u, y, fs=fs, nperseg=nper)
    _, Puu = signal.welch(u, fs=fs, nperseg=nper)
    _, coh = signal.coherence(u, y, fs=fs, nperseg=nper)
    res = identify_log(rec, axis=axis, params=p).axes[axis]
    coef = res.record.get("constrained", {}).get("coefficients") or {}
    fit = coef if "K" in coef and coef.get("K") is not None else None
    lin = transfer_function(p, axis)["simplified"]
    return {"f_hz": f, "H": Puy / Puu, "coherence": coh, "window_s": win, "identified": fit,
            "linearised": {"K": lin["K"], "a": lin["a"]}}


def _tf(K, a, f_hz):
    s = 2j * np.pi * f_hz
    return K / (s * (s + a))


def plot(out_png: str, logs: dict) -> str:
    """``logs``: ``{axis: path}``. Writes the figure; returns its path."""
    import matplotlib  # start-up time
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time

    fig, axs = plt.subplots(3, len(logs), figsize=(4.2 * len(logs), 8.5), sharex=True, squeeze=False)
    for j, (axis, path) in enumerate(logs.items()):
        r = log_response(path, axis)
        f = r["f_hz"]
        band = (f >= 0.25) & (f <= 8.5)
        lin = _tf(r["linearised"]["K"], r["linearised"]["a"], f[band])
        mag, ph, co = axs[0, j], axs[1, j], axs[2, j]
        mag.semilogx(f[band], 20 * np.log10(np.abs(r["H"][band])), ".", ms=3, label="ArduPilot's log")
        ph.semilogx(f[band], np.degrees(np.unwrap(np.angle(r["H"][band]))), ".", ms=3)
        if r["identified"]:
            idf = _tf(r["identified"]["K"], r["identified"]["a"], f[band])
            mag.semilogx(f[band], 20 * np.log10(np.abs(idf)), "-", label="identified K/(s(s+a))")
            ph.semilogx(f[band], np.degrees(np.unwrap(np.angle(idf))), "-")
        mag.semilogx(f[band], 20 * np.log10(np.abs(lin)), "--", label="linearisation (parameter file)")
        ph.semilogx(f[band], np.degrees(np.unwrap(np.angle(lin))), "--")
        co.semilogx(f[band], r["coherence"][band], ".", ms=3)
        co.axhline(0.6, color="grey", lw=0.8)
        mag.set_title(f"{axis}: the chirp, {r['window_s'][0]:.0f}-{r['window_s'][1]:.0f} s")
        mag.set_ylabel("magnitude (dB)")
        ph.set_ylabel("phase (deg)")
        co.set_ylabel("coherence")
        co.set_xlabel("frequency (Hz)")
        co.set_ylim(0, 1.05)
        for a in (mag, ph, co):
            a.set_xticks([0.3, 1, 3, 8])
            a.set_xticklabels(["0.3", "1", "3", "8"])
            a.minorticks_off()
        mag.grid(True, which="both", lw=0.3)
        ph.grid(True, which="both", lw=0.3)
        co.grid(True, which="both", lw=0.3)
        if j == 0:
            mag.legend(fontsize=7)
    fig.suptitle("arducopter-heli SYSTEMID over heli-sitl: the log's response, the identified model, the "
                 "linearisation", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 2:
        print("usage: python -m experiments.ardupilot_bode OUT.png ROLL.BIN [PITCH.BIN [YAW.BIN]]", file=sys.stderr)
        return 2
    out, logs = args[0], dict(zip(("roll", "pitch", "yaw"), args[1:], strict=False))
    print(plot(out, logs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
