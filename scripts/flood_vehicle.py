"""Flood a second ``heli-sitl run`` vehicle with MAVLink on loopback: a load to run the suite beside.

Starts ``heli-sitl run`` on its own loopback ports (``--out`` 127.0.0.1:24550, ``--listen`` 127.0.0.1:24551,
no TCP server, system id 2: below Linux's ephemeral range 32768-60999, where the tests' ``free_port()`` picks,
and away from the defaults 14550/14540/5760 and ArduPilot's 5760-6160 and 9002-9402), then sends it
``--rate`` MAVLink 2 datagrams per second (default 10,000), paced, for ``--duration`` s of wall time:
RC_CHANNELS_OVERRIDE addressed to it (most), MANUAL_CONTROL, a ground station's HEARTBEAT, PARAM_REQUEST_READ
(each answered) and ``--malformed`` of them damaged (bad CRC, truncated, junk before a packet, an unknown message
id). One socket bound on the vehicle's ``--out`` port sends the flood and reads the vehicle's stream, so the
vehicle sees one link.

It prints the achieved send rate, the vehicle's 50 Hz stream as received (ATTITUDE frames per wall second and
the simulation time they span against the wall time) and whether the vehicle stayed alive: still running and
its HEARTBEAT still arriving in the last ``ALIVE_WINDOW_S`` s. Exit 0 when it stayed alive, 1 when it did not,
2 on bad input. The vehicle is stopped on exit, on SIGTERM and on Ctrl-C; it also gets ``--duration`` (the
flood's plus a margin) so that it ends by itself if this script is killed outright.

Usage (the measurement of CONTRIBUTING.md, "The suite under load")::

    python scripts/flood_vehicle.py --duration 600 &
    python -m pytest tests/mavlink_bridge tests/scenarios -q
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

OUT_PORT, LISTEN_PORT = 24550, 24551
VEHICLE_SYSID = 2
#: the vehicle counts as alive when its HEARTBEAT (1 Hz) arrived within this many wall seconds of the end
ALIVE_WINDOW_S = 3.0
#: the most datagrams one pacing step sends after a stall (0.1 s at 10k/s): the pace catches up, never bursts
MAX_BURST = 1000
START_TIMEOUT_S = 60.0


class FloodError(Exception):
    """Bad input or a vehicle that cannot be started: one line, exit 2."""


def _packets(rng: random.Random, malformed: float, n: int = 1000) -> tuple[list[bytes], int]:
    """A cycle of ``n`` datagrams, one MAVLink 2 packet each, and how many of them are damaged."""
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    out, bad = [], 0
    for i in range(n):
        k = rng.random()
        if k < 0.80:
            chans = [rng.randrange(1100, 1901) for _ in range(4)] + [65535] * 4 + [0] * 10
            msg = M.MAVLink_rc_channels_override_message(VEHICLE_SYSID, 1, *chans)
        elif k < 0.90:
            msg = M.MAVLink_manual_control_message(VEHICLE_SYSID, *(rng.randrange(-1000, 1001) for _ in range(3)),
                                                   rng.randrange(0, 1001), 0)
        elif k < 0.98:
            msg = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        else:
            msg = M.MAVLink_param_request_read_message(VEHICLE_SYSID, 1, rng.choice([b"IXX", b"MASS"]), -1)
        mav.seq = i & 0xFF
        buf = bytearray(msg.pack(mav))
        if rng.random() < malformed:
            bad += 1
            how = rng.randrange(4)
            if how == 0:                                  # wrong CRC
                buf[-1] ^= 0xFF
            elif how == 1:                                # datagram ends inside the packet
                buf = buf[:rng.randrange(1, len(buf))]
            elif how == 2:                                # junk before a good packet
                buf = bytearray(rng.randrange(256) for _ in range(rng.randrange(1, 40))) + buf
            else:                                         # a message id common.xml does not have
                buf[7], buf[8], buf[9] = 0xFE, 0xFF, 0xFF
        out.append(bytes(buf))
    return out, bad


def _check_port(port: int) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
    except OSError as e:
        raise FloodError(f"UDP port 127.0.0.1:{port} is taken ({e.strerror}); pick others with "
                         "--out-port/--listen-port") from None
    finally:
        s.close()


def start_vehicle(out_port: int, listen_port: int, duration_s: float, workdir: str) -> subprocess.Popen:
    """``heli-sitl run`` on the given loopback ports, returned once its ready file exists."""
    ready = os.path.join(workdir, "ready")
    cmd = [sys.executable, "-m", "heli_sitl.cli", "run", "--out", f"udp:127.0.0.1:{out_port}",
           "--listen", f"udp:127.0.0.1:{listen_port}", "--tcp", "none", "--sysid", str(VEHICLE_SYSID),
           "--no-status", "--quiet", "--json", "--ready-file", ready, "--duration", f"{duration_s + 60:g}"]
    log_path = os.path.join(workdir, "vehicle.log")
    with open(os.path.join(workdir, "summary.json"), "w") as out, open(log_path, "w") as err:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=out, stderr=err)
    end = time.monotonic() + START_TIMEOUT_S
    while not os.path.exists(ready):
        if proc.poll() is not None:
            raise FloodError(f"the vehicle exited with {proc.returncode} before it was ready: "
                             + Path(log_path).read_text().strip()[-300:])
        if time.monotonic() > end:
            stop_vehicle(proc)
            raise FloodError(f"the vehicle was not ready within {START_TIMEOUT_S:g} s")
        time.sleep(0.05)
    return proc


def stop_vehicle(proc: subprocess.Popen) -> None:
    """SIGTERM (the vehicle prints its --json summary), SIGKILL after 10 s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


