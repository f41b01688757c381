"""``heli-sitl ardupilot fly`` and ``sysid``: real ArduPilot (arducopter-heli) over the physics.

The bad-input paths that need no ArduPilot run in the default suite (each well under a second,
the early-exit one a few seconds: it starts the physics). The flights are marked ``ardupilot``
and run when HELI_SITL_ARDUPILOT points to an arducopter-heli binary (docs/ardupilot.md says
how to build one); CI has none and skips them with that reason.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from heli_sitl.cli import main
from scenarios.ardupilot import (
    LATLON_TO_M,
    PHASES,
    ArduPilotError,
    Harness,
    check_binary,
    check_ports,
    fly,
    free_instance,
    ne_to_latlon,
    ports,
)
from scenarios.ardupilot_sysid import (
    AXES,
    LOG_BITMASK,
    LOG_SETTINGS,
    chirp_settings,
    log_parameters,
    log_rates,
    sysid_flight,
)

BINARY = os.environ.get("HELI_SITL_ARDUPILOT")
NO_BINARY = ("no ArduPilot SITL binary: set HELI_SITL_ARDUPILOT to arducopter-heli (docs/ardupilot.md says how "
             "to build it)")


def needs_ardupilot(test):
    """Marked ``ardupilot``, skipped without a binary, with room for a flight in real time."""
    return pytest.mark.ardupilot(pytest.mark.timeout(1200)(pytest.mark.skipif(not BINARY, reason=NO_BINARY)(test)))


def _one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


def _fake_tree(tmp_path, program: str, name: str = "arducopter-heli", marker: bool = True) -> Path:
    """An ArduPilot-shaped tree: build/sitl/bin/NAME (a copy of ``program``) and the stock parameter file."""
    binary = tmp_path / "build" / "sitl" / "bin" / name
    binary.parent.mkdir(parents=True)
    shutil.copy2(shutil.which(program), binary)
    if marker:     # what a TradHeli build holds (SWSH log message, RSC_ parameter group); ELF allows trailing bytes
        with open(binary, "ab") as f:
            f.write(b"\0SWSH\0RSC_\0")
    stock = tmp_path / "Tools" / "autotest" / "default_params" / "copter-heli.parm"
    stock.parent.mkdir(parents=True)
    stock.write_text("FRAME_CLASS 6\n")
    return binary


def test_bad_binaries_get_one_line(tmp_path, capsys):
    fly_ = ["ardupilot", "fly", "--binary"]
    assert "no such file" in _one_line_error(capsys, fly_ + [str(tmp_path / "missing")])
    plain = tmp_path / "arducopter-heli"
    plain.write_bytes(b"\x7fELF")
    assert "not an executable file" in _one_line_error(capsys, fly_ + [str(plain)])
    assert "not an executable file" in _one_line_error(capsys, fly_ + [str(tmp_path)])
    multi = _fake_tree(tmp_path / "multi", "true", name="arducopter")
    assert "not a helicopter build" in _one_line_error(capsys, fly_ + [str(multi)])
    unmarked = _fake_tree(tmp_path / "unmarked", "true", marker=False)
    assert "not an ArduPilot helicopter build" in _one_line_error(capsys, fly_ + [str(unmarked)])
    script = tmp_path / "s" / "arducopter-heli"
    script.parent.mkdir()
    script.write_text("#!/bin/sh\necho SWSH RSC_\n")
    script.chmod(0o755)
    assert "not an ELF executable" in _one_line_error(capsys, ["ardupilot", "sysid", "--axis", "roll", "--out",
                                                               str(tmp_path / "o"), "--binary", str(script)])
    assert "not a helicopter build" in _one_line_error(capsys, fly_ + [shutil.which("true")])
    assert check_binary(_fake_tree(tmp_path / "ok", "true")).name == "arducopter-heli"


def test_no_binary_and_bad_speedup(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("HELI_SITL_ARDUPILOT", raising=False)
    assert "no ArduPilot binary" in _one_line_error(capsys, ["ardupilot", "fly"])
    binary = _fake_tree(tmp_path, "true")
    assert "--speedup" in _one_line_error(capsys, ["ardupilot", "fly", "--binary", str(binary), "--speedup", "-3"])
    with pytest.raises(SystemExit):
        main(["ardupilot", "sysid", "--axis", "sideways", "--out", str(tmp_path), "--binary", str(binary)])
    assert "invalid choice: 'sideways'" in capsys.readouterr().err


def test_missing_stock_parameter_file(tmp_path):
    binary = _fake_tree(tmp_path, "true")
    (tmp_path / "Tools" / "autotest" / "default_params" / "copter-heli.parm").unlink()
    with pytest.raises(ArduPilotError, match="copter-heli.parm not found"):
        Harness(binary)


def test_busy_port_is_named():
    # ArduPilot instance 37's MAVLink port 5760 + 370 = 6130 (SITL_cmdline.cpp: +10 per instance)
    assert ports(37)["mavlink_tcp"] == 6130 and ports(37)["physics_udp"] == 9372 and ports(0)["physics_udp"] == 9002
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", ports(37)["physics_udp"]))
    except OSError:
        pytest.skip("UDP 9372 is busy")
    try:
        with pytest.raises(ArduPilotError, match=r"port 9372 \(UDP, ArduPilot instance 37's physics udp\) is in use"):
            check_ports(37)
    finally:
        s.close()
    assert check_ports(37)["physics_udp"] == 9372


def test_ardupilot_exiting_early_shows_its_last_lines_and_leaves_no_process(tmp_path):
    """A 'binary' that is bash: it refuses ArduPilot's options and exits at once."""
    binary = _fake_tree(tmp_path, "bash")
    h = Harness(binary, instance=41, out=tmp_path / "out")
    with pytest.raises(ArduPilotError, match=r"ArduPilot exited early \(status 2\); its last lines: .*option"):
        h.__enter__()
    assert h.ardupilot.poll() is not None and h.physics.poll() is not None
    assert h.tmp is None                                  # the temporary directory is gone
    assert (tmp_path / "out" / "ardupilot.out").exists()  # the output is kept


