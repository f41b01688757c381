"""Averaged flybar models against the blade model over a set of manoeuvres (docs/model.md, flybar-lag table).

Each manoeuvre is applied open loop to the trim sticks on the roll or pitch stand (or to
all three rotational axes at once in free flight), at two amplitudes; the attitude of the
averaged fidelity (quasi-steady and first-harmonic flybar) is compared with the blade
fidelity's. The figures: RMS and maximum of the difference in the excited angle, relative
to the maximum excursion of the blade response from trim.

Run: ``python examples/flybar_lag_table.py`` (about half a minute).
"""

from __future__ import annotations

import numpy as np

from scenarios.maneuvers import chirp, doublet, signal_3211
from sitl import layout as L
from sitl.params import load_params
from sitl.sensors import FRAME_S
from sitl.simulator import STAND_MOUNT_HEIGHT_M, Simulator
from sitl.trim import trim_hover

#: name -> (signal(t, amplitude, duration), duration_s); stick units (cyclic_max_m per unit)
MANOEUVRES = {
    "doublet 1 s": (doublet, 1.0),
    "doublet 2 s": (doublet, 2.0),
    "3211": (signal_3211, 3.5),
    "chirp 0.2-3 Hz": (lambda t, a, d: chirp(t, a, d, 0.2, 3.0), 6.0),
}
AMPLITUDES_M = (0.001, 0.002)      # swashplate displacement, m (1/6 and 1/3 of full cyclic stick)
#: free flight (open loop, three axes at once): 2 mm takes the 3211 to 40 deg of roll and 75 deg of yaw,
#: where the averaged and blade trajectories part (8 % RMS, 69 % max); the table stops at 1.5 mm
AMPLITUDES_FREE_M = (0.001, 0.0015)


def response(params, fidelity, stand, offsets_fn, total_s):
    """Attitude (n, 3) at each 20 ms frame; offsets_fn(t) -> command offsets (4,)."""
    trim = trim_hover(params, stand)
    sim = Simulator(params, fidelity=fidelity, stand=stand)
    x = trim.state.copy()
    if stand != "free":
        x[L.X_POS + 2] = -STAND_MOUNT_HEIGHT_M
    sim.reset(state=x)
    sim.armed = True
    out = []
    for k in range(int(round(total_s / FRAME_S))):
        sim.set_commands(trim.commands + offsets_fn(k * FRAME_S))
        sim.step(FRAME_S)
        out.append(sim.state[L.X_EUL:L.X_EUL + 3] - trim.state[L.X_EUL:L.X_EUL + 3])
    return np.array(out)


def compare(stand, signal, duration_s, amp_m, axes=None, params=None):
    """{model: (rms %, max %)} of averaged vs blade for one manoeuvre; axes: angles compared."""
    base = params if params is not None else load_params()
    start = 0.2
    if stand == "free":
        # roll, pitch and yaw together, as tests/sitl/test_flybar_yaw.py: pitch 5/3 of the roll amplitude
        # 0.3 s later, tail pitch 5 deg per 1.5 mm 0.15 s later
        def offsets(t):
            return np.array([signal(t - start, amp_m, duration_s), signal(t - start - 0.3, amp_m * 5 / 3, duration_s),
                             0.0, signal(t - start - 0.15, amp_m / 0.0015 * 5.0, duration_s)])
        axes = axes or (0, 1, 2)
    else:
        k = 0 if stand == "roll" else 1

        def offsets(t):
            o = np.zeros(4)
            o[k] = signal(t - start, amp_m, duration_s)
            return o
        axes = axes or (k,)
    total = start + duration_s + 1.0
    blade = response(base, "blade", stand, offsets, total)
    out = {}
    for model in ("quasi_steady", "first_harmonic"):
        avg = response(base.with_values({"effects.flybar.model": model}), "averaged", stand, offsets, total)
        rms, mx = [], []
        for a in axes:
            amp = np.max(np.abs(blade[:, a]))
            e = avg[:, a] - blade[:, a]
            rms.append(100 * np.sqrt(np.mean(e**2)) / amp)
            mx.append(100 * np.max(np.abs(e)) / amp)
        out[model] = (max(rms), max(mx))
    return out


def table() -> list[tuple]:
    rows = []
    for stand in ("roll", "pitch", "free"):
        for name, (sig, dur) in MANOEUVRES.items():
            for amp in (AMPLITUDES_FREE_M if stand == "free" else AMPLITUDES_M):
                r = compare(stand, sig, dur, amp)
                rows.append((stand, name, amp * 1000, r["quasi_steady"], r["first_harmonic"]))
    return rows


if __name__ == "__main__":
    print("| stand | manoeuvre | amplitude (mm) | quasi-steady RMS / max (%) | first-harmonic RMS / max (%) |")
    print("|---|---|---|---|---|")
    for stand, name, amp, qs, fh in table():
        print(f"| {stand} | {name} | {amp:.1f} | {qs[0]:.1f} / {qs[1]:.1f} | {fh[0]:.2f} / {fh[1]:.2f} |")
