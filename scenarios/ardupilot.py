"""Real ArduPilot (``arducopter-heli``) flying the helicopter: a harness and the ``fly`` sequence.

:class:`Harness` starts the physics (``heli-sitl run --ardupilot-json``, a subprocess) and
ArduPilot's SITL binary over it in a temporary directory (wiped parameters ``-w``; the stock
``copter-heli.parm`` of the binary's own source tree, then the file generated from the model,
:func:`mavlink_bridge.ardupilot_params.parameter_file`, then the run's own settings), connects
pymavlink to ArduPilot's ``tcp:127.0.0.1:5760`` and stops both on every exit path: ArduPilot
FIRST (once the physics stops answering, ArduPilot's SITL ignores SIGTERM), then the physics,
each as a process group, SIGKILL as the fallback. The DataFlash log (``logs/*.BIN``) and
both processes' output are kept in ``out`` when given.

:class:`Link` is the MAVLink side: messages read into the latest state and recorded tracks,
the simulation clock from ArduPilot's own ``time_boot_ms`` (so every wait and every metric is
in simulation seconds and a flight behaves the same at any ``--speedup``), RC overrides
re-sent while they are held, modes, arming, missions.

:func:`fly` is the sequence of ``heli-sitl ardupilot fly``: pre-arm, arm in STABILIZE with the
motor interlock low, rotor run-up, GUIDED takeoff, LOITER hold, 27 s of STABILIZE with centred
sticks (a collective pilot holds the height), an AUTO mission of four waypoints, RTL, LAND and
disarm. Each phase returns a :class:`Phase` with pass/fail and its metrics.

Facts of ArduCopter 4.7.0-dev (commit 90700977c553) this relies on:

- arming with the interlock (RC8, SITL's default 1800 us) high fails "Arm: Motor Interlock
  Enabled": ch8 is held at 1000 us to arm and raised afterwards;
- a mode without manual throttle is refused until the rotor's run-up (``H_RSC_RUNUP_TIME``)
  is over ("runup not complete"); :func:`fly` takes the first accepted GUIDED as its end;
- channel 5 is never overridden (1500 us there selects flight-mode slot 4, AUTO in the stock
  file, and pre-arm fails "Mode requires mission"); modes are set with MAV_CMD_DO_SET_MODE;
- LAND disarms by itself after touchdown (``land`` lowers the interlock only if it has not within 10 s).
"""

from __future__ import annotations

import dataclasses
import json
import math
import mmap
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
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


# ----------------------------------------------------------------------------------------------- checks
def check_binary(path: "str | os.PathLike | None") -> Path:
    """The ArduPilot SITL binary to run: an executable ELF file of a helicopter (``-heli``) build.

    Raises :class:`ArduPilotError` naming the problem: no path, no such file, not executable,
    a multicopter (or other vehicle's) build, not an ELF executable.
    """
    if not path:
        raise ArduPilotError("no ArduPilot binary: give --binary PATH to arducopter-heli (docs/ardupilot.md says "
                             "how to build it)")
    p = Path(path)
    if not p.exists():
        raise ArduPilotError(f"--binary {path}: no such file")
    if not p.is_file() or not os.access(p, os.X_OK):
        raise ArduPilotError(f"--binary {path}: not an executable file")
    if "heli" not in p.name.lower():
        raise ArduPilotError(f"--binary {path}: not a helicopter build; the TradHeli firmware is arducopter-heli "
                             f"('./waf heli'), {p.name} is another vehicle")
    try:
        with open(p, "rb") as f:
            if f.read(4) != b"\x7fELF":
                raise ArduPilotError(f"--binary {path}: not an ELF executable (an ArduPilot SITL build)")
            f.seek(0)
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
                missing = [k.decode() for k in HELI_MARKERS if m.find(k) < 0]
    except OSError as e:
        raise ArduPilotError(f"--binary {path}: cannot read ({e.strerror or e})") from None
    if missing:
        raise ArduPilotError(f"--binary {path}: not an ArduPilot helicopter build (no {', '.join(missing)} in it; "
                             "a multicopter arducopter has no swashplate)")
    return p.resolve()


def stock_parameter_file(binary: Path) -> Path:
    """``Tools/autotest/default_params/copter-heli.parm`` of the tree the binary was built in."""
    root = Path(binary).resolve().parents[3]
    stock = root / STOCK_PARM
    if not stock.is_file():
        raise ArduPilotError(f"{stock}: ArduPilot's stock copter-heli.parm not found (the binary is expected at "
                             "TREE/build/sitl/bin/arducopter-heli)")
    return stock


def ports(instance: int) -> dict:
    """ArduPilot SITL's ports for ``-I instance`` (libraries/AP_HAL_SITL/SITL_cmdline.cpp: +10 per instance)."""
    return {"mavlink_tcp": 5760 + 10 * instance, "serial1_tcp": 5762 + 10 * instance,
            "serial2_tcp": 5763 + 10 * instance, "rc_udp": 5501 + 10 * instance, "physics_udp": 9002 + 10 * instance}


