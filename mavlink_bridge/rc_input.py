"""RC input and the override failsafe: RC_CHANNELS_OVERRIDE and MANUAL_CONTROL to the PWM the vehicle flies.

:class:`RcInput` is a part of :class:`mavlink_bridge.vehicle.Vehicle` (a mixin
over its ``_override`` list, ``_last_input_us`` and ``failsafe``). Overrides
per channel; channels without one fly the failsafe values (cyclic and pedals
centred, collective ``FS_COLLECTIVE``). After ``RC_OVERRIDE_TIME`` without input
the failsafe engages: LAND in a stick mode with ``FS_ACTION`` 1
(:meth:`mavlink_bridge.modes.FlightModes.on_rc_lost`), the old failsafe otherwise.
The stick mapping is :mod:`sitl.sticks` (one definition for every client).
"""

from __future__ import annotations

import logging

from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge.telemetry import INT16_MAX, UINT16_MAX, clamp
from sitl.sticks import channel_map, stick_to_pwm, sticks_to_pwm

log = logging.getLogger("heli_sitl.vehicle")

M = mavlink2

#: PWM accepted as is; outside it, values are clamped into it if within
#: PWM_CLAMP_US, otherwise ignored (the channel keeps its value). Both counted.
PWM_VALID_US = (1000, 2000)
PWM_CLAMP_US = (800, 2200)


class RcInput:
    """RC overrides, MANUAL_CONTROL and the failsafe (part of :class:`~mavlink_bridge.vehicle.Vehicle`)."""

    @property
    def last_input_us(self) -> int | None:
        """Simulation time (us) of the last RC override or MANUAL_CONTROL accepted; None before the first."""
        return self._last_input_us

    def _axis_channels(self) -> dict:
        return channel_map(self.sim.params)

    def _failsafe_pwm(self) -> dict:
        ch = self._axis_channels()
        coll = round(stick_to_pwm(self.params.values["FS_COLLECTIVE"], centred=False))
        out = {c: 1500 for c in range(1, 9)}
        out[ch["roll"]] = out[ch["pitch"]] = out[ch["yaw"]] = 1500
        out[ch["collective"]] = coll
        return out

    def pwm_in_use(self) -> dict:
        """``{channel: us}`` the vehicle flies with: overrides where given, failsafe values elsewhere.

        The dict is the vehicle's own (updated on every input); do not modify it.
        """
        return self._pwm

    def _apply_pwm(self) -> None:
        pwm = self._failsafe_pwm()
        for c in range(1, 19):
            v = self._override[c]
            if v is not None:
                pwm[c] = v
        self._pwm = pwm
        if not self.modes.active:
            self.sim.set_pwm({c: pwm[c] for c in self._axis_channels().values()})

    def _check_override_timeout(self) -> None:
        timeout = self.params.values["RC_OVERRIDE_TIME"]
        if self._last_input_us is None or self.failsafe or timeout < 0:
            return
        if self.time_us - self._last_input_us > timeout * 1e6:
            self.failsafe = True
            self._override = [None] * 19
            if self.modes.on_rc_lost():
                text = f"RC override timeout ({timeout:g} s): failsafe, mode {self.modes.mode.name}"
                log.warning("t=%.2f s %s", self.time_s, text)
                self.statustext(M.MAV_SEVERITY_CRITICAL, text)
                self._apply_pwm()
                return
            self._apply_pwm()
            coll = self.params.values["FS_COLLECTIVE"]
            text = f"RC override timeout ({timeout:g} s): failsafe, cyclic/yaw centred, collective {coll:.2f}"
            log.warning("t=%.2f s %s", self.time_s, text)
            self.statustext(M.MAV_SEVERITY_CRITICAL, text)

    def _input_received(self) -> None:
        self._last_input_us = self.time_us
        if self.failsafe:
            self.failsafe = False
            log.info("t=%.2f s RC override regained", self.time_s)
            self.statustext(M.MAV_SEVERITY_NOTICE, "RC override regained")

    def _gcs_allowed(self, msg) -> bool:
        want = int(self.params.values["SYSID_MYGCS"])
        if want and msg.get_srcSystem() != want:
            self.counters["gcs_denied"] += 1
            return False
        return True

    def _from_our_gcs(self, msg) -> bool:
        """Addressed to us and sent by the allowed GCS (SYSID_MYGCS): what may fly the vehicle (counted if not)."""
        if not self._for_us(msg.target_system, msg.target_component):
            self.counters["other_target"] += 1
            return False
        return self._gcs_allowed(msg)

    def _on_rc_override(self, msg, link) -> None:
        if not self._from_our_gcs(msg):
            return
        changed = False
        bad = 0
        for ch in range(1, 19):
            v = getattr(msg, f"chan{ch}_raw")
            if ch <= 8:
                if v == UINT16_MAX:
                    continue           # ignore this field
                if v == 0:
                    if self._override[ch] is not None:
                        self._override[ch] = None   # release to the (failsafe) default
                        changed = True
                    continue
            else:
                if v in (0, UINT16_MAX):
                    continue
                if v == UINT16_MAX - 1:
                    if self._override[ch] is not None:
                        self._override[ch] = None
                        changed = True
                    continue
            if not PWM_VALID_US[0] <= v <= PWM_VALID_US[1]:
                bad += 1
                if not PWM_CLAMP_US[0] <= v <= PWM_CLAMP_US[1]:
                    continue           # far out of range: ignored
                v = clamp(v, *PWM_VALID_US)
            if self._override[ch] != v:
                self._override[ch] = int(v)
                changed = True
        if bad:
            self.counters["pwm_out_of_range"] += 1
        self._input_received()
        if changed:
            self._apply_pwm()

    def _on_manual_control(self, msg, link) -> None:
        if msg.target not in (0, self.sysid):
            self.counters["other_target"] += 1
            return
        if not self._gcs_allowed(msg):
            return
        ch = self._axis_channels()
        out_of_range = False
        updates = {}
        for axis, raw, lo, hi in (("pitch", msg.x, -1000, 1000), ("roll", msg.y, -1000, 1000),
                                  ("collective", msg.z, -1000, 1000), ("yaw", msg.r, -1000, 1000)):
            if raw == INT16_MAX:
                if self._override[ch[axis]] is not None:
                    updates[axis] = None
                continue
            if not lo <= raw <= hi:
                out_of_range = True
                raw = clamp(raw, lo, hi)
            if axis == "pitch":
                value = -raw / 1000.0      # x > 0 is stick forward = nose down = pitch stick negative
            elif axis == "collective":
                value = max(raw, 0) / 1000.0
            else:
                value = raw / 1000.0
            updates[axis] = value
        if out_of_range:
            self.counters["manual_out_of_range"] += 1
        sticks = {a: v for a, v in updates.items() if v is not None}
        pwm = sticks_to_pwm({**{"roll": 0.0, "pitch": 0.0, "collective": 0.0, "yaw": 0.0}, **sticks},
                            self.sim.params)
        for axis, v in updates.items():
            self._override[ch[axis]] = None if v is None else int(round(pwm[ch[axis]]))
        self._input_received()
        self._apply_pwm()
