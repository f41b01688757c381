"""The discrepancy workflow on a foreign log (issue 9, item 5).

* A base model far from the data (another airframe) is called mis-specified and no effect is named.
* A log without position replays attitude only and still names an effect that acts on attitude.
* Attitude at 25 Hz, a 2 s gap, 3 % of packets dropped: a verdict, never a traceback; a log too short
  after cutting at its gaps is a clear DiscrepancyError (one line, exit 2 at the console).

Flights are short and the options cheap (docs/discrepancy.md, "Foreign logs", has the measured figures).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from discrepancy_schema import check as check_schema

from experiments.discrepancy_flights import fly
from flightlog.csvlog import write_csv
from flightlog.record import EULER, POSITION, STICKS, FlightRecord, Signal
from heli_sitl import cli
from sitl.params import load_params
from sysid import discrepancy as D
from sysid.discrepancy.data import DiscrepancyError, from_log

#: Cheap settings for the damaged-log runs: one horizon length, few fitted horizons.
QUICK = D.Options(long_horizon_s=0.0, max_fit_horizons=12, max_eval_horizons=12, candidate_iterations=3)


def to_record(data, *, position=True, attitude_every=1, drop=0.0, gap_s=None, seed=0) -> FlightRecord:
    """A flight as a log would hold it: sticks at 50 Hz (held), attitude (and position) at their own stamps.

    ``attitude_every``: keep every k-th attitude/position sample (2: 25 Hz); ``drop``: fraction of those
    packets lost at random; ``gap_s``: (t0, t1), no message of any kind in between.
    """
    rng = np.random.default_rng(seed)
    t = data.t_s + 100.0   # a vehicle clock that does not start at 0
    keep = np.zeros(t.size, bool)
    keep[::attitude_every] = True
    if drop:
        keep &= rng.random(t.size) >= drop
    keep_s = np.ones(t.size, bool)
    if gap_s is not None:
        inside = (data.t_s > gap_s[0]) & (data.t_s < gap_s[1])
        keep &= ~inside
        keep_s &= ~inside
    rec = FlightRecord(meta={"format": "test", "path": "<test>", "input": "test sticks"})
    for j, n in enumerate(STICKS):
        rec.add(Signal.from_samples(n, t[keep_s], data.sticks[keep_s, j], f"test.{n}", "test"))
    rec.add(Signal.from_samples("armed", t[keep_s], data.armed[keep_s].astype(float), "test.armed", "test"))
    for j, n in enumerate(EULER):
        rec.add(Signal.from_samples(n, t[keep], data.euler_rad[keep, j], f"ATTITUDE.{n}", "test"))
    if position:
        for j, n in enumerate(POSITION):
            rec.add(Signal.from_samples(n, t[keep], data.pos_I_m[keep, j], f"LOCAL_POSITION_NED.{n}", "test"))
    return rec


@pytest.fixture
def heli(monkeypatch):
    if "sysid.discrepancy.cli" not in cli.COMMAND_MODULES:
        monkeypatch.setattr(cli, "COMMAND_MODULES", cli.COMMAND_MODULES + ("sysid.discrepancy.cli",))
    return cli.main


@pytest.fixture(scope="module")
def shipped():
    return load_params()


@pytest.fixture(scope="module")
def plain_flight(shipped):
    """20 s of the shipped model flown closed loop (the damaged-log tests' raw material)."""
    return fly(shipped, duration_s=20.0, seed=31)


# ---------------------------------------------------------------------------
# 1. A base model far from the data
# ---------------------------------------------------------------------------

def test_another_airframe_is_called_misspecified_and_no_effect_is_named(shipped):
    """A rotor 20 % smaller than the file's (measured: statistic 11.2 on 2 s horizons, 2.5 on 1 s; the library
    cases stay below the threshold, docs/discrepancy.md)."""
    truth = shipped.with_values({"rotor.radius_R_m": 0.8 * shipped["rotor.radius_R_m"]})
    data = fly(truth, duration_s=20.0, seed=950)
    res = D.run(data, shipped, max_effects=1,
                options=D.Options(max_fit_horizons=12, max_eval_horizons=12, candidate_iterations=3))
    bm = res.base_model
    assert bm.misspecified, bm
    assert bm.statistic > bm.threshold == D.Options().misspec_threshold
    assert res.named == []
    v = D.verdict(res)
    assert v.startswith("the base model is mis-specified") and "no effect named" in v
    doc = json.loads(json.dumps(res.to_json()))
    assert check_schema(doc) == []
    assert doc["named_effects"] == [] and doc["base_model"]["misspecified"] is True
    assert {"statistic", "threshold", "channels"} <= set(doc["base_model"])
    assert set(doc) >= {"named_effects", "unexplained", "params_out", "verdict", "ranking", "localisation",
                        "final_localisation"}


# ---------------------------------------------------------------------------
# 2. Attitude only, through the console
# ---------------------------------------------------------------------------

def test_attitude_only_log_names_the_missing_tail_gyro(shipped, tmp_path, heli, capsys):
    """No position in the log: attitude-only replay; the hidden tail gyro (yaw) is still named."""
    truth = shipped.with_values({"effects.tail_gyro.K_g_Nms_per_rad": 0.45})
    model = tmp_path / "model.toml"
    shipped.with_values({"effects.tail_gyro.enabled": False}).to_toml(model)
    data = fly(truth, duration_s=20.0, seed=12)
    log = tmp_path / "attitude_only.csv"
    write_csv(to_record(data, position=False), log)
    d = from_log(log, shipped)
    assert not d.has_position and d.meta["attitude_only"]
    out = tmp_path / "out"
    rc = heli(["discrepancy", str(log), "--params", str(model), "--out", str(out), "--max-effects", "1", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert check_schema(doc) == []   # docs/discrepancy.md's schema, with the attitude-only keys
    assert doc["attitude_only"] is True and "attitude-only" in doc["verdict"]
    assert [e["name"] for e in doc["named_effects"]] == ["tail_gyro"], doc["verdict"]
    assert doc["named_effects"][0]["main_channel"] in ("roll", "pitch", "yaw")
    assert not set(doc["localisation"]["flagged"]) & {"x", "y", "heave"}
    assert doc["base_model"]["misspecified"] is False
    assert "attitude-only replay" in (out / "table.txt").read_text()


# ---------------------------------------------------------------------------
# 3. Other rates and gaps: a verdict, never a traceback
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["attitude_25hz", "gap_2s", "dropped_3pct"])
def test_damaged_logs_run_to_a_verdict(kind, plain_flight, shipped):
    opts = {"attitude_25hz": dict(attitude_every=2), "gap_2s": dict(gap_s=(9.0, 11.0)),
            "dropped_3pct": dict(drop=0.03, seed=4)}[kind]
    d = from_log(to_record(plain_flight, **opts), shipped)
    if kind == "attitude_25hz":
        assert abs(d.meta["attitude_rate_hz"] - 25.0) < 0.5 and 0.45 < d.sampled.mean() < 0.55
    if kind == "gap_2s":
        assert len(d.meta["segments_s"]) == 2 and 8.0 < d.t_s[-1] < 9.5
    if kind == "dropped_3pct":
        assert 0.95 < d.sampled.mean() < 0.99
    res = D.run(d, shipped, max_effects=1, options=QUICK)
    v = D.verdict(res)
    assert isinstance(v, str) and v
    # the shipped model flew this flight: the residual statistics on the sampled frames stay at the noise
    assert res.base_model.misspecified is False, (kind, res.base_model)
    json.dumps(res.to_json())


def test_log_too_short_after_cutting_is_one_line_exit_2(plain_flight, shipped, tmp_path, heli, capsys):
    rec = to_record(plain_flight, gap_s=(4.0, 7.0))
    for t0, t1 in ((10.0, 11.0), (14.0, 15.5)):   # more gaps: no stretch of 5 s is left
        keep = {n: ~((rec[n].t_s - 100.0 > t0) & (rec[n].t_s - 100.0 < t1)) for n in rec.names()}
        for n, k in keep.items():
            s = rec[n]
            rec.add(Signal.from_samples(n, s.t_s[k], s.values[k], s.source, s.stamp_source))
    with pytest.raises(DiscrepancyError, match="without a gap"):
        from_log(rec, shipped)
    log = tmp_path / "cut.csv"
    write_csv(rec, log)
    rc = heli(["discrepancy", str(log), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "without a gap" in err[0] and "Traceback" not in err[0]