def check_ports(instance: int) -> dict:
    """The instance's ports, each checked free on loopback; :class:`ArduPilotError` names a busy one."""
    if not 0 <= instance <= 50:
        raise ArduPilotError(f"--instance {instance}: wants 0..50")
    p = ports(instance)
    for name, port in p.items():
        kind = socket.SOCK_STREAM if name.endswith("tcp") else socket.SOCK_DGRAM
        s = socket.socket(socket.AF_INET, kind)
        try:
            if kind == socket.SOCK_STREAM:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # a TIME_WAIT is no user
            s.bind(("0.0.0.0" if kind == socket.SOCK_STREAM else "127.0.0.1", port))
        except OSError:
            raise ArduPilotError(f"port {port} ({'TCP' if kind == socket.SOCK_STREAM else 'UDP'}, ArduPilot "
                                 f"instance {instance}'s {name.replace('_', ' ')}) is in use: another SITL is "
                                 f"running; stop it or give --instance N") from None
        finally:
            s.close()
    return p


def free_instance(first: int = 1) -> int:
    """The first ArduPilot instance from ``first`` whose ports are all free (other SITLs may be running)."""
    for instance in range(first, 51):
        try:
            check_ports(instance)
            return instance
        except ArduPilotError:
            continue
    raise ArduPilotError(f"no free ArduPilot instance in {first}..50: every one has a port in use")


def generated_parameter_file(model_params: "str | os.PathLike | None") -> str:
    """The TradHeli parameter file derived from the model (``heli-sitl ardupilot params``)."""
    from mavlink_bridge.ardupilot_params import parameter_file  # start-up time: numba, scipy

    return parameter_file(model_params)


def format_parm(settings: dict) -> str:
    return "".join(f"{k} {v}\n" for k, v in settings.items())


