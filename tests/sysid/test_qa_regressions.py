"""Regressions for the QA review of the identification layer: axes that did not move, unwritable
output directories, gray-box intervals on short records, non-tlog files, and a discrepancy
"finding" whose fitted parameter is zero within its uncertainty."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from heli_sitl import cli
from sitl.params import load_params
from sysid import discrepancy as D
from sysid import identify
from sysid.graybox import GrayBoxFit

I_XX = "body.I_xx_kg_m2"


def _heli(monkeypatch):
    if "sysid.discrepancy.cli" not in cli.COMMAND_MODULES:
        monkeypatch.setattr(cli, "COMMAND_MODULES", cli.COMMAND_MODULES + ("sysid.discrepancy.cli",))
    return cli.main


def _run(capsys, *argv, main=cli.main):
    rc = main([*map(str, argv)])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.fixture(scope="module")
def sim_logs(tmp_path_factory):
    """Logs made by ``heli-sitl simulate`` as the QA made them (a few seconds each)."""
    root = tmp_path_factory.mktemp("qa_logs")
    logs = {}
    for name, argv in {
        "yaw_stand": ("--stand", "yaw", "--maneuver", "multisine:yaw", "--pilot", "hover"),
        "roll_3211": ("--stand", "roll", "--maneuver", "3211:roll", "--pilot", "hover"),
        "free_yaw": ("--maneuver", "multisine:yaw", "--pilot", "hover"),
    }.items():
        rc = cli.main(["simulate", *argv, "--tlog", str(root / f"{name}.tlog")])
        assert rc == 0
        logs[name] = root / f"{name}.tlog"
    return logs


# ---------------------------------------------------------------------------
# 1. axes whose output did not move; the frequency-check warning
# ---------------------------------------------------------------------------

def test_explicit_axis_that_did_not_move_is_an_error(sim_logs, capsys):
    # heave is locked on the yaw stand: the collective moves (the hover pilot), the height does not
    rc, out, err = _run(capsys, "identify", sim_logs["yaw_stand"], "--axis", "heave")
    assert rc == 2, out
    assert "did not move" in err and "LOCAL_POSITION_NED.z" in err and "Traceback" not in err


def test_auto_skips_the_locked_axis_and_names_the_closed_loop(sim_logs, capsys):
    rc, out, err = _run(capsys, "identify", sim_logs["yaw_stand"], "--json")
    assert rc == 0, err
    axes = json.loads(out)["axes"]
    assert list(axes) == ["yaw"]
    r = axes["yaw"]
    assert r["output_excitation"] >= identify.MOVED_RATIO_MIN
    fc = r["frequency_check"]
    # the hover pilot flies on the tracker: its stick answers the tracker noise, so the input-to-output
    # spectral estimate is biased by the feedback (this check used to warn "disagree by 65-77 dB" while
    # the time-domain RMS equalled the noise); it must say the check does not apply, and why
    assert r["feedback_test"]["closed_loop"]
    assert fc["applies"] is False and "closed-loop" in fc["reason"]
    assert not any("disagree by" in w for w in r["warnings"])
    rc, out, _ = _run(capsys, "identify", sim_logs["yaw_stand"])
    assert rc == 0 and "frequency check: does not apply: closed-loop data" in out and "== heave ==" not in out


def test_a_well_identified_stand_axis_has_no_warnings(stand_log, capsys):
    path, _ = stand_log("cli_roll", "roll", {}, duration_s=40.0, seed=2)
    rc, out, err = _run(capsys, "identify", path, "--json")
    assert rc == 0, err
    axes = json.loads(out)["axes"]
    assert list(axes) == ["roll"]  # heave (collective moved by the pilot, roll stand) is not fitted
    assert axes["roll"]["warnings"] == []
    assert "warning" not in axes["roll"]["frequency_check"]


def test_output_excitation_separates_noise_from_motion():
    rng = np.random.default_rng(0)
    n = 3000
    t = np.arange(n) * identify.DT_S
    noise = identify.AxisRecord("roll", t, np.sin(t), rng.normal(0, 0.035, n), {})
    moved = identify.AxisRecord("roll", t, np.sin(t), 0.1 * np.sin(2 * math.pi * 0.4 * t) + rng.normal(0, 0.035, n), {})
    assert identify.output_excitation(noise) < identify.MOVED_RATIO_MIN
    assert identify.output_excitation(moved) > 10 * identify.MOVED_RATIO_MIN


# ---------------------------------------------------------------------------
# 2. output directories checked before the analysis
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("bad", ["/proc/nope", "file"])
def test_identify_plot_dir_is_checked_first(sim_logs, capsys, monkeypatch, tmp_path, bad):
    def boom(*a, **k):
        raise AssertionError("the analysis ran before the --plot directory was checked")

    monkeypatch.setattr(identify, "identify_log", boom)
    if bad == "file":
        bad = tmp_path / "a_file"
        bad.write_text("x")
    rc, _, err = _run(capsys, "identify", sim_logs["yaw_stand"], "--axis", "yaw", "--plot", bad)
    assert rc == 2
    assert "--plot" in err and "internal error" not in err and "Traceback" not in err


def test_discrepancy_out_dir_is_checked_first(sim_logs, capsys, monkeypatch):
    main = _heli(monkeypatch)

    def boom(*a, **k):
        raise AssertionError("the analysis ran before the --out directory was checked")

    monkeypatch.setattr(D, "run", boom)
    rc, _, err = _run(capsys, "discrepancy", sim_logs["free_yaw"], "--out", "/proc/x", main=main)
    assert rc == 2
    assert "/proc/x" in err and "internal error" not in err


# ---------------------------------------------------------------------------
# 3. gray-box: positive intervals, weak-excitation warning
# ---------------------------------------------------------------------------

def test_graybox_short_record_interval_stays_positive_and_warns(sim_logs, capsys):
    p = load_params()
    g = GrayBoxFit(names=(I_XX,), params=p, stand="roll").fit(sim_logs["roll_3211"])
    lo, hi = g.ci95_[I_XX]
    assert 0 < lo < g.values_[I_XX] < hi
    assert g.n_segments_ < GrayBoxFit.MIN_SEGMENTS
    assert any("short record" in w for w in g.warnings_)
    rc, out, err = _run(capsys, "identify", sim_logs["roll_3211"], "--graybox", I_XX, "--stand", "roll", "--json")
    assert rc == 0, err
    doc = json.loads(out)["graybox"]
    assert doc["ci95"][I_XX][0] > 0 and doc["warnings"]


def test_graybox_long_record_has_no_warning(stand_log):
    path, truth = stand_log("qa_roll_long", "roll", {}, duration_s=45.0, seed=3)
    g = GrayBoxFit(names=(I_XX,), params=truth, stand="roll", window_s=(0.6, 46)).fit(path)
    lo, hi = g.ci95_[I_XX]
    assert lo < truth[I_XX] < hi
    assert g.warnings_ == []


# ---------------------------------------------------------------------------
# 5. not a tlog
# ---------------------------------------------------------------------------

def test_random_bytes_are_not_a_tlog(capsys, tmp_path, monkeypatch):
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(np.random.default_rng(1).bytes(5000))
    rc, _, err = _run(capsys, "identify", junk)
    assert rc == 2 and "not a MAVLink tlog" in err
    rc, _, err = _run(capsys, "discrepancy", junk, "--out", tmp_path / "o", main=_heli(monkeypatch))
    assert rc == 2 and "not a MAVLink tlog" in err
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    rc, _, err = _run(capsys, "identify", empty)
    assert rc == 2 and "empty" in err


# ---------------------------------------------------------------------------
# 4. discrepancy: an effect fitted to zero is not named
# ---------------------------------------------------------------------------

def test_parameters_null_rule():
    assert D.parameters_null([-5.4e-05], [1.2e-04])
    assert not D.parameters_null([0.31], [0.039])
    assert not D.parameters_null([0.31, 1e-6], [0.039, 1e-3])  # one parameter clearly non-zero
    assert not D.parameters_null([], [])  # choice-only candidates are judged by the held-out test alone
    assert not D.parameters_null([1e-6], [np.inf])


@pytest.mark.extended
def test_tail_gyro_off_names_the_gyro_and_not_a_zero_hinge_offset(sim_logs, tmp_path, capsys, monkeypatch):
    """QA case: truth = the shipped model, the model handed over has the tail gyro off. The gyro is
    named; the hinge offset (fitted l_r_m = -5.4e-05 +- 1.2e-04 m before the fix) must not be."""
    model = tmp_path / "nogyro.toml"
    load_params().with_values({"effects.tail_gyro.enabled": False}).to_toml(model)
    rc, out, err = _run(capsys, "discrepancy", sim_logs["free_yaw"], "--params", model, "--out", tmp_path / "o",
                        "--json", main=_heli(monkeypatch))
    assert rc == 0, err
    named = json.loads(out)["named_effects"]
    assert [e["name"] for e in named] == ["tail_gyro"]
    # the gain refitted on longer horizons, 2 s on this short log (too few training horizons of 3 and 4 s)
    # (issue 13: 0.310 +- 0.039 on the 1 s horizons, 2.3 sigma low: the heading hold feeds the logged noise
    # into the tail stick, and the fitted initial states turn that into a bias); the truth is the shipped 0.4
    key = "effects.tail_gyro.K_g_Nms_per_rad"
    k_g, std = named[0]["parameters"][key], named[0]["uncertainty"][key]
    assert named[0]["fit_horizon_s"] == 2.0 and named[0]["horizon_s"] == 1.0
    assert abs(k_g - 0.4) <= 2 * std, (k_g, std)
