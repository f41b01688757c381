"""``heli-sitl simulate``: the same vehicle, headless, as fast as the machine allows.

No sockets and no wall clock: a virtual ground station (system 255,
component 190, MAVProxy's ids) arms the vehicle at t = 0 and sends one
RC_CHANNELS_OVERRIDE per 50 Hz frame with the PWM of the input file (and of
the optional ``input_provider``). Those packets go through the vehicle's own
receive path and into the tlog, exactly as a live ground station's would, so
the tlog of ``simulate`` has the same form as a live run's and the
identification tools read both alike.

Input file (CSV)
----------------
A header line, then one row per change::

    time_s,ch1,ch2,ch3,ch4
    0.0,1500,1500,1000,1500
    2.0,1500,1500,1420,1500

- ``time_s`` (s, non-decreasing); columns ``ch1`` .. ``ch18`` (us). A row
  applies from its time until the next row (zero-order hold), sampled at the
  start of each 50 Hz frame. An empty cell releases that channel (the vehicle
  falls back to its failsafe value for it, as for an override value of 0).
- optional ``armed`` column (0/1): disarm / arm at that row.
- Lines starting with ``#`` are comments.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.modes import BY_NAME
from mavlink_bridge.tlog import TlogWriter
from mavlink_bridge.vehicle import DEFAULT_HOME, UINT16_MAX, Telemetry, Vehicle
from sitl.errors import HeliSitlError
from sitl.sensors import FRAME_S

#: Frame period of the virtual ground station, us (50 Hz).
FRAME_US = int(round(FRAME_S * 1e6))
#: Longest run (s of simulation time): 24 h.
MAX_DURATION_S = 86_400.0
#: System / component ids of the virtual ground station.
GCS_SYSID, GCS_COMPID = 255, 190


class InputFileError(HeliSitlError):
    """The inputs CSV is malformed; the message names the line."""


@dataclass
class Inputs:
    """Piecewise-constant RC inputs: ``times_s`` (n,), ``pwm`` {channel: (n,) float, NaN = released}."""

    times_s: np.ndarray
    pwm: dict
    armed: np.ndarray | None = None

    @property
    def end_s(self) -> float:
        return float(self.times_s[-1]) if len(self.times_s) else 0.0

    def at(self, t_s: float) -> tuple[dict, bool | None]:
        i = int(np.searchsorted(self.times_s, t_s + 1e-9, side="right")) - 1
        if i < 0:
            return {}, None
        out = {}
        for ch, col in self.pwm.items():
            v = col[i]
            out[ch] = None if math.isnan(v) else float(v)
        armed = None if self.armed is None or math.isnan(self.armed[i]) else bool(self.armed[i])
        return out, armed


def load_inputs(path_or_file) -> Inputs:
    """Read an inputs CSV (see module docs)."""
    if isinstance(path_or_file, (str, os.PathLike)):
        try:
            with open(path_or_file, newline="", encoding="utf-8-sig") as f:
                text = f.read()
        except OSError as exc:
            raise InputFileError(f"cannot read inputs {os.fspath(path_or_file)!r}: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise InputFileError(f"inputs {os.fspath(path_or_file)!r} is not a text CSV (byte {exc.start}: "
                                 "not UTF-8)") from None
        where = os.fspath(path_or_file)
    else:
        text = path_or_file.read()
        where = "inputs"
    lines = [ln for ln in io.StringIO(text) if ln.strip() and not ln.lstrip().startswith("#")]
    rows = list(csv.reader(lines))
    if not rows:
        raise InputFileError(f"{where}: empty (need a header line 'time_s,ch1,...')")
    header = [h.strip().lower() for h in rows[0]]
    if not header or header[0] not in ("time_s", "time", "t"):
        raise InputFileError(f"{where}: first column must be time_s, got {rows[0][0]!r}")
    chans: dict[int, int] = {}
    armed_col = None
    for j, h in enumerate(header[1:], start=1):
        if h == "armed":
            armed_col = j
            continue
        name = h[2:] if h.startswith("ch") else h
        if not name.isdigit() or not 1 <= int(name) <= 18:
            raise InputFileError(f"{where}: column {rows[0][j]!r} is not ch1..ch18 or armed")
        chans[j] = int(name)
    times, cols, armed = [], {ch: [] for ch in chans.values()}, []
    for k, row in enumerate(rows[1:], start=2):
        if len(row) > len(header):
            raise InputFileError(f"{where}: data line {k} has {len(row)} cells, header has {len(header)}")
        row = row + [""] * (len(header) - len(row))
        try:
            t = float(row[0])
        except ValueError:
            raise InputFileError(f"{where}: data line {k}: time {row[0]!r} is not a number") from None
        if not math.isfinite(t) or t < 0 or (times and t < times[-1]):
            raise InputFileError(f"{where}: data line {k}: time {row[0]!r} must be finite, >= 0 and non-decreasing")
        times.append(t)
        for j, ch in chans.items():
            cell = row[j].strip()
            if not cell:
                cols[ch].append(math.nan)
                continue
            try:
                v = float(cell)
            except ValueError:
                raise InputFileError(f"{where}: data line {k}: ch{ch} value {cell!r} is not a number") from None
            if not math.isfinite(v) or not 0 <= v <= 65535:
                raise InputFileError(f"{where}: data line {k}: ch{ch} value {cell!r} is not a PWM in us")
            cols[ch].append(v)
        if armed_col is not None:
            cell = row[armed_col].strip()
            if cell not in ("", "0", "1"):
                raise InputFileError(f"{where}: data line {k}: armed must be 0 or 1, got {cell!r}")
            armed.append(math.nan if not cell else float(cell))
    return Inputs(np.asarray(times, float), {ch: np.asarray(v, float) for ch, v in cols.items()},
                  np.asarray(armed, float) if armed_col is not None else None)


def simulate(params=None, inputs=None, *, tlog=None, fidelity: str = "averaged", stand: str = "free",
             seed: int = 0, duration_s: float | None = None, home=DEFAULT_HOME, rates_hz: dict | None = None,
             input_provider: Callable[[Telemetry], dict | None] | None = None, arm: bool = True,
             protect=(), mode: str | None = None) -> dict:
    """Fly the vehicle headless and write its tlog.

    Parameters
    ----------
    params : sitl.params.Params, path or None
        Model parameters.
    inputs : Inputs, path or None
        RC inputs (see module docs); None flies with the failsafe sticks only
        (or whatever ``input_provider`` returns).
    tlog : path, file object, TlogWriter or None
        Where the log goes (None: no log).
    duration_s : float, optional
        Simulated time; default: the last input time plus one frame (at least 1 s
        without inputs).
    input_provider : callable(Telemetry) -> {channel: us} or None, optional
        Called at the start of every 50 Hz frame with what the vehicle measures
        and the true state; the PWM it returns overrides the file's channels for
        that frame. This is the hook for manoeuvres and virtual pilots.
    arm : bool
        Arm at t = 0 (with a COMMAND_LONG from the virtual ground station).
    mode : str, optional
        Flight mode to select at t = 0, after arming (a name of :data:`mavlink_bridge.modes.BY_NAME`, e.g.
        ``"ALT_HOLD"``: the onboard stabiliser flies and the sticks command it); default MANUAL.
    protect : iterable of paths
        Further input files the tlog must not overwrite (the params and inputs
        paths given here are always protected).

    Returns
    -------
    dict
        ``sim_time_s``, ``wall_s``, ``frames``, ``speed_x`` (sim / wall), ``counters``.
    """
    inputs_path = inputs if isinstance(inputs, (str, os.PathLike)) else None
    params_path = params if isinstance(params, (str, os.PathLike)) else None
    if inputs is not None and not isinstance(inputs, Inputs):
        inputs = load_inputs(inputs)
    if duration_s is None:
        duration_s = (inputs.end_s + FRAME_US * 1e-6) if inputs is not None and len(inputs.times_s) else 1.0
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise HeliSitlError(f"duration must be positive, got {duration_s}")
    if duration_s > MAX_DURATION_S:
        raise HeliSitlError(f"duration {duration_s:g} s is more than the {MAX_DURATION_S:g} s (24 h) of "
                            "simulation time one run may cover")
    writer = None
    if tlog is not None:
        writer = tlog if isinstance(tlog, TlogWriter) else TlogWriter(
            tlog, flush_interval_s=1.0, protect=(inputs_path, params_path, *(protect or ())))
    if mode is not None and mode not in BY_NAME:
        raise HeliSitlError(f"unknown flight mode {mode!r}; one of {', '.join(BY_NAME)}")
    vehicle = Vehicle(params, fidelity=fidelity, stand=stand, seed=seed, home=home, tlog=writer,
                      rates_hz=rates_hz)
    gcs = mavlink2.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    t_start = time.perf_counter()
    end_us = int(round(duration_s * 1e6))
    frames = 0
    try:
        if arm:
            inject(vehicle, gcs, mavlink2.MAVLink_command_long_message(
                vehicle.sysid, vehicle.compid, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        if mode is not None:
            inject(vehicle, gcs, mavlink2.MAVLink_command_long_message(
                vehicle.sysid, vehicle.compid, mavlink2.MAV_CMD_DO_SET_MODE, 0,
                mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, BY_NAME[mode].custom_mode, 0, 0, 0, 0, 0))
        last_armed = None
        while vehicle.time_us < end_us:
            t_s = vehicle.time_s
            pwm: dict = {}
            armed = None
            if inputs is not None:
                pwm, armed = inputs.at(t_s)
            if input_provider is not None:
                extra = input_provider(vehicle.telemetry())
                if extra:
                    pwm.update(extra)
            if armed is not None and armed != last_armed and armed != vehicle.sim.armed:
                inject(vehicle, gcs, mavlink2.MAVLink_command_long_message(
                    vehicle.sysid, vehicle.compid, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                    1 if armed else 0, 0, 0, 0, 0, 0, 0))
            last_armed = armed
            if pwm or inputs is not None:
                chans = [UINT16_MAX] * 8 + [0] * 10
                for ch, us in pwm.items():
                    if not 1 <= int(ch) <= 18:
                        raise HeliSitlError(f"input channel {ch} is not 1..18")
                    if us is None:
                        chans[int(ch) - 1] = 0 if int(ch) <= 8 else UINT16_MAX - 1
                    else:
                        chans[int(ch) - 1] = int(round(min(max(float(us), 0.0), 65533.0)))
                inject(vehicle, gcs, mavlink2.MAVLink_rc_channels_override_message(
                    vehicle.sysid, vehicle.compid, *chans))
            vehicle.advance_to(min(vehicle.time_us + FRAME_US, end_us))
            frames += 1
    finally:
        vehicle.close()
    wall = time.perf_counter() - t_start
    return {"sim_time_s": vehicle.time_s, "wall_s": wall, "frames": frames,
            "speed_x": vehicle.time_s / wall if wall > 0 else math.inf, "counters": dict(vehicle.counters)}


def inject(vehicle: Vehicle, gcs, msg) -> None:
    """Hand ``msg`` to the vehicle as if it had arrived from the virtual ground station."""
    buf = msg.pack(gcs)
    gcs.seq = (gcs.seq + 1) & 0xFF
    vehicle.counters["rx_packets"] += 1
    vehicle._log(buf)
    vehicle.handle(msg, None)
