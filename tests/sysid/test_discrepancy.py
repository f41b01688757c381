"""The discrepancy workflow on simulator data with hidden effects (issue 6).

Every case is a closed-loop free flight of the simulator (virtual pilot, set-point
tour, multisine stick offsets, the paper's tracker noise, a seed per case) with the
hidden effect on at a strength drawn from a realistic range, and the model handed
to the workflow with it off. Seeds go through a process pool (2 workers).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from experiments.discrepancy_cases import EXPECTED_CHANNELS, FLIGHTS, CaseSpec, run_case
from sitl.errors import HeliSitlError
from sitl.params import kernel_vector, load_params
from sitl.simulator import Simulator
from sysid import discrepancy as D
from sysid.discrepancy.data import DiscrepancyError, FlightData
from sysid.discrepancy.kernels import simulate_horizon

#: Effects the workflow must name from a 30 s flight (see docs/discrepancy.md for the others).
IDENTIFIABLE = ("ground_effect", "tail_gyro", "motor_torque", "hinge_offset", "tail_side_force", "flybar")
SEEDS_PER_EFFECT = 5
NEGATIVE_SEEDS = 40

#: a statistical sweep flies tens of seeded flights: the suite's 300 s per test is for the default run
SWEEP_TIMEOUT_S = 1800


def _map(specs):
    with ProcessPoolExecutor(max_workers=2) as ex:
        return list(ex.map(run_case, specs))


@pytest.fixture(scope="module")
def hidden_cases():
    specs = [CaseSpec((eff,), seed=100 * i + s) for i, eff in enumerate(IDENTIFIABLE) for s in range(SEEDS_PER_EFFECT)]
    return _map(specs)


# ---------------------------------------------------------------------------
# Oracles for the pieces
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("effects", [{}, {"effects.rotor_speed.enabled": True},
                                     {"effects.servo_delay.enabled": True, "effects.servo_delay.axes": "cyclic"}])
def test_replay_reproduces_the_simulator_exactly(effects):
    """The horizon replay is the simulator's own kernel: same state, same commands -> same outputs (with the rotor
    speed a state: started in the governor's equilibrium as the simulator starts it; a cyclic-only servo lag)."""
    from sitl.trim import trim_hover

    p = load_params().with_values(effects) if effects else load_params()
    tr = trim_hover(p)
    rng = np.random.default_rng(0)
    U = np.tile(tr.commands, (120, 1))
    U[40:, 0] += 0.0005 * rng.standard_normal(80)
    U[40:, 2] += 0.2 * rng.standard_normal(80)
    sim = Simulator(p)
    sim.reset(state=tr.state)
    sim.armed = True
    ref = []
    for k in range(30, 80):
        t = sim.truth()
        ref.append(np.r_[t.pos_I_m, t.euler_rad])
        sim.set_commands(U[k])
        sim.step(0.02)
    Y, _, ok = simulate_horizon(tr.state[:12], U, 30, 50, kernel_vector(p), p["sim.dt_averaged_s"], 4)
    assert ok
    np.testing.assert_allclose(Y, np.array(ref), atol=1e-6)


def test_sparse_regression_recovers_known_coefficients():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((2000, 30))
    A[:, 7] += 0.5 * A[:, 3]  # some collinearity
    coef = np.zeros(30)
    coef[3], coef[7] = 0.8, -0.5
    r = A @ coef + 0.1 * rng.standard_normal(2000)
    cols = [(("pitch", "q_dot", "rad/s^2"), (f"v{j}", "m/s")) for j in range(30)]
    m = D.SparseRegression(t_threshold=6.0, columns=cols).fit(A, r)
    assert set(np.flatnonzero(m.keep_)) == {3, 7}
    np.testing.assert_allclose(m.coef_[[3, 7]], [0.8, -0.5], atol=0.02)
    assert m.equations()[0].startswith("pitch: q_dot += ")


def test_whiteness_of_white_noise_is_not_rejected():
    rng = np.random.default_rng(5)
    ps = [D.ljung_box(rng.standard_normal((30, 50))) for _ in range(40)]
    assert np.mean(np.array(ps) < 0.01) <= 0.1


