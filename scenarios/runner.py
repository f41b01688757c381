"""Fly a scenario against a live vehicle through MAVSDK (mavsdk 4.x, the native binding).

A scenario is a :class:`scenarios.mission.Mission` (the API a scenario author writes
against, with a worked example); this module is the transport that flies one.

Pieces
------
- :class:`VehicleProcess`: starts ``heli-sitl run --lockstep`` as a child
  process on loopback (its own UDP port, no TCP server), and always stops it.
- :class:`Connection`: one MAVSDK instance listening on ``udpin://``; the
  plugins we use (MavlinkDirect for raw messages and RC_CHANNELS_OVERRIDE,
  ManualControl, Action, Param); every blocking call is bounded by a timeout.
- :class:`Flight`: the frame loop. A reading (ATTITUDE and LOCAL_POSITION_NED of
  one ``time_boot_ms``) goes to the scenario's :meth:`~scenarios.mission.Mission.on_frame`, whose
  sticks go out at once; then a lockstep grant (SYSTEM_TIME with
  ``time_unix_usec = 0``) lets the vehicle run one more 20 ms frame. The grant is
  paced to ``speedup`` times real time (``None``: as fast as the round trip
  allows). Because the vehicle only advances when granted and handles our sticks
  before the grant that follows them, a scenario with a given seed produces the
  same flight, byte for byte in the tlog, at any speedup.

Against a vehicle that is not in lockstep (``--connect`` to one started by
hand) the grants are ignored by it, and the scenario still paces itself by
``time_boot_ms``; only the determinism is lost (the round-trip delay then varies).

Scenario clock: only the vehicle's ``time_boot_ms``. Wall-clock time is used
for nothing but timeouts.
"""

from __future__ import annotations

import json
import logging
import math
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

# the Mission API (scenarios.mission) is re-exported: scenarios and the campaign engine import it from here too
from scenarios.mission import Mission, MissionIO, Truth  # noqa: F401
from sitl.errors import HeliSitlError
from sitl.geodesy import ned_from_geodetic
from sitl.params import load_params
from sitl.sensors import FRAME_S
from sitl.sticks import channel_map, stick_to_pwm

log = logging.getLogger("heli_sitl.scenario")

FRAME_MS = int(round(FRAME_S * 1000))
UINT16_MAX = 65535


class ScenarioError(HeliSitlError):
    """A scenario could not run (no vehicle, lost link, timeout); the message says why."""


# ---------------------------------------------------------------------------
# The vehicle process
# ---------------------------------------------------------------------------

