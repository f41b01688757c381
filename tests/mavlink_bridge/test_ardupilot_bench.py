"""``heli-sitl bench`` with a real ArduPilot: its bad input, and the bench itself when a binary is given."""

from __future__ import annotations

import os
import shutil
import socket

import pytest

from heli_sitl.cli import main
from mavlink_bridge.bench import ardupilot_json_speed, check_ardupilot_binary, free_ardupilot_instance
from sitl.errors import HeliSitlError


def _binary() -> str | None:
    path = os.environ.get("HELI_SITL_ARDUPILOT") or shutil.which("arducopter-heli")
    return path if path and os.access(path, os.X_OK) else None


def test_a_missing_or_unusable_binary_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HELI_SITL_ARDUPILOT", "")         # the command sets it from --ardupilot-binary
    plain = tmp_path / "arducopter-heli"
    plain.write_text("#!/bin/sh\n")
    tree = tmp_path / "tree" / "build" / "sitl" / "bin"
    tree.mkdir(parents=True)
    lone = tree / "arducopter-heli"
    lone.write_text("#!/bin/sh\n")
    lone.chmod(0o755)
    for path, word in ((tmp_path / "missing", "does not exist"), (plain, "not executable"),
                       (lone, "copter-heli.parm")):
        assert main(["bench", "--only", "ardupilot_json_speed", "--ardupilot-binary", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert word in err[-1] and not any("Traceback" in line for line in err)
    with pytest.raises(HeliSitlError, match="no ArduPilot binary"):
        check_ardupilot_binary(None)
    # without a binary the benchmark says so and runs nothing
    monkeypatch.delenv("HELI_SITL_ARDUPILOT")
    assert "skipped" in ardupilot_json_speed(quick=True)


def test_an_instance_whose_port_is_taken_is_not_used():
    i = 37
    taken = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        taken.bind(("127.0.0.1", 5760 + 10 * i + 2))      # one of the instance's four TCP ports
    except OSError:
        taken.close()
        pytest.skip("the port is in use already")
    try:
        with pytest.raises(HeliSitlError, match="ports in use"):
            free_ardupilot_instance(i, i)
        assert free_ardupilot_instance(i, i + 1) == i + 1
    finally:
        taken.close()
    assert free_ardupilot_instance(i, i) == i


@pytest.mark.ardupilot
@pytest.mark.skipif(_binary() is None, reason="no ArduPilot SITL binary: set HELI_SITL_ARDUPILOT to arducopter-heli "
                                              "(docs/ardupilot.md)")
def test_the_bench_flies_the_three_physics():
    r = ardupilot_json_speed(quick=True, binary=_binary())
    for physics in ("stub", "heli_sitl", "heli"):
        for speedup in (1, 10, 500):
            assert r[f"{physics}_x{speedup}_speed_x"] > 0
    # heli-sitl answered every frame, and idle on the ground most of them at rest
    for speedup in (1, 10, 500):
        assert r[f"heli_sitl_x{speedup}_physics_lost_frames"] == 0
        assert r[f"heli_sitl_x{speedup}_physics_rest_frames"] > 0
    assert r["heli_sitl_over_stub_at_x500"] > 0
