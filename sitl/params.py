"""Model parameters: one TOML file, validated against a schema kept in code.

Every leaf of the file is a table ``{ value = ..., source = "..." }``; its key
carries the unit (``I_xx_kg_m2``) and ``source`` says where the number comes from
(the paper's table, derived by a formula, or assumed, with why). The schema below
fixes which keys exist, their type and their physical range; loading a file that
disagrees fails with a :class:`~sitl.errors.ParamError` naming the key.

Derived quantities (``P1``, ``P3``, the thrust constant of eq. 20, ...) are computed
from the loaded values by :func:`derived`, never frozen at import time.
"""

from __future__ import annotations

import copy
import functools
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from sitl import layout
from sitl.errors import ParamError

DEFAULT_FILE = "ikarus_eco.toml"


@dataclass(frozen=True)
class Spec:
    """One parameter: dotted name, kind, allowed range, MAVLink name, meaning."""

    name: str
    kind: str  # "float", "int", "bool" or "choice:a|b|c"
    lo: float | None
    hi: float | None
    mav: str
    doc: str


def _s(name, kind, lo, hi, mav, doc):
    return Spec(name, kind, lo, hi, mav, doc)


INF = math.inf
SCHEMA: tuple[Spec, ...] = (
    _s("body.mass_kg", "float", 0.05, 50, "MASS", "helicopter mass m"),
    _s("body.g_m_s2", "float", 0, 20, "GRAVITY", "gravitational acceleration g"),
    _s("body.rho_kg_m3", "float", 0.3, 2.0, "AIR_DENSITY", "air density rho"),
    _s("body.I_xx_kg_m2", "float", 1e-5, 100, "IXX", "roll inertia I_xx"),
    _s("body.I_yy_kg_m2", "float", 1e-5, 100, "IYY", "pitch inertia I_yy"),
    _s("body.I_zz_kg_m2", "float", 1e-5, 100, "IZZ", "yaw inertia I_zz"),
    _s("rotor.n_blades", "int", 2, 2, "ROT_BLADES", "number of main blades n (the hub model is two-bladed)"),
    _s("rotor.lift_slope_a_per_rad", "float", 1, 7, "ROT_LIFT_SLOPE", "lift curve slope a"),
    _s("rotor.tip_loss_B", "float", 0.8, 1.0, "ROT_TIP_LOSS", "tip loss factor B"),
    _s("rotor.chord_c_m", "float", 0.005, 0.5, "ROT_CHORD", "main blade chord c"),
    _s("rotor.radius_R_m", "float", 0.1, 5, "ROT_RADIUS", "rotor radius R"),
    _s("rotor.speed_rpm", "float", 100, 5000, "ROT_RPM", "rotor speed Omega"),
    _s("rotor.hub_height_h_r_m", "float", 0, 2, "ROT_HUB_HEIGHT", "rotor hub above the CG, h_r"),
    _s("flybar.chord_c2_m", "float", 0.005, 0.2, "FB_CHORD", "flybar paddle chord c_2"),
    _s("flybar.inertia_I_f_kg_m2", "float", 1e-6, 1, "FB_INERTIA", "flybar flapping inertia I_f"),
    _s("flybar.R1_inner_m", "float", 0.01, 2, "FB_R1", "paddle inner radius R_1"),
    _s("flybar.R2_tip_m", "float", 0.01, 2, "FB_R2", "paddle tip radius R_2"),
    _s("flybar.alpha1", "float", 0, 10, "FB_ALPHA1", "Hiller input correction alpha_1 (eq. 15)"),
    _s("flybar.alpha2", "float", 0.01, 10, "FB_ALPHA2", "flybar aerodynamic damping correction alpha_2 (eq. 15)"),
    *(_s(f"hub.L{i}_m", "float", 1e-4, 0.5, f"HUB_L{i}", f"hub linkage length L_{i}") for i in range(1, 10)),
    _s("hub.alpha3", "float", 0.01, 10, "HUB_ALPHA3", "cyclic linkage correction alpha_3"),
    _s("hub.alpha4", "float", 0, 10, "HUB_ALPHA4", "main-blade aerodynamic damping correction alpha_4"),
    _s("tail.arm_L_T_m", "float", 0.05, 5, "TAIL_ARM", "tail rotor arm L_T"),
    _s("tail.M_dpsi_Nm_per_deg", "float", 1e-4, 10, "TAIL_MDPSI", "tail moment per degree of tail pitch"),
    _s("inflow.descent_correction_kappa", "float", 0, 2, "INFLOW_KAPPA", "correction on the descent ratio in eq. (8)"),
    _s("effects.flybar.enabled", "bool", None, None, "FX_FLYBAR", "flybar on"),
    _s("effects.flybar.model", "choice:first_harmonic|quasi_steady", None, None, "FX_FLYBAR_MODEL",
       "averaged-fidelity flybar: 0 first_harmonic, 1 quasi_steady"),
    _s("effects.collective_compliance.enabled", "bool", None, None, "FX_COMPLIANCE", "collective compliance on"),
    _s("effects.collective_compliance.K5_per_s", "float", 0.1, 1000, "CC_K5", "compliance damping K_5 (eq. 19)"),
    _s("effects.collective_compliance.K6_per_s2", "float", 1, 1e6, "CC_K6", "compliance stiffness K_6 (eq. 19)"),
    _s("effects.collective_compliance.static_gain", "float", 0.1, 20, "CC_GAIN", "K_4 / K_6"),
    _s("effects.ground_effect.enabled", "bool", None, None, "FX_GROUND_EFF", "ground effect on"),
    _s("effects.ground_effect.strength", "float", 0, 3, "GE_STRENGTH", "k in T/T_oge = 1/(1 - k (R/4h)^2)"),
    _s("effects.tail_gyro.enabled", "bool", None, None, "FX_TAIL_GYRO", "electronic tail gyro on"),
    _s("effects.tail_gyro.K_g_Nms_per_rad", "float", 0, 20, "GYRO_KG", "gyro gain K_g (eq. 25)"),
    _s("effects.motor_torque.enabled", "bool", None, None, "FX_MOTOR_TORQ", "motor reaction torque on"),
    _s("effects.motor_torque.K_m_Nm_per_deg", "float", 0, 10, "MOTOR_KM", "motor torque gain K_m (eq. 23)"),
    _s("effects.hinge_offset.enabled", "bool", None, None, "FX_HINGE_OFF", "rotor offset moment T l_r on"),
    _s("effects.hinge_offset.l_r_m", "float", -0.5, 0.5, "HINGE_LR", "longitudinal rotor offset l_r (eq. 4)"),
    _s("effects.fuselage_drag.enabled", "bool", None, None, "FX_DRAG", "fuselage drag on"),
    _s("effects.fuselage_drag.CdA_x_m2", "float", 0, 5, "DRAG_CDA_X", "drag area along x_B"),
    _s("effects.fuselage_drag.CdA_y_m2", "float", 0, 5, "DRAG_CDA_Y", "drag area along y_B"),
    _s("effects.fuselage_drag.CdA_z_m2", "float", 0, 5, "DRAG_CDA_Z", "drag area along z_B"),
    _s("effects.tail_side_force.enabled", "bool", None, None, "FX_TAIL_SIDE", "tail rotor side force on"),
    _s("effects.servo_delay.enabled", "bool", None, None, "FX_SERVO", "servo lag on"),
    _s("effects.servo_delay.tau_s", "float", 1e-3, 1, "SERVO_TAU", "servo first-order time constant"),
    _s("effects.servo_delay.axes", "choice:all|cyclic|collective|tail", None, None, "SERVO_AXES",
       "servos the lag acts on: all four, the two cyclic, the collective or the tail"),
    _s("effects.rotor_speed.enabled", "bool", None, None, "FX_ROTOR_SPEED", "rotor speed a state under a governor"),
    _s("effects.rotor_speed.inertia_I_R_kg_m2", "float", 1e-4, 1, "RS_INERTIA",
       "rotor and drivetrain inertia about the shaft I_R"),
    _s("effects.rotor_speed.setpoint_rpm", "float", 100, 5000, "RS_SET_RPM", "governor set speed Omega_set"),
    _s("effects.rotor_speed.governor_gain_Nm_s_per_rad", "float", 1e-3, 100, "RS_GOV_GAIN",
       "proportional governor gain K_gov (motor torque per rad/s of speed error)"),
    _s("effects.rotor_speed.governor_tau_s", "float", 1e-3, 2, "RS_GOV_TAU", "motor torque response time constant"),
    _s("effects.rotor_speed.torque_max_Nm", "float", 0.01, 50, "RS_TORQUE_MAX", "motor torque limit Q_max"),
    _s("effects.wind.enabled", "bool", None, None, "FX_WIND", "steady wind and Dryden turbulence on"),
    _s("effects.wind.north_m_s", "float", -30, 30, "WIND_N", "steady wind velocity, north (NED, air moving to)"),
    _s("effects.wind.east_m_s", "float", -30, 30, "WIND_E", "steady wind velocity, east"),
    _s("effects.wind.down_m_s", "float", -10, 10, "WIND_D", "steady wind velocity, down"),
    _s("effects.wind.sigma_u_m_s", "float", 0, 10, "WIND_SIG_U", "Dryden longitudinal gust intensity sigma_u"),
    _s("effects.wind.sigma_v_m_s", "float", 0, 10, "WIND_SIG_V", "Dryden lateral gust intensity sigma_v"),
    _s("effects.wind.sigma_w_m_s", "float", 0, 10, "WIND_SIG_W", "Dryden vertical gust intensity sigma_w"),
    _s("effects.wind.length_u_m", "float", 0.1, 2000, "WIND_L_U", "Dryden longitudinal length scale L_u"),
    _s("effects.wind.length_v_m", "float", 0.1, 2000, "WIND_L_V", "Dryden lateral length scale L_v"),
    _s("effects.wind.length_w_m", "float", 0.1, 2000, "WIND_L_W", "Dryden vertical length scale L_w"),
    _s("effects.wind.convection_speed_m_s", "float", 0.1, 50, "WIND_SPEED_V",
       "speed V at which the frozen turbulence passes the helicopter (Dryden forms)"),
    _s("effects.servo_dynamics.enabled", "bool", None, None, "FX_SERVO_DYN", "servo rate limits and bandwidth on"),
    _s("effects.servo_dynamics.cyclic_rate_max_m_s", "float", 1e-4, 10, "SD_CYC_RATE",
       "cyclic servo rate limit, m/s of swashplate displacement"),
    _s("effects.servo_dynamics.collective_rate_max_deg_s", "float", 0.1, 5000, "SD_COL_RATE",
       "collective servo rate limit, deg/s of blade pitch"),
    _s("effects.servo_dynamics.tail_rate_max_deg_s", "float", 0.1, 5000, "SD_TAIL_RATE",
       "tail servo rate limit, deg/s of tail pitch"),
    _s("effects.servo_dynamics.cyclic_bandwidth_hz", "float", 0.1, 50, "SD_CYC_BW", "cyclic servo -3 dB bandwidth"),
    _s("effects.servo_dynamics.collective_bandwidth_hz", "float", 0.1, 50, "SD_COL_BW",
       "collective servo -3 dB bandwidth"),
    _s("effects.servo_dynamics.tail_bandwidth_hz", "float", 0.1, 50, "SD_TAIL_BW", "tail servo -3 dB bandwidth"),
    _s("effects.servo_dynamics.damping_ratio", "float", 0.1, 2, "SD_DAMPING", "servo 2nd-order damping ratio zeta"),
    _s("effects.sensor_bias.enabled", "bool", None, None, "FX_SENSOR_BIAS",
       "tracker attitude bias and position offset on"),
    _s("effects.sensor_bias.roll_bias_deg", "float", -30, 30, "SB_ROLL", "tracker roll bias"),
    _s("effects.sensor_bias.pitch_bias_deg", "float", -30, 30, "SB_PITCH", "tracker pitch bias"),
    _s("effects.sensor_bias.yaw_bias_deg", "float", -180, 180, "SB_YAW", "tracker yaw bias"),
    _s("effects.sensor_bias.offset_north_m", "float", -10, 10, "SB_POS_N", "tracker position offset, north"),
    _s("effects.sensor_bias.offset_east_m", "float", -10, 10, "SB_POS_E", "tracker position offset, east"),
    _s("effects.sensor_bias.offset_down_m", "float", -10, 10, "SB_POS_D", "tracker position offset, down"),
    _s("effects.vibration.enabled", "bool", None, None, "FX_VIBRATION", "1/rev and 2/rev IMU vibration on"),
    _s("effects.vibration.accel_1rev_m_s2", "float", 0, 100, "VIB_ACC_1REV",
       "1/rev in-plane specific-force amplitude (rotor imbalance), x_B and y_B"),
    _s("effects.vibration.accel_2rev_m_s2", "float", 0, 100, "VIB_ACC_2REV", "2/rev vertical specific-force amplitude"),
    _s("effects.vibration.gyro_1rev_rad_s", "float", 0, 10, "VIB_GYR_1REV", "1/rev roll/pitch rate amplitude"),
    _s("effects.vibration.gyro_2rev_rad_s", "float", 0, 10, "VIB_GYR_2REV", "2/rev roll/pitch rate amplitude"),
    _s("sticks.ch_roll", "int", 1, 18, "RC_CH_ROLL", "RC channel of roll cyclic"),
    _s("sticks.ch_pitch", "int", 1, 18, "RC_CH_PITCH", "RC channel of pitch cyclic"),
    _s("sticks.ch_collective", "int", 1, 18, "RC_CH_COLL", "RC channel of collective"),
    _s("sticks.ch_yaw", "int", 1, 18, "RC_CH_YAW", "RC channel of tail pitch"),
    _s("sticks.cyclic_max_m", "float", 1e-4, 0.05, "STK_CYC_MAX", "swashplate travel at full cyclic stick"),
    _s("sticks.collective_min_deg", "float", -15, 15, "STK_COLL_MIN", "collective at 1000 us"),
    _s("sticks.collective_max_deg", "float", -15, 20, "STK_COLL_MAX", "collective at 2000 us"),
    _s("sticks.yaw_max_deg", "float", 0.1, 45, "STK_YAW_MAX", "tail pitch at full yaw stick"),
    _s("sticks.revo_mix_fraction", "float", 0, 2, "STK_REVO_MIX", "fraction of motor torque the transmitter mixes out"),
    _s("sensors.rate_hz", "float", 1, 1000, "SENS_RATE", "tracker rate"),
    _s("sensors.position_noise_m", "float", 0, 1, "SENS_POS_NOISE", "tracker position noise (RMS)"),
    _s("sensors.attitude_noise_deg", "float", 0, 30, "SENS_ATT_NOISE", "tracker attitude noise (RMS)"),
    _s("sensors.accel_noise_m_s2", "float", 0, 50, "SENS_ACC_NOISE", "IMU accelerometer noise (RMS per axis)"),
    _s("sensors.gyro_noise_rad_s", "float", 0, 5, "SENS_GYR_NOISE", "IMU gyro noise (RMS per axis)"),
    _s("ground.cg_height_landed_m", "float", 0.01, 2, "GND_CG_HEIGHT", "CG height when resting on the skids"),
    _s("ground.hard_landing_speed_m_s", "float", 0.1, 20, "GND_HARD_SPEED", "touchdown sink rate counted as hard"),
    _s("ground.tip_over_deg", "float", 1, 90, "GND_TIP_OVER", "touchdown tilt counted as a crash"),
    _s("stands.heave_hub_height_m", "float", 0.05, 5, "STAND_HEAVE_H", "hub height of the heave-stand reference"),
    _s("sim.dt_averaged_s", "float", 1e-4, 0.02, "SIM_DT_AVG", "physics step, averaged fidelity"),
    _s("sim.dt_blade_s", "float", 1e-5, 0.005, "SIM_DT_BLADE", "physics step, blade fidelity"),
)
SPECS = {s.name: s for s in SCHEMA}

