"""The vehicle's parameter table for the MAVLink parameter protocol.

Two kinds of entries, one index space (model first, in schema order, then the
vehicle's own):

- the flight model's parameters, named by ``Params.mavlink_names()``; reading
  goes to the simulator's current parameter set, writing goes through
  ``Simulator.set_param`` (which validates; a rejected value leaves the
  parameter unchanged and the reason is returned to the caller);
- the vehicle's parameters (:data:`VEHICLE_PARAMS`): the external disturbance
  wrench, the RC override timeout, the allowed GCS, the failsafe, and the flight modes
  heights and speeds (take-off, land, RTL).

Every value travels as MAV_PARAM_TYPE_REAL32. Booleans are 0/1, integers are
sent as floats (exact up to 2**24), a choice is its index in the list of its
spec (e.g. ``FX_FLYBAR_MODEL``: 0 first_harmonic, 1 quasi_steady).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from sitl.errors import ParamError


@dataclass
class VehicleParam:
    """A parameter of the vehicle itself (not of the flight model)."""

    name: str
    default: float
    lo: float
    hi: float
    doc: str
    integer: bool = False


#: The vehicle's own parameters. Units are in the docs (names are limited to 16 chars).
VEHICLE_PARAMS: tuple[VehicleParam, ...] = (
    VehicleParam("SIM_DIST_MX", 0.0, -50.0, 50.0, "external roll moment about x_B, N m (held until changed)"),
    VehicleParam("SIM_DIST_MY", 0.0, -50.0, 50.0, "external pitch moment about y_B, N m"),
    VehicleParam("SIM_DIST_MZ", 0.0, -50.0, 50.0, "external yaw moment about z_B, N m"),
    VehicleParam("SIM_DIST_FX", 0.0, -200.0, 200.0, "external force along x_B (forward), N"),
    VehicleParam("SIM_DIST_FY", 0.0, -200.0, 200.0, "external force along y_B (right), N"),
    VehicleParam("SIM_DIST_FZ", 0.0, -200.0, 200.0, "external force along z_B (down), N"),
    VehicleParam("RC_OVERRIDE_TIME", 3.0, -1.0, 120.0,
                 "RC override / MANUAL_CONTROL timeout, s of simulation time; -1 never times out"),
    VehicleParam("SYSID_MYGCS", 0.0, 0.0, 255.0,
                 "only this system id may send RC_CHANNELS_OVERRIDE / MANUAL_CONTROL; 0 = any", integer=True),
    VehicleParam("FS_COLLECTIVE", 0.0, 0.0, 1.0,
                 "collective stick (0..1) after the override timeout with FS_ACTION 0; cyclic and pedals centre"),
    VehicleParam("FS_ACTION", 1.0, 0.0, 1.0,
                 "RC override timeout in a stick mode: 1 = LAND (descend at LAND_SPEED, disarm on touchdown), "
                 "0 = sticks centred and collective FS_COLLECTIVE (the old failsafe)", integer=True),
    VehicleParam("MIS_TAKEOFF_ALT", 2.0, 0.3, 100.0, "take-off height when NAV_TAKEOFF gives none, m above home"),
    VehicleParam("TKO_SPEED", 0.5, 0.1, 2.0, "climb rate of a take-off, m/s"),
    VehicleParam("LAND_SPEED", 0.5, 0.1, 2.0, "descent rate of LAND, m/s (not ArduPilot's cm/s)"),
    VehicleParam("RTL_ALT", 3.0, 0.5, 100.0, "RTL climbs to at least this height before flying home, m"),
    VehicleParam("BATT_CAPACITY", 3000.0, 0.0, 100000.0,
                 "flight pack capacity, mAh (8 NiMH cells, mavlink_bridge.battery); setting it puts in a full "
                 "pack; 0 = no battery (SYS_STATUS says unknown, no BATTERY_STATUS)"),
)


class ParamTable:
    """Index, read and write the vehicle's parameters.

    Parameters
    ----------
    sim : sitl.simulator.Simulator
        Owner of the model parameters (``sim.params``, ``sim.set_param``).
    on_vehicle_change : callable(name, value)
        Called after a vehicle parameter changed.
    """

    def __init__(self, sim, on_vehicle_change: Callable[[str, float], None]):
        from sitl.params import SPECS

        self._sim = sim
        self._specs = SPECS
        self._on_change = on_vehicle_change
        self.model_names: dict[str, str] = dict(sim.params.mavlink_names())
        self.vehicle: dict[str, VehicleParam] = {p.name: p for p in VEHICLE_PARAMS}
        self.values: dict[str, float] = {p.name: float(p.default) for p in VEHICLE_PARAMS}
        clash = set(self.model_names) & set(self.vehicle)
        if clash:  # pragma: no cover - schema change
            raise RuntimeError(f"parameter names used twice: {sorted(clash)}")
        self.names: list[str] = list(self.model_names) + [p.name for p in VEHICLE_PARAMS]
        self.index: dict[str, int] = {n: i for i, n in enumerate(self.names)}
        too_long = [n for n in self.names if len(n) > 16]
        if too_long:  # pragma: no cover
            raise RuntimeError(f"MAVLink parameter names longer than 16 characters: {too_long}")

    def __len__(self) -> int:
        return len(self.names)

    def read_only(self, name: str) -> bool:
        """True for a parameter no PARAM_SET may change while the vehicle runs (the physics step ``SIM_DT_*``:
        :meth:`sitl.simulator.Simulator.set_param` refuses ``sim.dt*``)."""
        return self.model_names.get(name, "").startswith("sim.dt")

    def get(self, name: str) -> float:
        """Current value of ``name`` as the float sent in PARAM_VALUE."""
        if name in self.vehicle:
            return self.values[name]
        dotted = self.model_names[name]
        value = self._sim.params.get(dotted)
        kind = self._specs[dotted].kind
        if kind.startswith("choice:"):
            return float(kind[len("choice:"):].split("|").index(value))
        return float(value)

    def set(self, name: str, value: float) -> str | None:
        """Set ``name``; return None on success or the reason it was rejected."""
        if name not in self.index:
            return f"unknown parameter {name}"
        if not math.isfinite(value):
            return f"{name}: {value} is not a finite number"
        if name in self.vehicle:
            spec = self.vehicle[name]
            if not spec.lo <= value <= spec.hi:
                return f"{name}: {value:g} outside {spec.lo:g}..{spec.hi:g}"
            if spec.integer:
                if value != round(value):
                    return f"{name}: {value:g} is not an integer"
                value = float(round(value))
            if name == "RC_OVERRIDE_TIME" and value != -1.0 and value <= 0.0:
                return f"{name}: {value:g} must be -1 (never) or > 0 s"
            self.values[name] = float(value)
            self._on_change(name, float(value))
            return None
        dotted = self.model_names[name]
        kind = self._specs[dotted].kind
        if kind == "bool":
            if value not in (0.0, 1.0):
                return f"{name}: {value:g} must be 0 or 1"
            new = bool(value)
        elif kind == "int":
            if value != round(value):
                return f"{name}: {value:g} is not an integer"
            new = int(round(value))
        elif kind.startswith("choice:"):
            choices = kind[len("choice:"):].split("|")
            if value != round(value) or not 0 <= value < len(choices):
                return f"{name}: {value:g} must be an index 0..{len(choices) - 1} ({', '.join(choices)})"
            new = choices[int(round(value))]
        else:
            new = float(value)
        try:
            self._sim.set_param(dotted, new)
        except ParamError as exc:
            # the value came as float32: show it as %.6g, not as float32 noise (-0.136999994516...)
            text = str(exc)
            if isinstance(new, float):
                text = text.replace(repr(new), f"{new:.6g}")
            return f"{name}: {text}"
        return None
