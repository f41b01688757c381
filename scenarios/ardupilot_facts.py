"""ArduPilot's facts the flights rely on and the one-line error of ``heli-sitl ardupilot``.

Flight-mode numbers, the pre-arm bit, the RC channels' values (interlock, centred and low sticks, "leave
to the RC input"), where the stock ``copter-heli.parm`` lives in the binary's tree, the bytes that mark a
TradHeli build, and :data:`RUN_SETTINGS`, the parameters every run loads last. A leaf: the harness
(scenarios/ardupilot_harness.py), the MAVLink link (scenarios/ardupilot_link.py) and the phases
(scenarios/ardupilot_phases.py) import it.
"""

from __future__ import annotations

from pathlib import Path

from sitl.errors import HeliSitlError

#: ArduCopter's flight-mode numbers (ArduCopter/mode.h, enum class Number)
MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "SYSTEMID": 25}
MODE_NAMES = {v: k for k, v in MODES.items()}
#: ArduPilot's LATLON_TO_M (libraries/AP_Common/Location.h): metres per 1e-7 deg of latitude
LATLON_TO_M = 0.011131884502145034
#: MAV_SYS_STATUS_PREARM_CHECK of SYS_STATUS.onboard_control_sensors_health
PREARM_BIT = 1 << 28
#: the stock parameter file, relative to the ArduPilot tree (build/sitl/bin/arducopter-heli is 3 levels down)
STOCK_PARM = Path("Tools", "autotest", "default_params", "copter-heli.parm")
#: bytes found in a TradHeli build and not in a multicopter one: the swashplate's log message and the RSC's
#: parameter group (libraries/AP_Motors/AP_MotorsHeli_Swash.cpp, AP_MotorsHeli.cpp)
HELI_MARKERS = (b"SWSH", b"RSC_")
#: RC PWM of the interlock (RC8_OPTION 32 in copter-heli) and the centred / low sticks, us
INTERLOCK_OFF_US, INTERLOCK_ON_US = 1000, 2000
CENTRE_US, LOW_US = 1500, 1000
#: RC_CHANNELS_OVERRIDE: 65535 leaves a channel 1-8 to the RC input (channel 5, the mode switch, always)
IGNORE = 65535

#: the run's own settings, loaded after the generated file (LOG_BITMASK etc.: see scenarios/ardupilot_sysid.py)
RUN_SETTINGS = {
    # telemetry on SERIAL0 (tcp:5760), MAVLink channel 1 (MAV1_*, the SR0_* of earlier versions), per simulation
    # second: ATTITUDE 50 Hz, positions 25 Hz
    "MAV1_EXTRA1": 50, "MAV1_POSITION": 25, "MAV1_EXT_STAT": 5, "MAV1_EXTRA2": 10, "MAV1_EXTRA3": 5,
    "MAV1_RC_CHAN": 5, "MAV1_RAW_SENS": 0, "MAV1_RAW_CTRL": 0, "MAV1_PARAMS": 50,
    # the RC override holds 3 s after its last message; ours are re-sent every 0.1 s of simulation time
    "RC_OVERRIDE_TIME": 3,
    # RTL returns at its current altitude and loiters 2 s over home before the script's LAND
    "RTL_ALT": 0, "RTL_LOIT_TIME": 2000,
}


class ArduPilotError(HeliSitlError):
    """Bad input or an ArduPilot that cannot fly: one line for the user."""
