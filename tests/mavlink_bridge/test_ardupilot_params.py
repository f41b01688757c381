"""``heli-sitl ardupilot params``: the TradHeli parameter file derived from the model.

Oracles: the stored list of the parameter names the tested ArduPilot reports (every generated name
must be one), hand calculations from the linkage and the hover trim, the paper's closed forms (eq. 30
for the cyclic's steady rate, 1 / K_g for the yaw's, K_m delta_o = M_dpsi delta_psi for the tail's
hover pitch), and the log reader's own inverse (``sitl.swashplate.linkage_from_ardupilot``) of the
swashplate parameters.
"""

from __future__ import annotations

import math
import re

import pytest

from heli_sitl.cli import main
from mavlink_bridge.ardupilot_json import Linkage
from mavlink_bridge.ardupilot_params import (
    ARDUPILOT_COMMIT,
    known_parameter_names,
    parameter_file,
    tradheli_parameters,
    unknown_names,
)
from sitl.analytic import roll_pitch_eq30
from sitl.params import load_params
from sitl.swashplate import linkage_from_ardupilot
from sitl.trim import trim_hover

GENERIC = Linkage(servo_azimuth_deg=(-45.0, 45.0, 180.0), phase_deg=7.0, servo_trim_us=(1480.0, 1515.0, 1502.0),
                  servo_reversed=(False, True, False), collective_reversed=True)


@pytest.fixture(scope="module")
def default_file():
    return tradheli_parameters()


def test_every_generated_name_is_known_to_the_tested_ardupilot(default_file):
    known = known_parameter_names()
    # the list is the heli binary's full one (FRAME_CLASS 6 groups included), not a handful
    assert len(known) > 1000 and {"H_SW_TYPE", "H_SW_H3_PHANG", "H_COL_ANG_MAX", "ATC_HOVR_ROL_TRM",
                                  "ATC_RAT_RLL_FF", "H_FLYBAR_MODE", "SERVO16_FUNCTION"} <= known
    # the names that docs/ardupilot.md once used and ArduPilot silently ignored
    assert not {"ATC_RAT_RLL_VFF", "ATC_RAT_PIT_VFF", "H_SW_PHANG"} & known
    for values in (default_file.values, tradheli_parameters(linkage=GENERIC).values):
        assert unknown_names(values) == []
    assert unknown_names(["H_SW_PHANG", "FRAME_CLASS"]) == ["H_SW_PHANG"]


def test_values_against_a_hand_calculation(default_file):
    v, k, p = default_file.values, Linkage(), load_params()
    trim = trim_hover(p).as_dict()
    # swashplate and servos: the linkage's H3-120 layout, 1000..2000 us around the 1500 us trims
    # (H3-120 has no phase angle: the H_SW_H3_* parameters are the generic H3's, hidden for type 3)
    assert v["H_SW_TYPE"] == 3 and v["H_SW_COL_DIR"] == 0 and not [n for n in v if n.startswith("H_SW_H3_")]
    assert [v[f"SERVO{c}_FUNCTION"] for c in (1, 2, 3, 4, 8)] == [33, 34, 35, 36, 31]
    assert all(v[f"SERVO{c}_MIN"] == 1000 and v[f"SERVO{c}_MAX"] == 2000 and v[f"SERVO{c}_TRIM"] == 1500
               and v[f"SERVO{c}_REVERSED"] == 0 for c in (1, 2, 3, 4))
    # collective: 0 deg at 1460 + 2 x 280 / 12 us, 12 / 280 deg/us; -2 deg and the model's 12 deg at whole us
    zero_us, per_us = 1460.0 + 2.0 * 280.0 / 12.0, 12.0 / 280.0
    assert (v["H_COL_MIN"], v["H_COL_MAX"]) == (1460, 1787)        # 1506.67 - 46.67, 1506.67 + 280.0 (1786.67)
    assert v["H_COL_ANG_MIN"] == pytest.approx(-2.0, abs=1e-9)
    assert v["H_COL_ANG_MAX"] == pytest.approx((1787 - zero_us) * per_us, abs=5e-4)          # 12.014 deg
    hover_us = zero_us + trim["delta_o_deg"] / per_us                                         # 4.880 deg: 1620.5 us
    assert v["H_COL_HOVER"] == pytest.approx((hover_us - 1460) / (1787 - 1460), abs=5e-5)     # 0.4909
    assert v["H_COL_ZERO_THRST"] == 0
    # hover roll 5.891 deg in centidegrees
    assert v["ATC_HOVR_ROL_TRM"] == round(100 * trim["roll_deg"]) == 589
    # cyclic: a mixer unit is 450 us of a servo at 90 deg to the axis, 450 x 2.4e-5 m = 10.8 mm; 6 mm full stick
    unit_m = 450 * k.cyclic_m_per_us
    assert v["H_CYC_MAX"] == round(4500 * 0.006 / unit_m) == 2500
    # feed-forward: 1 / (steady rate per unit), the steady rate per m from eq. (30): K / a
    for axis, name in (("roll", "ATC_RAT_RLL_FF"), ("pitch", "ATC_RAT_PIT_FF")):
        eq30 = roll_pitch_eq30(p, axis)
        assert v[name] == pytest.approx(1.0 / (eq30["K"] / eq30["a"] * unit_m), abs=5e-5)     # 0.5103
    # yaw: one unit is 500 us x 0.1 deg/us x 0.0474 N m/deg = 2.37 N m; the gyro's steady rate 1 / K_g per N m
    assert v["ATC_RAT_YAW_FF"] == pytest.approx(0.400 / (500 * 0.1 * 0.0474), abs=5e-5)        # 0.1688
    # revo mix: the hover tail pitch cancels the motor torque, M_dpsi delta_psi = K_m delta_o (eqs. 23-25)
    tail_deg = 0.178 * trim["delta_o_deg"] / 0.0474
    assert trim["delta_psi_deg"] == pytest.approx(tail_deg, rel=1e-9)
    zero_pct = 2.0 / (2.0 + v["H_COL_ANG_MAX"])
    assert v["H_COL2YAW"] == pytest.approx(tail_deg / 50.0 / abs(v["H_COL_HOVER"] - zero_pct) ** 1.5, abs=2e-3)
    assert v["H_TAIL_TYPE"] == 0 and v["H_FLYBAR_MODE"] == 1 and v["FRAME_CLASS"] == 6
    assert v["H_RSC_MODE"] == 2 and 1000 + 10 * v["H_RSC_SETPOINT"] > k.rsc_run_us


