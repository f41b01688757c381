"""ArduPilot over MAVLink: the :class:`Link` the phases fly through, and the :class:`CollectivePilot`.

:class:`Link` reads messages into the latest state and recorded tracks, keeps the simulation clock
from ArduPilot's own ``time_boot_ms`` (so every wait and every metric is in simulation seconds and a
flight behaves the same at any ``--speedup``), re-sends RC overrides while they are held, and sets
modes, arms, reads and sets parameters and uploads missions. :class:`CollectivePilot` holds a height
through the collective stick in a manual-throttle mode (and optionally a point through the cyclic).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import TYPE_CHECKING

from .ardupilot_facts import CENTRE_US, IGNORE, LOW_US, MODES, ArduPilotError

if TYPE_CHECKING:   # the annotation only: the harness builds the Link
    from .ardupilot_harness import Harness


# ----------------------------------------------------------------------------------------------- MAVLink
@dataclasses.dataclass
class Sample:
    t_s: float
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


class Link:
    """ArduPilot over pymavlink: state, tracks, the simulation clock, overrides, modes, arming, missions."""

    #: RC override re-sent at this simulation-time interval while held (RC_OVERRIDE_TIME is 3 s)
    OVERRIDE_EVERY_S = 0.1

    def __init__(self, mav, harness: Harness):
        self.mav, self.h = mav, harness
        self.t_s = 0.0                       # ArduPilot's time_boot_ms, s
        self.heartbeat = None
        self.armed = False
        self.mode: int | None = None
        self.last: dict = {}
        self.texts: list = []                # (t_s, text)
        self.acks: dict = {}                 # command -> (t_s, result)
        self.track: list[Sample] = []
        self.att: list = []                  # (t_s, roll, pitch, yaw) rad
        self.reached: dict = {}              # mission seq -> t_s
        self.override = [IGNORE] * 8
        self._sent_at = -1.0
        self._wall_sent = 0.0
        self.on_position = None              # callback(Sample), e.g. a collective pilot

    @property
    def pos(self) -> Sample | None:
        return self.track[-1] if self.track else None

    def close(self) -> None:
        try:
            self.mav.close()
        except OSError:
            pass

    # -- reading
    def pump(self, wall_timeout_s: float = 0.05) -> None:
        m = self.mav.recv_match(blocking=True, timeout=wall_timeout_s)
        while m is not None:
            self._take(m)
            m = self.mav.recv_msg()
        self._resend()

    def _take(self, m) -> None:
        kind = m.get_type()
        if kind == "BAD_DATA":
            return
        if m.get_srcSystem() != 1:
            return
        tb = getattr(m, "time_boot_ms", None)
        if tb is not None and tb / 1000.0 > self.t_s:
            self.t_s = tb / 1000.0
        self.last[kind] = m
        if kind == "HEARTBEAT":
            if m.get_srcComponent() != 1 or m.type == 6:    # the autopilot, not a GCS
                return
            self.heartbeat = m
            self.armed = bool(m.base_mode & 128)
            self.mode = m.custom_mode
        elif kind == "STATUSTEXT":
            self.texts.append((self.t_s, m.text))
            self.h.echo(f"  [{self.t_s:7.2f} s] ArduPilot: {m.text}")
        elif kind == "LOCAL_POSITION_NED":
            s = Sample(self.t_s, m.x, m.y, m.z, m.vx, m.vy, m.vz)
            self.track.append(s)
            if self.on_position is not None:
                self.on_position(s)
        elif kind == "ATTITUDE":
            self.att.append((self.t_s, m.roll, m.pitch, m.yaw))
        elif kind == "COMMAND_ACK":
            self.acks[m.command] = (self.t_s, m.result)
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.setdefault(m.seq, self.t_s)

    def wait(self, cond, timeout_s: float, what: str, *, fail=None) -> float:
        """Read until ``cond()``; :class:`ArduPilotError` after ``timeout_s`` of simulation time (or a wall
        time of several times that at the speedup, if the clock stops) naming ``what``."""
        t0, wall_end = self.t_s, time.monotonic() + 30.0 + 4.0 * timeout_s / self.h.speedup
        while not cond():
            self.h.check_alive()
            if self.t_s - t0 > timeout_s or time.monotonic() > wall_end:
                raise ArduPilotError(fail() if fail else f"ArduPilot: no {what} within {timeout_s:g} s")
            self.pump()
        return self.t_s - t0

    def hold(self, seconds: float) -> None:
        t0 = self.t_s
        self.wait(lambda: self.t_s - t0 >= seconds, seconds + 30, f"{seconds:g} s of flight")

    def texts_since(self, t_s: float) -> list[str]:
        return [x for t, x in self.texts if t >= t_s]

    # -- sending
    def rc(self, **channels) -> None:
        """Hold RC overrides: ``rc(ch1=1500, ch3=1000, ch8=1000)``; None gives the channel back."""
        for k, v in channels.items():
            n = int(k[2:])
            if not 1 <= n <= 8 or n == 5:
                raise ValueError(f"rc: channel {n} is not overridden (1-4, 6-8; 5 is the mode switch)")
            self.override[n - 1] = IGNORE if v is None else int(round(min(max(v, 800), 2200)))
        self._resend(force=True)

    def _resend(self, force: bool = False) -> None:
        if all(v == IGNORE for v in self.override):
            return
        now = time.monotonic()
        if force or self.t_s - self._sent_at >= self.OVERRIDE_EVERY_S or now - self._wall_sent > 0.5:
            self.mav.mav.rc_channels_override_send(1, 1, *self.override)
            self._sent_at, self._wall_sent = self.t_s, now

    def command(self, cmd: int, *p, timeout_s: float = 5.0) -> int:
        """COMMAND_LONG; the result of its COMMAND_ACK (MAV_RESULT, 0 accepted)."""
        p = list(p) + [0.0] * (7 - len(p))
        sent = self.t_s
        self.acks.pop(cmd, None)
        self.mav.mav.command_long_send(1, 1, cmd, 0, *p)
        self.wait(lambda: cmd in self.acks and self.acks[cmd][0] >= sent, timeout_s, f"answer to command {cmd}")
        return self.acks[cmd][1]

    def set_mode(self, name: str, timeout_s: float = 5.0) -> bool:
        """MAV_CMD_DO_SET_MODE (never channel 5); True once the heartbeat shows the mode."""
        number = MODES[name]
        if self.command(176, 1, number, timeout_s=timeout_s) != 0:    # MAV_CMD_DO_SET_MODE, custom mode
            return False
        self.wait(lambda: self.mode == number, timeout_s + 3, f"heartbeat in {name}")
        return True

    def arm(self, timeout_s: float = 5.0) -> int:
        result = self.command(400, 1, timeout_s=timeout_s)               # MAV_CMD_COMPONENT_ARM_DISARM
        if result == 0:
            self.wait(lambda: self.armed, timeout_s + 3, "armed heartbeat")
        return result

    def param(self, name: str, timeout_s: float = 5.0) -> float:
        """One parameter's value (PARAM_REQUEST_READ)."""
        self.last.pop("PARAM_VALUE", None)
        self.mav.mav.param_request_read_send(1, 1, name.encode(), -1)

        def got():
            m = self.last.get("PARAM_VALUE")
            return m is not None and m.param_id == name
        self.wait(got, timeout_s, f"value of {name}")
        return float(self.last["PARAM_VALUE"].param_value)

    def set_param(self, name: str, value: float, timeout_s: float = 5.0) -> None:
        self.last.pop("PARAM_VALUE", None)
        self.mav.mav.param_set_send(1, 1, name.encode(), float(value), 9)    # MAV_PARAM_TYPE_REAL32

        def got():
            m = self.last.get("PARAM_VALUE")
            return m is not None and m.param_id == name and abs(m.param_value - value) <= 1e-4 * max(1, abs(value))
        self.wait(got, timeout_s, f"{name} set to {value:g}")

    def upload_mission(self, items: list[tuple], timeout_s: float = 10.0) -> None:
        """Mission items (frame, command, p1..p4, lat_e7, lon_e7, alt), item 0 the home placeholder."""
        n = len(items)
        self.last.pop("MISSION_ACK", None)
        self.mav.mav.mission_count_send(1, 1, n, 0)
        sent = set()

        def step():
            for kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                r = self.last.pop(kind, None)
                if r is not None and r.seq < n:
                    frame, cmd, p1, p2, p3, p4, x, y, z = items[r.seq]
                    self.mav.mav.mission_item_int_send(1, 1, r.seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0)
                    sent.add(r.seq)
            return "MISSION_ACK" in self.last
        self.wait(step, timeout_s, "mission upload")
        ack = self.last["MISSION_ACK"]
        if ack.type != 0 or len(sent) != n:
            raise ArduPilotError(f"ArduPilot refused the mission (MISSION_ACK type {ack.type}, "
                                 f"{len(sent)} of {n} items asked for)")


