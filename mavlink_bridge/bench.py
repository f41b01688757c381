"""Benchmarks of the vehicle (``heli-sitl bench``).

- ``vehicle_realtime``: a vehicle process at 1x and a client on loopback for
  60 s (10 s with ``quick``): p50/p99 of the error of the ATTITUDE arrival
  interval against 20 ms (client wall clock), frames missing (gaps in
  ``time_boot_ms``), and the vehicle's CPU time as a fraction of one core.
  Targets: p99 <= 2 ms, no missing frames, <= 10 % of a core. The vehicle's
  own view (how late each scheduled send left its loop, ``send_lateness_*``)
  and the machine's load average are reported beside it: on a loaded machine
  both processes wait for a CPU and the client-side figure includes its own waits.
- ``simulate_10min``: ``simulate`` of a 10-minute flight (1 min with
  ``quick``, scaled to 10 min) with the default 50 Hz logging. Target <= 10 s.
  Wall and CPU time are both reported: on a shared machine the CPU time is the
  figure that does not depend on the other processes.
  Also the time to read that tlog back into arrays.
- ``modes_overhead``: the CPU the flight modes add to the vehicle per 50 Hz
  frame (all of ``FlightModes.frame``, timed around each call in a real hover
  flight on the vehicle's clock) in MANUAL (filter only), HOLD, STABILIZE and
  POSITION, as a fraction of a core at 1x, with the load average. Target <= 1 %.
- ``ardupilot_json_lockstep``: the ArduPilot JSON physics (``run --ardupilot-json``)
  as a process, and a client on loopback sending 1200 Hz servo packets as fast as
  they are answered (as a faster-than-real-time ArduPilot) for 60 s of simulation
  time (10 s with ``quick``), the outputs changing every third frame as ArduPilot's
  400 Hz loop does: the sustained frame rate, and the backend's CPU per frame as a
  fraction of one core at 1200 Hz (speedup 1). Target: >= 1200 Hz, < 20 % of a core.
- ``ardupilot_json_speed`` (only given an ``arducopter-heli`` binary: ``heli-sitl bench
  --ardupilot-binary PATH`` or ``HELI_SITL_ARDUPILOT``; skipped otherwise): the real ArduPilot, on the
  ground and idle (disarmed), at ``--speedup`` 1, 10 and 500, with three physics in the same run:
  the do-nothing stub of :func:`json_stub` (the floor of the JSON exchange: ArduPilot's side and the
  UDP round trip), heli-sitl's JSON physics, and ArduPilot's own ``--model heli`` (no exchange). Per
  run: the speed reached (ArduPilot's ``SYSTEM_TIME.time_boot_ms`` over the wall clock), the JSON
  frame rate (that times ``SIM_RATE_HZ`` 1200), and the CPU of the physics and of ArduPilot as
  fractions of a core. Target: heli-sitl at speedup 500 within 10 % of the stub.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def stop_process(proc, timeout_s: float = 10.0) -> None:
    """SIGTERM, then SIGKILL if it has not ended within ``timeout_s``."""
    proc.terminate()
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def vehicle_realtime(quick: bool = False) -> dict:
    from pymavlink.dialects.v20 import common as mavlink2  # start-up time

    seconds = 10.0 if quick else 60.0
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.settimeout(0.5)
    with tempfile.TemporaryDirectory() as tmp:
        ready = os.path.join(tmp, "ready")
        out_path = os.path.join(tmp, "summary.json")
        out_file = open(out_path, "w")
        proc = subprocess.Popen([sys.executable, "-m", "heli_sitl.cli", "run", "--out", f"udp:127.0.0.1:{port}",
                                 "--tcp", "none", "--no-status", "--quiet", "--ready-file", ready, "--json",
                                 "--duration", str(seconds + 30)],
                                stdout=out_file, stderr=subprocess.DEVNULL)
        try:
            end = time.monotonic() + 60
            while not os.path.exists(ready) and time.monotonic() < end and proc.poll() is None:
                time.sleep(0.05)
            mav = mavlink2.MAVLink(None, 255, 190)
            mav.robust_parsing = True
            arrivals, stamps = [], []
            start = None
            cpu0 = None
            while True:
                try:
                    data = sock.recv(65535)
                except socket.timeout:
                    if time.monotonic() > end:
                        break
                    continue
                now = time.monotonic()
                for m in mav.parse_buffer(data) or []:
                    if m.get_type() != "ATTITUDE":
                        continue
                    if start is None:          # let the process settle for 2 s before measuring
                        if m.time_boot_ms < 2000:
                            continue
                        start = now
                        cpu0 = _proc_cpu_s(proc.pid)
                    arrivals.append(now)
                    stamps.append(m.time_boot_ms)
                if start is not None and now - start >= seconds:
                    break
            cpu = _proc_cpu_s(proc.pid) - cpu0 if cpu0 is not None else float("nan")
            wall = (arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else float("nan")
        finally:
            stop_process(proc)
            sock.close()
            out_file.close()
        try:
            with open(out_path) as f:
                vehicle_side = {k: v for k, v in json.load(f).items() if k.startswith("send_lateness")}
        except (OSError, ValueError):
            vehicle_side = {}
    a = np.asarray(arrivals)
    st = np.asarray(stamps)
    err_ms = np.abs(np.diff(a) - 0.020) * 1e3 if a.size > 1 else np.array([np.nan])
    missing = int(np.sum(np.diff(st) // 20 - 1)) if st.size > 1 else -1
    return {
        "seconds": seconds,
        "frames": int(st.size),
        "missing_frames": missing,
        "interval_err_p50_ms": float(np.percentile(err_ms, 50)),
        "interval_err_p99_ms": float(np.percentile(err_ms, 99)),
        "interval_err_max_ms": float(np.max(err_ms)),
        "cpu_fraction_of_core": float(cpu / wall) if wall and wall > 0 else float("nan"),
        **vehicle_side,
        "load_average_1min": os.getloadavg()[0],
        "target_p99_ms": 2.0,
        "target_cpu_fraction": 0.10,
    }


def _inputs_csv(duration_s: float) -> str:
    lines = ["time_s,ch1,ch2,ch3,ch4"]
    t = 0.0
    k = 0
    while t <= duration_s:
        roll = 1500 + (60 if (k // 25) % 4 == 1 else -60 if (k // 25) % 4 == 3 else 0)
        lines.append(f"{t:.2f},{roll},1500,1400,1500")
        t += 0.5
        k += 1
    return "\n".join(lines) + "\n"


def simulate_10min(quick: bool = False) -> dict:
    from mavlink_bridge.headless import simulate  # start-up time: pymavlink

    duration = 60.0 if quick else 600.0
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.tlog")
        simulate(None, io.StringIO(_inputs_csv(1.0)), tlog=None, stand="roll", duration_s=1.0)  # warm-up (JIT)
        t0 = time.perf_counter()
        c0 = time.process_time()
        summary = simulate(None, io.StringIO(_inputs_csv(duration)), tlog=path, stand="roll", duration_s=duration)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        size = os.path.getsize(path)
    scale = 600.0 / duration
    return {
        "sim_time_s": summary["sim_time_s"],
        "wall_s": wall,
        "wall_s_per_10min": wall * scale,
        "cpu_s_per_10min": cpu * scale,
        "speed_x": summary["sim_time_s"] / wall,
        "tlog_mb_per_10min": size * scale / 1e6,
        "target_wall_s_per_10min": 10.0,
    }


def modes_overhead(quick: bool = False) -> dict:
    """The CPU the flight modes add to the vehicle per 50 Hz frame, as a fraction of a core at 1x.

    In-process, on the vehicle's own clock (``advance_to`` in 20 ms steps, as the
    live loop drives it): MANUAL on the skids, then a take-off to 2 m and
    ``seconds`` each of HOLD, STABILIZE and POSITION in the air (sticks centred:
    no RC input). What a mode adds is everything :meth:`FlightModes.frame` does
    (filter update, the mode's set point, the LQR law, the sticks into the
    simulator, the filter prediction), timed in CPU time around every call: a
    vehicle without the onboard stabiliser does none of it (MANUAL does the
    filter only). The state at that instant (truth and tracker reading) is read
    before the timer starts: the 50 Hz telemetry reads it anyway. Reported per
    mode: the mean and p99 per frame and the mean as a fraction of one core
    (frame CPU / 20 ms), with the whole vehicle's CPU per second of simulation
    time beside it for scale (and that of a vehicle without the stabiliser, on
    the skids), and the load average.
    Target: STABILIZE and POSITION <= 1 % of a core.
    """
    from pymavlink.dialects.v20 import common as M  # start-up time

    from mavlink_bridge import modes as md
    from mavlink_bridge.vehicle import Vehicle  # start-up time: pymavlink

    seconds = 5.0 if quick else 20.0
    v = Vehicle()
    fm = v.modes
    fm.prepare()
    samples: list[int] = []
    frame = fm.frame

    def timed_frame():                        # the vehicle calls modes.frame(): time each call
        v.telemetry()       # this instant's state, which the 50 Hz telemetry reads anyway: not the mode's
        c0 = time.process_time_ns()
        frame()
        samples.append(time.process_time_ns() - c0)

    fm.frame = timed_frame

    def fly(mode: str) -> dict:
        if fm.mode.name != mode:
            fm.set_mode(md.BY_NAME[mode], "benchmark")
        samples.clear()
        t0, c0 = v.time_us, time.process_time()
        while v.time_us < t0 + seconds * 1e6:
            v.advance_to(v.time_us + md.CONTROL_PERIOD_US)
        cpu = time.process_time() - c0
        if fm.mode.name != mode:
            raise RuntimeError(f"benchmark flight left {mode} (now {fm.mode.name})")
        us = np.asarray(samples, float) / 1e3
        key = mode.lower()
        return {f"{key}_us_per_frame": float(us.mean()), f"{key}_p99_us_per_frame": float(np.percentile(us, 99)),
                f"{key}_fraction_of_core": float(us.mean()) / md.CONTROL_PERIOD_US,
                f"{key}_vehicle_fraction_of_core": cpu / seconds}

    tx, rx = M.MAVLink(None, 255, 190), M.MAVLink(None, 1, 1)

    def command(cmd: int, *params) -> None:
        msg = rx.parse_buffer(M.MAVLink_command_long_message(1, 1, cmd, 0, *params).pack(tx))[0]
        v.handle(msg, None)

    # for scale: the whole vehicle without the onboard stabiliser, on the skids
    bare = Vehicle()
    c0 = time.process_time()
    bare.advance_to(int(seconds * 1e6))
    out = {"seconds_per_mode": seconds, "no_stabiliser_vehicle_fraction_of_core": (time.process_time() - c0) / seconds}
    v.advance_to(100_000)
    out.update(fly("MANUAL"))
    command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, 0, 0, 0, 0, 0)
    command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    if fm.mode.name != "TAKEOFF":
        raise RuntimeError(f"benchmark take-off refused: {v.last_event}")
    while fm.mode.name == "TAKEOFF" and v.time_us < 30_000_000:
        v.advance_to(v.time_us + md.CONTROL_PERIOD_US)
    for mode in ("HOLD", "STABILIZE", "POSITION"):
        out.update(fly(mode))
    out["height_m_at_end"] = float(v.telemetry().truth.height_m)
    out["load_average_1min"] = os.getloadavg()[0]
    out["target_fraction_of_core"] = 0.01
    return out


def ardupilot_json_lockstep(quick: bool = False) -> dict:
    seconds = 10.0 if quick else 60.0
    rate = 1200
    warm = rate                                  # the first simulated second is not measured
    n = int(seconds * rate) + warm
    pack = struct.Struct("<HHI16H").pack
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    with tempfile.TemporaryDirectory() as tmp:
        ready = os.path.join(tmp, "ready")
        proc = subprocess.Popen([sys.executable, "-m", "heli_sitl.cli", "run", "--ardupilot-json",
                                 f"127.0.0.1:{port}", "--quiet", "--ready-file", ready],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            end = time.monotonic() + 60
            while not os.path.exists(ready) and time.monotonic() < end and proc.poll() is None:
                time.sleep(0.05)
            addr = ("127.0.0.1", port)
            lost = 0
            t0 = cpu0 = None
            for f in range(n):
                if f == warm:
                    t0, cpu0 = time.perf_counter(), _proc_cpu_s(proc.pid)
                k = f // 3                       # ArduPilot's outputs change at its 400 Hz loop
                d = int(10 * math.sin(k * 0.05))
                sock.sendto(pack(18458, rate, f, 1621 + d, 1621 - d, 1621, 1683, 1500, 1500, 1500, 1700,
                                 *[1500] * 8), addr)
                try:
                    sock.recvfrom(65535)
                except socket.timeout:
                    lost += 1
            wall = time.perf_counter() - t0
            cpu = _proc_cpu_s(proc.pid) - cpu0
        finally:
            stop_process(proc)
            sock.close()
    frames = n - warm
    return {
        "sim_seconds": seconds,
        "frames": frames,
        "unanswered": lost,
        "frames_per_s": frames / wall,
        "speedup_x_at_1200hz": frames / wall / rate,
        "backend_cpu_us_per_frame": cpu / frames * 1e6,
        "cpu_fraction_of_core_at_1200hz": cpu / (frames / rate),
        "load_average_1min": os.getloadavg()[0],
        "target_frames_per_s": rate,
        "target_cpu_fraction": 0.20,
    }


#: The stub's answer after the timestamp: at rest on the ground, level (valid for ArduPilot's JSON parser).
_STUB_TAIL = (b',"imu":{"gyro":[0,0,0],"accel_body":[0,0,-9.8]},"position":[0,0,0],"velocity":[0,0,0],'
              b'"quaternion":[1,0,0,0]}\n')


def json_stub(port: int, host: str = "127.0.0.1", ready_file: str | None = None, max_frames: int | None = None) -> int:
    """A do-nothing ArduPilot JSON physics: each servo packet is answered at once with a preformatted line
    (a helicopter at rest), its timestamp (frame_count + 1) / frame_rate. The floor of the exchange that
    heli-sitl's physics is measured against. Runs until killed (or ``max_frames`` answers); returns the count."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    if ready_file:
        with open(ready_file + ".tmp", "w") as f:
            f.write(f"pid {os.getpid()}\nudp {host}:{port}\n")
        os.replace(ready_file + ".tmp", ready_file)
    buf = bytearray(256)
    head = struct.Struct("<HHI").unpack_from
    recv, send, tail = sock.recvfrom_into, sock.sendto, _STUB_TAIL
    answered = 0
    try:
        while max_frames is None or answered < max_frames:
            n, addr = recv(buf)
            if n < 8:
                continue
            _, rate, frame = head(buf)
            if rate:
                send(b'{"timestamp":%r' % ((frame + 1) / rate) + tail, addr)
                answered += 1
    finally:
        sock.close()
    return answered


