"""The swashplate and its linkage: ArduPilot TradHeli's servo outputs and mixer commands <-> the paper's
pilot commands (delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg).

One definition of the mechanics, used both ways:

- the ArduPilot JSON physics (:mod:`mavlink_bridge.ardupilot_json`) turns each servo packet into the
  commands (:class:`OutputMap`, per frame);
- the log readers (:mod:`flightlog.actuators`) turn a closed loop's logged outputs (ArduPilot's
  ``RATE.ROut/POut/YOut/AOut`` mixer commands, ``RCOU`` or ``SERVO_OUTPUT_RAW`` servo PWM) into the
  same commands, vectorised, so that identification sees what reached the swashplate.

ArduPilot's side (AP_MotorsHeli_Single::move_actuators, AP_MotorsHeli_Swash::calculate / rc_write,
SRV_Channels::set_output_pwm_trimmed), for the H3 swashplates:

- roll and pitch mixer commands r, p (-1..1) are limited to norm(r, p) <= H_CYC_MAX / 4500;
- the collective command c (0..1) becomes the swash height fraction
  s_c = c (H_COL_MAX - H_COL_MIN) / 1000 + (H_COL_MIN - 1000) / 1000;
- servo i (0..1 of its travel) = s_c + 0.45 (cos(az_i + 90 - phase) r + cos(az_i - phase) p), written
  as 1500 + 500 (2 s_i - 1) us, then trimmed (``+ TRIM - 1500``) or reversed (``1500 - v + TRIM``);
- the tail servo is 1500 + 500 clip(yaw + yaw_offset, -1, 1) us, with the collective-to-yaw
  feed-forward yaw_offset = H_COL2YAW |c - c_zero_thrust|^1.5 (H_COL2YAW within +-5; none with an
  external gyro, ``H_TAIL_TYPE`` 1).

The :class:`Linkage` is the simulated helicopter's mechanics (servo azimuths and trims, throws): the
parameters of an ArduPilot log must describe it, as on a real helicopter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sitl.errors import ParamError
from sitl.layout import COMMAND_FIELDS

#: ArduPilot's swash mixer scales roll and pitch by this (AP_MotorsHeli_Swash::add_servo_raw).
AP_CYCLIC_FACTOR = 0.45


@dataclass(frozen=True)
class Linkage:
    """The simulated helicopter's mechanics between ArduPilot's servo PWM and the paper's commands.

    Channels are 1-based. Defaults: the H3-120 servo layout of ArduPilot's H_SW_TYPE 3
    (servo 1 left front at -60 deg, servo 2 right front at +60, servo 3 rear at 180;
    azimuth from the nose, positive to the right), and the collective throw of ArduPilot's
    stock ``copter-heli.parm`` (1460 us = -2 deg, 1740 us = +10 deg), so that the stock
    defaults and docs/ardupilot.md's parameter file describe the same helicopter.
    """

    servo_azimuth_deg: tuple = (-60.0, 60.0, 180.0)
    #: H_SW_PHANG of the real swashplate (rotates the cyclic axes)
    phase_deg: float = 0.0
    swash_channels: tuple = (1, 2, 3)
    #: PWM at which each servo arm sits at its neutral (swash level, mid height)
    servo_trim_us: tuple = (1500.0, 1500.0, 1500.0)
    #: a servo mounted the other way round (ArduPilot's SERVOn_REVERSED must match)
    servo_reversed: tuple = (False, False, False)
    #: the swash moves down for more pitch (ArduPilot's H_SW_COL_DIR 1 must match)
    collective_reversed: bool = False
    #: swash height (the PWM of three equal servos) giving zero collective blade pitch
    collective_zero_us: float = 1460.0 + 2.0 * 280.0 / 12.0
    #: collective blade pitch per us of swash height
    collective_deg_per_us: float = 12.0 / 280.0
    #: swashplate cyclic displacement (the paper's delta_phi / delta_theta, m) per us of the
    #: travel of a servo at 90 deg to the axis: ArduPilot's roll input r moves it 450 r us, so
    #: H_CYC_MAX 2500 (r = 0.556, 250 us) gives the model's full stick, 6 mm
    cyclic_m_per_us: float = 0.006 / 250.0
    tail_channel: int = 4
    #: tail servo PWM of zero tail pitch
    tail_zero_us: float = 1500.0
    #: tail blade pitch per us (positive: nose right); +-500 us = +-50 deg
    tail_deg_per_us: float = 0.1
    #: rotor-speed control channel (H_RSC, SERVO8_FUNCTION 31)
    rsc_channel: int = 8
    #: above this the rotor runs (the simulator is armed); ArduPilot sends 1000 disarmed
    rsc_run_us: float = 1100.0
    #: mechanical stops: every servo PWM is clamped to this range before the linkage
    pwm_min_us: float = 900.0
    pwm_max_us: float = 2100.0

    def __post_init__(self):
        for name in ("servo_azimuth_deg", "swash_channels", "servo_trim_us", "servo_reversed"):
            if len(getattr(self, name)) != 3:
                raise ParamError(f"Linkage.{name} wants 3 values (one per swash servo)")
        chans = list(self.swash_channels) + [self.tail_channel, self.rsc_channel]
        if len(set(chans)) != 5 or not all(1 <= c <= 32 for c in chans):
            raise ParamError(f"Linkage channels must be 5 different channels in 1..32, got {chans}")
        nums = [self.phase_deg, self.collective_zero_us, self.collective_deg_per_us, self.cyclic_m_per_us,
                self.tail_zero_us, self.tail_deg_per_us, self.rsc_run_us, self.pwm_min_us, self.pwm_max_us,
                *self.servo_azimuth_deg,
                *self.servo_trim_us]
        if not all(math.isfinite(float(v)) for v in nums):
            raise ParamError("Linkage values must be finite")
        if self.collective_deg_per_us <= 0 or self.cyclic_m_per_us <= 0 or self.tail_deg_per_us <= 0:
            raise ParamError("Linkage throws (collective_deg_per_us, cyclic_m_per_us, tail_deg_per_us) "
                             "must be positive")
        if not self.pwm_min_us < self.pwm_max_us:
            raise ParamError("Linkage.pwm_min_us must be below pwm_max_us")
        if abs(np.linalg.det(mix_matrix(self))) < 1e-6:
            raise ParamError(f"servo azimuths {self.servo_azimuth_deg} do not determine the swashplate "
                             "(collective, roll and pitch)")


def mix_matrix(linkage: Linkage) -> np.ndarray:
    """ArduPilot's swash mix: servo i (0..1 of its travel) = M[i] . (collective, roll, pitch).

    The factors of AP_MotorsHeli_Swash for H3 swashplates: collective 1,
    roll 0.45 cos(azimuth + 90 - phase), pitch 0.45 cos(azimuth - phase).
    """
    rows = []
    for az in linkage.servo_azimuth_deg:
        a = math.radians(az - linkage.phase_deg)
        rows.append([1.0, AP_CYCLIC_FACTOR * math.cos(a + math.pi / 2), AP_CYCLIC_FACTOR * math.cos(a)])
    return np.array(rows)


def swash_mix(collective: float, roll: float, pitch: float, linkage: Linkage = Linkage()) -> np.ndarray:
    """Forward mix as ArduPilot does it: swash (collective 0..1 of the servo travel, roll and pitch
    inputs) -> the three servo PWMs (us), with the servo trims and reversals. For tests and docs."""
    c = 1.0 - collective if linkage.collective_reversed else collective
    s = mix_matrix(linkage) @ np.array([c, roll, pitch])
    pwm = []
    for si, trim, rev in zip(s, linkage.servo_trim_us, linkage.servo_reversed, strict=True):
        d = 1000.0 * si - 500.0                   # us from the neutral, as 1500 + 500 (2 s - 1)
        pwm.append(trim - d if rev else trim + d)
    return np.array(pwm)


class SwashDemix:
    """Inverse of :func:`swash_mix`: three servo PWMs -> (collective 0..1, roll, pitch)."""

    def __init__(self, linkage: Linkage):
        self.linkage = linkage
        self._inv = np.linalg.inv(mix_matrix(linkage))
        self._sign = np.array([-1.0 if r else 1.0 for r in linkage.servo_reversed])
        self._trim = np.array(linkage.servo_trim_us, float)

    def __call__(self, pwm3) -> tuple[float, float, float]:
        c, r, p = self.arrays(np.asarray(pwm3, float))
        return float(c), float(r), float(p)

    def arrays(self, servos_us: np.ndarray) -> np.ndarray:
        """(collective, roll, pitch) of servo PWMs ``(3,)`` or ``(3, N)`` (one row per swash servo)."""
        shape = (3,) + (1,) * (servos_us.ndim - 1)
        s = 0.5 + self._sign.reshape(shape) * (servos_us - self._trim.reshape(shape)) / 1000.0
        c, r, p = self._inv @ s
        if self.linkage.collective_reversed:
            c = 1.0 - c
        return np.array([c, r, p])


def linkage_commands(k: Linkage, roll, pitch, height_us, tail_us) -> tuple:
    """The paper's commands (:data:`sitl.layout.COMMAND_FIELDS`) of swash roll and pitch
    inputs, the swash height (the PWM of three equal servos) and the tail servo PWM, through the linkage's
    throws; scalars or arrays alike."""
    travel_us = 1000.0 * AP_CYCLIC_FACTOR * k.cyclic_m_per_us
    return (roll * travel_us,                                           # delta_phi_m (roll right +)
            pitch * travel_us,                                          # delta_theta_m (nose up +)
            (height_us - k.collective_zero_us) * k.collective_deg_per_us,  # delta_o_deg
            (tail_us - k.tail_zero_us) * k.tail_deg_per_us)             # delta_psi_deg


class OutputMap:
    """ArduPilot's servo PWM (one packet) -> the paper's commands and whether the rotor runs."""

    def __init__(self, linkage: Linkage = Linkage()):
        self.linkage = linkage
        self.demix = SwashDemix(linkage)
        self._swash_idx = [c - 1 for c in linkage.swash_channels]

    def __call__(self, pwm) -> tuple[np.ndarray, bool]:
        k = self.linkage
        lo, hi = k.pwm_min_us, k.pwm_max_us
        c, r, p = self.demix([min(max(pwm[i], lo), hi) for i in self._swash_idx])
        cmd = np.array(linkage_commands(k, r, p, 1000.0 + 1000.0 * c, min(max(pwm[k.tail_channel - 1], lo), hi)))
        return cmd, pwm[k.rsc_channel - 1] > k.rsc_run_us


#: ArduPilot's H_SW_TYPE values (AP_MotorsHeli_Swash.h) and the servo azimuths of the fixed H3 layouts.
H_SW_TYPES = {0: "H3 (generic)", 1: "H1", 2: "H3-140", 3: "H3-120", 4: "H4-90", 5: "H4-45"}
_H3_120_AZIMUTH_DEG = (-60.0, 60.0, 180.0)
#: SERVOn_FUNCTION of the swash servos (Motor1..3), the tail (Motor4) and the rotor-speed output (HeliRSC).
SWASH_FUNCTIONS = (33, 34, 35)
TAIL_FUNCTION = 36
RSC_FUNCTION = 31


class LinkageError(ParamError):
    """A log's swashplate parameters do not describe a swashplate this mapping inverts (the message says why)."""


