"""Helpers for the vehicle tests: a real vehicle process on loopback and a pymavlink client.

The client uses pymavlink's MAVLink 2 ``common`` dialect directly (no mavutil),
one UDP socket bound where the vehicle sends (its ``--out``), and learns the
vehicle's address from the first packet. Every wait is bounded in time.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
REPO = Path(__file__).resolve().parents[2]


def free_port(kind=socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Client:
    """A minimal MAVLink 2 ground station on one UDP socket."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, key: bytes | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
            self.mav.signing.allow_unsigned_callback = lambda mav, msg_id: True
        self.peer = None
        self.backlog: list = []

    def close(self):
        self.sock.close()

    def pack(self, msg, mav=None) -> bytes:
        mav = mav or self.mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def send(self, msg, mav=None) -> None:
        assert self.peer is not None, "no packet from the vehicle yet"
        self.sock.sendto(self.pack(msg, mav), self.peer)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.peer)

    def _read(self, timeout: float) -> list:
        self.sock.settimeout(max(timeout, 1e-3))
        try:
            data, addr = self.sock.recvfrom(65535)
        except (socket.timeout, BlockingIOError):
            return []
        if self.peer is None:
            self.peer = addr
        msgs = self.mav.parse_buffer(data) or []
        return [m for m in msgs if not isinstance(m, (M.MAVLink_bad_data, M.MAVLink_unknown))]

    def recv(self, timeout: float = 0.2) -> list:
        if self.backlog:
            out, self.backlog = self.backlog, []
            return out
        return self._read(timeout)

    def wait(self, msg_type: str | tuple, timeout: float = 10.0, cond=None):
        """First message of ``msg_type`` (and ``cond``) within ``timeout`` s, else None."""
        types = (msg_type,) if isinstance(msg_type, str) else tuple(msg_type)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            batch = self.recv(min(0.2, max(end - time.monotonic(), 0.001)))
            for i, m in enumerate(batch):
                if m.get_type() in types and (cond is None or cond(m)):
                    # the vehicle sends several packets per datagram: keep the rest of
                    # this one (a reply may sit next to its COMMAND_ACK)
                    self.backlog = batch[:i] + batch[i + 1:] + self.backlog
                    return m
        return None

    def wait_n(self, msg_type: str | tuple, n: int, timeout: float = 30.0, cond=None) -> list:
        """The first ``n`` messages of ``msg_type`` (and ``cond``): bounded in count and in a generous wall time
        ``timeout`` (fewer when it runs out), not a fixed wall-clock window a busy machine can shrink."""
        out = []
        end = time.monotonic() + timeout
        while len(out) < n:
            left = end - time.monotonic()
            m = self.wait(msg_type, left, cond) if left > 0 else None
            if m is None:
                break
            out.append(m)
        return out

    def collect_sim(self, types, span_ms: int, timeout: float = 60.0) -> list:
        """Messages of ``types`` until each type has one stamped (``time_boot_ms``, the vehicle's simulation clock)
        at least ``span_ms`` after its first, or ``timeout`` s of wall time: a window of simulation time."""
        types = tuple(types)
        first, last, out = {}, {}, []
        end = time.monotonic() + timeout
        while time.monotonic() < end and not (len(last) == len(types) and
                                              all(last[k] - first[k] >= span_ms for k in types)):
            for m in self.recv(min(0.2, max(end - time.monotonic(), 0.001))):
                k = m.get_type()
                if k in types:
                    out.append(m)
                    first.setdefault(k, m.time_boot_ms)
                    last[k] = max(last.get(k, m.time_boot_ms), m.time_boot_ms)
        return out

    def collect(self, seconds: float, types=None) -> list:
        end = time.monotonic() + seconds
        out = []
        while time.monotonic() < end:
            for m in self.recv(min(0.2, max(end - time.monotonic(), 0.001))):
                if types is None or m.get_type() in types:
                    out.append(m)
        return out

    def drain(self) -> None:
        while self._read(0.001):
            pass

    # lockstep helpers
    def grant(self, t_ms: int) -> None:
        self.send(M.MAVLink_system_time_message(0, int(t_ms)))

    def step_to(self, t_ms: int, timeout: float = 10.0) -> list:
        """Grant ``t_ms`` and collect everything until ATTITUDE of that time arrives."""
        self.grant(t_ms)
        end = time.monotonic() + timeout
        out = []
        while time.monotonic() < end:
            for m in self.recv(0.2):
                out.append(m)
                if m.get_type() == "ATTITUDE" and m.time_boot_ms >= t_ms:
                    return out
        raise AssertionError(f"vehicle did not reach t={t_ms} ms in {timeout} s")

    def command(self, cmd: int, *params, timeout: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        return self.wait("COMMAND_ACK", timeout, cond=lambda m: m.command == cmd)

    def override(self, **chans) -> None:
        vals = [65535] * 8 + [0] * 10  # ch1-8 UINT16_MAX and ch9-18 0: ignore
        for k, v in chans.items():
            vals[int(k[2:]) - 1] = v
        self.send(M.MAVLink_rc_channels_override_message(1, 1, *vals))


class VehicleProcess:
    """``heli-sitl run`` as a subprocess; always killed by the fixture."""

    def __init__(self, tmp_path: Path, *args: str, out_port: int | None = None, tcp: bool = False,
                 env: dict | None = None):
        self.out_port = out_port or free_port()
        self.tcp_port = free_port(socket.SOCK_STREAM) if tcp else None
        self.ready = tmp_path / f"ready-{self.out_port}"
        self.stderr_path = tmp_path / f"vehicle-{self.out_port}.log"
        cmd = [sys.executable, "-m", "heli_sitl.cli", "run", "--out", f"udp:127.0.0.1:{self.out_port}",
               "--tcp", f"127.0.0.1:{self.tcp_port}" if tcp else "none", "--no-status",
               "--ready-file", str(self.ready), *args]
        self.stdout_path = tmp_path / f"vehicle-{self.out_port}.out"
        self._err = open(self.stderr_path, "w")
        self._out = open(self.stdout_path, "w")
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=self._out, stderr=self._err,
                                     env={**os.environ, **(env or {})})
        end = time.monotonic() + 60
        while not self.ready.exists():
            if self.proc.poll() is not None:
                raise AssertionError(f"vehicle exited with {self.proc.returncode}: {self.log()}")
            if time.monotonic() > end:
                raise AssertionError("vehicle did not start within 60 s")
            time.sleep(0.05)

    def log(self) -> str:
        if not self._err.closed:
            self._err.flush()
        return self.stderr_path.read_text()

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for f in (self._err, self._out):
            if not f.closed:
                f.close()
        return self.proc.returncode

    def summary(self) -> dict:
        """The --json summary the vehicle printed when it stopped."""
        import json

        return json.loads(self.stdout_path.read_text())

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)