def tail(path: Path, n: int = 8) -> str:
    try:
        lines = [ln for ln in Path(path).read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "(no output)"
    return " | ".join(lines[-n:]) if lines else "(no output)"


# ----------------------------------------------------------------------------------------------- processes
def _stop_group(proc: subprocess.Popen | None, term_wait_s: float) -> None:
    """SIGTERM to the process group, then SIGKILL if it has not ended within ``term_wait_s``."""
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(term_wait_s)
        return
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(10)


class Harness:
    """The physics and ArduPilot, started in a temporary directory and stopped on every exit path.

    Parameters
    ----------
    binary : path of ``arducopter-heli`` (checked by :func:`check_binary`).
    speedup : ArduPilot's ``--speedup`` (the physics is lock-stepped to it).
    model_params : the model's parameter TOML (default: the shipped Ikarus ECO), for the physics and
        for the generated ArduPilot parameter file alike.
    settings : extra ArduPilot parameters, loaded last (after :data:`RUN_SETTINGS`).
    instance : ArduPilot's ``-I`` (ports 5760 + 10 I, physics on UDP 9002 + 10 I).
    out : directory that keeps the DataFlash log, the outputs and the parameter files used.
    """

    CONNECT_TIMEOUT_S = 60.0

    def __init__(self, binary, *, speedup: float = 1.0, model_params=None, settings: dict | None = None,
                 instance: int = 0, out: "str | os.PathLike | None" = None, echo=None):
        if not (math.isfinite(speedup) and speedup > 0):
            raise ArduPilotError(f"--speedup {speedup}: wants a positive number")
        self.binary = check_binary(binary)
        self.stock = stock_parameter_file(self.binary)
        if model_params is not None and not Path(model_params).is_file():
            raise ArduPilotError(f"--params {model_params}: no such file")
        self.speedup, self.model_params, self.instance = float(speedup), model_params, int(instance)
        self.settings = dict(RUN_SETTINGS, **(settings or {}))
        self.out = Path(out) if out else None
        self.echo = echo or (lambda text: None)
        self.ports: dict = {}
        self.tmp: Path | None = None
        self.physics: subprocess.Popen | None = None
        self.ardupilot: subprocess.Popen | None = None
        self.link: Link | None = None
        self.physics_summary: dict = {}
        self.kept: dict = {}
        self._old_term = None

    # the files of the run, in the temporary directory
    def path(self, name: str) -> Path:
        assert self.tmp is not None
        return self.tmp / name

    def __enter__(self) -> "Harness":
        if threading.current_thread() is threading.main_thread():
            def _term(signum, frame):
                raise KeyboardInterrupt
            self._old_term = signal.signal(signal.SIGTERM, _term)   # SIGTERM runs the cleanup as Ctrl-C does
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> "Link":
        self.ports = check_ports(self.instance)
        self.tmp = Path(tempfile.mkdtemp(prefix="heli-sitl-ardupilot-"))
        if self.out:
            try:
                self.out.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise ArduPilotError(f"--out {self.out}: cannot create ({e.strerror or e})") from None
        self.path("heli_sitl.parm").write_text(generated_parameter_file(self.model_params))
        self.path("run.parm").write_text("# heli-sitl ardupilot: the run's own settings\n"
                                         + format_parm(self.settings))
        self._start_physics()
        self._start_ardupilot()
        self.link = self._connect()
        return self.link

    def _start_physics(self) -> None:
        ready = self.path("physics.ready")
        cmd = [sys.executable, "-m", "heli_sitl.cli", "run", "--ardupilot-json",
               f"127.0.0.1:{self.ports['physics_udp']}", "--quiet", "--json", "--ready-file", str(ready)]
        if self.model_params is not None:
            cmd += ["--params", str(self.model_params)]
        with open(self.path("physics.json"), "wb") as so, open(self.path("physics.log"), "wb") as se:
            self.physics = subprocess.Popen(cmd, stdout=so, stderr=se, stdin=subprocess.DEVNULL,
                                            start_new_session=True)
        end = time.monotonic() + 60
        while not ready.exists():
            if self.physics.poll() is not None:
                raise ArduPilotError(f"the physics (heli-sitl run --ardupilot-json) exited with status "
                                     f"{self.physics.returncode}: {tail(self.path('physics.log'), 3)}")
            if time.monotonic() > end:
                raise ArduPilotError("the physics (heli-sitl run --ardupilot-json) was not ready within 60 s")
            time.sleep(0.05)

    def _start_ardupilot(self) -> None:
        defaults = ",".join(str(p) for p in (self.stock, self.path("heli_sitl.parm"), self.path("run.parm")))
        cmd = [str(self.binary), "--model", "JSON:127.0.0.1", "--speedup", f"{self.speedup:g}", "-w",
               "--defaults", defaults, f"-I{self.instance}"]
        self.path("command.txt").write_text(" ".join(cmd) + "\n")
        with open(self.path("ardupilot.out"), "wb") as so:
            self.ardupilot = subprocess.Popen(cmd, cwd=self.tmp, stdout=so, stderr=subprocess.STDOUT,
                                              stdin=subprocess.DEVNULL, start_new_session=True)

    def check_alive(self) -> None:
        """:class:`ArduPilotError` with the last lines of its output if ArduPilot or the physics has ended."""
        if self.ardupilot is not None and self.ardupilot.poll() is not None:
            raise ArduPilotError(f"ArduPilot exited early (status {self.ardupilot.returncode}); its last lines: "
                                 f"{tail(self.path('ardupilot.out'))}")
        if self.physics is not None and self.physics.poll() is not None:
            raise ArduPilotError(f"the physics exited early (status {self.physics.returncode}): "
                                 f"{tail(self.path('physics.log'), 3)}")

    def _connect(self) -> "Link":
        from pymavlink import mavutil  # start-up time

        end = time.monotonic() + self.CONNECT_TIMEOUT_S
        url = f"tcp:127.0.0.1:{self.ports['mavlink_tcp']}"
        while True:
            self.check_alive()
            try:
                mav = mavutil.mavlink_connection(url, source_system=255, source_component=190, retries=0,
                                                 dialect="ardupilotmega")
                break
            except OSError:
                if time.monotonic() > end:
                    raise ArduPilotError(f"ArduPilot did not open {url} within {self.CONNECT_TIMEOUT_S:.0f} s; "
                                         f"its last lines: {tail(self.path('ardupilot.out'))}") from None
                time.sleep(0.2)
        link = Link(mav, self)
        link.wait(lambda: link.heartbeat is not None, 30, "ArduPilot's first heartbeat")
        return link

    def close(self) -> None:
        """ArduPilot first, then the physics; keep the log and outputs; remove the temporary directory."""
        try:
            if self.link is not None:
                self.link.close()
        finally:
            self.link = None
            try:
                _stop_group(self.ardupilot, 5.0)    # ArduPilot FIRST: without physics it ignores SIGTERM
            finally:
                _stop_group(self.physics, 10.0)
                self._keep()
                if self._old_term is not None:
                    signal.signal(signal.SIGTERM, self._old_term)
                    self._old_term = None
                if self.tmp is not None:
                    shutil.rmtree(self.tmp, ignore_errors=True)
                    self.tmp = None

    def _keep(self) -> None:
        if self.tmp is None:
            return
        try:
            text = self.path("physics.json").read_text().strip()
            self.physics_summary = json.loads(text) if text else {}
        except (OSError, ValueError):
            self.physics_summary = {}
        if not self.out:
            return
        self.out.mkdir(parents=True, exist_ok=True)
        logs = sorted(self.path("logs").glob("*.BIN")) if self.path("logs").is_dir() else []
        for f in logs:
            shutil.copy2(f, self.out / f.name)
        for name in ("ardupilot.out", "physics.log", "physics.json", "command.txt", "heli_sitl.parm", "run.parm"):
            if self.path(name).exists():
                shutil.copy2(self.path(name), self.out / name)
        shutil.copy2(self.stock, self.out / "copter-heli.parm")
        self.kept = {"dir": str(self.out), "logs": [str(self.out / f.name) for f in logs]}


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


# ----------------------------------------------------------------------------------------------- phases
@dataclasses.dataclass
class Phase:
    """One phase of a flight: pass/fail, metrics (units in their names) and reasons."""

    name: str
    passed: bool = True
    metrics: dict = dataclasses.field(default_factory=dict)
    reasons: list = dataclasses.field(default_factory=list)

    def check(self, ok: bool, reason: str) -> None:
        if not ok:
            self.passed = False
            self.reasons.append(reason)

    def to_dict(self) -> dict:
        return {"name": self.name, "passed": self.passed, "metrics": self.metrics, "reasons": self.reasons}


def _rms(values) -> float:
    v = list(values)
    if not v:
        return math.nan
    mean = sum(v) / len(v)
    return math.sqrt(sum((x - mean) ** 2 for x in v) / len(v))


def attitude_rms_deg(link: Link, t0: float, t1: float) -> dict:
    """RMS of roll and pitch about their mean over [t0, t1] (s), deg."""
    a = [x for x in link.att if t0 <= x[0] <= t1]
    return {"roll_rms_deg": math.degrees(_rms(x[1] for x in a)),
            "pitch_rms_deg": math.degrees(_rms(x[2] for x in a))}


def samples(link: Link, t0: float, t1: float = math.inf) -> list[Sample]:
    return [s for s in link.track if t0 <= s.t_s <= t1]


def fresh_position(link: Link) -> Sample:
    """The next LOCAL_POSITION_NED after now (not one queued earlier)."""
    n = len(link.track)
    link.wait(lambda: len(link.track) > n, 5, "fresh LOCAL_POSITION_NED")
    return link.track[n]


@dataclasses.dataclass
class FlightPlan:
    """What :func:`fly` flies; lengths in m, times in s (simulation time)."""

    takeoff_alt_m: float = 5.0
    loiter_hold_s: float = 20.0
    settle_s: float = 5.0
    stabilize_s: float = 27.0
    #: the four waypoints, north and east of the point the mission starts at (m)
    waypoints_ne_m: tuple = ((10.0, 0.0), (10.0, 10.0), (0.0, 10.0), (0.0, 0.0))
    waypoint_hold_s: float = 1.0
    prearm_timeout_s: float = 180.0
    runup_timeout_s: float = 40.0
    # done-when figures (issue 23)
    stabilize_drift_max_m: float = 10.0
    loiter_hold_max_m: float = 0.5
    waypoint_pass_max_m: float = 1.0
    touchdown_max_mps: float = 1.0


def prearm(link: Link, timeout_s: float) -> Phase:
    """Wait for SYS_STATUS's pre-arm bit; name the failing check (STATUSTEXT "PreArm: ...") otherwise."""
    ph = Phase("prearm")
    # the interlock is a pre-arm check: low (and the collective low, the sticks centred) from the start
    link.rc(ch1=CENTRE_US, ch2=CENTRE_US, ch3=LOW_US, ch4=CENTRE_US, ch8=INTERLOCK_OFF_US)

    def ok():
        s = link.last.get("SYS_STATUS")
        gps = link.last.get("GPS_RAW_INT")
        return (s is not None and s.onboard_control_sensors_health & PREARM_BIT and link.pos is not None
                and gps is not None and gps.fix_type >= 3)

    def failure():
        fails = [x for x in link.texts_since(0) if x.startswith(("PreArm:", "Arm:"))]
        if not fails:   # ask: an arming attempt names the failing check at once
            try:
                link.command(400, 1, timeout_s=3)
                link.hold(1.0)
            except ArduPilotError:
                pass
            fails = [x for x in link.texts_since(0) if x.startswith(("PreArm:", "Arm:"))]
        return (f"ArduPilot's pre-arm checks did not pass within {timeout_s:g} s: "
                + (fails[-1] if fails else "no PreArm message (SYS_STATUS never showed the pre-arm bit)"))

    ph.metrics["time_s"] = round(link.wait(ok, timeout_s, "pre-arm", fail=failure), 2)
    return ph


def arm_and_runup(link: Link, plan: FlightPlan) -> Phase:
    """STABILIZE, sticks centred and collective low, interlock low; arm; interlock high; run-up."""
    ph = Phase("arm_runup")
    link.rc(ch1=CENTRE_US, ch2=CENTRE_US, ch3=LOW_US, ch4=CENTRE_US, ch8=INTERLOCK_OFF_US)
    if not link.set_mode("STABILIZE"):
        raise ArduPilotError(f"ArduPilot refused STABILIZE: {link.texts_since(link.t_s - 2)}")
    t0 = link.t_s
    end = t0 + 30
    result = -1
    while link.t_s < end:
        result = link.arm()
        if result == 0:
            break
        link.hold(1.0)
    if not link.armed:
        said = [x for x in link.texts_since(t0) if "Arm" in x]
        raise ArduPilotError(f"ArduPilot did not arm in STABILIZE (result {result}): "
                             f"{said[-1] if said else 'no reason given'}")
    ph.metrics["arm_time_s"] = round(link.t_s - t0, 2)
    link.rc(ch8=INTERLOCK_ON_US)
    t1 = link.t_s
    runup = link.param("H_RSC_RUNUP_TIME")
    # a mode without manual throttle is refused until the run-up is complete: the first accepted GUIDED ends it
    # (asked from H_RSC_RUNUP_TIME on, so that the log does not fill with refusals)
    link.hold(max(0.0, runup - (link.t_s - t1)))
    while True:
        if link.set_mode("GUIDED"):
            break
        if link.t_s - t1 > plan.runup_timeout_s:
            raise ArduPilotError(f"rotor run-up not complete within {plan.runup_timeout_s:g} s: "
                                 f"{link.texts_since(t1)[-1:] or 'GUIDED refused'}")
        link.hold(0.5)
    ph.metrics["runup_s"] = round(link.t_s - t1, 2)
    ph.metrics["H_RSC_RUNUP_TIME_s"] = runup
    ph.check(link.armed, "disarmed during the run-up")
    return ph


def takeoff(link: Link, plan: FlightPlan) -> Phase:
    """GUIDED takeoff (MAV_CMD_NAV_TAKEOFF) to the plan's altitude: time to altitude, then 5 s hold."""
    ph = Phase("guided_takeoff")
    z0 = fresh_position(link).z
    t0 = link.t_s
    result = link.command(22, 0, 0, 0, 0, 0, 0, plan.takeoff_alt_m)      # MAV_CMD_NAV_TAKEOFF
    ph.check(result == 0, f"takeoff refused (MAV_RESULT {result}): {link.texts_since(t0 - 1)[-1:]}")
    if result != 0:
        return ph
    target = plan.takeoff_alt_m
    link.wait(lambda: z0 - link.pos.z >= 0.95 * target, 30, f"climb to {0.95 * target:g} m")
    ph.metrics["time_to_altitude_s"] = round(link.t_s - t0, 2)
    t1 = link.t_s
    link.hold(plan.settle_s)
    seg = samples(link, t1)
    ph.metrics["peak_altitude_m"] = round(max(z0 - s.z for s in seg), 3)
    ph.metrics["altitude_error_max_m"] = round(max(abs(z0 - s.z - target) for s in samples(link, t1 + 2)), 3)
    ph.metrics.update({k: round(v, 3) for k, v in attitude_rms_deg(link, t1, link.t_s).items()})
    ph.check(ph.metrics["time_to_altitude_s"] <= 20, "climb slower than 20 s")
    return ph


def loiter_hold(link: Link, plan: FlightPlan, name: str = "loiter_hold") -> Phase:
    """LOITER with centred sticks: a fresh reference after settling, then the worst 3-D wander."""
    ph = Phase(name)
    link.rc(ch1=CENTRE_US, ch2=CENTRE_US, ch3=CENTRE_US, ch4=CENTRE_US)
    ok = link.set_mode("LOITER")
    ph.check(ok, f"LOITER refused: {link.texts_since(link.t_s - 2)[-1:]}")
    if not ok:
        return ph
    link.hold(plan.settle_s)
    ref = fresh_position(link)
    t0 = ref.t_s
    link.hold(plan.loiter_hold_s)
    seg = samples(link, t0)
    worst = max(math.dist((s.x, s.y, s.z), (ref.x, ref.y, ref.z)) for s in seg)
    ph.metrics["position_hold_max_m"] = round(worst, 3)
    ph.metrics["horizontal_hold_max_m"] = round(max(math.hypot(s.x - ref.x, s.y - ref.y) for s in seg), 3)
    ph.metrics["altitude_error_max_m"] = round(max(abs(s.z - ref.z) for s in seg), 3)
    ph.metrics["hold_s"] = round(seg[-1].t_s - t0, 2)
    ph.metrics.update({k: round(v, 3) for k, v in attitude_rms_deg(link, t0, link.t_s).items()})
    ph.check(worst <= plan.loiter_hold_max_m, f"LOITER wandered {worst:.2f} m > {plan.loiter_hold_max_m} m")
    return ph


def stabilize_drift(link: Link, plan: FlightPlan, hover_stick: float) -> Phase:
    """STABILIZE with centred cyclic and yaw sticks; a collective pilot holds the height. Drift in 27 s."""
    ph = Phase("stabilize_drift")
    start = fresh_position(link)
    pilot = CollectivePilot(link, -start.z, hover_stick)
    pilot(start)
    link.on_position = pilot
    try:
        ok = link.set_mode("STABILIZE")
        ph.check(ok, "STABILIZE refused")
        if not ok:
            return ph
        t0 = link.t_s
        ref = fresh_position(link)
        link.hold(plan.stabilize_s)
    finally:
        link.on_position = None
    seg = samples(link, t0)
    drift = [math.hypot(s.x - ref.x, s.y - ref.y) for s in seg]
    ph.metrics["drift_m"] = round(drift[-1], 3)
    ph.metrics["drift_max_m"] = round(max(drift), 3)
    ph.metrics["seconds"] = round(seg[-1].t_s - t0, 2)
    ph.metrics["altitude_error_max_m"] = round(max(abs(s.z - ref.z) for s in seg), 3)
    ph.metrics.update({k: round(v, 3) for k, v in attitude_rms_deg(link, t0, link.t_s).items()})
    ph.check(max(drift) <= plan.stabilize_drift_max_m,
             f"STABILIZE drifted {max(drift):.1f} m > {plan.stabilize_drift_max_m} m in {plan.stabilize_s:g} s")
    return ph


def ne_to_latlon(lat_e7: int, lon_e7: int, north_m: float, east_m: float) -> tuple[int, int]:
    """ArduPilot's Location::offset (flat earth, LATLON_TO_M, longitude scaled by cos(latitude))."""
    dlat = north_m / LATLON_TO_M
    dlon = east_m / (LATLON_TO_M * max(math.cos(math.radians(lat_e7 * 1e-7)), 0.01))
    return int(round(lat_e7 + dlat)), int(round(lon_e7 + dlon))


def auto_mission(link: Link, plan: FlightPlan) -> Phase:
    """Four waypoints from here at the current altitude; the closest approach to each."""
    ph = Phase("auto_mission")
    here = fresh_position(link)
    g = link.last["GLOBAL_POSITION_INT"]
    alt = g.relative_alt / 1000.0
    items = [(0, 16, 0, 0, 0, 0, g.lat, g.lon, 0.0)]
    targets = []
    for n, e in plan.waypoints_ne_m:
        lat, lon = ne_to_latlon(g.lat, g.lon, n, e)
        items.append((6, 16, plan.waypoint_hold_s, 0, 0, 0, lat, lon, alt))    # GLOBAL_RELATIVE_ALT_INT
        targets.append((here.x + n, here.y + e, here.z))
    link.upload_mission(items)
    link.reached.clear()
    ok = link.set_mode("AUTO")
    ph.check(ok, f"AUTO refused: {link.texts_since(link.t_s - 2)[-1:]}")
    if not ok:
        return ph
    t0 = link.t_s
    last = len(plan.waypoints_ne_m)
    link.wait(lambda: last in link.reached, 120, f"waypoint {last} reached")
    link.hold(plan.waypoint_hold_s + 1)
    seg = samples(link, t0)
    passes = [min(math.dist((s.x, s.y, s.z), wp) for s in seg) for wp in targets]
    ph.metrics["waypoint_pass_m"] = [round(d, 3) for d in passes]
    ph.metrics["duration_s"] = round(link.reached[last] - t0, 2)
    ph.metrics.update({k: round(v, 3) for k, v in attitude_rms_deg(link, t0, link.t_s).items()})
    for i, d in enumerate(passes, 1):
        ph.check(d <= plan.waypoint_pass_max_m, f"waypoint {i} passed at {d:.2f} m > {plan.waypoint_pass_max_m} m")
    return ph


def rtl(link: Link, plan: FlightPlan, home: Sample) -> Phase:
    """RTL at the current altitude until over home (within 1 m, slower than 0.3 m/s)."""
    ph = Phase("rtl")
    ok = link.set_mode("RTL")
    ph.check(ok, f"RTL refused: {link.texts_since(link.t_s - 2)[-1:]}")
    if not ok:
        return ph
    t0 = link.t_s

    def over_home():
        p = link.pos
        return math.hypot(p.x - home.x, p.y - home.y) <= 1.0 and math.hypot(p.vx, p.vy) < 0.3
    link.wait(over_home, 90, "return over home")
    p = link.pos
    ph.metrics["return_s"] = round(link.t_s - t0, 2)
    ph.metrics["home_error_m"] = round(math.hypot(p.x - home.x, p.y - home.y), 3)
    return ph


def land(link: Link, plan: FlightPlan, home: Sample) -> Phase:
    """LAND: touchdown speed (descent rate where the skids are within 0.3 m of the ground), then the
    interlock low (a TradHeli disarms at ground idle) and disarm."""
    ph = Phase("land")
    ok = link.set_mode("LAND")
    ph.check(ok, f"LAND refused: {link.texts_since(link.t_s - 2)[-1:]}")
    if not ok:
        return ph
    t0 = link.t_s

    def landed():
        e = link.last.get("EXTENDED_SYS_STATE")
        return (e is not None and e.landed_state == 1) or not link.armed
    link.wait(landed, 120, "touchdown (EXTENDED_SYS_STATE on ground)")
    ph.metrics["descent_s"] = round(link.t_s - t0, 2)
    seg = samples(link, t0)
    low = [s for s in seg if home.z - s.z <= 0.3]
    ph.metrics["touchdown_speed_mps"] = round(low[0].vz, 3) if low else math.nan
    p = link.pos
    ph.metrics["landing_error_m"] = round(math.hypot(p.x - home.x, p.y - home.y), 3)
    t1 = link.t_s
    try:    # ArduPilot's LAND disarms by itself once the land detector is sure
        link.wait(lambda: not link.armed, 10, "disarm after landing")
        ph.metrics["disarmed_by"] = "LAND"
    except ArduPilotError:
        link.rc(ch3=LOW_US, ch8=INTERLOCK_OFF_US)
        link.wait(lambda: not link.armed, 30, "disarm after landing, interlock low")
        ph.metrics["disarmed_by"] = "interlock low"
    ph.metrics["disarm_after_s"] = round(link.t_s - t1, 2)
    ph.check(not link.armed, "did not disarm")
    if low:
        ph.check(low[0].vz <= plan.touchdown_max_mps,
                 f"touchdown at {low[0].vz:.2f} m/s > {plan.touchdown_max_mps} m/s")
    return ph


# ----------------------------------------------------------------------------------------------- the sequence
def fly(binary, *, speedup: float = 1.0, model_params=None, out=None, instance: int = 0,
        plan: FlightPlan | None = None, echo=None, settings: dict | None = None) -> dict:
    """``heli-sitl ardupilot fly``: the whole sequence; a dict with ``passed``, ``phases`` and ``physics``.

    A phase that raises (ArduPilot refuses, times out) ends the flight as failed with its reason;
    bad input and ArduPilot exiting early raise :class:`ArduPilotError`.
    """
    plan = plan or FlightPlan()
    phases: list[Phase] = []
    result = {"speedup": speedup, "binary": str(binary), "phases": phases}
    wall0 = time.monotonic()
    from .ardupilot_sysid import LOG_SETTINGS

    with Harness(binary, speedup=speedup, model_params=model_params, out=out, instance=instance, echo=echo,
                 settings=dict(LOG_SETTINGS, **(settings or {}))) as h:
        link = h.link
        try:
            phases.append(prearm(link, plan.prearm_timeout_s))
            home = fresh_position(link)
            phases.append(arm_and_runup(link, plan))
            phases.append(takeoff(link, plan))
            phases.append(loiter_hold(link, plan))
            hover = link.param("H_COL_HOVER")
            phases.append(stabilize_drift(link, plan, hover))
            # back to LOITER (and its height) before the mission
            link.rc(ch1=CENTRE_US, ch2=CENTRE_US, ch3=CENTRE_US, ch4=CENTRE_US)
            if not link.set_mode("LOITER"):
                raise ArduPilotError("LOITER refused after STABILIZE")
            link.hold(plan.settle_s)
            phases.append(auto_mission(link, plan))
            phases.append(rtl(link, plan, home))
            phases.append(land(link, plan, home))
        except ArduPilotError as e:
            if not h.ardupilot or h.ardupilot.poll() is not None or not phases:
                raise
            failed = Phase(_next_phase(phases), passed=False, reasons=[str(e)])
            phases.append(failed)
        result["sim_s"] = round(link.t_s, 2)
    result["wall_s"] = round(time.monotonic() - wall0, 2)
    result["physics"] = h.physics_summary
    result["kept"] = h.kept
    result["passed"] = bool(phases) and all(p.passed for p in phases) and len(phases) == len(PHASES)
    result["phases"] = [p.to_dict() for p in phases]
    return result


#: the phases of :func:`fly`, in order
PHASES = ("prearm", "arm_runup", "guided_takeoff", "loiter_hold", "stabilize_drift", "auto_mission", "rtl", "land")


def _next_phase(done: list[Phase]) -> str:
    return PHASES[len(done)] if len(done) < len(PHASES) else "after_" + done[-1].name


def format_flight(res: dict) -> str:
    """Pass/fail per phase with its metrics, one line each."""
    lines = [f"{'PASS' if res.get('passed') else 'FAIL'} ardupilot fly at speedup {res.get('speedup'):g}: "
             f"{res.get('sim_s', 0):.1f} s simulated in {res.get('wall_s', 0):.1f} s"]
    for p in res["phases"]:
        m = ", ".join(f"{k} {fmt_value(v)}" for k, v in p["metrics"].items())
        lines.append(f"  {'pass' if p['passed'] else 'FAIL'} {p['name']:16s} {m}")
        lines.extend(f"       {r}" for r in p["reasons"])
    ph = res.get("physics") or {}
    if ph:
        lines.append(f"  physics: {ph.get('frames')} frames, {ph.get('repeats')} repeated, "
                     f"{ph.get('blowups', 0)} blow-ups, {ph.get('cpu_s', 0):.1f} s CPU in {ph.get('wall_s', 0):.1f} s")
    if res.get("kept"):
        lines.append(f"  kept in {res['kept']['dir']}: {', '.join(Path(x).name for x in res['kept']['logs'])}")
    return "\n".join(lines)


def fmt_value(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    return str(v)


# ----------------------------------------------------------------------------------------------- command line
def _binary_arg(args):
    return args.binary or os.environ.get("HELI_SITL_ARDUPILOT")


def _speedup_arg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ArduPilotError(f"--speedup wants a positive number, got {text!r}")
    return v


def _echo(args):
    return None if args.json or args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))