def test_waypoint_offsets_are_ardupilots():
    """Location::offset: 1e-7 deg of latitude is LATLON_TO_M m; longitude shrinks with cos(latitude)."""
    lat, lon = -353632610, 1491652300
    n_lat, n_lon = ne_to_latlon(lat, lon, 10.0, 0.0)
    assert n_lon == lon and (n_lat - lat) * LATLON_TO_M == pytest.approx(10.0, abs=0.006)
    e_lat, e_lon = ne_to_latlon(lat, lon, 0.0, 10.0)
    assert e_lat == lat
    assert (e_lon - lon) * LATLON_TO_M * math.cos(math.radians(-35.363261)) == pytest.approx(10.0, abs=0.006)
    # ArduPilot's sphere: RADIUS_OF_EARTH 6378100 m (AP_Math/definitions.h), 2 pi R / 360 per degree
    assert LATLON_TO_M * 1e7 == pytest.approx(2 * math.pi * 6378100 / 360, rel=1e-12)


def test_sysid_axes_and_logging_bits():
    """SID_AXIS mixer values (ModeSystemId::AxisType) and LOG_BITMASK bits (ArduCopter/defines.h)."""
    assert AXES == {"roll": 10, "pitch": 11, "yaw": 12, "collective": 13}
    bits = {0: "ATTITUDE_FAST", 1: "ATTITUDE_MED", 10: "RCOUT", 12: "PID", 6: "RCIN"}
    assert all(LOG_BITMASK & (1 << b) for b in bits)
    assert LOG_BITMASK == 137215


def test_every_setting_is_a_name_the_tested_ardupilot_knows():
    """The run's settings against the stored list of 90700977c553's names; the SID_* chirp parameters are
    hidden behind SID_AXIS (AP_PARAM_FLAG_ENABLE) in a list fetched with SID_AXIS 0, and checked in the
    SYSID flight's own log instead (test_sysid_roll_chirp_is_logged_at_the_loop_rate)."""
    from mavlink_bridge.ardupilot_params import unknown_names
    from scenarios.ardupilot import RUN_SETTINGS
    from scenarios.ardupilot_sysid import LOG_SETTINGS, chirp_settings

    names = list(RUN_SETTINGS) + list(LOG_SETTINGS) + list(chirp_settings("roll")) + ["H_RSC_RUNUP_TIME", "H_COL_HOVER"]
    assert sorted(unknown_names(names)) == ["SID_F_START_HZ", "SID_F_STOP_HZ", "SID_MAGNITUDE", "SID_T_FADE_IN",
                                            "SID_T_FADE_OUT", "SID_T_REC"]


