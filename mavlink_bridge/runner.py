"""``heli-sitl run``: the live vehicle, paced in real time, faster, or in lockstep.

One thread, one loop: wait (in ``select``) for input until the wall-clock
moment of the next scheduled message, handle what arrived, then step the
physics to that message's simulation time and send it. Input is handled as it
arrives, so a command is acknowledged within one loop turn; the physics always
runs from the last scheduled time, so the simulation only depends on which
inputs arrived before which scheduled time.

Input never holds up the schedule: the loop handles input only until the next
message is due (and for at most :data:`INPUT_BUDGET_S` once it is), and keeps
what it has read but not handled, in order, for the next turn. Under a flood
the 50 Hz stream keeps its time; the input waits (a queue of at most
``endpoints.RX_BATCH`` datagrams per socket here, then the kernel's, whose
overflow is counted as ``rx_kernel_dropped``).

Pacing
------
- real time (``speedup`` 1) and faster (``speedup`` X): scheduled time t_sim is
  sent at wall time ``t0 + t_sim / X``. If the loop falls more than
  :data:`MAX_LAG_S` behind (machine stalled), the wall clock is re-anchored
  instead of bursting to catch up, and the event is counted (``overruns``).
- lockstep: simulation time advances only up to what a client has granted
  with ``SYSTEM_TIME`` carrying ``time_unix_usec = 0`` and ``time_boot_ms = T``:
  the vehicle runs as fast as it can up to T ms, then waits. Grants only grow.
  Ground stations send SYSTEM_TIME with their real clock (``time_unix_usec`` not
  0), which is ignored, so they cannot drive a lockstep vehicle by accident.
"""

from __future__ import annotations

import glob
import inspect
import logging
import math
import os
import signal
import sys
import threading
import time
from collections import deque

from mavlink_bridge.endpoints import Network
from mavlink_bridge.vehicle import DEFAULT_HOME, Vehicle
from sitl.errors import HeliSitlError

log = logging.getLogger("heli_sitl.run")

#: Re-anchor the wall clock when this far behind schedule (s of wall time).
MAX_LAG_S = 0.25
#: Longest wait in one select call (s), so housekeeping runs even when idle.
MAX_WAIT_S = 0.1
#: Wall time (s) spent on input that is already here once a message is due, before it is sent (a tenth of the
#: 50 Hz frame): under a flood the message leaves at most this late, the rest of the input waits its turn.
INPUT_BUDGET_S = 0.002

DEFAULT_OUTS = [("127.0.0.1", 14550), ("127.0.0.1", 14540)]


def flight_model_cached() -> bool:
    """True if numba's cache holds the flight model's compiled kernels for the current source.

    numba (``cache=True``) writes an index file per kernel, ``<module>.<function>-<line>.py<ver>.nbi``,
    in the dispatcher's cache directory (``dispatcher.stats.cache_path``); an index older than its
    source file is stale and the kernel is compiled again. Checked, without compiling anything,
    for the two kernels the first physics step compiles (the integrator and the right-hand side).
    """
    from sitl import dynamics

    for k in (dynamics.integrate, dynamics.state_derivative):
        src = inspect.getsourcefile(k.py_func)
        name = f"*.{k.py_func.__qualname__}-{k.py_func.__code__.co_firstlineno}.py*.nbi"
        index = glob.glob(os.path.join(glob.escape(k.stats.cache_path), name))
        if not index or min(os.path.getmtime(i) for i in index) < os.path.getmtime(src):
            return False
    return True