#: ArduPilot SITL's ports of instance I: TCP 5760 + 10 I (serial0) .. 5763 + 10 I, UDP 9002 + 10 I (JSON out).
def _instance_ports(instance: int) -> tuple[list[int], list[int]]:
    return [5760 + 10 * instance + k for k in range(4)], [9002 + 10 * instance, 9003 + 10 * instance]


def _port_free(kind: int, port: int) -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_ardupilot_instance(first: int = 5, last: int = 40) -> int:
    """An ArduPilot SITL instance number (``-I``) whose TCP and UDP ports on loopback are all free.

    Raises
    ------
    HeliSitlError
        Every instance in ``first..last`` has a port in use.
    """
    from sitl.errors import HeliSitlError

    for i in range(first, last + 1):
        tcp, udp = _instance_ports(i)
        if all(_port_free(socket.SOCK_STREAM, p) for p in tcp) and all(_port_free(socket.SOCK_DGRAM, p) for p in udp):
            return i
    raise HeliSitlError(f"ArduPilot SITL ports in use: no instance {first}..{last} has its TCP 5760+10I.. and "
                        "UDP 9002+10I free on 127.0.0.1")


def check_ardupilot_binary(path: str | None) -> tuple[str, str]:
    """``(binary, copter-heli.parm)`` of an ``arducopter-heli`` build (build/sitl/bin/ in an ArduPilot tree).

    Raises
    ------
    HeliSitlError
        No path, a missing or non-executable file, or no ``Tools/autotest/default_params/copter-heli.parm``
        in the tree the binary was built in.
    """
    from sitl.errors import HeliSitlError

    if not path:
        raise HeliSitlError("no ArduPilot binary: give --ardupilot-binary PATH or set HELI_SITL_ARDUPILOT")
    p = Path(path)
    if not p.is_file():
        raise HeliSitlError(f"ArduPilot binary {path} does not exist")
    if not os.access(p, os.X_OK):
        raise HeliSitlError(f"ArduPilot binary {path} is not executable")
    parents = p.resolve().parents
    parm = parents[3] / "Tools" / "autotest" / "default_params" / "copter-heli.parm" if len(parents) > 3 else None
    if parm is None or not parm.is_file():
        raise HeliSitlError(f"{path}: no Tools/autotest/default_params/copter-heli.parm in its ArduPilot tree "
                            "(expected the binary at TREE/build/sitl/bin/)")
    return str(p), str(parm)


