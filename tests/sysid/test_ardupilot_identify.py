"""ArduPilot's own SYSTEMID logs identify the parameter file back (issue: real ArduPilot flies the flybar
helicopter). Real arducopter-heli flies its System Identification mode over this physics (closed loop:
its rate loops run while the chirp is injected at the mixer); identify reads the mixer commands that
reached the swashplate (RATE, flightlog.actuators) and the chirp's window (SIDD), and must recover the
inertias of the file the physics flew within 10 %.

Marked ``ardupilot``: runs when HELI_SITL_ARDUPILOT points to an arducopter-heli binary (docs/ardupilot.md),
skipped otherwise (CI has none). Each flight takes about 40 s of wall time at speedup 10.
"""

from __future__ import annotations

import os

import pytest

from scenarios.ardupilot import free_instance
from scenarios.ardupilot_sysid import sysid_flight
from sitl.params import load_params
from sysid.identify import identify_log

BINARY = os.environ.get("HELI_SITL_ARDUPILOT")
TRUTH = {"roll": ["body.I_xx_kg_m2"], "pitch": ["body.I_yy_kg_m2"],
         "yaw": ["body.I_zz_kg_m2", "effects.tail_gyro.K_g_Nms_per_rad"]}


@pytest.mark.ardupilot
@pytest.mark.timeout(1200)
@pytest.mark.skipif(not BINARY, reason="no ArduPilot SITL binary: set HELI_SITL_ARDUPILOT to arducopter-heli "
                                       "(docs/ardupilot.md says how to build it)")
@pytest.mark.parametrize("axis", list(TRUTH))
def test_systemid_log_gives_the_parameter_file_back(tmp_path, axis):
    flight = sysid_flight(BINARY, axis, tmp_path, speedup=10, instance=free_instance())
    assert flight["passed"], flight
    log = flight["kept"]["logs"][0]
    res = identify_log(log, axis=axis)
    assert res.window["s"][1] - res.window["s"][0] > 30          # the chirp, found in SIDD
    ax = res.axes[axis]
    assert ax.record["data"]["input"]["stream"].startswith("RATE.")  # the mixer commands, not the sticks
    truth = load_params()
    for name in TRUTH[axis]:
        est = ax.parameters[name]
        assert est.estimated, (name, est)
        assert abs(est.value / truth[name] - 1) < 0.10, (name, est.value, truth[name])


@pytest.mark.ardupilot
@pytest.mark.timeout(1200)
@pytest.mark.skipif(not BINARY, reason="no ArduPilot SITL binary: set HELI_SITL_ARDUPILOT to arducopter-heli "
                                       "(docs/ardupilot.md says how to build it)")
def test_hidden_tail_gyro_is_named_on_ardupilots_log(tmp_path):
    """The hidden-effect loop with real firmware: the physics flies the file (tail gyro on), ArduPilot flies
    its yaw SYSTEMID chirp; against a model with the gyro off the workflow names tail_gyro at the file's
    K_g, and against the file itself it names nothing (the negative control)."""
    import json
    from importlib import resources

    from heli_sitl.cli import main
    from sitl.params import DEFAULT_FILE

    flight = sysid_flight(BINARY, "yaw", tmp_path / "fly", speedup=10, instance=free_instance())
    assert flight["passed"], flight
    log = str(flight["kept"]["logs"][0])
    src = resources.files("sitl").joinpath("data", DEFAULT_FILE).read_text()
    i = src.index("[effects.tail_gyro]")
    j = src.index("value = true", i)
    (tmp_path / "no_gyro.toml").write_text(src[:j] + "value = false" + src[j + len("value = true"):])
    assert main(["discrepancy", log, "--params", str(tmp_path / "no_gyro.toml"), "--out", str(tmp_path / "d1"),
                 "--json"]) == 0
    named = json.loads((tmp_path / "d1" / "discrepancy.json").read_text())["named_effects"]
    assert [e["name"] for e in named][:1] == ["tail_gyro"], named
    k_g = named[0]["parameters"]["effects.tail_gyro.K_g_Nms_per_rad"]
    assert abs(k_g / 0.4 - 1) < 0.10, k_g
    assert main(["discrepancy", log, "--out", str(tmp_path / "d0"), "--json"]) == 0
    assert json.loads((tmp_path / "d0" / "discrepancy.json").read_text())["named_effects"] == []
