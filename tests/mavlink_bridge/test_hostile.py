"""Hostile input against the live vehicle: fuzzing and flooding over loopback UDP."""

from __future__ import annotations

import random
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from flightlog.tlog import read_tlog

M = mavlink2
pytestmark = pytest.mark.network

# message classes that carry a target_system field (so fuzzed copies can be aimed elsewhere)
_CLASSES = [cls for cls in M.mavlink_map.values() if cls.msgname not in ("SYSTEM_TIME",)]


def _random_value(rng: random.Random, ftype: str, length: int):
    def one():
        if ftype == "char":
            return None
        if ftype.startswith("float") or ftype.startswith("double"):
            return rng.choice([0.0, 1.0, -1.0, 1e30, -1e30, float("nan"), float("inf"), rng.uniform(-1e4, 1e4)])
        bits = int("".join(ch for ch in ftype if ch.isdigit()) or 8)
        if ftype.startswith("u"):
            return rng.choice([0, 2**bits - 1, 2**bits - 2, rng.randrange(2**bits)])
        return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))
    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(length or 1))
    if length:
        return [one() for _ in range(length)]
    return one()


def _random_message(rng: random.Random):
    cls = rng.choice(_CLASSES)
    args = []
    for name, ftype, length in zip(cls.fieldnames, cls.fieldtypes, _lengths(cls), strict=True):
        if name in ("target_system", "target"):
            args.append(9)     # aim fuzzed valid packets at another system (state stays predictable)
        else:
            args.append(_random_value(rng, ftype, length))
    return cls(*args)


def _lengths(cls):
    by_ordered = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return [by_ordered[n] for n in cls.fieldnames]


def _hostile_for_us(rng: random.Random):
    """Valid packets addressed to us, with hostile content."""
    k = rng.randrange(4)
    if k == 0:
        chans = [rng.choice([0, 1, 999, 1000, 1500, 2000, 2001, 30000, 65534, 65535]) for _ in range(18)]
        return M.MAVLink_rc_channels_override_message(1, 1, *chans)
    if k == 1:
        return M.MAVLink_manual_control_message(1, *(rng.randrange(-32768, 32768) for _ in range(4)),
                                                rng.randrange(65536))
    if k == 2:
        name = rng.choice([b"IXX", b"MASS", b"ROT_RPM", b"SIM_DIST_MX", b"NOT_A_PARAM", b"\xff\xfe"])
        value = rng.choice([float("nan"), float("inf"), -float("inf"), 1e38, -1e38])
        return M.MAVLink_param_set_message(1, 1, name, value, 9)
    return M.MAVLink_command_long_message(1, 1, rng.choice([400, 511, 512, 176]), 0,
                                          float("nan"), float("inf"), 0, 0, 0, 0, 0)