def stop_ardupilot(proc, timeout_s: float = 5.0) -> None:
    """SIGTERM, then SIGKILL: an ArduPilot SITL whose physics stopped answering ignores SIGTERM."""
    if proc.poll() is not None:
        return
    stop_process(proc, timeout_s)


def connect_ardupilot(port: int, proc=None, timeout_s: float = 60.0):
    """pymavlink on ArduPilot SITL's serial0 (``tcp:127.0.0.1:PORT``) once it listens, and its first heartbeat.

    Raises
    ------
    HeliSitlError
        ArduPilot exited (the message has its exit status) or did not answer within ``timeout_s``.
    """
    from pymavlink import mavutil  # start-up time

    from sitl.errors import HeliSitlError

    end = time.monotonic() + timeout_s
    while True:                       # wait for the port (pymavlink's own retries print to stdout)
        if proc is not None and proc.poll() is not None:
            raise HeliSitlError(f"ArduPilot exited with status {proc.returncode} before it listened on tcp:{port}")
        probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            probe.settimeout(1.0)
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                break
        finally:
            probe.close()
        if time.monotonic() > end:
            raise HeliSitlError(f"ArduPilot did not listen on tcp:{port} within {timeout_s:g} s")
        time.sleep(0.2)
    with contextlib.redirect_stdout(io.StringIO()):
        mav = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", retries=30)
    if mav.wait_heartbeat(timeout=max(1.0, end - time.monotonic())) is None:
        mav.close()
        raise HeliSitlError(f"no heartbeat from ArduPilot on tcp:{port} within {timeout_s:g} s")
    return mav