def _function_channel(logp: dict, function: int) -> int | None:
    for key, value in logp.items():
        if key.startswith("SERVO") and key.endswith("_FUNCTION") and int(round(float(value))) == function:
            ch = key[5:-len("_FUNCTION")]
            if ch.isdigit():
                return int(ch)
    return None


def linkage_from_ardupilot(logp: dict, base: Linkage = Linkage()) -> Linkage:
    """The linkage an ArduPilot TradHeli log describes: servo layout, channels, trims and reversals, the
    collective direction and phase from the log's parameters; the mechanical throws (cyclic m per us,
    tail deg per us) and the collective's blade-pitch mapping from ``base`` where the log cannot say.

    The collective's blade pitch is taken from the log (``H_COL_MIN/MAX`` us at ``H_COL_ANG_MIN/MAX``
    deg) when all four are present: that is what the log states the linkage to be.

    Raises
    ------
    LinkageError
        A swashplate type other than H3 / H3-120, or servos the log does not assign.
    """
    sw_type = int(round(float(logp.get("H_SW_TYPE", 3))))
    if sw_type == 3:
        azimuth = _H3_120_AZIMUTH_DEG
    elif sw_type == 0:
        try:
            azimuth = tuple(float(logp[f"H_SW_H3_SV{i}_POS"]) for i in (1, 2, 3))
        except KeyError as exc:
            raise LinkageError(f"H_SW_TYPE 0 (generic H3) without {exc.args[0]} in the log") from None
    else:
        raise LinkageError(f"H_SW_TYPE {sw_type} ({H_SW_TYPES.get(sw_type, 'unknown')}) is not mapped back; "
                           "only H3-120 (3) and the generic H3 (0) are")
    chans = tuple(_function_channel(logp, f) for f in SWASH_FUNCTIONS)
    if None in chans:
        missing = [f"Motor{i + 1} (SERVOn_FUNCTION {f})" for i, (f, c) in enumerate(zip(SWASH_FUNCTIONS, chans,
                                                                                         strict=True)) if c is None]
        raise LinkageError(f"no servo output assigned to the swashplate's {', '.join(missing)} in the log")
    tail = _function_channel(logp, TAIL_FUNCTION) or base.tail_channel
    rsc = _function_channel(logp, RSC_FUNCTION) or base.rsc_channel
    changes = dict(
        servo_azimuth_deg=azimuth,
        # H3-120 ignores H_SW_H3_PHANG (AP_MotorsHeli_Swash::configure: fixed azimuths); the generic H3 applies it
        phase_deg=float(logp.get("H_SW_H3_PHANG", base.phase_deg)) if sw_type == 0 else 0.0,
        swash_channels=chans,
        servo_trim_us=tuple(float(logp.get(f"SERVO{c}_TRIM", 1500.0)) for c in chans),
        servo_reversed=tuple(bool(round(float(logp.get(f"SERVO{c}_REVERSED", 0)))) for c in chans),
        collective_reversed=bool(round(float(logp.get("H_SW_COL_DIR", 0)))),
        tail_channel=tail, rsc_channel=rsc,
    )
    if all(k in logp for k in ("H_COL_MIN", "H_COL_MAX", "H_COL_ANG_MIN", "H_COL_ANG_MAX")):
        lo_us, hi_us = float(logp["H_COL_MIN"]), float(logp["H_COL_MAX"])
        lo_deg, hi_deg = float(logp["H_COL_ANG_MIN"]), float(logp["H_COL_ANG_MAX"])
        if hi_us > lo_us and hi_deg > lo_deg:
            per_us = (hi_deg - lo_deg) / (hi_us - lo_us)
            changes.update(collective_deg_per_us=per_us, collective_zero_us=lo_us - lo_deg / per_us)
    try:
        return replace(base, **changes)
    except ParamError as exc:
        raise LinkageError(f"the log's swashplate parameters: {exc}") from None


