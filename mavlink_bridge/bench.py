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
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time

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
    from pymavlink.dialects.v20 import common as mavlink2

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
            import json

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
    import io

    from mavlink_bridge.headless import simulate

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
    from pymavlink.dialects.v20 import common as M

    from mavlink_bridge import modes as md
    from mavlink_bridge.vehicle import Vehicle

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
    import math
    import struct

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


BENCHMARKS = {"vehicle_realtime": vehicle_realtime, "simulate_10min": simulate_10min,
              "modes_overhead": modes_overhead, "ardupilot_json_lockstep": ardupilot_json_lockstep}