class Runner:
    """The live loop around one :class:`Vehicle` and one :class:`Network`."""

    def __init__(self, vehicle: Vehicle, network: Network, *, speedup: float = 1.0, lockstep: bool = False,
                 duration_s: float | None = None, status: bool | None = None, ready_file: str | None = None):
        if not (speedup > 0 and speedup < float("inf")):
            from sitl.errors import HeliSitlError

            raise HeliSitlError(f"--speedup must be positive, got {speedup}")
        self.vehicle = vehicle
        self.net = network
        self.speedup = float(speedup)
        self.lockstep = lockstep
        self.end_us = None if duration_s is None else int(round(duration_s * 1e6))
        self.status = sys.stdout.isatty() if status is None else status
        self.ready_file = ready_file
        self.overruns = 0
        #: histogram of how late each scheduled send left the loop, 0.1 ms bins up to 1 s
        self.lateness_ms = [0] * 10_001
        self.stop = False
        self.frames = 0
        #: input read from the network and not yet handled (oldest first): what a budget left over
        self._pending: deque = deque()
        vehicle.links = network.links

    def _write_ready(self) -> None:
        if not self.ready_file:
            return
        tmp = self.ready_file + ".tmp"
        with open(tmp, "w") as f:
            udp = " ".join(f"{h}:{p}" for h, p in self.net.udp_addresses())
            tcp = self.net.tcp_address()
            f.write(f"pid {os.getpid()}\nudp {udp}\ntcp {'%s:%d' % tcp if tcp else '-'}\n")
        os.replace(tmp, self.ready_file)

    def _warm_up(self) -> None:
        """Run a throwaway simulator and the message builders once, before the clock starts.

        The first physics step compiles (or loads) the numba kernels; done on the
        live vehicle's clock, it would make the first frames late and then burst.
        """
        from sitl.simulator import Simulator  # start-up time: numba, scipy

        v = self.vehicle
        if not flight_model_cached():
            # numba compiles the kernels on their first call and caches them: about 7-10 s once after
            # install (or after the physics source changed), 0.5 s on later starts
            log.info("compiling the flight model (once after install, about 10 s)...")
        scratch = Simulator(v.sim.params, fidelity=v.sim.fidelity, stand=v.sim.stand, seed=0)
        scratch.armed = True
        scratch.step(scratch.dt_s)
        scratch.truth()
        scratch.measure()
        # the onboard stabiliser's design (about 2 s of trim and linearisation). Its filter runs from
        # the first frame after the design, so in lockstep it is designed before the clock starts: the
        # flight must not depend on how many grants arrived while it was being designed (a scenario
        # at 10x would start its filter later in vehicle time than at 1x, and land differently).
        # Paced by the wall clock, it runs beside the loop (a command that needs it before it is ready
        # waits for it: FlightModes.prepare holds a lock), and the vehicle answers from the start.
        if v.sim.stand == "free":         # on a stand only MANUAL flies
            if self.lockstep:
                v.modes.prepare()
            else:
                threading.Thread(target=v.modes.prepare, name="stabiliser-design", daemon=True).start()

    def run(self) -> dict:
        v, net = self.vehicle, self.net
        self._warm_up()
        self._write_ready()
        wall0 = time.monotonic()
        sim0 = v.time_us
        last_status = last_house = 0.0
        cpu0 = time.process_time()
        cpu_mark, wall_mark = cpu0, wall0
        old_term = signal.getsignal(signal.SIGTERM)
        old_int = signal.getsignal(signal.SIGINT)

        def _term(signum, frame):
            self.stop = True
        # SIGINT (Ctrl-C) ends the loop as SIGTERM does, so both give the same --json summary
        signal.signal(signal.SIGTERM, _term)
        signal.signal(signal.SIGINT, _term)
        try:
            while not self.stop:
                due = v.next_due_us()
                if self.end_us is not None and v.time_us >= self.end_us:
                    break
                if self.end_us is not None:
                    due = min(due, self.end_us)
                now = time.monotonic()
                if self.lockstep:
                    ready = due <= v.lockstep_grant_us
                    wait = 0.0 if ready else MAX_WAIT_S
                else:
                    deadline = wall0 + (due - sim0) * 1e-6 / self.speedup
                    wait = deadline - now
                    if wait < -MAX_LAG_S:
                        self.overruns += 1
                        wall0 = now - (due - sim0) * 1e-6 / self.speedup
                        wait = 0.0
                    ready = wait <= 0.0
                if ready:
                    # input that is already here (no waiting, INPUT_BUDGET_S at most), then send what is due
                    self.handle_input(0.0, time.monotonic() + INPUT_BUDGET_S)
                    v.advance_to(due)
                    self.frames += 1
                    if not self.lockstep:
                        late_ms = (time.monotonic() - (wall0 + (due - sim0) * 1e-6 / self.speedup)) * 1e3
                        self.lateness_ms[min(int(late_ms * 10), len(self.lateness_ms) - 1)] += 1
                else:
                    self.handle_input(min(wait, MAX_WAIT_S), now + min(wait, MAX_WAIT_S))
                v.service_links()
                net.flush()
                now = time.monotonic()
                if now - last_house >= 0.5:
                    last_house = now
                    net.housekeeping()
                    v.counters["rx_kernel_dropped"] = net.kernel_dropped
                    v.counters["tx_dropped"] = net.tx_dropped()
                    cpu = time.process_time()
                    if now > wall_mark:
                        v.load_permille = int(1000 * (cpu - cpu_mark) / (now - wall_mark))
                    cpu_mark, wall_mark = cpu, now
                    if v.tlog is not None:
                        v.tlog.maybe_flush()
                if self.status and now - last_status >= 0.25:
                    last_status = now
                    sys.stdout.write("\r" + v.status_line(net.peer_count()) + "\x1b[K")
                    sys.stdout.flush()
        finally:
            signal.signal(signal.SIGTERM, old_term)
            signal.signal(signal.SIGINT, old_int)
            if self.status:
                sys.stdout.write("\n")
        summary = {
            "sim_time_s": v.time_s,
            "frames": self.frames,
            "overruns": self.overruns,
            **self._lateness_summary(),
            "cpu_s": time.process_time() - cpu0,
            "counters": dict(v.counters),
        }
        return summary

    def _lateness_summary(self) -> dict:
        total = sum(self.lateness_ms)
        if not total:
            return {}
        out = {}
        for q in (50, 99):
            need, acc = total * q / 100.0, 0
            for i, n in enumerate(self.lateness_ms):
                acc += n
                if acc >= need:
                    out[f"send_lateness_p{q}_ms"] = i / 10.0
                    break
        out["send_lateness_max_ms"] = max(i for i, n in enumerate(self.lateness_ms) if n) / 10.0
        return out

    def handle_input(self, timeout_s: float, until: float) -> int:
        """Handle input, oldest first, until the wall clock (``time.monotonic``) reads ``until``; returns how many
        items were handled. The network is read (waiting up to ``timeout_s``) only when nothing read earlier is
        still waiting; what is left when ``until`` comes stays for the next call."""
        pending, v = self._pending, self.vehicle
        if not pending:
            pending.extend(self.net.poll(timeout_s))
        n = 0
        while pending:
            link, data, datagram = pending.popleft()
            v.receive(link, data, datagram)
            n += 1
            if time.monotonic() >= until:
                break
        return n