def servo_arrays_to_commands(pwm_by_channel: dict, linkage: Linkage) -> dict:
    """Vectorised :class:`OutputMap` for logs: ``{channel: ndarray us}`` of the swash and tail servos ->
    ``delta_phi_m``, ``delta_theta_m``, ``delta_o_deg``, ``delta_psi_deg`` arrays."""
    k = linkage
    try:
        servos = np.vstack([np.clip(np.asarray(pwm_by_channel[c], float), k.pwm_min_us, k.pwm_max_us)
                            for c in k.swash_channels])
        tail = np.clip(np.asarray(pwm_by_channel[k.tail_channel], float), k.pwm_min_us, k.pwm_max_us)
    except KeyError as exc:
        raise LinkageError(f"servo output channel {exc.args[0]} is not in the log") from None
    c, r, p = SwashDemix(k).arrays(servos)
    return dict(zip(COMMAND_FIELDS, linkage_commands(k, r, p, 1000.0 + 1000.0 * c, tail), strict=True))


#: H_TAIL_TYPE of a tail servo driven through an external gyro (AP_MotorsHeli_Single::TAIL_TYPE), and the
#: limits ArduPilot puts on H_COL2YAW (AP_MOTORS_HELI_SINGLE_COLYAW_RANGE).
TAIL_SERVO_EXTGYRO = 1
COL2YAW_RANGE = 5.0