#: The switchable effects, in the order `heli-sitl effects` lists them.
EFFECTS = {
    "flybar": "Bell-Hiller flybar (eqs. 11-18, 27): its tilt feeds the main-blade cyclic and damps roll/pitch",
    "collective_compliance": ("collective linkage compliance (eq. 19): blade pitch lags the collective servo as a "
                              "2nd-order system"),
    "ground_effect": "ground effect: thrust rises near the ground, T/T_oge = 1/(1 - k (R/4h)^2) (K_2 of section 4.3)",
    "tail_gyro": "electronic tail gyro (eq. 25): yaw damping -K_g r",
    "motor_torque": "motor reaction torque (eq. 23): yaw moment -K_m delta_o",
    "hinge_offset": "rotor offset from the CG (eq. 4): pitch moment -T l_r",
    "fuselage_drag": "fuselage profile drag (eq. 3): quadratic drag along each body axis",
    "tail_side_force": "tail rotor side force (eq. 3): -T_T along y_B",
    "servo_delay": "servo lag: the servos of `axes` (all four, the cyclic pair, the collective or the tail) "
                   "follow the commands as first-order lags",
    "rotor_speed": "rotor speed as a state: proportional governor, motor lag and torque limit, droop under the "
                   "eq. (23) load; thrust, flybar, cyclic and tail follow Omega^2",
    "wind": "steady wind plus Dryden turbulence (MIL-F-8785C), seeded; the air-relative velocity enters "
            "the inflow (eq. 6) and the fuselage drag",
    "servo_dynamics": "servo rate limit and 2nd-order bandwidth per axis (cyclic, collective, tail), after the lag",
    "sensor_bias": "tracker attitude bias and position offset (measurement side)",
    "vibration": "1/rev and 2/rev rotor vibration in the IMU readings",
}


