"""The physics and ArduPilot's SITL binary, started in a temporary directory and stopped on every exit path.

:func:`check_binary` (an executable ELF file of a helicopter build), :func:`stock_parameter_file`,
:func:`check_ports` and :func:`free_instance` check the input before anything starts.
:class:`Harness` starts the physics (``heli-sitl run --ardupilot-json``, a subprocess) and
ArduPilot's SITL binary over it in a temporary directory (wiped parameters ``-w``; the stock
``copter-heli.parm`` of the binary's own source tree, then the file generated from the model,
:func:`mavlink_bridge.ardupilot_params.parameter_file`, then the run's own settings), connects
pymavlink to ArduPilot's ``tcp:127.0.0.1:5760`` (a :class:`scenarios.ardupilot_link.Link`) and stops
both on every exit path: ArduPilot FIRST (once the physics stops answering, ArduPilot's SITL ignores
SIGTERM), then the physics, each as a process group, SIGKILL as the fallback. The DataFlash log
(``logs/*.BIN``) and both processes' output are kept in ``out`` when given.
"""

from __future__ import annotations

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

from .ardupilot_facts import HELI_MARKERS, RUN_SETTINGS, STOCK_PARM, ArduPilotError
from .ardupilot_link import Link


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
