"""``heli-sitl figures OUTDIR``: the paper's figures, and the effects beyond it, regenerated from the simulator.

Each figure is a pair: a ``*_data`` function that flies the simulator (or the vehicle) and
returns the arrays the figure shows, and a plot that writes ``OUTDIR/<name>.png``. The tests
check the physical claims on the data functions; ``docs/model.md`` embeds the PNGs committed
under ``docs/figures/``. Everything is seeded, so two runs draw the same figures.

Figures (:data:`FIGURES`):

- ``fig6_flybar``: Fig. 6, the roll-stand response to a roll-moment pulse, flybar on and off
  (``effects.flybar.enabled``), with the closed form of eq. (30) beside each;
- ``fig9_flybar_tilt``: Fig. 9, a pitch-stand response of the blade model (eq. 17 integrated at
  1 ms) to a pitch-cyclic doublet, with the flybar-disc tilt beta_max sin xi_max (eq. 27) found
  per rotor revolution, magnified 10x, beside the first-harmonic flybar's;
- ``fig12_stands``: Fig. 12, the four stand flights of section 4 (:func:`experiments.stands.fly_stand`),
  the identified model (:func:`sysid.identify.identify_log`) against the tracker data;
- ``fig13_coupled``: Fig. 13, the roll and pitch single-axis models applied to a free flight with
  both cyclic axes excited (:func:`experiments.stands.fly_coupled`, :func:`sysid.identify.apply_models`);
- ``fig14_6dof``, ``fig15_6dof``, ``fig16_6dof``: Figs. 14-16, the 6-DOF nonlinear model with the
  parameters identified on the stands, driven by the logged sticks of three free flights from the
  estimated hover point (zero velocities), against the tracker data;
- ``effect_rotor_speed``, ``effect_wind``, ``effect_servo_dynamics``, ``effect_sensor_bias``,
  ``effect_vibration``: each effect of issue 13 on and off on one standard manoeuvre
  (:func:`standard_manoeuvre`: the virtual pilot hovers at 1 m, then a roll doublet and a
  collective doublet on top of its sticks); vibration on the IMU at the physics rate in hover.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import tempfile
import textwrap
import time

import numpy as np

from sitl import layout as L
from sitl.errors import HeliSitlError
from sitl.params import SPECS, derived, load_params
from sitl.sensors import FRAME_S

#: Resolution of the PNGs (they are committed: a few tens of kB each).
DPI = 100
#: Stand flights of Fig. 12 and the free flights of Figs. 13-16 (s of excitation; the paper flew ~40 s).
STAND_S = 20.0
COUPLED_S = 16.0
#: Seeds of the flights (tracker noise, multisine phases).
STAND_SEED = 1
FREE_FLIGHT_SEEDS = {"fig14_6dof": 1, "fig15_6dof": 2, "fig16_6dof": 3}
#: The standard manoeuvre of the effect figures: hover at 1 m, roll doublet, collective doublet (s, stick).
MANOEUVRE = {"duration_s": 14.0, "roll_at_s": 7.0, "roll_amp": 0.15, "roll_half_s": 0.5,
             "heave_at_s": 10.0, "heave_amp": 0.04, "heave_half_s": 0.75}


def _plt():
    import matplotlib  # start-up time

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time

    return plt


def _save(fig, out_dir: str, name: str) -> str:
    """Write ``fig`` as ``out_dir/name.png``: a 64-colour palette PNG (line plots need no more; a third of the
    bytes)."""
    from PIL import Image  # start-up time

    path = os.path.join(out_dir, f"{name}.png")
    fig.tight_layout()
    fig.set_dpi(DPI)
    fig.canvas.draw()
    rgb = Image.fromarray(np.asarray(fig.canvas.buffer_rgba())).convert("RGB")
    _plt().close(fig)
    rgb.quantize(colors=64, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    return path


# ----------------------------------------------------------------------
# Fig. 6: flybar on and off, roll-moment pulse on the roll stand
# ----------------------------------------------------------------------
def fig6_data(params=None, moment_Nm: float = 0.3, pulse_s: float = 0.1, start_s: float = 0.2,
              duration_s: float = 2.5) -> dict:
    """Roll-stand response to a roll-moment pulse with the flybar on and off.

    Returns ``{"t_s", "moment_Nm", "on": {...}, "off": {...}}``; each case holds the simulated
    ``roll_rad`` and ``p_rad_s``, the closed-form ``roll_eq30_rad`` (eq. 30's 1/(I s (s + a))
    driven by the same moment) and ``a_per_s``, ``I_kg_m2``.
    """
    from scipy.signal import lsim  # start-up time

    from sitl.analytic import roll_pitch_eq30
    from sitl.simulator import Simulator  # start-up time: numba, scipy
    from sitl.trim import trim_hover  # start-up time: numba, scipy

    base = load_params() if params is None else params
    out = {}
    for case, on in (("on", True), ("off", False)):
        p = base.with_values({"effects.flybar.enabled": on, "effects.flybar.model": "quasi_steady"})
        trim = trim_hover(p, stand="roll")
        sim = Simulator(p, stand="roll")
        sim.reset(state=trim.state)
        sim.set_commands(trim.commands)
        sim.armed = True
        dt = sim.dt_s
        n = int(round(duration_s / dt)) + 1
        t = np.arange(n) * dt
        m = np.where((t >= start_s - 1e-9) & (t < start_s + pulse_s - 1e-9), moment_Nm, 0.0)
        roll = np.empty(n)
        rate = np.empty(n)
        for k in range(n):
            x = sim.state
            roll[k], rate[k] = x[L.X_EUL] - trim.state[L.X_EUL], x[L.X_OMG]
            sim.set_disturbance(moment_B_Nm=(m[k], 0.0, 0.0))
            sim.step(dt)
        eq30 = roll_pitch_eq30(p, "roll")
        inertia = p["body.I_xx_kg_m2"]
        # eq. (30) with the moment as input: Phi / M = 1 / (I s (s + a)); zero-order hold as the simulator applies it
        _, lin, _ = lsim(([1.0 / inertia], [1.0, eq30["a"], 0.0]), m, t, interp=False)
        out[case] = {"roll_rad": roll, "p_rad_s": rate, "roll_eq30_rad": lin, "a_per_s": eq30["a"],
                     "I_kg_m2": inertia}
    out.update(t_s=t, moment_Nm=m, impulse_Nms=moment_Nm * pulse_s)
    return out


def fig6(out_dir: str, params=None) -> str:
    d = fig6_data(params)
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    for case, color in (("on", "tab:blue"), ("off", "tab:red")):
        c = d[case]
        label = f"flybar {case} (a = {c['a_per_s']:.2f} 1/s)"
        ax1.plot(d["t_s"], np.degrees(c["roll_rad"]), color=color, label=label)
        ax1.plot(d["t_s"], np.degrees(c["roll_eq30_rad"]), "--", color=color, lw=0.9, label=f"eq. (30), flybar {case}")
        ax2.plot(d["t_s"], np.degrees(c["p_rad_s"]), color=color)
    ax1.set_ylabel("roll [deg]")
    ax1.legend(fontsize=8, loc="lower right")
    ax1.set_title(f"Fig. 6: roll stand, {d['impulse_Nms']:.3g} N m s roll-moment pulse")
    ax2.set_ylabel("roll rate [deg/s]")
    ax2.set_xlabel("time [s]")
    axd = ax2.twinx()
    axd.fill_between(d["t_s"], d["moment_Nm"], step="post", color="0.85", zorder=0)
    axd.set_ylabel("moment [N m]", color="0.5")
    ax2.set_zorder(axd.get_zorder() + 1)
    ax2.patch.set_visible(False)
    return _save(fig, out_dir, "fig6_flybar")


# ----------------------------------------------------------------------
# Fig. 9: the flybar-disc tilt in the blade model
# ----------------------------------------------------------------------
def per_revolution_tilt(t_s, xi_rad, beta_rad, samples_per_rev: int):
    """beta_c, beta_s of eq. (27), beta = beta_c cos xi + beta_s sin xi (+ mean), fitted over each revolution.

    Returns ``(t_mid_s, beta_c_rad, beta_s_rad)``, one value per whole revolution
    (``samples_per_rev`` consecutive samples), as the paper determines beta_max, xi_max.
    """
    n_rev = len(t_s) // samples_per_rev
    tm, bc, bs = np.empty(n_rev), np.empty(n_rev), np.empty(n_rev)
    for i in range(n_rev):
        sl = slice(i * samples_per_rev, (i + 1) * samples_per_rev)
        xi = xi_rad[sl]
        A = np.column_stack([np.cos(xi), np.sin(xi), np.ones_like(xi)])
        coef = np.linalg.lstsq(A, beta_rad[sl], rcond=None)[0]
        tm[i], bc[i], bs[i] = np.mean(t_s[sl]), coef[0], coef[1]
    return tm, bc, bs


def fig9_data(params=None, amplitude: float = 0.3, half_s: float = 0.4, start_s: float = 0.2,
              duration_s: float = 2.0) -> dict:
    """Pitch-stand doublet of the pitch stick in the blade model and in the first-harmonic flybar.

    Returns ``t_s``, ``delta_theta_m`` (1 ms grid) and per model ``t_s``, ``theta_rad``, ``q_rad_s``
    sampled at its step (``blade`` 1 ms, ``first_harmonic`` 5 ms); ``blade`` adds the per-revolution
    ``t_rev_s``, ``beta_s_rad`` (beta_max sin xi_max), ``first_harmonic`` its state ``beta_s_rad``.
    """
    from sitl.simulator import Simulator  # start-up time: numba, scipy
    from sitl.trim import trim_hover  # start-up time: numba, scipy

    base = load_params() if params is None else params
    p_blade = base.with_values({"effects.flybar.enabled": True})
    p_fh = p_blade.with_values({"effects.flybar.model": "first_harmonic"})
    trim = trim_hover(p_fh, stand="pitch")
    dt = float(base["sim.dt_blade_s"])
    n = int(round(duration_s / dt))
    t = np.arange(n) * dt
    sign = np.where(t < start_s + half_s, 1.0, -1.0)
    d_theta = np.where((t >= start_s) & (t < start_s + 2 * half_s), amplitude * sign, 0.0) * base["sticks.cyclic_max_m"]
    out = {"t_s": t, "delta_theta_m": d_theta}
    for case, p, fid in (("blade", p_blade, "blade"), ("first_harmonic", p_fh, "averaged")):
        sim = Simulator(p, fidelity=fid, stand="pitch")
        sim.reset(state=trim.state)
        sim.armed = True
        every = int(round(sim.dt_s / dt))      # 1 (blade) or 5 (averaged, 5 ms steps): sampled per step
        idx = np.arange(0, n, every)
        cmd = np.array(trim.commands, float)
        rec = np.empty((idx.size, 5))
        for i, k in enumerate(idx):
            x = sim.state
            rec[i] = (x[L.X_EUL + 1], x[L.X_OMG + 1], x[L.X_XI], x[L.X_BETA], x[L.X_BS])
            cmd[1] = trim.commands[1] + d_theta[k]
            sim.set_commands(cmd)
            sim.step(sim.dt_s)
        res = {"t_s": t[idx], "theta_rad": rec[:, 0] - trim.state[L.X_EUL + 1], "q_rad_s": rec[:, 1]}
        if case == "blade":
            spr = int(round(2 * math.pi / (_rotor_speed(base) * dt)))
            res["t_rev_s"], _, res["beta_s_rad"] = per_revolution_tilt(t, rec[:, 2], rec[:, 3], spr)
        else:
            res["beta_s_rad"] = rec[:, 4]
        out[case] = res
    return out


def _rotor_speed(params) -> float:
    return derived(params)["Omega_rad_s"]


def fig9(out_dir: str, params=None) -> str:
    d = fig9_data(params)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(d["t_s"], d["delta_theta_m"] * 1e3, color="k", lw=1, label="pilot input delta_theta [mm]")
    ax.plot(d["t_s"], np.degrees(d["blade"]["theta_rad"]), color="tab:blue", label="pitch theta [deg], blade model")
    ax.plot(d["blade"]["t_rev_s"], 10 * np.degrees(d["blade"]["beta_s_rad"]), ".-", ms=3, color="tab:red",
            label="10 x beta_max sin xi_max [deg], per revolution")
    fh = d["first_harmonic"]
    ax.plot(fh["t_s"], 10 * np.degrees(fh["beta_s_rad"]), "--", lw=0.9, color="tab:orange",
            label="10 x beta_s [deg], first-harmonic flybar")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.set_xlabel("time [s]")
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title("Fig. 9: pitch stand, nonlinear (blade) flybar model")
    return _save(fig, out_dir, "fig9_flybar_tilt")


# ----------------------------------------------------------------------
# Figs. 12-16: the section-4 identification on stand and free flights
# ----------------------------------------------------------------------
#: Fig. 12's panel order (the paper's: pitch, roll, yaw, heave).
STAND_AXES = ("pitch", "roll", "yaw", "heave")


@functools.lru_cache(maxsize=16)
def identified_stand(params, axis: str, duration_s: float = STAND_S, seed: int = STAND_SEED) -> dict:
    """Fly ``axis`` on its stand (quasi-steady flybar, the structure section 4 assumes) and identify the tlog.

    Returns the :class:`sysid.result.AxisResult` of :func:`sysid.identify.identify_log` (with the signals
    kept); the tlog is deleted. Cached per process: Figs. 12-16 share the four stand flights.
    """
    from experiments.stands import fly_stand, quasi_steady  # start-up time: pymavlink
    from sysid.identify import identify_log  # start-up time: scipy

    p = quasi_steady(params)
    with tempfile.TemporaryDirectory(prefix="heli_sitl_figures_") as tmp:
        path = os.path.join(tmp, f"stand_{axis}.tlog")
        fly_stand(path, p, axis, duration_s=duration_s, seed=seed)
        return identify_log(path, axis=axis, params=p, keep_signals=True).axes[axis]


def fig12_data(params=None) -> dict:
    """Per stand axis: ``t_s``, ``measured``, ``identified`` (the constrained model's simulation), ``u``,
    the output unit and scale, the fit (%) and the RMS error."""
    from sysid.identify import CONFIGS  # start-up time: scipy

    base = load_params() if params is None else params
    out = {}
    for axis in STAND_AXES:
        r = identified_stand(base, axis)
        sig = r.sessions[0].signals
        cfg = CONFIGS[axis]
        out[axis] = {"t_s": sig.t_s - sig.t_s[0], "measured": sig.y * cfg.output_scale,
                     "identified": sig.y_fit * cfg.output_scale, "u": sig.u, "unit": cfg.output_unit,
                     "input_unit": cfg.input_unit, "fit_percent": r.fit_percent, "rms_error": r.rms_error,
                     "form": r.record["constrained"]["form"]}
    return out


def _measured_and_model(ax, t, measured, model, unit, name, model_label):
    ax.plot(t, measured, ".", ms=1.5, color="0.45", label="measured (tracker)")
    ax.plot(t, model, "-", lw=1, color="tab:blue", label=model_label)
    ax.set_ylabel(f"{name} [{unit}]")


def fig12(out_dir: str, params=None) -> str:
    d = fig12_data(params)
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=(10, 6))
    for ax, axis in zip(axs.ravel(), STAND_AXES, strict=True):
        r = d[axis]
        _measured_and_model(ax, r["t_s"], r["measured"], r["identified"], r["unit"], axis,
                            f"identified {r['form']}")
        ax.set_title(f"{axis} stand: fit {r['fit_percent']:.0f} %, RMS {r['rms_error']:.3g} {r['unit']}", fontsize=9)
        ax.set_xlabel("time [s]")
    axs[0, 0].legend(fontsize=7, loc="upper right", markerscale=4)
    fig.suptitle("Fig. 12: identified transfer functions against the stand data", fontsize=10)
    return _save(fig, out_dir, "fig12_stands")


def identified_params(params):
    """``params`` with the physical parameters identified on the four stands (Table 2's names)."""
    updates = {}
    for axis in STAND_AXES:
        for name, v in identified_stand(params, axis)["parameters"].items():
            if name in SPECS and v["mean"] is not None and math.isfinite(v["mean"]):  # withheld: no number
                updates[name] = v["mean"]
    return params.with_values(updates, source="identified on the stands (heli-sitl figures)")


@functools.lru_cache(maxsize=8)
def free_flight(params, seed: int, duration_s: float = COUPLED_S) -> tuple:
    """A free flight with both cyclic axes excited (:func:`experiments.stands.fly_coupled`).

    Returns ``(record, t0_s, t1_s)``: the tlog read as a :class:`flightlog.FlightRecord` (the tlog is
    deleted) and the excitation's span in vehicle time.
    """
    import flightlog
    from experiments.stands import fly_coupled, quasi_steady  # start-up time: pymavlink

    with tempfile.TemporaryDirectory(prefix="heli_sitl_figures_") as tmp:
        path = os.path.join(tmp, "coupled.tlog")
        _, t0, t1 = fly_coupled(path, quasi_steady(params), duration_s=duration_s, seed=seed, amp=0.3, hover_s=5.0)
        return flightlog.read_log(path, params=params), t0, t1


def fig13_data(params=None) -> dict:
    """The roll and pitch stand models applied to the coupled free flight (Table 1's experiment)."""
    from experiments.stands import quasi_steady  # start-up time: pymavlink
    from sysid.identify import CONFIGS, apply_models  # start-up time: scipy

    base = load_params() if params is None else params
    rec, t0, t1 = free_flight(base, FREE_FLIGHT_SEEDS["fig14_6dof"])
    models = {axis: identified_stand(base, axis) for axis in ("pitch", "roll")}
    applied = apply_models(models, rec, params=quasi_steady(base), window_s=(t0, t1))
    out = {}
    for axis, r in applied.items():
        scale = CONFIGS[axis].output_scale
        out[axis] = {"t_s": r["_t"] - r["_t"][0], "measured": r["_y"] * scale, "model": r["_y_sim"] * scale,
                     "unit": r["rms_error_unit"], "rms_error": r["rms_error"], "fit_percent": r["fit_percent"]}
    return out


def fig13(out_dir: str, params=None) -> str:
    d = fig13_data(params)
    plt = _plt()
    fig, axs = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for ax, axis in zip(axs, ("pitch", "roll"), strict=True):
        r = d[axis]
        _measured_and_model(ax, r["t_s"], r["measured"], r["model"], r["unit"], axis, "single-axis model")
        ax.set_title(f"{axis}: RMS {r['rms_error']:.3g} {r['unit']}", fontsize=9)
    axs[0].legend(fontsize=7, loc="upper right", markerscale=4)
    axs[-1].set_xlabel("time [s]")
    fig.suptitle("Fig. 13: stand models applied to a flight with pitch and roll excited together", fontsize=10)
    return _save(fig, out_dir, "fig13_coupled")


#: Figs. 14-16: the channels, their log signals, scale and unit.
SIX_DOF = (("x", "x_I_m", 1.0, "m"), ("y", "y_I_m", 1.0, "m"), ("z", "z_I_m", 1.0, "m"),
           ("roll", "roll_rad", 180 / math.pi, "deg"), ("pitch", "pitch_rad", 180 / math.pi, "deg"),
           ("yaw", "yaw_rad", 180 / math.pi, "deg"))
STICKS = ("stick_roll", "stick_pitch", "stick_collective", "stick_yaw")


def six_dof_data(params=None, seed: int = 1, lead_s: float = 1.0, window_s: float = 10.0,
                 init_s: float = 0.5) -> dict:
    """The 6-DOF model with the stand-identified parameters, driven by a free flight's logged sticks.

    As in the paper's Figs. 14-16: the simulation starts at the estimated hover point (the mean of
    the tracker readings over ``init_s``, ``lead_s`` before the excitation) with zero velocities and
    runs open loop (the helicopter is unstable, so the positions drift apart). Returns ``t_s``,
    ``sticks`` and per channel of :data:`SIX_DOF` ``measured`` and ``model`` (in the unit given).
    """
    import flightlog
    from experiments.stands import quasi_steady  # start-up time: pymavlink
    from sitl.simulator import Simulator  # start-up time: numba, scipy
    from sitl.trim import trim_hover  # start-up time: numba, scipy

    base = load_params() if params is None else params
    rec, t_ex, t_end = free_flight(base, seed)
    names = [s for _, s, _, _ in SIX_DOF]
    t0 = t_ex - lead_s
    g = flightlog.to_grid(rec, list(STICKS) + names, window_s=(t0, min(t_end, t0 + window_s)))
    model_params = quasi_steady(identified_params(base))
    trim = trim_hover(model_params)
    x0 = trim.state.copy()
    n_init = max(1, int(round(init_s / FRAME_S)))
    x0[L.X_POS:L.X_POS + 3] = [np.mean(g[s][:n_init]) for s in ("x_I_m", "y_I_m", "z_I_m")]
    x0[L.X_EUL:L.X_EUL + 3] = [np.mean(g[s][:n_init]) for s in ("roll_rad", "pitch_rad", "yaw_rad")]
    sim = Simulator(model_params, stand="free")
    sim.reset(state=x0)
    sim.armed = True
    model = np.empty((g.n, 6))
    idx = [L.X_POS, L.X_POS + 1, L.X_POS + 2, L.X_EUL, L.X_EUL + 1, L.X_EUL + 2]
    sticks = np.column_stack([g[s] for s in STICKS])
    for k in range(g.n):
        model[k] = sim.state[idx]
        sim.set_sticks(*(float(v) for v in sticks[k]))
        sim.step(FRAME_S)
    t = np.arange(g.n) * FRAME_S
    out = {"t_s": t, "sticks": sticks, "seed": seed}
    for j, (name, sig, scale, unit) in enumerate(SIX_DOF):
        out[name] = {"measured": g[sig] * scale, "model": model[:, j] * scale, "unit": unit}
    return out


def six_dof_figure(name: str, out_dir: str, params=None) -> str:
    d = six_dof_data(params, seed=FREE_FLIGHT_SEEDS[name])
    plt = _plt()
    fig, axs = plt.subplots(3, 2, sharex=True, figsize=(10, 6.5))
    for ax, (ch, _, _, _) in zip(axs.T.ravel(), SIX_DOF, strict=True):
        r = d[ch]
        _measured_and_model(ax, d["t_s"], r["measured"], r["model"], r["unit"], ch, "6-DOF model, identified")
    axs[0, 0].legend(fontsize=7, loc="best", markerscale=4)
    axs[-1, 0].set_xlabel("time [s]")
    axs[-1, 1].set_xlabel("time [s]")
    number = name[3:5]
    fig.suptitle(f"Fig. {number}: 6-DOF nonlinear model (stand-identified parameters, open loop from the hover "
                 f"point) against free flight {d['seed']}", fontsize=10)
    return _save(fig, out_dir, name)


# ----------------------------------------------------------------------
# The effects beyond the paper, on and off, on one standard manoeuvre
# ----------------------------------------------------------------------
EFFECTS = ("rotor_speed", "wind", "servo_dynamics", "sensor_bias", "vibration")


def _doublet(t, at_s: float, half_s: float, amp: float) -> float:
    if at_s <= t < at_s + half_s:
        return amp
    if at_s + half_s <= t < at_s + 2 * half_s:
        return -amp
    return 0.0


def standard_manoeuvre(params, pilot_params=None, seed: int = 0) -> dict:
    """Fly :data:`MANOEUVRE` in the simulator with the virtual pilot (designed on ``pilot_params``).

    The pilot takes off to 1 m and holds; a roll doublet and then a collective doublet are added to
    its sticks. The pilot reads the tracker, as on the vehicle. Returns per 20 ms frame ``t_s``,
    ``pos_I_m``, ``euler_rad``, ``omega_B_rad_s`` (truth), ``meas_pos_I_m``, ``meas_euler_rad``
    (tracker), ``rotor_rpm``, ``servo_cmd`` and ``servo_pos`` (the four channels), ``sticks``.
    """
    from control.pilot import FlightPlan, VirtualPilot  # start-up time: numba, scipy
    from sitl.simulator import Simulator  # start-up time: numba, scipy

    m = MANOEUVRE
    pilot = VirtualPilot(_pilot_design(pilot_params or params), FlightPlan(hover_height_m=1.0))
    sim = Simulator(params, stand="free", seed=seed)
    sim.armed = True
    n = int(round(m["duration_s"] / FRAME_S))
    keys = ("pos_I_m", "euler_rad", "omega_B_rad_s", "meas_pos_I_m", "meas_euler_rad")
    rec = {k: np.empty((n, 3)) for k in keys}
    rec.update(rotor_rpm=np.empty(n), servo_cmd=np.empty((n, 4)), servo_pos=np.empty((n, 4)), sticks=np.empty((n, 4)))
    pilot.takeoff(1.0)
    for k in range(n):
        t = k * FRAME_S
        x = sim.state
        meas = sim.measure()
        rec["pos_I_m"][k], rec["euler_rad"][k] = x[L.X_POS:L.X_POS + 3], x[L.X_EUL:L.X_EUL + 3]
        rec["omega_B_rad_s"][k] = x[L.X_OMG:L.X_OMG + 3]
        rec["meas_pos_I_m"][k], rec["meas_euler_rad"][k] = meas.pos_I_m, meas.euler_rad
        rec["rotor_rpm"][k] = x[L.X_OMR] * 60 / (2 * math.pi)
        rec["servo_cmd"][k], rec["servo_pos"][k] = x[L.X_SERVO:L.X_SERVO + 4], x[L.X_SPOS:L.X_SPOS + 4]
        pilot.set_offsets({"roll": _doublet(t, m["roll_at_s"], m["roll_half_s"], m["roll_amp"]),
                           "heave": _doublet(t, m["heave_at_s"], m["heave_half_s"], m["heave_amp"])})
        s = pilot.step(meas.time_s, meas.pos_I_m, meas.euler_rad)
        rec["sticks"][k] = [s["roll"], s["pitch"], s["collective"], s["yaw"]]
        sim.set_sticks(**s)
        sim.step(FRAME_S)
    rec["t_s"] = np.arange(n) * FRAME_S
    return rec


@functools.lru_cache(maxsize=4)
def _pilot_design(params):
    from control.design import design, hover_model  # start-up time: numba, scipy

    return design(hover_model(params))


def effect_data(effect: str, params=None, seed: int = 0) -> dict:
    """The standard manoeuvre with ``effect`` off and on (its default parameters), one pilot for both."""
    base = load_params() if params is None else params
    off = base.with_values({f"effects.{effect}.enabled": False})
    on = base.with_values({f"effects.{effect}.enabled": True})
    return {"off": standard_manoeuvre(off, off, seed), "on": standard_manoeuvre(on, off, seed),
            "parameters": on.effect_parameters(effect)}


def vibration_data(params=None, seed: int = 0, duration_s: float = 1.0) -> dict:
    """IMU readings at every physics step (5 ms) in hover, vibration off and on.

    Starts at the hover trim and holds its sticks (open loop; the drift over ``duration_s`` is small).
    Returns ``t_s`` and per case ``accel_B_m_s2`` and ``omega_B_rad_s`` (n x 3); ``rotor_hz``.
    """
    from sitl.simulator import Simulator  # start-up time: numba, scipy
    from sitl.trim import trim_hover  # start-up time: numba, scipy

    base = load_params() if params is None else params
    out = {}
    for case, on in (("off", False), ("on", True)):
        p = base.with_values({"effects.vibration.enabled": on})
        trim = trim_hover(p)
        sim = Simulator(p, stand="free", seed=seed)
        sim.reset(state=trim.state)
        sim.set_commands(trim.commands)
        sim.armed = True
        n = int(round(duration_s / sim.dt_s))
        acc, gyr = np.empty((n, 3)), np.empty((n, 3))
        for k in range(n):
            r = sim.measure_imu()
            acc[k], gyr[k] = r.accel_B_m_s2, r.omega_B_rad_s
            sim.step(sim.dt_s)
        out[case] = {"accel_B_m_s2": acc, "omega_B_rad_s": gyr}
        out["t_s"] = np.arange(n) * sim.dt_s
    out["rotor_hz"] = derived(base)["Omega_rad_s"] / (2 * math.pi)
    out["parameters"] = base.with_values({"effects.vibration.enabled": True}).effect_parameters("vibration")
    return out


def amplitude_spectrum(t_s, values):
    """One-sided amplitude spectrum (a sine of amplitude A reads A at its frequency; Hann window)."""
    v = np.asarray(values, float) - np.mean(values)
    w = np.hanning(v.size)
    spec = np.abs(np.fft.rfft(v * w)) * 2 / np.sum(w)
    return np.fft.rfftfreq(v.size, t_s[1] - t_s[0]), spec


def _on_off(ax, t, off, on, ylabel):
    ax.plot(t, off, color="0.35", lw=1, label="effect off")
    ax.plot(t, on, color="tab:red", lw=1, label="effect on")
    ax.set_ylabel(ylabel, fontsize=9)


def _effect_panels(effect: str, d: dict):
    """``[(ylabel, off series, on series)]`` of the channels where ``effect`` shows."""
    off, on = d["off"], d["on"]
    deg = 180 / math.pi
    if effect == "rotor_speed":
        return [("rotor speed [rpm]", off["rotor_rpm"], on["rotor_rpm"]),
                ("height [m]", -off["pos_I_m"][:, 2], -on["pos_I_m"][:, 2]),
                ("yaw [deg]", off["euler_rad"][:, 2] * deg, on["euler_rad"][:, 2] * deg)]
    if effect == "wind":
        return [("north [m]", off["pos_I_m"][:, 0], on["pos_I_m"][:, 0]),
                ("east [m]", off["pos_I_m"][:, 1], on["pos_I_m"][:, 1]),
                ("pitch [deg]", off["euler_rad"][:, 1] * deg, on["euler_rad"][:, 1] * deg)]
    if effect == "servo_dynamics":
        return [("roll servo [mm]", off["servo_pos"][:, 0] * 1e3, on["servo_pos"][:, 0] * 1e3),
                ("roll rate [deg/s]", off["omega_B_rad_s"][:, 0] * deg, on["omega_B_rad_s"][:, 0] * deg),
                ("collective servo [deg]", off["servo_pos"][:, 2], on["servo_pos"][:, 2])]
    if effect == "sensor_bias":
        def err(case, key_meas, key_true, j, scale):   # tracker minus truth, 1 s moving mean (the noise averages out)
            e = (case[key_meas][:, j] - case[key_true][:, j]) * scale
            return np.convolve(e, np.ones(50), mode="same") / np.convolve(np.ones_like(e), np.ones(50), mode="same")
        return [(f"{name} error [{unit}]", err(off, km, kt, j, s), err(on, km, kt, j, s))
                for name, km, kt, j, s, unit in (("roll", "meas_euler_rad", "euler_rad", 0, deg, "deg"),
                                                 ("yaw", "meas_euler_rad", "euler_rad", 2, deg, "deg"),
                                                 ("down", "meas_pos_I_m", "pos_I_m", 2, 100.0, "cm"))]
    raise HeliSitlError(f"no manoeuvre panels for effect {effect!r}")


def _parameter_text(params: dict) -> str:
    """``name = value, ...`` without the ``effects.<effect>.`` prefix."""
    return ", ".join(f"{k.rsplit('.', 1)[-1]} = {v:g}" if isinstance(v, float) else f"{k.rsplit('.', 1)[-1]} = {v}"
                     for k, v in params.items())


def effect_figure(effect: str, out_dir: str, params=None) -> str:
    plt = _plt()
    if effect == "vibration":
        d = vibration_data(params)
        fig, axs = plt.subplots(2, 2, figsize=(10, 5.5))
        show = d["t_s"] < 0.25
        for row, (key, j, label) in enumerate((("accel_B_m_s2", 2, "IMU f_z [m/s^2]"),
                                               ("omega_B_rad_s", 0, "IMU p [rad/s]"))):
            _on_off(axs[row, 0], d["t_s"][show], d["off"][key][show, j], d["on"][key][show, j], label)
            for case, color in (("off", "0.35"), ("on", "tab:red")):
                f, a = amplitude_spectrum(d["t_s"], d[case][key][:, j])
                axs[row, 1].plot(f, a, color=color, lw=1)
            for h in (1, 2):
                axs[row, 1].axvline(h * d["rotor_hz"], color="0.7", lw=0.6, ls=":")
            axs[row, 1].set_ylabel("amplitude", fontsize=9)
        axs[1, 0].set_xlabel("time [s] (200 Hz, every physics step)")
        axs[1, 1].set_xlabel(f"frequency [Hz] (dotted: 1/rev {d['rotor_hz']:.1f} Hz and 2/rev)")
        axs[0, 0].legend(fontsize=8, loc="upper right")
        title = f"effect vibration in hover: {_parameter_text(d['parameters'])}"
    else:
        d = effect_data(effect, params)
        panels = _effect_panels(effect, d)
        fig, axs = plt.subplots(len(panels), 1, sharex=True, figsize=(8, 1.9 * len(panels) + 0.8))
        for ax, (label, off, on) in zip(axs, panels, strict=True):
            _on_off(ax, d["off"]["t_s"], off, on, label)
            for key in ("roll_at_s", "heave_at_s"):
                ax.axvline(MANOEUVRE[key], color="0.8", lw=0.6, ls=":")
        axs[0].legend(fontsize=8, loc="best")
        axs[-1].set_xlabel("time [s] (take-off to 1 m; roll doublet at 7 s, collective doublet at 10 s)")
        title = f"effect {effect}: {_parameter_text(d['parameters'])}"
        if effect == "sensor_bias":
            title += " (the errors: tracker minus truth, 1 s moving mean)"
    fig.suptitle("\n".join(_wrap_text(title, 110)), fontsize=9)
    return _save(fig, out_dir, f"effect_{effect}")


def _wrap_text(text: str, width: int) -> list[str]:
    return textwrap.wrap(text, width)


# ----------------------------------------------------------------------
# The list, the runner and the subcommand
# ----------------------------------------------------------------------
#: name -> (draw(out_dir, params) -> path, what it shows). In the order they are drawn.
FIGURES = {
    "fig6_flybar": (fig6, "Fig. 6: roll-moment pulse on the roll stand, flybar on and off, with eq. (30)"),
    "fig9_flybar_tilt": (fig9, "Fig. 9: pitch doublet in the blade model, flybar-disc tilt x10 per revolution"),
    "fig12_stands": (fig12, "Fig. 12: the four stand identifications, identified model against the data"),
    "fig13_coupled": (fig13, "Fig. 13: roll and pitch stand models applied to a coupled free flight"),
    **{name: (functools.partial(six_dof_figure, name), f"Fig. {name[3:5]}: 6-DOF model with the identified "
              f"parameters against free flight {seed}") for name, seed in FREE_FLIGHT_SEEDS.items()},
    **{f"effect_{e}": (functools.partial(effect_figure, e), f"effect {e} on and off"
                       + (" (IMU in hover)" if e == "vibration" else " (standard manoeuvre)")) for e in EFFECTS},
}


def parse_only(only: str | None) -> list[str]:
    """``"a,b"`` -> the figure names, checked against :data:`FIGURES` (``None``: all of them)."""
    if not only:
        return list(FIGURES)
    names = [n.strip() for n in only.split(",") if n.strip()]
    unknown = [n for n in names if n not in FIGURES]
    if unknown or not names:
        raise HeliSitlError(f"unknown figure {', '.join(unknown) or repr(only)}; choose from {', '.join(FIGURES)}")
    return names


def make_figures(out_dir: str, names=None, params=None, progress=None) -> list[str]:
    """Draw the figures ``names`` (default all) into ``out_dir``; returns the PNG paths.

    ``progress(name, path, seconds)`` is called after each figure.
    """
    names = list(FIGURES) if names is None else list(names)
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise HeliSitlError(f"cannot create the output directory {out_dir}: {exc.strerror or exc}") from None
    if not os.access(out_dir, os.W_OK):
        raise HeliSitlError(f"the output directory {out_dir} is not writable")
    base = load_params() if params is None else params
    paths = []
    for name in names:
        t0 = time.perf_counter()
        path = FIGURES[name][0](out_dir, params=base)
        paths.append(path)
        if progress is not None:
            progress(name, path, time.perf_counter() - t0)
    return paths


def register(sub) -> None:
    """The ``figures`` subcommand."""
    listing = "\n".join(f"  {name:24s}{what}" for name, (_, what) in FIGURES.items())
    p = sub.add_parser("figures", help="regenerate the paper's figures (Figs. 6, 9, 12-16) and the effects' from "
                                       "the simulator, as PNGs",
                       description="Regenerate, from the simulator, PNGs of what Kim and Tilbury (2000) show, and "
                                   "each effect beyond the paper on and off. Seeded: two runs draw the same "
                                   "figures.",
                       epilog="figures:\n" + listing, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("outdir", metavar="OUTDIR", help="directory for the PNGs (created if missing)")
    p.add_argument("--only", metavar="NAME[,NAME...]", help="draw only these figures (names below)")
    p.add_argument("--params", metavar="FILE.toml", help="parameter file (default: the shipped Ikarus ECO)")
    p.set_defaults(func=_main)


def _main(args) -> int:
    names = parse_only(args.only)
    params = load_params(args.params) if args.params else None
    make_figures(args.outdir, names, params,
                 progress=lambda name, path, s: print(f"{name}: {path} ({s:.1f} s)", flush=True))
    return 0