class Params:
    """Validated, immutable parameter set.

    Values are accessed by dotted name (``params.get("body.I_xx_kg_m2")``);
    ``sources`` keeps each value's source text. A set never changes: :meth:`with_values`
    returns a new one. Sets with equal values are equal and hash alike (sources and path
    are provenance, not part of the value), so a set can key a cache.
    """

    __slots__ = ("_values", "_sources", "_path", "_hash")

    def __init__(self, values: dict, sources: dict, path: str | None = None):
        object.__setattr__(self, "_values", dict(values))
        object.__setattr__(self, "_sources", dict(sources))
        object.__setattr__(self, "_path", path)
        object.__setattr__(self, "_hash", None)
        _check_consistency(self._values)

    def __setattr__(self, name, value):
        raise AttributeError(f"Params is immutable (cannot set {name!r}); use with_values()")

    def __reduce__(self):  # pickling (Dask workers, process pools) rebuilds through the validation
        return (Params, (self._values, self._sources, self._path))

    @property
    def path(self) -> str | None:
        """The file the set was loaded from (None for the shipped defaults or a derived set)."""
        return self._path

    def __hash__(self) -> int:
        if self._hash is None:
            object.__setattr__(self, "_hash", hash(tuple(sorted(self._values.items()))))
        return self._hash

    def get(self, name: str):
        try:
            return self._values[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def __getitem__(self, name: str):
        return self.get(name)

    def source(self, name: str) -> str:
        return self._sources.get(name, "")

    def names(self) -> list[str]:
        return [s.name for s in SCHEMA]

    def as_dict(self) -> dict:
        return dict(self._values)

    def with_values(self, updates: dict, source: str = "set by user") -> "Params":
        """A copy with ``updates`` applied (each validated); this object is unchanged."""
        values = dict(self._values)
        sources = dict(self._sources)
        for name, raw in updates.items():
            spec = SPECS.get(name)
            if spec is None:
                raise ParamError(f"unknown parameter {name!r}")
            values[name] = coerce_value(spec, raw)
            sources[name] = source
        return Params(values, sources, self.path)

    def effect_enabled(self, name: str) -> bool:
        return bool(self.get(f"effects.{name}.enabled"))

    def effect_names(self) -> list[str]:
        return list(EFFECTS)

    def effect_parameters(self, name: str) -> dict:
        prefix = f"effects.{name}."
        return {k: v for k, v in self._values.items() if k.startswith(prefix) and k != prefix + "enabled"}

    def mavlink_names(self) -> dict:
        """``{MAVLink param_id (<= 16 chars): dotted name}`` in schema order."""
        return {s.mav: s.name for s in SCHEMA}

    def to_toml(self, path: str | Path | None = None) -> str:
        """Write (and return) the TOML text; it loads back to equal values."""
        text = _dump_toml(self._values, self._sources)
        if path is not None:
            Path(path).write_text(text)
        return text

    def __eq__(self, other):
        return other is self or (isinstance(other, Params) and self._values == other._values)


def coerce_value(spec: Spec, raw):
    """Check one value against its spec and return it in canonical type."""
    name = spec.name
    if spec.kind == "bool":
        if isinstance(raw, bool):
            return raw
        if isinstance(raw, (int, float)) and raw in (0, 1):
            return bool(raw)
        raise ParamError(f"{name}: expected true or false, got {raw!r}")
    if spec.kind.startswith("choice:"):
        choices = spec.kind[7:].split("|")
        if isinstance(raw, str) and raw in choices:
            return raw
        if (isinstance(raw, (int, float)) and not isinstance(raw, bool) and float(raw).is_integer()
                and 0 <= raw < len(choices)):
            return choices[int(raw)]
        raise ParamError(f"{name}: expected one of {choices}, got {raw!r}")
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ParamError(f"{name}: expected a number, got {raw!r}")
    value = float(raw)
    if not math.isfinite(value):
        raise ParamError(f"{name}: value must be finite, got {raw!r}")
    if spec.kind == "int":
        if not value.is_integer():
            raise ParamError(f"{name}: expected an integer, got {raw!r}")
        value = int(value)
    if spec.lo is not None and value < spec.lo or spec.hi is not None and value > spec.hi:
        raise ParamError(f"{name}: {raw!r} is outside the allowed range [{spec.lo}, {spec.hi}] ({spec.doc})")
    return value


def _check_consistency(values: dict) -> None:
    """Cross-parameter checks (each message names the keys)."""
    if values["flybar.R1_inner_m"] >= values["flybar.R2_tip_m"] * values["rotor.tip_loss_B"]:
        raise ParamError("flybar.R1_inner_m must be smaller than rotor.tip_loss_B * flybar.R2_tip_m")
    if values["sticks.collective_min_deg"] >= values["sticks.collective_max_deg"]:
        raise ParamError("sticks.collective_min_deg must be below sticks.collective_max_deg")
    chans = [values[f"sticks.ch_{a}"] for a in ("roll", "pitch", "collective", "yaw")]
    if len(set(chans)) != 4:
        raise ParamError(f"sticks.ch_*: the four stick channels must differ, got {chans}")
    # No triangle-inequality check on I_xx, I_yy, I_zz: the paper's identified values
    # (0.137, 0.221, 0.0323) violate it, because they lump rotor and flybar effects
    # into "effective" inertias (section 3.2). See docs/model.md.
    dt_avg = values["sim.dt_averaged_s"]
    if abs(round(0.02 / dt_avg) * dt_avg - 0.02) > 1e-12:
        raise ParamError("sim.dt_averaged_s must divide the 20 ms tracker frame")
    dt_bl = values["sim.dt_blade_s"]
    if abs(round(0.02 / dt_bl) * dt_bl - 0.02) > 1e-12:
        raise ParamError("sim.dt_blade_s must divide the 20 ms tracker frame")


def _flatten(doc: dict, prefix: str = "") -> dict:
    out = {}
    for key, val in doc.items():
        name = f"{prefix}{key}"
        if isinstance(val, dict) and "value" in val:
            out[name] = val
        elif isinstance(val, dict):
            out.update(_flatten(val, name + "."))
        else:
            out[name] = {"value": val, "source": None}
    return out


def parse(text: str, path: str | None = None) -> Params:
    """Parse and validate TOML text."""
    where = path or "<text>"
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamError(f"{where}: not valid TOML: {exc}") from None
    leaves = _flatten(doc)
    unknown = sorted(set(leaves) - set(SPECS))
    if unknown:
        raise ParamError(f"{where}: unknown parameter(s) {', '.join(unknown)}")
    missing = [s.name for s in SCHEMA if s.name not in leaves]
    if missing:
        raise ParamError(f"{where}: missing parameter(s) {', '.join(missing)}")
    values, sources = {}, {}
    for spec in SCHEMA:
        leaf = leaves[spec.name]
        extra = set(leaf) - {"value", "source"}
        if extra:
            raise ParamError(f"{where}: {spec.name}: unexpected field(s) {sorted(extra)} (use value and source)")
        if not leaf.get("source"):
            raise ParamError(f"{where}: {spec.name}: every value needs a source (paper table, derived, or assumed)")
        try:
            values[spec.name] = coerce_value(spec, leaf["value"])
        except ParamError as exc:
            raise ParamError(f"{where}: {exc}") from None
        sources[spec.name] = leaf["source"]
    try:
        return Params(values, sources, path)
    except ParamError as exc:
        raise ParamError(f"{where}: {exc}") from None


def load_params(path: str | Path | None = None) -> Params:
    """Load a parameter file (default: the shipped Ikarus ECO file)."""
    if path is None:
        text = resources.files("sitl").joinpath("data", DEFAULT_FILE).read_text()
        return parse(text, f"<default {DEFAULT_FILE}>")
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ParamError(f"parameter file {str(p)!r} does not exist") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ParamError(f"cannot read parameter file {str(p)!r}: {exc}") from None
    return parse(text, str(p))


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def _dump_toml(values: dict, sources: dict) -> str:
    sections: dict[str, list[str]] = {}
    for spec in SCHEMA:
        section, key = spec.name.rsplit(".", 1)
        src = sources.get(spec.name) or "unspecified"
        sections.setdefault(section, []).append(
            f"{key} = {{ value = {_toml_value(values[spec.name])}, source = {_toml_value(src)} }}"
        )
    out = ["# heli-sitl model parameters (units in the key names; every value has a source)"]
    for section, lines in sections.items():
        out.append(f"\n[{section}]")
        out.extend(lines)
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------
# Derived values
# --------------------------------------------------------------------------

def derived(p: Params) -> dict:
    """Quantities computed from the loaded values (section 4.1 groups, eq. 20, ...).

    Computed once per parameter set (sets are immutable and hash by value) and returned as a fresh
    dict: the stick mapping asks for the revo mix on every frame.
    """
    return dict(_derived(p))


@functools.lru_cache(maxsize=256)
def _derived(p: Params) -> dict:
    n = p["rotor.n_blades"]
    a = p["rotor.lift_slope_a_per_rad"]
    B = p["rotor.tip_loss_B"]
    c = p["rotor.chord_c_m"]
    R = p["rotor.radius_R_m"]
    rho = p["body.rho_kg_m3"]
    omega = p["rotor.speed_rpm"] * 2 * math.pi / 60
    c2 = p["flybar.chord_c2_m"]
    R1, R2 = p["flybar.R1_inner_m"], p["flybar.R2_tip_m"]
    I_f = p["flybar.inertia_I_f_kg_m2"]
    L = {i: p[f"hub.L{i}_m"] for i in range(1, 10)}
    P1 = n * omega**2 / 8 * rho * a * c2 * (B**4 * R2**4 - R1**4) / I_f      # section 4.1
    P2 = L[7] * L[8] / (L[5] * L[6] * L[9])                                    # section 4.1
    P3 = n * rho * a * c * omega**2 * R**4 * B**4 / (16 * L[1] * (L[2] + L[3]))  # after eq. (29)
    k_T = n / 2 * a * c * rho * math.pi * R**3 * omega**2                      # eq. (20) prefactor
    K6 = p["effects.collective_compliance.K6_per_s2"]
    K4 = p["effects.collective_compliance.static_gain"] * K6
    m = p["body.mass_kg"]
    K3_per_deg = k_T * B**3 / 3 / m * math.pi / 180                           # eq. (31) K_3, per degree
    revo = p["sticks.revo_mix_fraction"] * p["effects.motor_torque.K_m_Nm_per_deg"] / p["tail.M_dpsi_Nm_per_deg"]
    return {
        "Omega_rad_s": omega,
        "tip_speed_m_s": omega * R,
        "P1_per_s2": P1,
        "P2_per_m": P2,
        "P3_N": P3,
        "flybar_damping_D_per_s": P1 * p["flybar.alpha2"] / omega,
        "k_T_N": k_T,
        "disc_area_m2": math.pi * R**2,
        "K3_m_s2_per_deg": K3_per_deg,
        "K4_per_s2": K4,
        "K3K4": K3_per_deg * K4,
        "k_tail_N_per_deg": p["tail.M_dpsi_Nm_per_deg"] / p["tail.arm_L_T_m"],
        "revo_mix_deg_per_deg": revo,
        "hover_induced_velocity_m_s": math.sqrt(m * p["body.g_m_s2"] / (2 * rho * math.pi * R**2)),
    }


def kernel_vector(p: Params) -> np.ndarray:
    """Pack the parameters the numba kernels need (layout in :mod:`sitl.layout`)."""
    from sitl.servo import lagged_commands, omega_n_from_bandwidth  # start-up time: sitl.servo imports numba

    d = derived(p)
    e = p.effect_enabled
    zeta = p["effects.servo_dynamics.damping_ratio"]
    lagged = lagged_commands(p["effects.servo_delay.axes"])
    v = {
        "mass_kg": p["body.mass_kg"], "g_m_s2": p["body.g_m_s2"], "rho_kg_m3": p["body.rho_kg_m3"],
        "I_xx_kg_m2": p["body.I_xx_kg_m2"], "I_yy_kg_m2": p["body.I_yy_kg_m2"], "I_zz_kg_m2": p["body.I_zz_kg_m2"],
        "n_blades": p["rotor.n_blades"], "a_per_rad": p["rotor.lift_slope_a_per_rad"], "B_tip": p["rotor.tip_loss_B"],
        "c_m": p["rotor.chord_c_m"], "R_m": p["rotor.radius_R_m"], "Omega_rad_s": d["Omega_rad_s"],
        "k_T_N": d["k_T_N"], "area_m2": d["disc_area_m2"], "kappa_nu": p["inflow.descent_correction_kappa"],
        "P1_per_s2": d["P1_per_s2"], "P2_per_m": d["P2_per_m"], "P3_N": d["P3_N"],
        "alpha1": p["flybar.alpha1"], "alpha2": p["flybar.alpha2"],
        "alpha3": p["hub.alpha3"], "alpha4": p["hub.alpha4"],
        **{f"L{i}_m": p[f"hub.L{i}_m"] for i in range(1, 10)},
        "h_r_m": p["rotor.hub_height_h_r_m"], "l_r_m": p["effects.hinge_offset.l_r_m"],
        "L_T_m": p["tail.arm_L_T_m"], "k_tail_N_per_deg": d["k_tail_N_per_deg"],
        "flybar_on": e("flybar"), "flybar_first_harmonic": p["effects.flybar.model"] == "first_harmonic",
        "compliance_on": e("collective_compliance"), "K4_per_s2": d["K4_per_s2"],
        "K5_per_s": p["effects.collective_compliance.K5_per_s"],
        "K6_per_s2": p["effects.collective_compliance.K6_per_s2"],
        "ground_effect_on": e("ground_effect"), "ground_effect_strength": p["effects.ground_effect.strength"],
        "tail_gyro_on": e("tail_gyro"), "K_g_Nms": p["effects.tail_gyro.K_g_Nms_per_rad"],
        "motor_torque_on": e("motor_torque"), "K_m_Nm_per_deg": p["effects.motor_torque.K_m_Nm_per_deg"],
        "hinge_offset_on": e("hinge_offset"),
        "drag_on": e("fuselage_drag"), "CdA_x_m2": p["effects.fuselage_drag.CdA_x_m2"],
        "CdA_y_m2": p["effects.fuselage_drag.CdA_y_m2"], "CdA_z_m2": p["effects.fuselage_drag.CdA_z_m2"],
        "tail_side_force_on": e("tail_side_force"),
        "servo_on": e("servo_delay"), "servo_tau_s": p["effects.servo_delay.tau_s"],
        "cg_height_landed_m": p["ground.cg_height_landed_m"],
        "hard_landing_speed_m_s": p["ground.hard_landing_speed_m_s"],
        "tip_over_rad": math.radians(p["ground.tip_over_deg"]),
        "rotor_speed_on": e("rotor_speed"), "I_R_kg_m2": p["effects.rotor_speed.inertia_I_R_kg_m2"],
        "Omega_set_rad_s": p["effects.rotor_speed.setpoint_rpm"] * 2 * math.pi / 60,
        "K_gov_Nms_per_rad": p["effects.rotor_speed.governor_gain_Nm_s_per_rad"],
        "tau_gov_s": p["effects.rotor_speed.governor_tau_s"], "Q_max_Nm": p["effects.rotor_speed.torque_max_Nm"],
        "wind_on": e("wind"), "wind_N_m_s": p["effects.wind.north_m_s"], "wind_E_m_s": p["effects.wind.east_m_s"],
        "wind_D_m_s": p["effects.wind.down_m_s"],
        "servo_dyn_on": e("servo_dynamics"),
        "rate_max_cyc_m_s": p["effects.servo_dynamics.cyclic_rate_max_m_s"],
        "rate_max_coll_deg_s": p["effects.servo_dynamics.collective_rate_max_deg_s"],
        "rate_max_tail_deg_s": p["effects.servo_dynamics.tail_rate_max_deg_s"],
        "omega_n_cyc_rad_s": omega_n_from_bandwidth(p["effects.servo_dynamics.cyclic_bandwidth_hz"], zeta),
        "omega_n_coll_rad_s": omega_n_from_bandwidth(p["effects.servo_dynamics.collective_bandwidth_hz"], zeta),
        "omega_n_tail_rad_s": omega_n_from_bandwidth(p["effects.servo_dynamics.tail_bandwidth_hz"], zeta),
        "zeta_servo": zeta,
        "azimuth_on": e("vibration"),
        **{f"servo_lag_{a}": float(i in lagged) for a, i in (("cyc", 0), ("coll", 2), ("tail", 3))},
    }
    missing = set(layout.KERNEL_FIELDS) - set(v)
    assert not missing, missing
    return np.array([float(v[name]) for name in layout.KERNEL_FIELDS], dtype=np.float64)


def copy_params(p: Params) -> Params:
    return copy.deepcopy(p)