def _ardupilot_run(binary: str, parm: str, model: str, speedup: float, window_s: float, physics: str) -> dict:
    """One ArduPilot SITL run, idle on the ground: the speed reached over ``window_s`` of wall clock."""
    from pymavlink import mavutil  # start-up time

    instance = free_ardupilot_instance()
    tcp, udp = _instance_ports(instance)
    json_port = udp[0]
    with tempfile.TemporaryDirectory() as tmp:
        ready = os.path.join(tmp, "ready")
        phys = ap = mav = None
        summary_path = os.path.join(tmp, "physics.json")
        try:
            if physics == "stub":
                phys = subprocess.Popen([sys.executable, "-c",
                                         "import sys; from mavlink_bridge.bench import json_stub; "
                                         "json_stub(int(sys.argv[1]), ready_file=sys.argv[2])", str(json_port), ready],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            elif physics == "heli-sitl":
                with open(summary_path, "w") as out:
                    phys = subprocess.Popen([sys.executable, "-m", "heli_sitl.cli", "run", "--ardupilot-json",
                                             f"127.0.0.1:{json_port}", "--quiet", "--json", "--ready-file", ready],
                                            stdout=out, stderr=subprocess.DEVNULL)
            if phys is not None:
                end = time.monotonic() + 120
                while not os.path.exists(ready) and time.monotonic() < end and phys.poll() is None:
                    time.sleep(0.05)
                if not os.path.exists(ready):
                    raise RuntimeError(f"the {physics} physics did not start")
            log = open(os.path.join(tmp, "ardupilot.log"), "w")
            ap = subprocess.Popen([binary, "--model", model, "--speedup", f"{speedup:g}", "-w", "--defaults", parm,
                                   "-I", str(instance)], cwd=tmp, stdout=log, stderr=subprocess.STDOUT)
            log.close()
            mav = connect_ardupilot(tcp[0], ap)
            mav.mav.command_long_send(mav.target_system, mav.target_component,
                                      mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      mavutil.mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 200_000, 0, 0, 0, 0, 0)

            def boot_ms(timeout_s=10.0):
                m = mav.recv_match(type="SYSTEM_TIME", blocking=True, timeout=timeout_s)
                if m is None:
                    raise RuntimeError("no SYSTEM_TIME from ArduPilot")
                return m.time_boot_ms, time.perf_counter()

            b, _ = boot_ms(30.0)
            while b < 5000:                       # boot: the first 5 s of simulation time are not measured
                b, _ = boot_ms()
            b0, w0 = boot_ms()
            c_ap0 = _proc_cpu_s(ap.pid)
            c_ph0 = _proc_cpu_s(phys.pid) if phys is not None else 0.0
            b1, w1 = b0, w0
            while w1 - w0 < window_s:
                b1, w1 = boot_ms()
            c_ap = _proc_cpu_s(ap.pid) - c_ap0
            c_ph = (_proc_cpu_s(phys.pid) - c_ph0) if phys is not None else float("nan")
        finally:
            if mav is not None:
                mav.close()
            if ap is not None:                    # ArduPilot first: once the physics is gone it ignores SIGTERM
                stop_ardupilot(ap)
            if phys is not None:
                stop_process(phys)
        wall = w1 - w0
        speed = (b1 - b0) / 1e3 / wall
        out = {"speed_x": speed, "frames_per_s": speed * 1200,
               "ardupilot_cpu_fraction_of_core": c_ap / wall,
               "physics_cpu_fraction_of_core": c_ph / wall}
        if physics == "heli-sitl":
            try:
                with open(summary_path) as f:
                    s = json.load(f)
                out.update(physics_frames=s["frames"], physics_lost_frames=s["lost_frames"],
                           physics_rest_frames=s.get("rest_frames"))
            except (OSError, ValueError, KeyError):
                pass
    return out


def ardupilot_json_speed(quick: bool = False, binary: str | None = None) -> dict:
    """The real ArduPilot with the stub, heli-sitl's JSON physics and its own heli model (module docs).

    At speedup 1 and 10 one run of each; at 500 (the highest speed each reaches) ``rounds`` runs of each,
    alternating stub, heli-sitl and ArduPilot's heli on the shared machine, reported each and as medians.
    """
    binary = binary or os.environ.get("HELI_SITL_ARDUPILOT")
    if not binary:
        return {"skipped": "no ArduPilot binary: give heli-sitl bench --ardupilot-binary PATH or set "
                           "HELI_SITL_ARDUPILOT"}
    binary, parm = check_ardupilot_binary(binary)
    window = 5.0 if quick else 10.0
    rounds = 1 if quick else 3
    physics_models = (("stub", "JSON:127.0.0.1"), ("heli-sitl", "JSON:127.0.0.1"), ("heli", "heli"))
    out: dict = {"window_wall_s": window, "rounds_at_x500": rounds}
    for speedup in (1, 10):
        for physics, model in physics_models:
            r = _ardupilot_run(binary, parm, model, speedup, window, physics)
            key = physics.replace("-", "_")
            for k, v in r.items():
                out[f"{key}_x{speedup}_{k}"] = v
    runs: dict = {p: [] for p, _ in physics_models}
    for _ in range(rounds):
        for physics, model in physics_models:
            runs[physics].append(_ardupilot_run(binary, parm, model, 500, window, physics))
    for physics, rs in runs.items():
        key = physics.replace("-", "_")
        for k in rs[0]:
            vals = [r.get(k, float("nan")) for r in rs]
            out[f"{key}_x500_{k}"] = float(np.median(vals))
        out[f"{key}_x500_speed_x_runs"] = [r["speed_x"] for r in rs]
    out["heli_sitl_over_stub_at_x500"] = out["heli_sitl_x500_speed_x"] / out["stub_x500_speed_x"]
    out["load_average_1min"] = os.getloadavg()[0]
    out["target_heli_sitl_over_stub"] = 0.90
    return out


BENCHMARKS = {"vehicle_realtime": vehicle_realtime, "simulate_10min": simulate_10min,
              "modes_overhead": modes_overhead, "ardupilot_json_lockstep": ardupilot_json_lockstep,
              "ardupilot_json_speed": ardupilot_json_speed}
