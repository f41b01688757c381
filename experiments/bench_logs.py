"""Benchmarks of the log readers (``heli-sitl bench``).

- ``read_dataflash_10min``: a 10-minute ArduPilot DataFlash ``.bin`` (ATT, RATE, RCIN, RCOU at
  50 Hz, three IMU instances at 50 Hz, POS and two XKF1 cores at 10 Hz, PARM, FMTU) read with
  :func:`flightlog.dataflash.read_dataflash`. Target <= 2 s. Without ``quick`` also DFReader's own
  ``recv_match`` loop over the same records, for comparison.
- ``read_ulog_10min``: a 10-minute PX4 ULog (the seven topics read, at 50 Hz) read with
  :func:`flightlog.ulog.read_ulog`. Target <= 2 s.
- ``read_tlog_100mb``: a ~100 MB tlog (20 MB with ``quick``) read with :func:`flightlog.read_log`.
  Target <= 10 s.

The DataFlash and ULog files are written by the tests' format writers (``tests/flightlog``, so
these two need the source tree) from the tests' simulated flight, repeated with shifted stamps
to ten minutes. The tlog is a simulated 60 s flight (20 s with ``quick``) of this vehicle whose
records are repeated with shifted record stamps (the packets, and so their boot times, repeat).
CPU time is reported beside wall time: on a shared machine it is the figure that does not
depend on the other processes.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import flightlog
from flightlog.tlog import tlog_records
from sitl.params import load_params

TEN_MIN_S = 600.0


def _writers():
    """The tests' DataFlash and ULog writers (they live in the source tree's tests/flightlog)."""
    here = Path(__file__).resolve().parents[1] / "tests" / "flightlog"
    if not (here / "dataflash_writer.py").exists():
        return None
    if str(here) not in sys.path:
        sys.path.insert(0, str(here))
    try:
        import dataflash_writer  # optional: tests/flightlog's log writers
        import ulog_writer  # optional: tests/flightlog's log writers
    except ImportError:  # the test extras (pytest) are not installed
        return None

    return dataflash_writer, ulog_writer


def _tile(messages: dict, n: int, period: int, stamp_keys) -> dict:
    """Messages repeated ``n`` times, the stamp columns shifted by ``period`` each time."""
    out = {}
    for name, cols in messages.items():
        out[name] = {c: np.concatenate([np.asarray(v) + (k * period if c in stamp_keys else 0) for k in range(n)])
                     for c, v in cols.items()}
    return out


def _timed(fn):
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def _no_writers():
    return {"skipped": "needs the source tree (tests/flightlog writers) and the test extras"}


def read_dataflash_10min(quick: bool = False) -> dict:
    w = _writers()
    if w is None:
        return _no_writers()
    W = w[0]
    from flightlog.dataflash import NEEDED, read_dataflash

    with tempfile.TemporaryDirectory() as tmp:
        _, rec, _ = W.truth_flight(tmp)
        span_us = int(round(W.FLIGHT_S * 1e6))
        msgs = W.dataflash_messages(rec, xkf1=True, imu_instances=3)
        arm = msgs.pop("ARM")
        big = _tile(msgs, int(TEN_MIN_S / W.FLIGHT_S), span_us, ("TimeUS",))
        big["ARM"] = arm
        path = os.path.join(tmp, "ten_min.bin")
        W.write_dataflash(path, big, W.dataflash_params())
        out, wall, cpu = _timed(lambda: read_dataflash(path))
        res = {"file_mb": os.path.getsize(path) / 1e6,
               "records": sum(v["count"] for v in out.meta["messages"].values()),
               "read_s": wall, "read_cpu_s": cpu, "target_s": 2.0, "ok": wall <= 2.0,
               "duration_s": out.span_s()[1] - out.span_s()[0]}
        if not quick:
            from pymavlink.DFReader import DFReader_binary  # start-up time

            def loop():
                df = DFReader_binary(path)
                n = 0
                while df.recv_match(type=list(NEEDED)) is not None:
                    n += 1
                return n

            _, res["dfreader_open_and_recv_match_s"], _ = _timed(loop)
        return res


def read_ulog_10min(quick: bool = False) -> dict:
    w = _writers()
    if w is None:
        return _no_writers()
    W, U = w
    from flightlog.ulog import read_ulog

    with tempfile.TemporaryDirectory() as tmp:
        _, rec, _ = W.truth_flight(tmp)
        span_us = int(round(W.FLIGHT_S * 1e6))
        topics = U.ulog_topics(rec)
        status = topics.pop(("vehicle_status", 0))
        big = _tile(topics, int(TEN_MIN_S / W.FLIGHT_S), span_us,
                    ("timestamp", "timestamp_sample", "timestamp_last_signal"))
        big[("vehicle_status", 0)] = status
        path = os.path.join(tmp, "ten_min.ulg")
        U.write_ulog(path, big, U.ulog_params())
        out, wall, cpu = _timed(lambda: read_ulog(path))
        return {"file_mb": os.path.getsize(path) / 1e6,
                "messages": sum(v["count"] for v in out.meta["messages"].values()),
                "read_s": wall, "read_cpu_s": cpu, "target_s": 2.0, "ok": wall <= 2.0,
                "duration_s": out.span_s()[1] - out.span_s()[0]}


def read_tlog_100mb(quick: bool = False) -> dict:
    from mavlink_bridge.headless import simulate

    target_mb = 20.0 if quick else 100.0
    with tempfile.TemporaryDirectory() as tmp:
        base = os.path.join(tmp, "base.tlog")
        seconds = 20.0 if quick else 60.0
        simulate(None, None, tlog=base, stand="roll", duration_s=seconds)
        with open(base, "rb") as f:
            recs = tlog_records(f.read())
        span_us = int(seconds * 1e6)
        one = sum(8 + len(p) for _, p in recs)
        copies = int(np.ceil(target_mb * 1e6 / one))
        path = os.path.join(tmp, "big.tlog")
        with open(path, "wb") as f:
            for k in range(copies):
                f.write(b"".join((s + k * span_us).to_bytes(8, "big") + p for s, p in recs))
        out, wall, cpu = _timed(lambda: flightlog.read_log(path))
        return {"file_mb": os.path.getsize(path) / 1e6, "simulated_s": seconds * copies, "read_s": wall,
                "read_cpu_s": cpu, "target_s": 10.0, "ok": wall <= 10.0, "signals": len(out.names())}


def identify_foreign_10min(quick: bool = False) -> dict:
    """identify on a 10-minute ArduPilot DataFlash log (a roll-stand flight of the vehicle written at 50 Hz with
    the sticks on other channels and an offset, reversed calibration): read, grid, fit, checks and the held-out
    validation, timed together. Target 5 s. The flight is flown first and not timed (``quick``: 2 min, scaled)."""
    w = _writers()
    if w is None:
        return _no_writers()
    W = w[0]
    from experiments.stands import fly_stand, quasi_steady
    from sysid.identify import identify_log

    seconds = 120.0 if quick else TEN_MIN_S
    chans, cal = (2, 1, 3, 4), {"roll": (1100.0, 1520.0, 1900.0, True)}
    with tempfile.TemporaryDirectory() as tmp:
        params = quasi_steady(load_params())
        tlog = os.path.join(tmp, "flight.tlog")
        fly_stand(tlog, params, "roll", duration_s=seconds, seed=3)
        path = os.path.join(tmp, "flight.bin")
        W.write_dataflash(path, W.dataflash_messages(flightlog.read_log(tlog), channels=chans, cal=cal),
                          W.dataflash_params(channels=chans, cal=cal))
        res, wall, cpu = _timed(lambda: identify_log(path, axis="roll", params=params))
        est = res.axes["roll"].parameters["body.I_xx_kg_m2"]
        scale = TEN_MIN_S / seconds
        return {"log_s": seconds, "file_mb": os.path.getsize(path) / 1e6, "identify_s": wall, "identify_cpu_s": cpu,
                "identify_s_per_10min": wall * scale, "target_s": 5.0, "ok": wall * scale <= 5.0,
                "I_xx_error_percent": 100 * (est.value / params["body.I_xx_kg_m2"] - 1) if est.value else None}


BENCHMARKS = {"read_dataflash_10min": read_dataflash_10min, "read_ulog_10min": read_ulog_10min,
              "read_tlog_100mb": read_tlog_100mb, "identify_foreign_10min": identify_foreign_10min}