class Stream:
    """What arrives from the vehicle: HEARTBEAT wall times, ATTITUDE simulation stamps, PARAM_VALUE count."""

    def __init__(self):
        self.mav = M.MAVLink(None, 255, 190)
        self.mav.robust_parsing = True
        self.heartbeats: list[float] = []
        self.attitude_ms: list[int] = []
        self.attitude_wall: list[float] = []
        self.param_values = 0

    def feed(self, data: bytes, now: float) -> None:
        for m in self.mav.parse_buffer(data) or ():
            if m.get_srcSystem() != VEHICLE_SYSID:
                continue
            kind = m.get_type()
            if kind == "HEARTBEAT":
                self.heartbeats.append(now)
            elif kind == "ATTITUDE":
                self.attitude_ms.append(m.time_boot_ms)
                self.attitude_wall.append(now)
            elif kind == "PARAM_VALUE":
                self.param_values += 1


def flood(sock: socket.socket, dest: tuple[str, int], packets: list[bytes], rate_hz: float, duration_s: float,
          stream: Stream, stop) -> dict:
    """Send ``rate_hz`` datagrams per second for ``duration_s`` s (paced: catch up after a stall, at most
    :data:`MAX_BURST` at once) and read the vehicle's stream between the sends."""
    sent = refused = 0
    i = 0
    t0 = time.monotonic()
    end = t0 + duration_s
    while not stop() and (now := time.monotonic()) < end:
        due = min(int((now - t0) * rate_hz) - sent - refused, MAX_BURST)
        for _ in range(max(due, 0)):
            try:
                sock.sendto(packets[i], dest)
                sent += 1
            except OSError:                           # a full socket buffer, ICMP unreachable: not sent
                refused += 1
            i = (i + 1) % len(packets)
        for _ in range(64):
            try:
                data = sock.recv(65535)
            except OSError:                           # nothing waiting (or an ICMP error): read later
                break
            stream.feed(data, time.monotonic())
        time.sleep(0.0005)
    wall = time.monotonic() - t0
    return {"sent": sent, "not_sent": refused, "wall_s": wall, "t0": t0}


def report(result: dict, stream: Stream, alive: bool, summary: dict | None, rate_hz: float, bad: int,
           cycle: int) -> dict:
    wall, t0 = result["wall_s"], result["t0"]
    frames = sorted(set(stream.attitude_ms))
    gaps = [b - a for a, b in zip(frames, frames[1:], strict=False)]
    out = {
        "target_rate_hz": rate_hz,
        "achieved_rate_hz": result["sent"] / wall if wall > 0 else 0.0,
        "sent": result["sent"],
        "not_sent": result["not_sent"],
        "malformed_share": bad / cycle,
        "wall_s": wall,
        "attitude_frames": len(frames),
        "attitude_frames_per_wall_s": len(frames) / wall if wall > 0 else 0.0,
        "attitude_sim_span_s": (frames[-1] - frames[0]) / 1e3 if frames else 0.0,
        "attitude_largest_gap_ms": max(gaps) if gaps else None,
        "heartbeats": len(stream.heartbeats),
        "last_heartbeat_before_end_s": (t0 + wall - stream.heartbeats[-1]) if stream.heartbeats else None,
        "param_values": stream.param_values,
        "alive": alive,
    }
    if summary is not None:
        out["vehicle"] = {k: summary.get(k) for k in ("sim_time_s", "frames", "overruns",
                                                     "send_lateness_p50_ms", "send_lateness_p99_ms",
                                                     "send_lateness_max_ms", "cpu_s")}
        out["vehicle"]["counters"] = {k: v for k, v in summary.get("counters", {}).items() if v}
    return out


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"wants a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"wants a positive number, got {text!r}")
    return value