def main_fly(args) -> int:
    """``heli-sitl ardupilot fly``: exit 0 when every phase passes, 1 otherwise, 2 on bad input."""
    res = fly(_binary_arg(args), speedup=_speedup_arg(args.speedup), model_params=args.params, out=args.out,
              instance=args.instance, echo=_echo(args))
    if args.figures and res.get("kept", {}).get("logs"):
        res["figures"] = flight_figures(res["kept"]["logs"][-1], args.figures)
    print(json.dumps(res, indent=2) if args.json else format_flight(res))
    return 0 if res["passed"] else 1


def main_sysid(args) -> int:
    """``heli-sitl ardupilot sysid``: exit 0 when the mode ran to its end and the helicopter landed."""
    from .ardupilot_sysid import format_sysid, log_rates, sysid_flight

    res = sysid_flight(_binary_arg(args), args.axis, args.out, speedup=_speedup_arg(args.speedup),
                       model_params=args.params, instance=args.instance, echo=_echo(args),
                       magnitude=args.magnitude, hold_position=not args.no_hold)
    if res.get("kept", {}).get("logs"):
        res["log_rates_hz"] = log_rates(res["kept"]["logs"][-1])
    print(json.dumps(res, indent=2) if args.json else format_sysid(res)
          + ("\n  log rates (Hz, over SIDD): " + ", ".join(f"{k} {v:g}" for k, v in res.get("log_rates_hz", {}).items())
             if res.get("log_rates_hz") else ""))
    return 0 if res["passed"] else 1


