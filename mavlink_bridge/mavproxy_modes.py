"""A MAVProxy module that names this vehicle's flight modes.

``mavproxy.py --load-module mavlink_bridge.mavproxy_modes``.

MAVProxy (1.8.75) takes its mode names from pymavlink alone: ``mavfile.mode_mapping()`` returns PX4's
table for ``MAV_AUTOPILOT_PX4`` and otherwise pymavlink's table for the HEARTBEAT's vehicle type, which
for ``MAV_TYPE_HELICOPTER`` is ArduCopter's; the prompt's mode is ``mavutil.mode_string_v10``, from the
same table. It reads neither AVAILABLE_MODES nor CURRENT_MODE. Our vehicle is a GENERIC helicopter whose
HEARTBEAT carries PX4's encoding (MAVSDK needs it, docs/vehicle.md "Flight modes"), so plain MAVProxy
lists ArduCopter's 29 modes, shows ``Mode(65536)`` and answers ``mode HOLD`` with "Unknown mode".

Loaded into MAVProxy, this module gives every ``MAV_AUTOPILOT_GENERIC`` helicopter this vehicle's ten
modes (:data:`mavlink_bridge.modes.MODES`) by name: ``mode`` lists them, ``mode HOLD`` sends
DO_SET_MODE with HOLD's custom mode, and the prompt and "Mode ..." announcements show the names. It
changes nothing for other vehicles (an ArduPilot helicopter is ARDUPILOTMEGA and keeps ArduCopter's
table), and it writes no file: pymavlink's ``~/.pymavlink/custom_mode_map.json`` would replace the
helicopter table of every vehicle, a real TradHeli's too.
"""

from __future__ import annotations

from pymavlink import mavutil

from mavlink_bridge.modes import MODES

try:  # only inside MAVProxy; the mapping below is usable (and tested) without it
    from MAVProxy.modules.lib import mp_module
except ImportError:  # pragma: no cover - MAVProxy is a test extra
    mp_module = None

_ml = mavutil.mavlink
#: custom_mode -> name, and name -> custom_mode, of this vehicle
NAME_OF_MODE = {m.custom_mode: m.name for m in MODES}
MODE_OF_NAME = {m.name: m.custom_mode for m in MODES}


def is_heli_sitl(autopilot, mav_type) -> bool:
    """True for what this vehicle's HEARTBEAT says: a GENERIC helicopter."""
    return autopilot == _ml.MAV_AUTOPILOT_GENERIC and mav_type == _ml.MAV_TYPE_HELICOPTER


def mode_string(msg, fallback):
    """``mavutil.mode_string_v10`` with this vehicle's names for a GENERIC helicopter's HEARTBEAT."""
    if (msg.get_type() == "HEARTBEAT" and is_heli_sitl(msg.autopilot, msg.type)
            and msg.base_mode & _ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and msg.custom_mode in NAME_OF_MODE):
        return NAME_OF_MODE[msg.custom_mode]
    return fallback(msg)


def mode_mapping(master, fallback):
    """``mavfile.mode_mapping()`` with this vehicle's name -> custom_mode for a GENERIC helicopter."""
    state = master.sysid_state.get(master.sysid)
    if state is not None and is_heli_sitl(state.mav_autopilot, state.mav_type):
        return dict(MODE_OF_NAME)
    return fallback()


def _install(master) -> None:
    """Wrap pymavlink's two lookups (the module-level one once, ``master``'s own per connection)."""
    if not getattr(mavutil.mode_string_v10, "_heli_sitl", False):
        original = mavutil.mode_string_v10

        def wrapped(msg):
            return mode_string(msg, original)
        wrapped._heli_sitl = True
        mavutil.mode_string_v10 = wrapped
    if master is not None and not getattr(master.mode_mapping, "_heli_sitl", False):
        original_mapping = master.mode_mapping

        def mapping():
            return mode_mapping(master, original_mapping)
        mapping._heli_sitl = True
        master.mode_mapping = mapping


if mp_module is not None:
    class HeliSitlModes(mp_module.MPModule):
        """Names this vehicle's modes in MAVProxy (see the module's docstring)."""

        def __init__(self, mpstate):
            super().__init__(mpstate, "heli_sitl_modes", "heli-sitl flight mode names")
            for m in mpstate.mav_master:
                _install(m)

        def mavlink_packet(self, m):
            for master in self.mpstate.mav_master:   # links added after loading
                _install(master)

    def init(mpstate):
        """MAVProxy's module entry point."""
        return HeliSitlModes(mpstate)
