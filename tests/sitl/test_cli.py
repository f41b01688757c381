"""The flight-model subcommands, through the real console script."""

import json
import subprocess
import sys

from sitl.params import EFFECTS


def run(*args, check=True):
    return subprocess.run([sys.executable, "-m", "heli_sitl.cli", *args], capture_output=True, text=True,
                          timeout=120, check=check)


def test_effects_lists_every_effect_with_a_description():
    out = run("effects").stdout
    for name in EFFECTS:
        assert name in out
    rows = json.loads(run("effects", "--json").stdout)
    assert [r["name"] for r in rows] == list(EFFECTS)
    assert all(r["description"] for r in rows)


def test_linearize_json_schema():
    r = json.loads(run("linearize", "--json").stdout)
    assert set(r) == {"trim", "roll", "pitch", "yaw", "heave"}
    for axis in ("roll", "pitch", "yaw", "heave"):
        tf = r[axis]
        for key in ("num", "den", "poles", "gain", "input", "output", "input_unit", "output_unit"):
            assert key in tf, (axis, key)
        assert tf["den"][0] == 1.0
    assert r["yaw"]["input"] == "M_dpsi"
    assert 4.0 < r["trim"]["delta_o_deg"] < 6.0


def test_bad_parameter_file_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[body]\nmass_kg = { value = 'heavy', source = 'x' }\n")
    r = run("linearize", "--params", str(bad), check=False)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert str(bad) in r.stderr


def test_bench_reports_realtime_factors():
    r = json.loads(run("bench", "--json", "--quick", "--only", "averaged", "blade").stdout)
    assert r["averaged"]["realtime_factor"] > 1 and r["blade"]["realtime_factor"] > 1