def add_flight_commands(group) -> None:
    """Add ``fly`` and ``sysid`` to the ``heli-sitl ardupilot`` group (scenarios/ardupilot_cli.py)."""
    common = []

    def opts(p):
        p.add_argument("--binary", metavar="PATH", help="arducopter-heli (default: $HELI_SITL_ARDUPILOT)")
        p.add_argument("--speedup", default="1", metavar="N", help="ArduPilot's --speedup (default 1)")
        p.add_argument("--params", metavar="TOML", help="model parameter file, for the physics and the generated "
                                                        "ArduPilot file (default: the shipped Ikarus ECO)")
        p.add_argument("--instance", type=int, default=0, metavar="I",
                       help="ArduPilot's -I: MAVLink tcp 5760+10I, physics udp 9002+10I (default 0)")
        p.add_argument("--json", action="store_true", help="the result as JSON")
        p.add_argument("--quiet", action="store_true", help="no ArduPilot messages on stderr")
        common.append(p)

    f = group.add_parser("fly", help="fly ArduPilot over the physics: takeoff, LOITER, STABILIZE, AUTO, RTL, LAND",
                         description="Start the physics and arducopter-heli (wiped parameters, copter-heli.parm, "
                                     "the generated file), then: pre-arm, arm in STABILIZE with the interlock low, "
                                     "run-up, GUIDED takeoff, LOITER hold, 27 s of STABILIZE with centred sticks, "
                                     "an AUTO mission of four waypoints, RTL, LAND. Pass/fail per phase.")
    opts(f)
    f.add_argument("--out", metavar="DIR", help="keep ArduPilot's DataFlash log, its output and the parameter files")
    f.add_argument("--figures", metavar="DIR", help="altitude, attitude and track of the kept log as PNGs")
    f.set_defaults(func=main_fly)

    s = group.add_parser("sysid", help="fly ArduPilot's SYSTEMID mode (25) on one axis and keep the log",
                         description="Fly Copter's System Identification mode at the mixer injection point of one "
                                     "axis (SID_AXIS 10 roll, 11 pitch, 12 yaw, 13 collective) from STABILIZE with "
                                     "a collective pilot holding the height; keep the DataFlash log, logged at the "
                                     "loop rate, and the parameters used in --out DIR.")
    opts(s)
    s.add_argument("--axis", required=True, choices=("roll", "pitch", "yaw", "collective"))
    s.add_argument("--out", required=True, metavar="DIR", help="directory for the log and the parameters")
    s.add_argument("--magnitude", type=float, metavar="U", help="SID_MAGNITUDE, mixer units (default per axis)")
    s.add_argument("--no-hold", action="store_true", help="no slow cyclic pilot holding the point during the chirp")
    s.set_defaults(func=main_sysid)


