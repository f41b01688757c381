"""Stand experiments: tlogs made by the real vehicle (mavlink_bridge.vehicle.Vehicle around sitl's Simulator).

Used by the benchmarks and the tests as "data the tool did not make": the
identification only ever sees the tlog.

A "pilot" flies the stand: a deterministic multisine (scenarios.maneuvers) on the
stick of the axis, plus a weak proportional-derivative correction on the *true*
attitude (the pilot watches the helicopter, not the tracker), on top of the hover
trim sticks. Every 20 ms frame the pilot's RC_CHANNELS_OVERRIDE is fed to the
vehicle as received bytes (so it is logged as a received packet), then the vehicle
advances 20 ms and streams ATTITUDE / LOCAL_POSITION_NED with the paper's tracker
noise. The tlog is written to ``path``.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from sitl.sensors import FRAME_S

DT = FRAME_S
GCS_SYSID, GCS_COMPID = 255, 190


class _Link:
    name = "test-gcs"

    def __init__(self):
        self.mav = mavlink2.MAVLink(None, 1, 1)

    def send_msg(self, msg):  # the vehicle's replies are not needed
        pass


def quasi_steady(params):
    """The structure the paper's identification assumes: the quasi-steady flybar (eq. 27-30)."""
    return params.with_values({"effects.flybar.model": "quasi_steady"})


#: Per axis: multisine peak (normalised stick), band (Hz), PD gains on truth (stick per rad, per rad/s).
PILOT = {
    "roll": dict(amp=0.8, band=(0.1, 2.5), kp=0.15, kd=0.0),
    "pitch": dict(amp=0.8, band=(0.1, 2.5), kp=0.15, kd=0.0),
    "yaw": dict(amp=0.9, band=(0.1, 3.0), kp=0.15, kd=0.0, kind="binary", dwell_s=0.1),
    # heave: the static gain (~3 m/deg) is ~400 times the gain at the compliance mode (12 Hz), so the
    # pilot puts a small input at low frequency and a large one in 2-15 Hz (two multisines). The low band's
    # 0.002 keeps the height within ~13 mm RMS of its mean: the ground-effect stiffness K2 ~ 1/h^3 changes
    # ~0.5 % per mm at the 0.664 m hub height, and at 0.005 (30 mm RMS) the linear fit's K2 moved with the
    # realised trajectory by 2-3 times its noise std (docs/identification.md, "Calibrated standard deviations")
    "heave": dict(amp=0.002, band=(0.1, 1.0), kp=0.0, kd=0.0, amp_hi=0.04, band_hi=(2.0, 15.0)),
}