def test_the_file_describes_the_linkage_to_the_log_reader():
    """What ArduPilot logs of these parameters maps back to the same linkage (sitl.swashplate's inverse)."""
    for linkage in (Linkage(), GENERIC):
        v = tradheli_parameters(linkage=linkage).values
        back = linkage_from_ardupilot({name: float(value) for name, value in v.items()})
        assert back.servo_azimuth_deg == linkage.servo_azimuth_deg and back.phase_deg == linkage.phase_deg
        assert back.swash_channels == linkage.swash_channels and back.servo_reversed == linkage.servo_reversed
        assert back.servo_trim_us == linkage.servo_trim_us and back.collective_reversed == linkage.collective_reversed
        assert (back.tail_channel, back.rsc_channel) == (linkage.tail_channel, linkage.rsc_channel)
        assert back.collective_deg_per_us == pytest.approx(linkage.collective_deg_per_us, rel=2e-3)
        assert back.collective_zero_us == pytest.approx(linkage.collective_zero_us, abs=0.5)
    g = tradheli_parameters(linkage=GENERIC).values
    assert g["H_SW_TYPE"] == 0 and g["H_SW_H3_ENABLE"] == 1 and g["H_SW_H3_PHANG"] == 7
    assert [g[f"H_SW_H3_SV{i}_POS"] for i in (1, 2, 3)] == [-45, 45, 180]
    assert [g[f"SERVO{c}_REVERSED"] for c in (1, 2, 3)] == [0, 1, 0] and g["H_SW_COL_DIR"] == 1
    assert [g[f"SERVO{c}_TRIM"] for c in (1, 2, 3)] == [1480, 1515, 1502]
    # the H3-120 azimuths with a phase angle are a generic H3 for ArduPilot
    assert tradheli_parameters(linkage=Linkage(phase_deg=5.0)).values["H_SW_TYPE"] == 0


def test_a_changed_model_changes_the_file(tmp_path, default_file):
    base = default_file.values
    heavier = tradheli_parameters(load_params().with_values({"body.mass_kg": 1.6})).values
    assert heavier["H_COL_HOVER"] > base["H_COL_HOVER"] and heavier["H_COL2YAW"] != base["H_COL2YAW"]
    gyro = tradheli_parameters(load_params().with_values({"effects.tail_gyro.K_g_Nms_per_rad": 0.5})).values
    assert gyro["ATC_RAT_YAW_FF"] == pytest.approx(0.5 / 2.37, abs=5e-5)
    no_gyro = tradheli_parameters(load_params().with_values({"effects.tail_gyro.enabled": False})).values
    assert no_gyro["ATC_RAT_YAW_FF"] == 0                # an integrating yaw has no steady rate
    # the hover trim through a TOML file and the console script: a longer tail arm needs less tail
    # thrust, so less roll (the thrust tilts to balance it)
    toml = tmp_path / "long_tail.toml"
    toml.write_text(re.sub(r"arm_L_T_m = \{ value = 0\.635", "arm_L_T_m = { value = 0.8",
                           (load_params().to_toml())))
    out = tmp_path / "long_tail.parm"
    assert main(["ardupilot", "params", "--params", str(toml), "--out", str(out)]) == 0
    text = out.read_text()
    assert "long_tail.toml" in text.splitlines()[0]
    values = dict(line.split() for line in text.splitlines() if line and not line.startswith("#"))
    trim = trim_hover(load_params(toml)).as_dict()
    assert int(values["ATC_HOVR_ROL_TRM"]) == round(100 * trim["roll_deg"]) < base["ATC_HOVR_ROL_TRM"]
    assert unknown_names(values) == []


def test_the_command_writes_the_file_and_refuses_bad_input(tmp_path, capsys, default_file):
    assert main(["ardupilot", "params"]) == 0
    assert capsys.readouterr().out == parameter_file() == default_file.text()
    assert ARDUPILOT_COMMIT in default_file.text().splitlines()[0]
    for argv, word in ((["ardupilot", "params", "--params", str(tmp_path / "missing.toml")], "missing.toml"),
                       (["ardupilot", "params", "--out", str(tmp_path / "no" / "dir.parm")], "dir.parm"),
                       (["ardupilot"], "subcommand")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert word in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_every_line_is_a_name_and_a_number(default_file):
    """ArduPilot's defaults-file parser: NAME VALUE per line (or a # comment), names of at most 16 characters."""
    for line in default_file.text().splitlines():
        if line.startswith("#"):
            continue
        name, value = line.split()
        assert re.fullmatch(r"[A-Z][A-Z0-9_]{0,15}", name) and math.isfinite(float(value))