# ----------------------------------------------------------------------------------------------- figures
def flight_figures(log_path, out_dir) -> list[str]:
    """Altitude, attitude and track of a DataFlash log (POS, ATT, CTUN) as three PNGs; their paths."""
    import matplotlib  # start-up time

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time
    from pymavlink import DFReader  # start-up time

    log = DFReader.DFReader_binary(str(log_path), zero_time_base=True)
    pos, att, ctun, mode = [], [], [], []
    while True:
        m = log.recv_match(type=["POS", "ATT", "CTUN", "MODE"])
        if m is None:
            break
        t = m.TimeUS * 1e-6
        kind = m.get_type()
        if kind == "POS":
            pos.append((t, m.Lat, m.Lng, m.RelHomeAlt))
        elif kind == "ATT":
            att.append((t, m.Roll, m.Pitch, m.DesRoll, m.DesPitch))
        elif kind == "CTUN":
            ctun.append((t, m.Alt, m.DAlt))
        else:
            mode.append((t, MODE_NAMES.get(m.ModeNum, str(m.ModeNum))))
    if not pos or not att:
        raise ArduPilotError(f"{log_path}: no POS or ATT messages to plot")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    def marks(ax):
        for t, name in mode:
            ax.axvline(t, color="0.8", lw=0.8)
            ax.text(t, 1.0, " " + name, transform=ax.get_xaxis_transform(), rotation=90, va="top", fontsize=7)

    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.plot([p[0] for p in pos], [p[3] for p in pos], label="POS.RelHomeAlt")
    manual = [(t, name in ("STABILIZE", "ACRO", "SYSTEMID")) for t, name in mode]

    def is_manual(t):   # no altitude target in a manual-throttle mode (CTUN.DAlt reads 0 there)
        now = [m for tm, m in manual if tm <= t]
        return bool(now and now[-1])
    target = [(c[0], math.nan if is_manual(c[0]) else c[2]) for c in ctun]
    if target:
        ax.plot([c[0] for c in target], [c[1] for c in target], "--", label="CTUN.DAlt (target)")
    marks(ax)
    ax.set(xlabel="time (s)", ylabel="altitude above home (m)")
    ax.legend(loc="lower center", fontsize=8)
    fig.tight_layout()
    paths.append(str(out / "ardupilot_flight_altitude.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(2, 1, figsize=(8, 4.5), sharex=True)
    for ax, i, name in ((axs[0], 1, "roll"), (axs[1], 2, "pitch")):
        ax.plot([a[0] for a in att], [a[i] for a in att], lw=0.8, label=f"ATT.{name.capitalize()}")
        ax.plot([a[0] for a in att], [a[i + 2] for a in att], lw=0.8, ls="--", label="desired")
        ax.set_ylabel(f"{name} (deg)")
        ax.legend(loc="upper right", fontsize=8)
        marks(ax)
    axs[1].set_xlabel("time (s)")
    fig.tight_layout()
    paths.append(str(out / "ardupilot_flight_attitude.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    lat0, lng0 = pos[0][1], pos[0][2]
    north = [(p[1] - lat0) * 1e7 * LATLON_TO_M for p in pos]
    east = [(p[2] - lng0) * 1e7 * LATLON_TO_M * math.cos(math.radians(lat0)) for p in pos]
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(east, north, lw=0.9)
    ax.plot(east[0], north[0], "ko", label="home")
    ax.set(xlabel="east (m)", ylabel="north (m)", aspect="equal")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(str(out / "ardupilot_flight_track.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
