"""``heli-sitl figures``: the PNGs are written, and the physical claim of each cheap figure holds.

The claims are checked on the data the figures draw, against oracles that do not come from the
figure code: eq. (30)'s closed form (Fig. 6), the first-harmonic flybar against the blade model's
eq. (17) (Fig. 9), the vibration amplitudes of the parameter file (effect_vibration) and the paper's
hover rotor speed (effect_rotor_speed).
"""

import math
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from experiments import figures as F
from heli_sitl.cli import main
from sitl.params import derived, load_params

CHEAP = ("fig6_flybar", "fig9_flybar_tilt")


def test_cli_writes_the_cheapest_two_as_valid_pngs(tmp_path):
    out = tmp_path / "figs"
    r = subprocess.run([sys.executable, "-m", "heli_sitl.cli", "figures", str(out), "--only", ",".join(CHEAP)],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    for name in CHEAP:
        path = out / f"{name}.png"
        assert name in r.stdout
        with Image.open(path) as im:
            im.verify()                      # a complete, uncorrupted PNG
        with Image.open(path) as im:
            assert im.format == "PNG"
            w, h = im.size
            assert 500 <= w <= 1200 and 300 <= h <= 900          # ~100 dpi
            extrema = im.convert("L").getextrema()
            assert extrema[0] < 100 and extrema[1] > 200          # something is drawn on a light background
        assert 5_000 < path.stat().st_size < 80_000               # small enough to commit


def test_unknown_figure_is_a_clear_message(tmp_path, capsys):
    assert main(["figures", str(tmp_path), "--only", "fig6_flybar,fig7"]) == 2
    err = capsys.readouterr().err
    assert "unknown figure fig7" in err and "fig6_flybar" in err
    assert "Traceback" not in err
    assert not list(tmp_path.iterdir())          # checked before anything is drawn


def test_help_lists_every_figure(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["figures", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in F.FIGURES:
        assert name in out


def test_fig6_without_the_flybar_the_pulse_moves_the_helicopter_further_and_slower():
    d = F.fig6_data()
    on, off = d["on"], d["off"]
    # the linearisation's claim (eq. 30): the flybar adds roll damping
    assert off["a_per_s"] < on["a_per_s"] / 2
    for case in (on, off):
        # a moment impulse J into 1 / (I s (s + a)) leaves the roll at J / (I a) (hand calculation)
        assert case["roll_rad"][-1] == pytest.approx(d["impulse_Nms"] / (case["I_kg_m2"] * case["a_per_s"]), rel=0.01)
        # the whole response is eq. (30)'s
        assert np.max(np.abs(case["roll_rad"] - case["roll_eq30_rad"])) < 1e-3 * np.max(np.abs(case["roll_rad"]))
    # larger: the final roll scales as 1 / a; slower: the rate decays with 1 / a
    assert off["roll_rad"][-1] / on["roll_rad"][-1] == pytest.approx(on["a_per_s"] / off["a_per_s"], rel=0.01)
    t = d["t_s"]
    end_pulse = t > 0.3 + 1e-9

    def time_to_a_tenth(rate):
        peak = np.max(rate)
        return t[end_pulse][np.argmax(rate[end_pulse] < 0.1 * peak)] - 0.3

    assert time_to_a_tenth(on["p_rad_s"]) == pytest.approx(math.log(10) / on["a_per_s"], abs=0.02)
    assert time_to_a_tenth(off["p_rad_s"]) == pytest.approx(math.log(10) / off["a_per_s"], abs=0.02)


def test_per_revolution_tilt_recovers_eq27():
    t = np.arange(0, 0.2, 0.001)
    xi = 124.6 * t + 0.3
    beta = 0.01 * np.cos(xi) - 0.02 * np.sin(xi) + 0.001
    spr = int(round(2 * math.pi / (124.6 * 0.001)))
    _, bc, bs = F.per_revolution_tilt(t, xi, beta, spr)
    assert np.allclose(bc, 0.01, atol=1e-12) and np.allclose(bs, -0.02, atol=1e-12)


def test_fig9_blade_tilt_follows_the_pitch_rate_with_the_flybar_lag():
    d = F.fig9_data()
    blade, fh = d["blade"], d["first_harmonic"]
    bs_fh = np.interp(blade["t_rev_s"], fh["t_s"], fh["beta_s_rad"])
    peak = np.max(np.abs(blade["beta_s_rad"]))
    # eq. (17) integrated per blade passage against the first-harmonic flybar (eq. 18 with eq. 27)
    assert np.max(np.abs(blade["beta_s_rad"] - bs_fh)) < 0.05 * peak
    # quasi-steady, on the pitch stand with alpha1 = 0: beta_s = 2 q / D (sitl.flybar); the blade model lags it
    D = derived(load_params())["flybar_damping_D_per_s"]
    q = np.interp(blade["t_rev_s"], blade["t_s"], blade["q_rad_s"])
    qs = 2 * q / D
    assert np.max(np.abs(blade["beta_s_rad"])) == pytest.approx(np.max(np.abs(qs)), rel=0.15)
    lags = np.arange(0, 12)                 # revolutions (~50 ms each)
    err = [np.sum((blade["beta_s_rad"][k:] - qs[:qs.size - k]) ** 2) for k in lags]
    lag_s = lags[int(np.argmin(err))] * 2 * math.pi / derived(load_params())["Omega_rad_s"]
    assert 0.02 < lag_s < 0.2               # the ~2/D = 80 ms flybar lag, not zero


def _amplitude_at(t, x, f_hz):
    A = np.column_stack([np.cos(2 * math.pi * f_hz * t), np.sin(2 * math.pi * f_hz * t), np.ones_like(t)])
    c = np.linalg.lstsq(A, x, rcond=None)[0]
    return math.hypot(c[0], c[1])


def test_effect_vibration_puts_the_parameter_amplitudes_at_1_and_2_per_rev():
    d = F.vibration_data(duration_s=0.5)
    p = d["parameters"]
    f1 = d["rotor_hz"]
    t = d["t_s"]
    on, off = d["on"], d["off"]
    assert _amplitude_at(t, on["accel_B_m_s2"][:, 2], 2 * f1) == pytest.approx(
        p["effects.vibration.accel_2rev_m_s2"], rel=0.05)
    assert _amplitude_at(t, on["accel_B_m_s2"][:, 0], f1) == pytest.approx(
        p["effects.vibration.accel_1rev_m_s2"], rel=0.05)
    assert _amplitude_at(t, on["omega_B_rad_s"][:, 0], f1) == pytest.approx(
        p["effects.vibration.gyro_1rev_rad_s"], rel=0.1)
    assert _amplitude_at(t, on["omega_B_rad_s"][:, 0], 2 * f1) == pytest.approx(
        p["effects.vibration.gyro_2rev_rad_s"], rel=0.15)
    assert _amplitude_at(t, off["accel_B_m_s2"][:, 2], 2 * f1) < 0.05 * p["effects.vibration.accel_2rev_m_s2"]


def test_effect_rotor_speed_hovers_at_the_papers_rotor_speed_and_droops_under_load():
    run = F.standard_manoeuvre(load_params().with_values({"effects.rotor_speed.enabled": True}), load_params())
    t = run["t_s"]
    hover = (t > 5.0) & (t < F.MANOEUVRE["roll_at_s"])
    # the governor's set speed is calibrated so that the hover droop lands on the paper's 1190 rpm
    assert np.mean(run["rotor_rpm"][hover]) == pytest.approx(1190.0, abs=1.5)
    # on the ground (collective low, no load) the rotor runs at the set speed: droop is load
    assert run["rotor_rpm"][0] == pytest.approx(1217.6, abs=0.5)