# ---------------------------------------------------------------------------------------- with ArduPilot
def _report(res) -> str:
    from scenarios.ardupilot import format_flight

    return format_flight(res)


@needs_ardupilot
@pytest.mark.parametrize("speedup", [1, 10])
def test_fly_passes_every_phase(tmp_path, speedup):
    res = fly(BINARY, speedup=speedup, out=tmp_path, instance=free_instance())
    print(_report(res))
    assert [p["name"] for p in res["phases"]] == list(PHASES), _report(res)
    assert res["passed"], _report(res)
    m = {p["name"]: p["metrics"] for p in res["phases"]}
    assert m["stabilize_drift"]["drift_max_m"] <= 10.0
    assert m["loiter_hold"]["position_hold_max_m"] <= 0.5
    assert max(m["auto_mission"]["waypoint_pass_m"]) <= 1.0
    assert res["physics"]["blowups"] == 0 and res["physics"]["bad_size"] == 0
    assert res["kept"]["logs"] and Path(res["kept"]["logs"][0]).stat().st_size > 100_000


@needs_ardupilot
def test_prearm_failure_is_named(tmp_path):
    """A battery below its arming voltage: pre-arm never passes, the error names ArduPilot's check."""
    from scenarios.ardupilot import prearm

    with Harness(BINARY, speedup=10, instance=free_instance(), settings={"BATT_ARM_VOLT": 60}) as h:
        with pytest.raises(ArduPilotError, match=r"pre-arm checks did not pass within 40 s: (Pre)?Arm: .*[Bb]att"):
            prearm(h.link, 40)
    assert h.ardupilot.poll() is not None and h.physics.poll() is not None


@needs_ardupilot
def test_sysid_roll_chirp_is_logged_at_the_loop_rate(tmp_path):
    res = sysid_flight(BINARY, "roll", tmp_path, speedup=10, instance=free_instance())
    sid = {p["name"]: p for p in res["phases"]}["systemid"]
    assert res["passed"], res
    assert sid["metrics"]["roll_excursion_max_deg"] <= 15
    rates = log_rates(res["kept"]["logs"][-1])
    assert rates["SIDD"] >= 50 and rates["RATE"] >= 50 and rates["ANG"] >= 50, rates
    assert (tmp_path / "run.parm").read_text().count("SID_AXIS 10") == 1
    # the chirp's settings took (the names hidden behind SID_AXIS in the stored list), and the logging's
    want = dict(chirp_settings("roll"), **LOG_SETTINGS)
    got = log_parameters(res["kept"]["logs"][-1], set(want))
    assert got == pytest.approx(want, rel=1e-6), got
    assert (tmp_path / "model.toml").exists() and (tmp_path / "heli_sitl.parm").exists()


def _processes_with(marker: str) -> list[int]:
    """Pids whose command line contains ``marker`` (read from /proc)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if marker in (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


@needs_ardupilot
def test_sigterm_stops_ardupilot_and_the_physics():
    """SIGTERM to ``heli-sitl ardupilot fly`` mid-flight: exit 130, ArduPilot and the physics both gone."""
    instance = free_instance(30)
    physics = f"--ardupilot-json 127.0.0.1:{9002 + 10 * instance}"
    proc = subprocess.Popen([sys.executable, "-m", "heli_sitl.cli", "ardupilot", "fly", "--binary", BINARY,
                             "--speedup", "10", "--instance", str(instance), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        end = time.monotonic() + 60
        while not _processes_with(f"-I{instance}") and time.monotonic() < end and proc.poll() is None:
            time.sleep(0.2)
        assert _processes_with(f"-I{instance}") and _processes_with(physics), "ArduPilot never started"
        time.sleep(2)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 130
        assert "interrupted" in proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert _processes_with(f"-I{instance}") == [] and _processes_with(physics) == []