def _share(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"wants a share in [0, 1], got {text!r}")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"wants a port 1..65535, got {text!r}")
    return value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=_positive, default=60.0, metavar="S", help="wall seconds of flood (60)")
    ap.add_argument("--rate", type=_positive, default=10_000.0, metavar="HZ", help="datagrams per second (10000)")
    ap.add_argument("--malformed", type=_share, default=0.05, metavar="SHARE", help="damaged share (0.05)")
    ap.add_argument("--out-port", type=_port, default=OUT_PORT, help=f"the vehicle's --out port ({OUT_PORT})")
    ap.add_argument("--listen-port", type=_port, default=LISTEN_PORT,
                    help=f"the vehicle's --listen port ({LISTEN_PORT})")
    ap.add_argument("--seed", type=int, default=0, help="seed of the packet mix (0)")
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    args = ap.parse_args(argv)
    if args.out_port == args.listen_port:
        print("flood_vehicle: --out-port and --listen-port must differ", file=sys.stderr)
        return 2
    stopping = []

    def _term(signum, frame):
        stopping.append(signum)
    signal.signal(signal.SIGTERM, _term)
    signal.signal(signal.SIGINT, _term)

    packets, bad = _packets(random.Random(args.seed), args.malformed)
    with tempfile.TemporaryDirectory(prefix="flood_vehicle_") as work:
        proc = None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            _check_port(args.listen_port)
            try:
                sock.bind(("127.0.0.1", args.out_port))
            except OSError as e:
                raise FloodError(f"UDP port 127.0.0.1:{args.out_port} is taken ({e.strerror}); pick others "
                                 "with --out-port/--listen-port") from None
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            sock.setblocking(False)
            proc = start_vehicle(args.out_port, args.listen_port, args.duration, work)
            stream = Stream()
            result = flood(sock, ("127.0.0.1", args.listen_port), packets, args.rate, args.duration, stream,
                           lambda: bool(stopping))
            end = result["t0"] + result["wall_s"]
            alive = (proc.poll() is None and bool(stream.heartbeats)
                     and end - stream.heartbeats[-1] <= ALIVE_WINDOW_S)
            stop_vehicle(proc)
            try:
                summary = json.loads(Path(work, "summary.json").read_text())
            except ValueError:
                summary = None
        except FloodError as e:
            print(f"flood_vehicle: {e}", file=sys.stderr)
            return 2
        finally:
            sock.close()
            if proc is not None:
                stop_vehicle(proc)
    out = report(result, stream, alive, summary, args.rate, bad, len(packets))
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        v = out.get("vehicle") or {}
        print(f"flood: {out['sent']} datagrams in {out['wall_s']:.1f} s = {out['achieved_rate_hz']:.0f}/s "
              f"(target {args.rate:.0f}/s, {100 * out['malformed_share']:.0f} % malformed, "
              f"{out['not_sent']} not sent)")
        print(f"stream: {out['attitude_frames']} ATTITUDE frames = {out['attitude_frames_per_wall_s']:.1f}/s of "
              f"wall time, {out['attitude_sim_span_s']:.1f} s of simulation time in {out['wall_s']:.1f} s, "
              f"largest gap {out['attitude_largest_gap_ms']} ms; {out['heartbeats']} heartbeats, "
              f"{out['param_values']} PARAM_VALUE replies")
        if v:
            print(f"vehicle: {v.get('frames')} frames, {v.get('overruns')} overruns, send lateness p50/p99/max "
                  f"{v.get('send_lateness_p50_ms')}/{v.get('send_lateness_p99_ms')}/"
                  f"{v.get('send_lateness_max_ms')} ms, cpu {v.get('cpu_s') or 0:.1f} s; "
                  f"counters {v.get('counters')}")
        print("vehicle alive: " + ("yes (its heartbeat still arrives)" if alive else "NO"))
    return 0 if alive else 1


if __name__ == "__main__":
    sys.exit(main())