def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class VehicleProcess:
    """``heli-sitl run`` as a child process, sending only to ``127.0.0.1:port``.

    Parameters
    ----------
    port : int
        UDP port the scenario listens on (the vehicle's only ``--out``).
    stand, seed, params, tlog, fidelity : as ``heli-sitl run``
    lockstep : bool
        Start with ``--lockstep`` (default; the scenario grants time).
    speedup : float
        Passed as ``--speedup`` when not in lockstep.
    extra_args : sequence of str
        More ``heli-sitl run`` arguments.
    """

    def __init__(self, port: int, *, stand: str = "free", seed: int = 0, params: str | None = None,
                 tlog: str | None = None, fidelity: str = "averaged", lockstep: bool = True, speedup: float = 1.0,
                 extra_args=(), start_timeout_s: float = 30.0):
        self.port = port
        self.start_timeout_s = start_timeout_s
        self._dir = tempfile.mkdtemp(prefix="heli-scn-")
        self.ready_file = os.path.join(self._dir, "ready")
        self.log_path = os.path.join(self._dir, "vehicle.log")
        args = [sys.executable, "-m", "heli_sitl.cli", "run", "--out", f"udp:127.0.0.1:{port}", "--tcp", "none",
                "--stand", stand, "--seed", str(int(seed)), "--fidelity", fidelity, "--no-status",
                "--ready-file", self.ready_file]
        if lockstep:
            args.append("--lockstep")
        else:
            args += ["--speedup", repr(float(speedup))]
        if params:
            args += ["--params", str(params)]
        if tlog:
            args += ["--tlog", str(tlog)]
        self.args = args + list(extra_args)
        self.proc: subprocess.Popen | None = None

    def start(self) -> "VehicleProcess":
        self._logf = open(self.log_path, "wb")
        self.proc = subprocess.Popen(self.args, stdout=self._logf, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            if os.path.exists(self.ready_file):
                return self
            if self.proc.poll() is not None:
                raise ScenarioError(f"the vehicle process exited at start (status {self.proc.returncode}): "
                                    f"{self.log_tail()}")
            time.sleep(0.02)
        self.stop()
        raise ScenarioError(f"the vehicle process was not ready within {self.start_timeout_s:g} s: {self.log_tail()}")

    def log_tail(self, n: int = 800) -> str:
        try:
            with open(self.log_path, "rb") as f:
                data = f.read()
        except OSError:
            return ""
        return data[-n:].decode("utf-8", "replace").strip()

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after ``timeout_s``; returns the exit status."""
        p = self.proc
        rc = None
        if p is not None:
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGTERM)
                    rc = p.wait(timeout=timeout_s)
                except subprocess.TimeoutExpired:
                    p.kill()
                    rc = p.wait(timeout=timeout_s)
                except ProcessLookupError:
                    rc = p.poll()
            else:
                rc = p.returncode
        if getattr(self, "_logf", None):
            self._logf.close()
            self._logf = None
        return rc

    def cleanup(self) -> None:
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


# ---------------------------------------------------------------------------
# MAVSDK
# ---------------------------------------------------------------------------

def _bounded(fn, timeout_s: float, what: str):
    """Run a blocking MAVSDK call in a helper thread; ScenarioError if it does not return in time."""
    box = {}

    def work():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed back to the caller
            box["error"] = exc

    th = threading.Thread(target=work, name=f"mavsdk-{what}", daemon=True)
    th.start()
    th.join(timeout_s)
    if th.is_alive():
        raise ScenarioError(f"{what}: no answer from the vehicle within {timeout_s:g} s")
    if "error" in box:
        raise ScenarioError(f"{what} failed: {box['error']}")
    return box.get("value")


_MAVSDK_LOG = logging.getLogger("heli_sitl.mavsdk")
_mavsdk_log_routed = False


def _route_mavsdk_log() -> None:
    """Send MAVSDK's own log lines to Python logging (debug/info/warning/error) instead of the terminal."""
    global _mavsdk_log_routed
    if _mavsdk_log_routed:
        return
    from mavsdk import LogLevel, log_subscribe  # start-up time

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.DEBUG, LogLevel.WARN: logging.INFO,
              LogLevel.ERROR: logging.WARNING}

    def handler(level, message, file, line):
        _MAVSDK_LOG.log(levels.get(level, logging.INFO), "%s", message)
        return True

    log_subscribe(handler)
    _mavsdk_log_routed = True