def mixer_arrays_to_commands(roll, pitch, collective, yaw, logp: dict, linkage: Linkage) -> dict:
    """ArduPilot's mixer commands (``RATE.ROut``, ``POut``, ``AOut``, ``YOut``: roll and pitch -1..1,
    collective 0..1, yaw -1..1, the system-identification injection included) -> the commands, through
    the log's ``H_CYC_MAX``, ``H_COL_MIN/MAX``, ``H_COL2YAW``, ``H_COL_ZERO_THRST`` and the linkage (the tail
    as a pitch servo: ``H_TAIL_TYPE`` 0, 1, 2 or 5; a direct-drive fixed-pitch tail's motor is not mapped): what
    :func:`servo_arrays_to_commands` gives from the servos ArduPilot writes for them (module docs),
    without the servos' 1 us quantisation and at the rate the commands are logged."""
    r = np.asarray(roll, float)
    p = np.asarray(pitch, float)
    cyc_max = float(logp.get("H_CYC_MAX", 2500.0)) / 4500.0
    norm = np.hypot(r, p)
    scale = np.where(norm > cyc_max, cyc_max / np.maximum(norm, 1e-12), 1.0)
    r, p = r * scale, p * scale
    c = np.clip(np.asarray(collective, float), 0.0, 1.0)
    col_min, col_max = float(logp.get("H_COL_MIN", 1250.0)), float(logp.get("H_COL_MAX", 1750.0))
    s_c = c * (col_max - col_min) / 1000.0 + (col_min - 1000.0) / 1000.0
    height_us = 1000.0 + 1000.0 * s_c                  # three equal servos at this PWM (the swash height)
    tail_type = int(round(float(logp.get("H_TAIL_TYPE", 0))))
    offset = np.zeros_like(c)
    if tail_type != TAIL_SERVO_EXTGYRO:                 # ArduPilot adds the collective-to-yaw feed-forward unless
        ang_lo, ang_hi = float(logp.get("H_COL_ANG_MIN", -10.0)), float(logp.get("H_COL_ANG_MAX", 10.0))
        zero = (float(logp.get("H_COL_ZERO_THRST", 0.0)) - ang_lo) / (ang_hi - ang_lo) if ang_hi > ang_lo else 0.0
        col2yaw = min(max(float(logp.get("H_COL2YAW", 0.0)), -COL2YAW_RANGE), COL2YAW_RANGE)
        offset = col2yaw * np.abs(c - zero) ** 1.5      # an external gyro holds the tail (get_yaw_offset)
    tail_us = 1500.0 + 500.0 * np.clip(np.asarray(yaw, float) + offset, -1.0, 1.0)
    return dict(zip(COMMAND_FIELDS, linkage_commands(linkage, r, p, height_us, tail_us), strict=True))
