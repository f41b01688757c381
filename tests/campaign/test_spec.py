"""Campaign specs: validation errors name the problem; the plan is fixed by the seed."""

import numpy as np
import pytest

from campaign.spec import SpecError, parse_spec, plan, run_seed

BASE = """
[campaign]
runs = 50
seed = 7
[flight]
scenario = "gust"
[dispersions]
"body.I_xx_kg_m2" = { dist = "uniform", low = 0.8, high = 1.2, relative = true }
"gust.speed_m_s" = { dist = "uniform", low = 0.0, high = 3.0 }
"""


def test_plan_is_fixed_by_the_seed_and_independent_of_other_dispersions():
    a = plan(parse_spec(BASE))
    b = plan(parse_spec(BASE))
    assert a == b
    more = parse_spec(BASE + '"body.mass_kg" = { dist = "normal", mean = 1.36, sd = 0.05 }\n')
    c = plan(more)
    for ra, rc in zip(a, c, strict=True):
        assert ra["params"]["body.I_xx_kg_m2"] == rc["params"]["body.I_xx_kg_m2"]
        assert ra["seed"] == rc["seed"] == run_seed(7, ra["run"])
    ixx = np.array([r["params"]["body.I_xx_kg_m2"] for r in a])
    assert ixx.min() >= 0.8 * 0.137 and ixx.max() <= 1.2 * 0.137
    assert len(set(r["seed"] for r in a)) == 50
    # another seed, another plan
    other = plan(parse_spec(BASE.replace("seed = 7", "seed = 8")))
    assert other[0]["params"] != a[0]["params"]


def test_distributions_draw_what_they_say():
    spec = parse_spec(BASE.replace("runs = 50", "runs = 400") + """
"body.mass_kg" = { dist = "loguniform", low = 1.0, high = 2.0 }
"effects.flybar.enabled" = { dist = "list", values = [true, false] }
""")
    rows = plan(spec)
    m = np.log([r["params"]["body.mass_kg"] for r in rows])
    assert m.min() >= 0 and m.max() <= np.log(2.0)
    assert abs(m.mean() - np.log(2.0) / 2) < 0.05   # log-uniform: uniform in log, sd 0.2/sqrt(400)
    flags = [r["params"]["effects.flybar.enabled"] for r in rows]
    assert set(flags) == {True, False} and 150 < sum(flags) < 250


@pytest.mark.parametrize("text, words", [
    ("[campaign\nruns = 2", "not valid TOML"),
    (BASE + '"body.I_q" = { dist = "uniform", low = 0, high = 1 }\n', "unknown parameter 'body.I_q'"),
    (BASE + '"body.mass_kg" = { dist = "uniform", low = 2, high = 1 }\n', "low (2) must not exceed high (1)"),
    (BASE + '"body.mass_kg" = { dist = "loguniform", low = 0, high = 1 }\n', "loguniform needs low > 0"),
    (BASE + '"body.mass_kg" = { dist = "normal", mean = 1, sd = -1 }\n', "sd must be >= 0"),
    (BASE + '"body.mass_kg" = { dist = "gamma", k = 1 }\n', "dist must be one of"),
    (BASE + '"body.mass_kg" = { dist = "uniform", low = 10, high = 100 }\n', "reaches 100"),
    (BASE.replace('scenario = "gust"', 'scenario = "loop"'), "unknown scenario 'loop'"),
    (BASE.replace("runs = 50", "runs = 0"), "campaign.runs must be a whole number >= 1"),
    (BASE + "[effects]\nflybars = true\n", "unknown effect 'flybars'"),
    (BASE + "[record]\nanalysis = \"identify\"\n", "set record.tlog = true"),
])
def test_bad_specs_are_one_line_errors(text, words):
    with pytest.raises(SpecError) as exc:
        parse_spec(text)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_cli_reports_a_bad_spec_with_exit_2(tmp_path, capsys):
    from heli_sitl.cli import main

    p = tmp_path / "bad.toml"
    p.write_text(BASE + '"body.nope" = { dist = "uniform", low = 0, high = 1 }\n')
    assert main(["campaign", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown parameter 'body.nope'" in err[0]
    assert main(["campaign", str(tmp_path / "missing.toml")]) == 2


ROLL = """
[campaign]
seed = 5
[flight]
maneuver = "3211:roll"
pilot = "none"
stand = "roll"
duration_s = 5.0
"""


@pytest.mark.parametrize("value, words", [
    ("0", "flight.amplitude must be in (0, 1]"),
    ("0.0", "flight.amplitude must be in (0, 1]"),
    ("-0.2", "flight.amplitude must be in (0, 1]"),
    ("1.01", "flight.amplitude must be in (0, 1]"),
    ("nan", "flight.amplitude must be a finite number, got nan"),
    ("inf", "flight.amplitude must be a finite number, got inf"),
    ('"0.5"', "flight.amplitude must be a finite number, got '0.5'"),
    ("true", "flight.amplitude must be a finite number, got True"),
    ("[0.5]", "flight.amplitude must be a finite number, got [0.5]"),
])
def test_bad_amplitudes_are_one_line_errors(value, words):
    with pytest.raises(SpecError) as exc:
        parse_spec(ROLL + f"amplitude = {value}\n")
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_an_amplitude_needs_a_manoeuvre():
    with pytest.raises(SpecError, match=r"flight.amplitude is a manoeuvre's peak: it needs maneuver = "):
        parse_spec(BASE.replace('scenario = "gust"', 'scenario = "gust"\namplitude = 0.5'))


def test_the_amplitude_is_the_peak_stick_of_the_flown_manoeuvre(tmp_path):
    """The spec's amplitude reaches the manoeuvre: the tlog's roll stick swings +-amplitude about trim (0 on the
    roll stand, open loop) to within a microsecond of PWM (1/500 of the half throw); no amplitude: the axis's
    default. The batch path flies the same amplitude as the vehicle path."""
    from campaign.runs import TIMING_COLUMNS, run_batch, run_one
    from flightlog import read_log
    from scenarios.maneuvers import DEFAULT_AMPLITUDE

    for text, amp in ((ROLL + "amplitude = 0.5\n[record]\ntlog = true\n", 0.5),
                      (ROLL + "[record]\ntlog = true\n", DEFAULT_AMPLITUDE["roll"])):
        spec = parse_spec(text)
        assert spec.amplitude == (None if amp == DEFAULT_AMPLITUDE["roll"] else amp)
        row = run_one(spec, plan(spec)[0], str(tmp_path))
        assert row["status"] != "error", row["error"]
        stick = read_log(row["tlog"]).get("stick_roll").values
        assert abs(stick.max() - amp) <= 1 / 500 and abs(stick.min() + amp) <= 1 / 500, (amp, stick.min(), stick.max())
    rows = {}
    for physics in ("batch", "vehicle"):
        spec = parse_spec(ROLL + f"amplitude = 0.5\nphysics = \"{physics}\"\n")
        assert spec.uses_batch_physics() == (physics == "batch")
        rows[physics] = (run_batch if physics == "batch" else run_one)(spec, plan(spec)[:1] if physics == "batch"
                                                                      else plan(spec)[0])
    batch, vehicle = rows["batch"][0], rows["vehicle"]
    skip = set(TIMING_COLUMNS) | {"spec_sha256"}
    assert {k: v for k, v in batch.items() if k not in skip} == {k: v for k, v in vehicle.items() if k not in skip}