class Connection:
    """A MAVSDK ground-station connection to one vehicle.

    Parameters
    ----------
    url : str
        MAVSDK connection URL, e.g. ``udpin://127.0.0.1:14540``.
    """

    def __init__(self, url: str):
        from mavsdk import ComponentType, Configuration, Mavsdk  # start-up time

        _route_mavsdk_log()
        self.url = url
        self._override_msg = None
        self._grant_msg = None
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self.mavsdk = Mavsdk(cfg)
        self.system = None
        self.sysid = None
        self._subs = []
        try:
            self._conn = self.mavsdk.add_any_connection_with_handle(url)
        except Exception as exc:  # noqa: BLE001 - MAVSDK raises plain exceptions
            self.close()
            raise ScenarioError(f"cannot open MAVSDK connection {url!r}: {exc}") from None

    def wait_vehicle(self, timeout_s: float) -> None:
        """Wait for the first autopilot's heartbeat; ScenarioError after ``timeout_s``."""
        from mavsdk.plugins.action import Action  # start-up time
        from mavsdk.plugins.manual_control import ManualControl  # start-up time
        from mavsdk.plugins.mavlink_direct import MavlinkDirect  # start-up time
        from mavsdk.plugins.param import Param  # start-up time

        system = self.mavsdk.first_autopilot(float(timeout_s))
        if system is None:
            raise ScenarioError(f"no vehicle heartbeat on {self.url} within {timeout_s:g} s")
        self.system = system
        self.sysid = system.get_system_id()
        self.direct = MavlinkDirect(system)
        self.action = Action(system)
        self.manual = ManualControl(system)
        self.param = Param(system)

    def subscribe(self, name: str, callback) -> None:
        """``callback(fields: dict)`` for each ``name`` message (on MAVSDK's thread)."""

        def cb(msg, _ud):
            try:
                callback(json.loads(msg.fields_json))
            except Exception:  # noqa: BLE001 - never let a parse error kill MAVSDK's thread
                log.exception("error handling %s", name)

        self._subs.append(self.direct.subscribe_message(name, cb))

    def send(self, name: str, fields: dict) -> None:
        """Send a message by name with JSON fields (MavlinkDirect)."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage  # start-up time

        msg = MavlinkMessage(message_name=name, system_id=0, component_id=0, target_system_id=self.sysid,
                             target_component_id=1, fields_json=json.dumps(fields))
        self.direct.send_message(msg)

    def rc_override(self, pwm: dict) -> None:
        """RC_CHANNELS_OVERRIDE with ``{channel: us}``; other channels 1-8 'ignore', 9-18 'ignore'."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage  # start-up time

        if self._override_msg is None:
            self._override_msg = MavlinkMessage(message_name="RC_CHANNELS_OVERRIDE", system_id=0, component_id=0,
                                                target_system_id=self.sysid, target_component_id=1)
        chans = [UINT16_MAX] * 8 + [0] * 10
        for ch, us in pwm.items():
            chans[int(ch) - 1] = int(round(us))
        # the JSON by hand: this runs every frame on the critical path
        self._override_msg.fields_json = (
            '{"target_system":%d,"target_component":1,' % self.sysid
            + ",".join(f'"chan{i + 1}_raw":{v}' for i, v in enumerate(chans)) + "}")
        self.direct.send_message(self._override_msg)

    def grant(self, t_ms: int) -> None:
        """Lockstep grant: the vehicle may run up to ``t_ms`` of simulation time."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage  # start-up time

        if self._grant_msg is None:
            self._grant_msg = MavlinkMessage(message_name="SYSTEM_TIME", system_id=0, component_id=0,
                                             target_system_id=self.sysid, target_component_id=1)
        self._grant_msg.fields_json = '{"time_unix_usec":0,"time_boot_ms":%d}' % int(t_ms)
        self.direct.send_message(self._grant_msg)

    def arm(self, timeout_s: float = 10.0) -> str:
        """Arm with MAVSDK's Action plugin; see :meth:`_arm_disarm`. Returns how it was done."""
        return self._arm_disarm(True, timeout_s)

    def disarm(self, timeout_s: float = 10.0) -> str:
        return self._arm_disarm(False, timeout_s)

    def _arm_disarm(self, arm: bool, timeout_s: float) -> str:
        """``Action.arm()`` / ``disarm()``; if the vehicle denies it, COMMAND_LONG with zeros.

        MAVSDK's Action fills the unused params of MAV_CMD_COMPONENT_ARM_DISARM
        with NaN (param2..7), which a strict vehicle may deny; then the same
        command is sent again through MavlinkDirect with param2..7 = 0.
        """
        what = "arm" if arm else "disarm"
        try:
            _bounded(self.action.arm if arm else self.action.disarm, timeout_s, what)
            return "action"
        except ScenarioError as exc:
            if "DENIED" not in str(exc):
                raise
            first = str(exc)
        from mavsdk.plugins.mavlink_direct import MavlinkMessage  # start-up time

        fields = {"target_system": self.sysid, "target_component": 1, "command": 400, "confirmation": 0,
                  "param1": 1.0 if arm else 0.0, "param2": 0.0, "param3": 0.0, "param4": 0.0, "param5": 0.0,
                  "param6": 0.0, "param7": 0.0}
        cmd = MavlinkMessage(message_name="COMMAND_LONG", system_id=0, component_id=0,
                             target_system_id=self.sysid, target_component_id=1, fields_json=json.dumps(fields))
        ack = _bounded(lambda: self.direct.send_command(cmd), timeout_s, f"{what} (COMMAND_LONG)")
        result = json.loads(ack.fields_json or "{}").get("result")
        if result != 0:
            raise ScenarioError(f"{what} refused by the vehicle: {first}; COMMAND_LONG with zero params: "
                                f"result {result}")
        log.warning("%s: Action plugin was denied (%s); done with COMMAND_LONG and zero params instead", what, first)
        return "command_long"

    def set_param(self, name: str, value: float, timeout_s: float = 10.0) -> None:
        _bounded(lambda: self.param.set_param_float(name, float(value)), timeout_s, f"set parameter {name}")

    def close(self) -> None:
        for h in self._subs:
            try:
                self.direct.unsubscribe_message(h)
            except Exception:  # noqa: BLE001
                pass
        self._subs = []
        m, self.mavsdk = getattr(self, "mavsdk", None), None
        if m is not None:
            m.destroy()