@pytest.fixture
def udp_port():
    """A function returning a free UDP port on loopback."""
    return free_port


@pytest.fixture
def vehicle_process(tmp_path):
    """``vehicle_process(*args, out_port=..., tcp=False) -> VehicleProcess``, killed at teardown."""
    made = []

    def _make(*args, **kw):
        vp = VehicleProcess(tmp_path, *args, **kw)
        made.append(vp)
        return vp

    yield _make
    for vp in made:
        vp.kill()
        vp.stop()


@pytest.fixture
def spawn(tmp_path):
    """``spawn(*args, **kw) -> (VehicleProcess, Client)``; everything is killed at teardown."""
    made = []

    def _spawn(*args, key: bytes | None = None, client_sysid: int = 255, **kw):
        out_port = free_port()
        client = Client(out_port, sysid=client_sysid, key=key)
        try:
            vp = VehicleProcess(tmp_path, *args, out_port=out_port, **kw)
        except BaseException:
            client.close()
            raise
        made.append((vp, client))
        assert client.wait("HEARTBEAT", 20) is not None, vp.log()
        return vp, client

    yield _spawn
    for vp, client in made:
        vp.kill()
        vp.stop()
        client.close()


class MavproxySession:
    """A real MAVProxy (``python -m MAVProxy.mavproxy`` of the interpreter under test) on a loopback port,
    driven through its console: :meth:`cmd` types a line, :meth:`read_until` reads its output (raw: it
    prints prompts without newlines) until a pattern, within a time bound."""

    def __init__(self, tmp_path, port: int, logfile=None, env=None, capture: bool = True, args=()):
        import selectors

        pytest.importorskip("MAVProxy")
        args = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
                f"--state-basedir={tmp_path}", "--nowait", *args]
        if logfile is not None:
            args.append(f"--logfile={logfile}")
        self.out = bytearray()
        self._seen = 0
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE if capture else subprocess.DEVNULL,
                                     stderr=subprocess.STDOUT if capture else subprocess.DEVNULL, cwd=tmp_path,
                                     env={**os.environ, **(env or {})})
        self._sel = None
        if capture:
            self._sel = selectors.DefaultSelector()
            self._sel.register(self.proc.stdout, selectors.EVENT_READ)

    def cmd(self, text: str) -> None:
        self.proc.stdin.write(text.encode() + b"\n")
        self.proc.stdin.flush()

    def read_until(self, pattern: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pattern.encode() in self.out[self._seen:]:
                self._seen = self.out.index(pattern.encode(), self._seen) + len(pattern)
                return True
            if self._sel is None or not self._sel.select(0.2):
                continue
            chunk = os.read(self.proc.stdout.fileno(), 65536)
            if not chunk:
                return False
            self.out.extend(chunk)
        return False

    def text(self) -> str:
        return self.out.decode(errors="replace")

    def exit(self) -> None:
        """``exit`` at the console, then wait for MAVProxy to write its log and stop (killed if it does not)."""
        if self.proc.poll() is None:
            try:
                self.cmd("exit")
                self.proc.stdin.close()
                self.proc.wait(20)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self.close()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)


@pytest.fixture
def mavproxy(tmp_path):
    """``mavproxy(port, logfile=None, env=None, capture=True, args=()) -> MavproxySession``, killed at teardown."""
    made = []

    def _make(port, **kw):
        s = MavproxySession(tmp_path, port, **kw)
        made.append(s)
        return s

    yield _make
    for s in made:
        s.close()