def _mutate(rng: random.Random, buf: bytes) -> bytes:
    b = bytearray(buf)
    k = rng.randrange(6)
    if k == 0:                                   # flip bits
        for _ in range(rng.randrange(1, 4)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif k == 1:                                 # truncate
        b = b[:rng.randrange(1, len(b))]
    elif k == 2:                                 # wrong length byte
        b[1] = rng.randrange(256)
    elif k == 3:                                 # unknown message id with a valid-looking frame
        b[7], b[8], b[9] = rng.randrange(256), rng.randrange(256), 0xFF
    elif k == 4:                                 # wrong CRC
        b[-1] ^= 0xFF
    else:                                        # junk before a good packet
        b = bytearray(rng.randrange(256) for _ in range(rng.randrange(1, 40))) + b
    return bytes(b)


@pytest.mark.extended
@pytest.mark.slow
def test_fuzz_100k_packets(spawn, tmp_path):
    tlog = tmp_path / "fuzz.tlog"
    vp, c = spawn("--tlog", str(tlog), "--json")
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    rng = random.Random(1234)
    mav = M.MAVLink(None, 254, 190)
    n_packets = 0
    kinds = {"random_bytes": 0, "mutated": 0, "valid_other_target": 0, "valid_hostile": 0}
    t_end = time.monotonic() + 120
    while n_packets < 100_000 and time.monotonic() < t_end:
        datagram = []
        for _ in range(20):
            r = rng.random()
            if r < 0.25:
                datagram.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60))))
                kinds["random_bytes"] += 1
            else:
                msg = _random_message(rng) if r < 0.7 else _hostile_for_us(rng)
                try:
                    buf = c.pack(msg, mav)
                except Exception:      # noqa: BLE001 - pymavlink refuses some random values (struct range)
                    buf = bytes(rng.randrange(256) for _ in range(30))
                if r < 0.5:
                    buf = _mutate(rng, buf)
                    kinds["mutated"] += 1
                elif r < 0.7:
                    kinds["valid_other_target"] += 1
                else:
                    kinds["valid_hostile"] += 1
                datagram.append(buf)
            n_packets += 1
        c.send_raw(b"".join(datagram))
        if n_packets % 2000 == 0:
            c.drain()            # keep our own receive queue short
            time.sleep(0.01)     # let the vehicle keep up (2-core machine)
    assert n_packets >= 100_000
    # still alive, still streaming at 50 Hz in simulation time
    c.drain()
    c.override(ch1=1500, ch2=1500, ch3=1000, ch4=1500)  # the fuzz left overrides in place; set known sticks
    att = c.wait_n("ATTITUDE", 100, timeout=60.0)
    t = np.array(sorted({m.time_boot_ms for m in att}))
    assert t.size >= 95, f"stream after fuzz: {t.size} distinct ATTITUDE of 100 waited for"
    assert np.all(np.diff(t) == 20)
    assert vp.proc.poll() is None, vp.log()
    assert vp.stop() == 0
    summary = vp.summary()["counters"]
    for key in ("bad_crc", "bad_bytes", "truncated", "unknown_id", "other_target", "pwm_out_of_range",
                "manual_out_of_range", "param_rejected", "nonfinite"):
        assert summary[key] > 0, (key, summary)
    assert summary["parser_errors"] == 0, vp.log()
    assert "Traceback" not in vp.log()
    total = sum(summary.values())
    assert total >= 0.5 * n_packets, (summary, n_packets)   # most of what we sent was seen and classified
    print("fuzz:", n_packets, "packets", kinds, "vehicle counters", summary)
    # the tlog is intact: readable, nothing corrupt, no frame missing
    stats = {}
    log = read_tlog(tlog, stats=stats)
    nvi = log["NAMED_VALUE_INT"]
    announced = set(nvi["name"][nvi["_srcSystem"] == 1])
    assert {"RX_BADCRC", "RX_JUNK", "RX_UNKNOWN", "RX_OTHTGT", "RX_PWMRNG"} <= announced, announced
    assert stats["corrupt_bytes"] == 0 and stats["truncated_tail"] == 0
    ours = log["ATTITUDE"]["_srcSystem"] == 1      # the fuzzer sent ATTITUDEs of its own too
    tl = log["ATTITUDE"]["time_boot_ms"][ours]
    assert np.all(np.diff(tl) == 20) and tl[0] == 0


_FLOODER = r"""
import socket, sys, time
from pymavlink.dialects.v20 import common as M
host, port, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
mav = M.MAVLink(None, 253, 190)
pkts = []
for i in range(256):
    mav.seq = i
    pkts.append(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav))
    pkts.append(M.MAVLink_param_request_read_message(1, 1, b"IXX", -1).pack(mav))
    pkts.append(M.MAVLink_rc_channels_override_message(7, 1, *([1900] * 8), *([0] * 10)).pack(mav))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setblocking(False)
n = 0
end = time.monotonic() + seconds
while time.monotonic() < end:
    for p in pkts:
        try:
            s.sendto(p, (host, port))
            n += 1
        except BlockingIOError:
            pass
print(n)
"""


def test_flood_keeps_stream_and_log(spawn, tmp_path, udp_port):
    tlog = tmp_path / "flood.tlog"
    listen = udp_port()
    vp, c = spawn("--tlog", str(tlog), "--listen", f"udp:127.0.0.1:{listen}", "--json")
    c.drain()
    flood = subprocess.Popen([sys.executable, "-c", _FLOODER, "127.0.0.1", str(listen), "4"],
                             stdout=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        att = c.collect(4.0, types=("ATTITUDE",))
        wall = time.monotonic() - t0
        sent = int(flood.communicate(timeout=30)[0].strip() or 0)
    finally:
        if flood.poll() is None:
            flood.kill()
            flood.wait(5)
    rate = sent / 4.0
    assert rate > 10_000, f"flooder only managed {rate:.0f} packets/s"
    t = np.array(sorted({m.time_boot_ms for m in att}))
    # the stream kept going while flooded (lenient: a busy machine may slow everything down)
    assert t.size > 0 and t[-1] - t[0] >= 1000, (t[-1] - t[0], wall)
    # and every frame went out (the client may lose some datagrams under load, the log may not)
    att2 = c.wait_n("ATTITUDE", 60, timeout=30.0)
    t2 = np.array(sorted({m.time_boot_ms for m in att2}))
    assert t2.size >= 50 and np.all(np.diff(t2) == 20)
    # RC_CHANNELS unchanged: the flooder's overrides were for system 7
    rc = c.wait("RC_CHANNELS", 2)
    assert rc.chan1_raw == 1500
    vp.stop()
    summary = vp.summary()["counters"]
    print(f"flood: {rate:.0f} packets/s for 4 s; vehicle counters {summary}")
    assert summary["other_target"] > 1000
    log = read_tlog(tlog)
    tl = log["ATTITUDE"]["time_boot_ms"]
    assert np.all(np.diff(tl) == 20) and tl[0] == 0