# ---------------------------------------------------------------------------
# The frame loop (the Mission API it calls is scenarios.mission)
# ---------------------------------------------------------------------------

def pwm_from_sticks(sticks: dict, chan: dict) -> dict:
    """Normalised sticks -> ``{channel: us}`` on the channels ``chan`` ({axis: channel},
    :func:`sitl.sticks.channel_map`), through the one mapping :func:`sitl.sticks.stick_to_pwm`."""
    return {chan[a]: stick_to_pwm(sticks[a], centred=a != "collective") for a in ("roll", "pitch", "collective", "yaw")}


class Flight:
    """Runs a :class:`Mission` over a :class:`Connection` (see module docstring).

    Threads: MAVSDK's callback thread assembles readings and runs the mission's
    :meth:`Mission.on_frame` and the sticks and grant at once (the fast path, one
    thread hop less per frame); the calling thread sleeps for pacing, runs the
    mission's blocking requests (arm, parameters) between frames, and watches
    for a stalled or lost vehicle.
    """

    def __init__(self, conn: Connection, mission: Mission, *, speedup: float | None = None,
                 stall_timeout_s: float = 10.0, home=None, regrant_s: float = 0.5):
        self.conn = conn
        self.mission = mission
        self.speedup = speedup if speedup and speedup > 0 else None
        self.stall_timeout_s = stall_timeout_s
        self.regrant_s = regrant_s
        params = mission.params if mission.params is not None else load_params()
        # the transmitter's channel map, read once (sticks_to_pwm is the reference: see tests)
        chan = channel_map(params)
        self._pwm = lambda s: pwm_from_sticks(s, chan)
        #: geodetic origin for SIM_STATE -> NED; asked of the vehicle (HOME_POSITION) at start
        self.home = home
        self.q: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._half: dict[int, dict] = {}
        self.pending_actions: list = []
        self.sending = True
        self.frames = 0
        self.t_ms = None
        self.t_first_ms = None
        self.granted_ms = 0
        self.wall_start = None
        self.wall_end = None
        self.last_frame_wall = None
        self.callback_errors = 0
        self._last_text_id = 0
        self.io = MissionIO(self)
        self._done = threading.Event()

    # -- MAVSDK's callback thread ---------------------------------------------
    def _on_attitude(self, f):
        self._pair(int(f["time_boot_ms"]), "att", (f["roll"], f["pitch"], f["yaw"]))

    def _on_lpn(self, f):
        self._pair(int(f["time_boot_ms"]), "pos", (f["x"], f["y"], f["z"]))

    def _pair(self, t_ms, key, value):
        slot = self._half.setdefault(t_ms, {})
        slot[key] = value
        if len(slot) == 2:
            del self._half[t_ms]
            for old in [k for k in self._half if k < t_ms]:
                del self._half[old]
            self._guarded(self._frame, t_ms, slot["pos"], slot["att"])

    def _on_sim_state(self, f):
        self._guarded(lambda: self.mission.on_truth(self._truth(f)))

    def _on_statustext(self, f):
        # MAVLink 2 splits long texts into chunks sharing a non-zero id; join them.
        text, sid = f.get("text", ""), int(f.get("id", 0) or 0)

        def note():
            # In lockstep anything after frame k was sent on the way to frame k + 1.
            t = ((self.t_ms or 0) + FRAME_MS) / 1000.0
            texts = self.mission.statustext
            if sid and self._last_text_id == sid and texts:
                texts[-1] = (texts[-1][0], texts[-1][1] + text)
            else:
                texts.append((t, text))
            self._last_text_id = sid
        self._guarded(note)

    def _on_heartbeat(self, f):
        self.mission.armed = bool(int(f.get("base_mode", 0)) & 128)

    def _on_ext_state(self, f):
        self.mission.landed_state = f.get("landed_state")

    def _guarded(self, fn, *args):
        with self._lock:
            if self._done.is_set():
                return
            try:
                fn(*args)
            except Exception as exc:  # noqa: BLE001 - a scenario bug must end the flight, not hang it
                self.callback_errors += 1
                log.exception("scenario error")
                self.mission.fail(f"scenario error: {type(exc).__name__}: {exc}")
            if self.mission.finished:
                self._done.set()
                self.q.put(None)

    def _frame(self, t_ms, pos, att):
        m = self.mission
        if self.t_ms is not None and t_ms <= self.t_ms:
            return  # duplicate or stale
        if self.t_ms is None and t_ms < FRAME_MS:
            return  # the t = 0 frame races our subscription: always start at the first granted frame
        self.t_ms = t_ms
        if self.t_first_ms is None:
            self.t_first_ms = t_ms
        self.frames += 1
        self.last_frame_wall = time.monotonic()
        t_s = t_ms / 1000.0
        if t_s > m.max_sim_s:
            m.fail(f"not finished by simulation time {m.max_sim_s:g} s")
            return
        sticks = m.on_frame(t_s, np.asarray(pos, float), np.asarray(att, float), self.io)
        if sticks is not None and self.sending:
            if m.input == "manual":
                # MANUAL_CONTROL: x forward (= -pitch stick), y roll, z collective 0..1, r yaw
                self.conn.manual.set_manual_control_input(
                    float(-sticks["pitch"]), float(sticks["roll"]), float(sticks["collective"]), float(sticks["yaw"]))
            else:
                self.conn.rc_override(self._pwm(sticks))
        if m.finished:
            return
        nxt = t_ms + FRAME_MS
        if self.pending_actions or self.speedup:
            # blocking requests and pacing happen on the other thread, then it grants
            actions, self.pending_actions = self.pending_actions, []
            self.q.put((nxt, actions))
        else:
            self._grant(nxt)

    # -- the calling thread ------------------------------------------------------
    def run(self, wall_timeout_s: float) -> dict:
        c = self.conn
        m = self.mission
        if self.home is None:
            self.fetch_home()
        m.on_start(self.io)
        pending = self.pending_actions
        self.pending_actions = []
        self._do_actions(pending)
        c.subscribe("SIM_STATE", self._on_sim_state)
        c.subscribe("STATUSTEXT", self._on_statustext)
        c.subscribe("HEARTBEAT", self._on_heartbeat)
        c.subscribe("EXTENDED_SYS_STATE", self._on_ext_state)
        c.subscribe("LOCAL_POSITION_NED", self._on_lpn)
        c.subscribe("ATTITUDE", self._on_attitude)
        self.wall_start = time.monotonic()
        self.cpu_start = time.process_time()
        self.last_frame_wall = self.wall_start
        deadline = self.wall_start + wall_timeout_s
        # The vehicle may have sent its t = 0 frame before we subscribed: ask for the next.
        self._grant(FRAME_MS)
        while not self._done.is_set():
            now = time.monotonic()
            if now > deadline:
                self._end(f"wall-clock timeout: {wall_timeout_s:g} s passed at simulation time "
                          f"{(self.t_ms or 0) / 1000:.2f} s (the vehicle is too slow or stalled)")
                break
            try:
                item = self.q.get(timeout=min(self.regrant_s, max(deadline - now, 0.01)))
            except queue.Empty:
                idle = time.monotonic() - self.last_frame_wall
                if idle > self.stall_timeout_s:
                    self._end(f"lost the vehicle: no telemetry for {idle:.1f} s (last frame at simulation "
                              f"time {(self.t_ms or 0) / 1000:.2f} s)")
                    break
                if idle > self.regrant_s:
                    self._grant(self.granted_ms, force=True)  # a grant may have been lost: repeat it
                continue
            if item is None:
                continue
            nxt, actions = item
            self._do_actions(actions)
            if self.speedup:
                delay = self.wall_start + (nxt / 1000.0) / self.speedup - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            if not self._done.is_set():
                self._grant(nxt)
        self.wall_end = time.monotonic()
        self.cpu_end = time.process_time()
        return self.summary()

    def _end(self, reason):
        with self._lock:
            self.mission.fail(reason)
            self._done.set()

    def _do_actions(self, actions):
        for kind, args in actions:
            err = None
            try:
                if kind == "arm":
                    self.conn.arm()
                elif kind == "disarm":
                    self.conn.disarm()
                elif kind == "param":
                    self.conn.set_param(*args)
            except ScenarioError as exc:
                err = str(exc)
            with self._lock:
                self.mission.on_action_done(kind, err)
                if self.mission.finished:
                    self._done.set()

    def _grant(self, t_ms, force=False):
        if t_ms > self.granted_ms or force:
            self.granted_ms = max(self.granted_ms, t_ms)
            try:
                self.conn.grant(self.granted_ms)
            except Exception as exc:  # noqa: BLE001 - MAVSDK raises if the system vanished
                log.warning("grant failed: %s", exc)

    def fetch_home(self, timeout_s: float = 5.0) -> None:
        """Ask the vehicle for HOME_POSITION (MAV_CMD_REQUEST_MESSAGE) and keep it as the NED origin."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage  # start-up time

        got = threading.Event()

        def on_home(f):
            self.home = (f["latitude"] * 1e-7, f["longitude"] * 1e-7, f["altitude"] * 1e-3)
            got.set()

        self.conn.subscribe("HOME_POSITION", on_home)
        fields = {"target_system": self.conn.sysid, "target_component": 1, "command": 512, "confirmation": 0,
                  "param1": 242.0, "param2": 0.0, "param3": 0.0, "param4": 0.0, "param5": 0.0, "param6": 0.0,
                  "param7": 0.0}
        cmd = MavlinkMessage(message_name="COMMAND_LONG", system_id=0, component_id=0,
                             target_system_id=self.conn.sysid, target_component_id=1, fields_json=json.dumps(fields))
        try:
            _bounded(lambda: self.conn.direct.send_command(cmd), timeout_s, "request HOME_POSITION")
        except ScenarioError as exc:
            log.warning("%s", exc)
        if not got.wait(timeout_s) and self.home is None:
            raise ScenarioError(f"the vehicle sent no HOME_POSITION within {timeout_s:g} s (needed to judge by "
                                "SIM_STATE)")

    def _truth(self, f) -> Truth:
        lat0, lon0, alt0 = self.home
        lat = f["lat_int"] * 1e-7 if f.get("lat_int") else f["lat"]
        lon = f["lon_int"] * 1e-7 if f.get("lon_int") else f["lon"]
        north, east = (float(v) for v in ned_from_geodetic(lat, lon, lat0, lon0))
        down = alt0 - f["alt"]
        t = (self.t_ms or 0) / 1000.0
        return Truth(t, np.array([north, east, down]), np.array([f["roll"], f["pitch"], f["yaw"]]),
                     np.array([f["vn"], f["ve"], f["vd"]]))

    def summary(self) -> dict:
        wall = (self.wall_end or time.monotonic()) - (self.wall_start or time.monotonic())
        sim = (self.t_ms or 0) / 1000.0
        elapsed = ((self.t_ms or 0) - (self.t_first_ms or 0)) / 1000.0
        cpu = getattr(self, "cpu_end", time.process_time()) - getattr(self, "cpu_start", time.process_time())
        return {"sim_time_s": sim, "sim_elapsed_s": elapsed, "wall_s": wall, "frames": self.frames,
                "speedup_achieved": elapsed / wall if wall > 0 else math.inf,
                "client_cpu_ms_per_frame": 1000.0 * cpu / self.frames if self.frames else None}


# ---------------------------------------------------------------------------
# One call: start (or connect), fly, judge
# ---------------------------------------------------------------------------

def run_mission(mission: Mission, *, connect: str | None = None, speedup: float | None = None,
                tlog: str | None = None, params_path: str | None = None, connect_timeout_s: float = 20.0,
                wall_timeout_s: float | None = None, vehicle_args=()) -> dict:
    """Fly ``mission`` and return its verdict.

    Parameters
    ----------
    mission : Mission
    connect : str, optional
        MAVSDK URL of a running vehicle (e.g. ``udpin://0.0.0.0:14540``); None starts
        one (lockstep, loopback, the mission's stand and seed).
    speedup : float, optional
        Pace to this many times real time; None or 0: as fast as possible.
    tlog : str, optional
        Path of the tlog the started vehicle writes (ignored with ``connect``).
    params_path : str, optional
        Parameter file for the started vehicle.
    wall_timeout_s : float, optional
        Give up after this much wall time (default: from ``max_sim_s`` at 1x, plus 60 s).

    Returns
    -------
    dict
        ``scenario, passed, metrics, reasons, sim_time_s, wall_s, speedup_achieved, tlog``.
    """
    if wall_timeout_s is None:
        pace = speedup if speedup else 1.0
        wall_timeout_s = mission.max_sim_s / min(pace, 1.0) + 60.0 if pace <= 1.0 else mission.max_sim_s / pace + 60.0
    proc = None
    conn = None
    started = time.monotonic()
    out = {"scenario": mission.name, "seed": mission.seed, "passed": False, "metrics": {}, "reasons": []}
    try:
        if connect:
            url = connect
        else:
            port = free_udp_port()
            url = f"udpin://127.0.0.1:{port}"
        # Listen before the vehicle starts: a lockstep vehicle sends its first
        # heartbeat at t = 0 and then waits for us.
        conn = Connection(url)
        if not connect:
            rate_args = [a for k, v in mission.rates.items() for a in ("--rate", f"{k}={v:g}")]
            proc = VehicleProcess(port, stand=mission.stand, seed=mission.seed, params=params_path, tlog=tlog,
                                  extra_args=list(rate_args) + list(vehicle_args)).start()
        conn.wait_vehicle(connect_timeout_s)
        flight = Flight(conn, mission, speedup=speedup)
        summary = flight.run(wall_timeout_s)
        out.update(summary)
        res = mission.result()
        out.update(passed=bool(res["passed"]), metrics=res.get("metrics", {}), reasons=res.get("reasons", []))
    except ScenarioError as exc:
        out["reasons"] = [str(exc)]
    finally:
        if conn is not None:
            conn.close()
        if proc is not None:
            rc = proc.stop()
            if rc not in (0, None, -signal.SIGTERM) and out["passed"]:
                out["reasons"].append(f"vehicle process exited with status {rc}")
            if not out["passed"] and proc.log_tail():
                out["vehicle_log_tail"] = proc.log_tail(400)
            proc.cleanup()
    out["tlog"] = tlog if tlog and not connect else None
    if tlog and connect:
        out.setdefault("notes", []).append("--tlog is written by the vehicle process: with --connect, start the "
                                           "vehicle with its own --tlog")
    out["total_wall_s"] = time.monotonic() - started
    return out