def fly_stand(path, params, axis, duration_s=40.0, seed=0, fidelity="averaged", pilot=None):
    """Fly ``axis`` on its stand for ``duration_s`` (after 0.5 s at trim); write the tlog to ``path``.

    ``seed`` sets the tracker noise and the multisine phases; ``pilot``
    overrides entries of :data:`PILOT`. Returns the parameter set flown.
    """
    from mavlink_bridge.vehicle import Vehicle
    from scenarios.maneuvers import design_multisine, multisine
    from sitl import layout as L
    from sitl.sticks import sticks_to_pwm
    from sitl.trim import trim_hover  # start-up time: numba, scipy

    stand = axis
    veh = Vehicle(params, fidelity=fidelity, stand=stand, seed=seed, tlog=str(path))
    trim = trim_hover(params, stand=stand)
    base = dict(trim.sticks)
    rng = np.random.default_rng(1000 + seed)
    cfg = dict(PILOT[axis], **(pilot or {}))
    # few crest-factor trials: the design's cost grows with lines x grid x trials
    design = design_multisine(duration_s, rng, f_min_hz=cfg["band"][0], f_max_hz=cfg["band"][1], n_trials=2)
    n = int(round(duration_s / DT))
    t = np.arange(n) * DT
    ms = multisine(t, cfg["amp"], design)
    if cfg.get("kind") == "binary":
        # a pilot's bang-bang stick (random binary, minimum dwell): the most input power for a given
        # stick throw (crest factor 1 against ~1.8 for the multisine), spectrum flat to ~1/(2 dwell)
        dwell = int(round(cfg["dwell_s"] / DT))
        n_sw = -(-n // dwell)
        levels = np.where(rng.random(n_sw) < 0.5, -1.0, 1.0)
        ms = cfg["amp"] * np.repeat(levels, dwell)[:n]
    if cfg.get("amp_hi"):
        step = max(1, int(duration_s / 40))  # about 500 lines whatever the duration
        hi = design_multisine(duration_s, rng, f_min_hz=cfg["band_hi"][0], f_max_hz=cfg["band_hi"][1],
                              n_trials=2, line_step=step)
        ms = ms + multisine(t, cfg["amp_hi"], hi)
    link = _Link()
    gcs = mavlink2.MAVLink(None, GCS_SYSID, GCS_COMPID)

    def send(msg):
        veh.receive(link, msg.pack(gcs))

    stick_key = {"roll": "roll", "pitch": "pitch", "yaw": "yaw", "heave": "collective"}[axis]
    out_index = {"roll": L.X_EUL, "pitch": L.X_EUL + 1, "yaw": L.X_EUL + 2, "heave": L.X_POS + 2}.get(axis)
    rate_index = {"roll": L.X_OMG, "pitch": L.X_OMG + 1, "yaw": L.X_OMG + 2, "heave": L.X_VEL + 2}.get(axis)
    x_trim = trim.state.copy()

    def pwm_msg(sticks):
        pwm = sticks_to_pwm(sticks, params)
        chans = [int(round(pwm.get(c, 1500))) for c in range(1, 9)]
        return mavlink2.MAVLink_rc_channels_override_message(1, 1, *chans)

    send(pwm_msg(base))
    send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    veh.sim.reset(state=trim.state)  # start in the trimmed hover on the stand (the record starts there)
    veh.sim.armed = True
    send(pwm_msg(dict(base, collective=base["collective"] + 1e-3)))  # re-apply the trim sticks after reset
    send(pwm_msg(base))
    veh.advance_to(int(0.5e6))  # settle at trim
    t0_us = veh.time_us
    for k in range(n):
        sticks = dict(base)
        x = veh.sim.state
        fb = 0.0
        if out_index is not None:
            sign = -1.0 if axis == "heave" else 1.0  # heave: stick up for height (-z) below trim
            fb = -sign * (cfg["kp"] * (x[out_index] - x_trim[out_index]) + cfg["kd"] * x[rate_index])
        sticks[stick_key] = base[stick_key] + ms[k] + fb
        send(pwm_msg(sticks))
        veh.advance_to(t0_us + int(round((k + 1) * DT * 1e6)))
    veh.tlog.close()
    return params


def fly_coupled(path, params, duration_s=40.0, seed=0, amp=0.3, band=(0.1, 2.0), hover_s=8.0):
    """The coupled experiment of Table 1: free flight, both cyclic inputs excited at once.

    The virtual pilot (:class:`scenarios.pilot.VirtualPilot`, flying from the noisy
    tracker readings) takes off to 1 m and hovers for ``hover_s``; then independent
    multisines are added to its roll and pitch sticks for ``duration_s``. Returns
    ``(params, t_excitation_start_s, t_end_s)`` in vehicle time (time_boot_ms / 1000).
    """
    from mavlink_bridge.vehicle import Vehicle
    from scenarios import pilot as pl
    from scenarios.maneuvers import design_multisine, multisine
    from sitl.sticks import sticks_to_pwm

    veh = Vehicle(params, stand="free", seed=seed, tlog=str(path))
    link = _Link()
    gcs = mavlink2.MAVLink(None, GCS_SYSID, GCS_COMPID)

    def send(msg):
        veh.receive(link, msg.pack(gcs))

    def pwm_msg(sticks):
        pwm = sticks_to_pwm(sticks, params)
        return mavlink2.MAVLink_rc_channels_override_message(1, 1, *[int(round(pwm.get(c, 1500))) for c in range(1, 9)])

    pilot = pl.VirtualPilot(pl.design(pl.hover_model(params)))
    rng = np.random.default_rng(2000 + seed)
    ex_r = design_multisine(duration_s, rng, f_min_hz=band[0], f_max_hz=band[1], n_trials=2)
    ex_p = design_multisine(duration_s, rng, f_min_hz=band[0], f_max_hz=band[1], n_trials=2)
    send(pwm_msg({"roll": 0.0, "pitch": 0.0, "collective": 0.0, "yaw": 0.0}))
    send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    n = int(round((0.5 + hover_s + duration_s) / DT))
    t_ex = None
    for k in range(n):
        tel = veh.telemetry()
        t = tel.time_s
        if k == int(round(0.5 / DT)):
            pilot.takeoff(1.0)
        if k * DT >= 0.5 + hover_s:
            if t_ex is None:
                t_ex = t
            te = t - t_ex
            pilot.set_offsets({"roll": float(multisine(te, amp, ex_r)), "pitch": float(multisine(te, amp, ex_p))})
        sticks = pilot.step(t, tel.measurement.pos_I_m, tel.measurement.euler_rad)
        send(pwm_msg(sticks))
        veh.advance_to(int(round((k + 1) * DT * 1e6)))
    veh.tlog.close()
    return params, t_ex, veh.time_s