def run(*, params=None, fidelity="averaged", stand="free", outs=None, listens=(), tcp=None, speedup=1.0,
        lockstep=False, tlog=None, seed=0, sysid=1, duration_s=None, home=None, signing_key=None,
        gcs_sysid=0, override_timeout_s=3.0, rates_hz=None, status=None, ready_file=None) -> dict:
    """Run the live vehicle until ``duration_s`` of simulation time (None: until SIGINT/SIGTERM)."""
    from mavlink_bridge.headless import MAX_DURATION_S
    # check the arguments before anything is opened (the tlog) or logged
    if not (math.isfinite(speedup) and speedup > 0):
        raise HeliSitlError(f"--speedup must be positive, got {speedup:g}")
    if duration_s is not None and not (math.isfinite(duration_s) and 0 < duration_s <= MAX_DURATION_S):
        raise HeliSitlError(f"--duration must be a number of seconds in (0, {MAX_DURATION_S:g}], got {duration_s:g}")
    vehicle = Vehicle(params, fidelity=fidelity, stand=stand, seed=seed, sysid=sysid,
                      home=home or DEFAULT_HOME, tlog=tlog, signing_key=signing_key, gcs_sysid=gcs_sysid,
                      override_timeout_s=override_timeout_s, rates_hz=rates_hz)
    try:
        net = Network(vehicle.sysid, vehicle.compid, DEFAULT_OUTS if outs is None else outs, listens, tcp,
                      signing_key)
    except BaseException:
        vehicle.close()
        raise
    log.info("vehicle sysid %d, %s fidelity, stand %s, seed %d; sending to %s%s%s%s", sysid, fidelity, stand, seed,
             ", ".join(f"{h}:{p}" for h, p in (DEFAULT_OUTS if outs is None else outs)) or "nobody",
             f"; tlog {tlog}" if tlog else "", "; lockstep" if lockstep else f"; speedup {speedup:g}",
             "; signing on" if signing_key else "")
    runner = Runner(vehicle, net, speedup=speedup, lockstep=lockstep, duration_s=duration_s, status=status,
                    ready_file=ready_file)
    try:
        summary = runner.run()
    except KeyboardInterrupt:
        summary = {"sim_time_s": vehicle.time_s, "interrupted": True, "counters": dict(vehicle.counters)}
    finally:
        try:
            net.flush()
        except OSError:
            pass
        net.close()
        vehicle.close()
    hostile = {k: v for k, v in vehicle.counters.items() if v and k != "rx_packets"}
    log.info("stopped at t=%.2f s; %d packets received; counters %s", vehicle.time_s,
             vehicle.counters["rx_packets"], hostile or "all zero")
    return summary