# ---------------------------------------------------------------------------
# Hidden effects of the library
# ---------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.extended
@pytest.mark.timeout(SWEEP_TIMEOUT_S)
def test_top1_naming_rate(hidden_cases):
    hits = [c["named"] and c["named"][0]["name"] == c["spec"].effects[0] for c in hidden_cases]
    rate = float(np.mean(hits))
    misses = [(c["spec"].effects[0], c["spec"].seed, c["verdict"])
              for c, h in zip(hidden_cases, hits, strict=True) if not h]
    assert rate >= 0.9, f"top-1 naming rate {rate:.2f} over {len(hits)} cases; misses: {misses}"
    for eff in IDENTIFIABLE:  # and every effect is named in most of its own seeds
        own = [h for c, h in zip(hidden_cases, hits, strict=True) if c["spec"].effects[0] == eff]
        assert np.mean(own) >= 2 / 3, (eff, misses)


@pytest.mark.slow
@pytest.mark.extended
@pytest.mark.timeout(SWEEP_TIMEOUT_S)
def test_named_effect_halves_the_heldout_error_on_its_channel(hidden_cases):
    for c in hidden_cases:
        if not c["named"] or c["named"][0]["name"] != c["spec"].effects[0]:
            continue
        ev = c["named"][0]
        eff = ev["name"]
        # the held-out excess over the tracker noise on the channel the effect acts on
        drop = max(ev["drops"][ch] for ch in EXPECTED_CHANNELS[eff])
        assert drop >= 0.5, (eff, c["spec"].seed, ev["drops"])
        assert ev["rms_after"] < ev["rms_before"]


@pytest.mark.slow
@pytest.mark.extended
@pytest.mark.timeout(SWEEP_TIMEOUT_S)
def test_fitted_parameters_within_15_percent(hidden_cases):
    checked = 0
    for c in hidden_cases:
        if not c["named"] or c["named"][0]["name"] != c["spec"].effects[0]:
            continue
        for key, true in c["truth"].items():
            got = c["named"][0]["parameters"][key]
            assert abs(got - true) <= 0.15 * abs(true), (key, true, got, c["spec"].seed)
            checked += 1
    assert checked >= 8


@pytest.mark.slow
@pytest.mark.extended
@pytest.mark.timeout(SWEEP_TIMEOUT_S)
def test_effects_that_need_a_designed_flight():
    """servo_delay: fast stick motion (3x multisine, 120 s); fuselage_drag: speed (legs at 4-5 m/s, 60 s);
    collective_compliance: 3x multisine, 120 s, found on the long-horizon pass."""
    specs = [CaseSpec(("servo_delay",), seed=41, **FLIGHTS["servo_delay"]),
             CaseSpec(("fuselage_drag",), seed=42, **FLIGHTS["fuselage_drag"]),
             CaseSpec(("collective_compliance",), seed=43, **FLIGHTS["collective_compliance"])]
    servo, drag, comp = _map(specs)
    for r in (servo, drag, comp):
        eff = r["spec"].effects[0]
        assert r["named"] and r["named"][0]["name"] == eff, r["verdict"]
        ev = r["named"][0]
        assert max(ev["drops"][ch] for ch in EXPECTED_CHANNELS[eff]) >= 0.5, (eff, ev["drops"])
    tau = servo["truth"]["effects.servo_delay.tau_s"]
    assert servo["named"][0]["parameters"]["effects.servo_delay.tau_s"] == pytest.approx(tau, rel=0.15)
    # drag: the side area is within 15 %; the frontal and top areas are not identifiable to 15 % from
    # 60 s at <= 6 m/s (docs/discrepancy.md) - their reported uncertainty must cover the truth.
    got, std = drag["named"][0]["parameters"], drag["named"][0]["std"]
    key = "effects.fuselage_drag.CdA_y_m2"
    assert got[key] == pytest.approx(drag["truth"][key], rel=0.15)
    for key in ("effects.fuselage_drag.CdA_x_m2", "effects.fuselage_drag.CdA_z_m2"):
        assert abs(got[key] - drag["truth"][key]) <= 3.0 * std[key] + 1e-6, (key, got[key], std[key], drag["truth"])
    # compliance (named on the 2 s horizons): the static gain is within 15 %; K5 and K6 (a 10-14 Hz mode seen
    # by a 50 Hz tracker) are not identifiable to 15 % (docs/discrepancy.md) - their uncertainty covers the truth.
    got, std = comp["named"][0]["parameters"], comp["named"][0]["std"]
    assert got["effects.collective_compliance.static_gain"] == pytest.approx(1.0, rel=0.15)
    for key in ("effects.collective_compliance.K5_per_s", "effects.collective_compliance.K6_per_s2"):
        assert abs(got[key] - comp["truth"][key]) <= 3.0 * std[key], (key, got[key], std[key], comp["truth"])


