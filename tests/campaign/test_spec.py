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
    for ra, rc in zip(a, c):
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