# ----------------------------------------------------------------------------------------------- pilots
class CollectivePilot:
    """Holds a height through the collective stick (ch3) in a manual-throttle mode (STABILIZE, SYSTEMID).

    A PID on the altitude above the EKF origin (-z of LOCAL_POSITION_NED, m) and the climb rate
    (-vz, m/s) around the hover stick (H_COL_HOVER), 0..1 of the stick: ArduPilot's STABILIZE
    collective curve (IM_STB_COL_1..4, 0/40/60/100 % by default, AC_InputManager_Heli.h) is the
    identity, so one unit of stick is the whole collective range (H_COL_MIN..H_COL_MAX, 14 deg),
    roughly 20 m/s^2 of thrust near hover. The gains were set from that estimate; flown, they held
    the height within 0.07 m over STABILIZE's 27 s and 0.32 m under a collective chirp.
    Optionally a cyclic pilot too (ch1, ch2: lean angle targets of STABILIZE-like modes) that
    pulls the helicopter slowly back to a point, below the chirp's band.
    """

    KP, KD, KI = 0.06, 0.08, 0.02         # stick per m, per m/s, per m s
    I_LIMIT = 0.15
    #: cyclic hold: desired acceleration -KP_XY x - KD_XY v (m/s^2), over g to a lean angle
    KP_XY, KD_XY = 0.08, 0.4

    def __init__(self, link: Link, alt_m: float, hover_stick: float, *, hold_xy: tuple | None = None,
                 angle_max_deg: float = 30.0):
        self.link, self.alt_m, self.hover = link, alt_m, hover_stick
        self.integral, self.t_last = 0.0, None
        self.hold_xy, self.angle_max = hold_xy, math.radians(angle_max_deg)

    def __call__(self, s: Sample) -> None:
        dt = 0.0 if self.t_last is None else max(0.0, s.t_s - self.t_last)
        self.t_last = s.t_s
        err = self.alt_m - (-s.z)
        self.integral = min(max(self.integral + self.KI * err * dt, -self.I_LIMIT), self.I_LIMIT)
        stick = self.hover + self.KP * err + self.KD * s.vz + self.integral
        ch = {"ch3": LOW_US + 1000 * min(max(stick, 0.0), 1.0)}
        if self.hold_xy is not None:
            ax = -self.KP_XY * (s.x - self.hold_xy[0]) - self.KD_XY * s.vx
            ay = -self.KP_XY * (s.y - self.hold_xy[1]) - self.KD_XY * s.vy
            yaw = self.link.att[-1][3] if self.link.att else 0.0
            fwd = math.cos(yaw) * ax + math.sin(yaw) * ay           # body forward / right acceleration
            right = -math.sin(yaw) * ax + math.cos(yaw) * ay
            pitch = -math.atan2(fwd, 9.80665)                     # nose down to accelerate forward
            roll = math.atan2(right, 9.80665)
            ch["ch1"] = CENTRE_US + 500 * min(max(roll / self.angle_max, -0.3), 0.3)
            ch["ch2"] = CENTRE_US + 500 * min(max(pitch / self.angle_max, -0.3), 0.3)   # stick back = nose up
        self.link.override[2] = int(round(ch["ch3"]))
        if "ch1" in ch:
            self.link.override[0] = int(round(ch["ch1"]))
            self.link.override[1] = int(round(ch["ch2"]))