@pytest.mark.slow
@pytest.mark.extended
@pytest.mark.timeout(SWEEP_TIMEOUT_S)
def test_negative_control_names_nothing():
    res = _map([CaseSpec((), seed=500 + s) for s in range(NEGATIVE_SEEDS)])
    clean = [not r["named"] for r in res]
    rate = float(np.mean(clean))
    assert rate >= 0.95, [(r["spec"].seed, r["verdict"]) for r in res if r["named"]]
    assert sum(r["verdict"] == "no significant discrepancy" for r in res) >= 0.9 * NEGATIVE_SEEDS


@pytest.mark.slow
@pytest.mark.extended
@pytest.mark.timeout(SWEEP_TIMEOUT_S)
def test_two_hidden_effects_are_both_found():
    (res,) = _map([CaseSpec(("ground_effect", "tail_gyro"), seed=777, max_effects=3)])
    names = [n["name"] for n in res["named"]]
    assert set(names[:2]) == {"ground_effect", "tail_gyro"}, res["verdict"]
    for n in res["named"][:2]:
        for key, got in n["parameters"].items():
            true = res["truth"][key]
            assert abs(got - true) <= 0.15 * abs(true), (key, true, got)


@pytest.mark.slow
@pytest.mark.extended
@pytest.mark.timeout(SWEEP_TIMEOUT_S)
def test_effect_outside_the_library_is_flagged_not_misnamed():
    """A pitch moment proportional to the forward speed (injected with set_disturbance)."""
    res = _map([CaseSpec((), seed=900 + s, disturbance="pitch_moment_from_forward_speed", disturbance_gain=0.1)
                for s in range(2)])
    for r in res:
        assert not r["named"], r["verdict"]
        assert "pitch" in r["unexplained"], r["verdict"]
        top = r["sparse_terms"][0]
        # the forward speed, linear (the injected law) or its quadratic library twin
        assert top["channel"] == "pitch" and top["variable"] in ("u_B", "u_B|u_B|"), r["sparse_terms"]
        if top["variable"] == "u_B":  # q_dot = -k u_B / I_yy
            expect = -0.1 / load_params()["body.I_yy_kg_m2"]
            assert top["coefficient"] == pytest.approx(expect, rel=0.3)


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------

def test_bad_flight_data_raises_clear_errors():
    t = np.arange(200) * 0.02
    good = dict(t_s=t, sticks=np.zeros((200, 4)), pos_I_m=np.zeros((200, 3)), euler_rad=np.zeros((200, 3)),
                armed=np.ones(200, bool))
    with pytest.raises(DiscrepancyError, match="non-finite"):
        FlightData(**{**good, "pos_I_m": np.full((200, 3), np.nan)})
    with pytest.raises(DiscrepancyError, match="at least 100"):
        FlightData(**{k: v[:50] for k, v in good.items()})
    with pytest.raises(DiscrepancyError, match="uniformly"):
        FlightData(**{**good, "t_s": t * 1.5})
    grounded = FlightData(**good)  # sitting on the ground, never airborne
    with pytest.raises(DiscrepancyError, match="airborne"):
        D.run(grounded, load_params())
    assert issubclass(DiscrepancyError, HeliSitlError)
