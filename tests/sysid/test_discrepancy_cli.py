"""``heli-sitl discrepancy`` end to end: tlog in, named effect, parameter file, JSON, PNG, HTML out."""

from __future__ import annotations

import hashlib
import json

import pytest
from discrepancy_schema import check as check_schema

from experiments.discrepancy_flights import fly_tlog
from heli_sitl import cli
from sitl.params import load_params
from sysid.discrepancy import cli as discrepancy_cli
from sysid.discrepancy.data import from_log

TRUE_STRENGTH = 1.25


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def hidden_ground_effect(tmp_path_factory):
    root = tmp_path_factory.mktemp("discrepancy_cli")
    p = load_params()
    truth = p.with_values({"effects.ground_effect.strength": TRUE_STRENGTH})
    log = root / "flight.tlog"
    fly_tlog(log, truth, duration_s=30.0, seed=11)
    model = root / "model.toml"
    p.with_values({"effects.ground_effect.enabled": False}).to_toml(model)
    return log, model


@pytest.fixture
def heli(monkeypatch):
    """The console script with this package's subcommand registered (the lead adds it to COMMAND_MODULES)."""
    if "sysid.discrepancy.cli" not in cli.COMMAND_MODULES:
        monkeypatch.setattr(cli, "COMMAND_MODULES", cli.COMMAND_MODULES + ("sysid.discrepancy.cli",))
    return cli.main


def test_tlog_adapter_reads_the_headless_log(hidden_ground_effect):
    log, model = hidden_ground_effect
    d = from_log(log, load_params(model))
    assert d.n == 1500 or d.n == 1501
    assert d.armed.sum() > 1400
    assert d.sticks[:, 2].max() > 0.3


def test_cli_names_ground_effect_and_writes_everything(hidden_ground_effect, tmp_path, heli, capsys):
    log, model = hidden_ground_effect
    before = (_sha(log), _sha(model))
    out = tmp_path / "out"
    rc = heli(["discrepancy", str(log), "--params", str(model), "--out", str(out), "--max-effects", "2", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert check_schema(doc) == []   # keys and types as docs/discrepancy.md documents them
    assert json.loads((out / "discrepancy.json").read_text()) == doc
    assert set(doc) >= {"named_effects", "unexplained", "params_out"}
    first = doc["named_effects"][0]
    assert first["name"] == "ground_effect"
    assert first["parameters"]["effects.ground_effect.strength"] == pytest.approx(TRUE_STRENGTH, rel=0.15)
    assert set(first["channels"]) == {"roll", "pitch", "yaw", "heave", "x", "y"}
    heave = first["channels"]["heave"]
    for key in ("rms", "fit_pct", "whiteness_p", "excess_rms"):
        assert key in heave["before"] and key in heave["after"]
    assert heave["after"]["excess_rms"] <= 0.5 * heave["before"]["excess_rms"]
    updated = load_params(doc["params_out"])
    assert updated.effect_enabled("ground_effect")
    strength = "effects.ground_effect.strength"
    assert updated[strength] == pytest.approx(first["parameters"][strength])
    for name in ("report.html", "table.txt", "discrepancy.json", "bands.png"):
        assert (out / name).stat().st_size > 0
    assert list(out.glob("residual_1_ground_effect.png"))
    assert "ground effect" in (out / "report.html").read_text()
    assert (_sha(log), _sha(model)) == before  # inputs never modified


@pytest.mark.parametrize("case", ["missing", "garbage", "directory", "bad_params", "overwrite"])
def test_bad_input_is_a_clear_error_not_a_traceback(case, hidden_ground_effect, tmp_path, heli, capsys):
    log, model = hidden_ground_effect
    args = ["discrepancy", str(log), "--out", str(tmp_path / "o")]
    if case == "missing":
        args[1] = str(tmp_path / "nope.tlog")
    elif case == "garbage":
        g = tmp_path / "garbage.tlog"
        g.write_bytes(b"\x00\x01not a tlog" * 100)
        args[1] = str(g)
    elif case == "directory":
        args[1] = str(tmp_path)
    elif case == "bad_params":
        bad = tmp_path / "bad.toml"
        bad.write_text("[body]\nmass_kg = { value = -1, source = 'x' }\n")
        args += ["--params", str(bad)]
    elif case == "overwrite":
        # an output directory holding the parameter file: the input must not be overwritten
        d = tmp_path / "o"
        d.mkdir()
        target = d / "params_updated.toml"
        target.write_text(model.read_text())
        args += ["--params", str(target)]
        before = _sha(target)
    rc = heli(args)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.startswith("heli-sitl discrepancy: error:")
    if case == "overwrite":
        assert _sha(target) == before


def test_register_adds_the_subcommand():
    import argparse

    ap = argparse.ArgumentParser()
    discrepancy_cli.register(ap.add_subparsers())
    a = ap.parse_args(["discrepancy", "x.tlog", "--max-effects", "1", "--json"])
    assert a.max_effects == 1 and a.json and a.params is None


def test_the_schema_check_finds_a_missing_key_a_wrong_type_and_an_extra_key():
    """The documented schema (docs/discrepancy.md) is read from the doc, and the check can fail."""
    from discrepancy_schema import load_schema

    check = check_schema
    schema = load_schema()
    documented = set(schema["document"]["children"])
    assert {"named_effects", "ranking", "localisation", "base_model", "excitation"} <= documented
    loc = {"channels": {"roll": {"rms": 1.0, "noise_rms": 0.5, "excess_rms": 0.1, "mse_adj": 1.0, "fit_pct": 90.0,
                                 "whiteness_p": 0.3, "white": True}},
           "windows": {"roll": [{"t_start_s": 0.0, "t_end_s": 1.0, "excess_rms": 0.1}]},
           "bands": {"roll": {"0-1 Hz": 1.0}},
           "input_correlation": {"roll": {"yaw": {"max_abs_correlation": 0.1, "lag_frames": 2, "independent": True}}},
           "flagged": [], "horizons": 4, "horizon_s": 1.0}
    good = {"named_effects": [], "unexplained": [], "params_out": None, "verdict": "no significant discrepancy",
            "ranking": [], "localisation": loc, "final_localisation": loc, "base_model": None, "attitude_only": False,
            "excitation": None, "lookalikes": [], "turbulence": None}
    assert check(good, schema) == []
    bad = {**good, "verdict": 3, "extra": 1, "final_localisation": {**loc, "horizons": 4.5}}
    del bad["ranking"]
    assert sorted(check(bad, schema)) == sorted([
        "discrepancy.json: key 'ranking' missing", "discrepancy.json: key 'extra' not in the schema",
        "discrepancy.json.verdict: int, the schema says str",
        "discrepancy.json.final_localisation.horizons: float, the schema says int"])
