"""Regenerate the stored list of the parameter names a real ``arducopter-heli`` reports.

``mavlink_bridge/data/ardupilot_params_<commit>.txt`` is what the tests check every name of
``heli-sitl ardupilot params`` against (ArduPilot silently ignores an unknown name in a defaults
file). This script runs an already built binary; it does not build ArduPilot.

It starts heli-sitl's JSON physics (``heli-sitl run --ardupilot-json``) and the binary with wiped
parameters and the stock ``copter-heli.parm`` followed by the generated file
(``--model JSON:127.0.0.1 -w --defaults copter-heli.parm,generated.parm``) in a temporary directory,
on a free SITL instance (loopback ports only), fetches every parameter over MAVLink
(PARAM_REQUEST_LIST, then PARAM_REQUEST_READ for any index missed), reboots ArduPilot (groups that
depend on FRAME_CLASS and other enable parameters appear after a reboot) and fetches again. It does
so twice: with the shipped model's file (H3-120) and with the file of a generic H3 linkage
(``H_SW_TYPE 0``, whose ``H_SW_H3_*`` parameters ArduPilot hides behind ``H_SW_H3_ENABLE`` otherwise).
Each file's values are read back (a value ArduPilot did not take is printed and the exit status is 1),
and the sorted union of the names is written. ArduPilot is stopped before the physics (once the physics
stops answering, ArduPilot ignores SIGTERM; SIGKILL is the fallback).

Usage::

    python scripts/ardupilot_param_names.py /path/to/ardupilot/build/sitl/bin/arducopter-heli \\
        [--commit 90700977c553] [--out mavlink_bridge/data/ardupilot_params_90700977c553.txt]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

# scripts/ on sys.path would shadow packages that numba probes (see detection_power.py)
sys.path[:] = [d for d in sys.path if os.path.abspath(d or ".") != os.path.dirname(os.path.abspath(__file__))]

from mavlink_bridge.ardupilot_json import Linkage  # noqa: E402
from mavlink_bridge.ardupilot_params import ARDUPILOT_COMMIT, parameter_file, tradheli_parameters  # noqa: E402
from mavlink_bridge.bench import check_ardupilot_binary, free_ardupilot_instance, stop_ardupilot, stop_process  # noqa: E402
from sitl.errors import HeliSitlError  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def fetch_all(mav, timeout_s: float = 60.0) -> dict:
    """Every parameter over MAVLink, ``{name: value}``: the list, then each missed index read one by one."""
    mav.mav.param_request_list_send(mav.target_system, mav.target_component)
    names: dict[int, tuple] = {}
    count = None
    quiet_until = time.monotonic() + timeout_s
    while time.monotonic() < quiet_until:
        m = mav.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
        if m is None:
            if count is not None:
                break                          # the list has ended; read the missing ones below
            continue
        count = m.param_count
        names[m.param_index] = (m.param_id, m.param_value)
        if len(names) >= count:
            break
        quiet_until = time.monotonic() + 10.0
    if count is None:
        raise RuntimeError("ArduPilot sent no PARAM_VALUE")
    for _attempt in range(5):
        missing = [i for i in range(count) if i not in names]
        if not missing:
            break
        for i in missing:
            mav.mav.param_request_read_send(mav.target_system, mav.target_component, b"", i)
            m = mav.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
            if m is not None and m.param_index < count:
                names[m.param_index] = (m.param_id, m.param_value)
    missing = [i for i in range(count) if i not in names]
    if missing:
        raise RuntimeError(f"{len(missing)} of {count} parameters never arrived (indices {missing[:10]} ...)")
    return dict(names.values())


def run_and_fetch(binary: str, stock: str, parm_text: str, instance: int, reboot: bool) -> tuple[dict, list]:
    """ArduPilot with ``copter-heli.parm`` and ``parm_text`` as defaults: every parameter's value (first boot,
    and after a reboot when ``reboot``), and the counts fetched."""
    from pymavlink import mavutil  # start-up time

    tcp, json_port = 5760 + 10 * instance, 9002 + 10 * instance
    with tempfile.TemporaryDirectory() as tmp:
        generated = os.path.join(tmp, "generated.parm")
        with open(generated, "w") as f:
            f.write(parm_text)
        ready = os.path.join(tmp, "ready")
        physics = subprocess.Popen([sys.executable, "-m", "heli_sitl.cli", "run", "--ardupilot-json",
                                    f"127.0.0.1:{json_port}", "--quiet", "--ready-file", ready],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        ardupilot = mav = None
        values: dict = {}
        counts = []
        try:
            end = time.monotonic() + 120
            while not os.path.exists(ready) and time.monotonic() < end and physics.poll() is None:
                time.sleep(0.1)
            if not os.path.exists(ready):
                raise RuntimeError("the physics did not start")
            log = open(os.path.join(tmp, "ardupilot.log"), "w")
            ardupilot = subprocess.Popen([binary, "--model", "JSON:127.0.0.1", "--speedup", "1", "-w",
                                          "--defaults", f"{stock},{generated}", "-I", str(instance)],
                                         cwd=tmp, stdout=log, stderr=subprocess.STDOUT)
            log.close()
            for boot in range(2 if reboot else 1):
                mav = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp}", retries=60)
                if mav.wait_heartbeat(timeout=60) is None:
                    raise RuntimeError("no heartbeat from ArduPilot")
                got = fetch_all(mav)
                values.update(got)
                counts.append(len(got))
                if boot == 0 and reboot:
                    mav.mav.command_long_send(mav.target_system, mav.target_component,
                                              mavutil.mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0)
                    ack = mav.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
                    if ack is None or ack.result != 0:
                        raise RuntimeError(f"ArduPilot did not accept the reboot ({ack})")
                    mav.close()
                    mav = None
                    time.sleep(3.0)
        except Exception:
            with open(os.path.join(tmp, "ardupilot.log")) as f:
                print("ArduPilot's last lines:\n" + "".join(f.readlines()[-15:]), file=sys.stderr)
            raise
        finally:
            if mav is not None:
                mav.close()
            if ardupilot is not None:            # ArduPilot first
                stop_ardupilot(ardupilot)
            stop_process(physics)
    return values, counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("binary", help="arducopter-heli (in TREE/build/sitl/bin/)")
    ap.add_argument("--commit", default=ARDUPILOT_COMMIT, help="the ArduPilot commit the binary was built from")
    ap.add_argument("--out", help="the list (default: mavlink_bridge/data/ardupilot_params_COMMIT.txt)")
    args = ap.parse_args(argv)
    try:
        binary, stock = check_ardupilot_binary(args.binary)
        instance = free_ardupilot_instance()
    except HeliSitlError as exc:
        print(f"ardupilot_param_names: error: {exc}", file=sys.stderr)
        return 2
    out = args.out or os.path.join(REPO, "mavlink_bridge", "data", f"ardupilot_params_{args.commit}.txt")
    names: set = set()
    mismatches = []
    # the shipped model's file (H3-120), then a generic H3 (H_SW_TYPE 0: its H_SW_H3_* parameters are hidden
    # behind H_SW_H3_ENABLE otherwise); each file's values are read back: ArduPilot took every line
    for label, linkage in (("H3-120", Linkage()), ("generic H3", Linkage(servo_azimuth_deg=(-45.0, 45.0, 180.0),
                                                                         phase_deg=7.0))):
        wanted = tradheli_parameters(linkage=linkage).values
        values, counts = run_and_fetch(binary, stock, parameter_file(linkage=linkage), instance, reboot=True)
        names |= set(values)
        for name, value in wanted.items():
            if name not in values or abs(values[name] - float(value)) > 1e-4 * max(1.0, abs(float(value))):
                mismatches.append(f"{label}: {name} {value} read back as {values.get(name)}")
        print(f"{label}: {counts} parameters (first boot, after the reboot); {len(wanted)} set by the file",
              file=sys.stderr)
    for m in mismatches:
        print(f"not taken: {m}", file=sys.stderr)
    names = sorted(names)
    with open(out, "w") as f:
        f.write(f"# the parameter names arducopter-heli reports at ArduPilot {args.commit}: {len(names)} names,\n"
                "# fetched over MAVLink (first boot and after a reboot) with copter-heli.parm and the file of\n"
                "# heli-sitl ardupilot params loaded, for an H3-120 and a generic H3 swashplate (H_SW_H3_*);\n"
                "# regenerate with scripts/ardupilot_param_names.py BINARY\n")
        f.write("\n".join(names) + "\n")
    print(f"wrote {len(names)} names to {out}", file=sys.stderr)
    return 1 if mismatches else 0


if __name__ == "__main__":
    sys.exit(main())
