"""Parameter file: validation, round trip, derived values against hand calculation."""

import math

import pytest

from sitl import layout
from sitl.errors import ParamError
from sitl.params import SCHEMA, derived, load_params, parse


def test_default_file_loads_and_every_value_has_a_source():
    p = load_params()
    for spec in SCHEMA:
        assert p.source(spec.name), spec.name


def test_derived_values_match_hand_calculation():
    # NOTES.md arithmetic on the printed values
    d = derived(load_params())
    assert d["Omega_rad_s"] == pytest.approx(1190 * 2 * math.pi / 60)
    assert d["Omega_rad_s"] == pytest.approx(124.6, abs=0.05)
    assert d["tip_speed_m_s"] == pytest.approx(63.3, abs=0.05)
    # P1 = n Omega^2/8 rho a c2 (B^4 R2^4 - R1^4) / I_f
    P1 = 2 * 124.6165**2 / 8 * 1.2 * 6 * 0.038 * (0.97**4 * 0.21**4 - 0.15**4) / 0.00128
    assert d["P1_per_s2"] == pytest.approx(P1, rel=1e-4)
    assert d["P1_per_s2"] == pytest.approx(1008.7, rel=1e-3)
    assert d["P2_per_m"] == pytest.approx(0.0234 * 0.0175 / (0.0177 * 0.0110 * 0.0266), rel=1e-12)
    assert d["P3_N"] == pytest.approx(87938, rel=1e-4)
    assert d["flybar_damping_D_per_s"] == pytest.approx(24.28, abs=0.01)
    assert d["hover_induced_velocity_m_s"] == pytest.approx(2.62, abs=0.01)
    assert d["K3_m_s2_per_deg"] == pytest.approx(7.9, abs=0.02)


def test_derived_values_follow_loaded_values():
    p = load_params().with_values({"rotor.speed_rpm": 1500.0})
    assert derived(p)["Omega_rad_s"] == pytest.approx(157.08, abs=0.01)


def test_round_trip_through_toml(tmp_path):
    p = load_params().with_values({"body.I_xx_kg_m2": 0.2, "effects.servo_delay.enabled": True})
    path = tmp_path / "p.toml"
    p.to_toml(path)
    q = load_params(path)
    assert q == p
    assert q.source("body.I_xx_kg_m2") == "set by user"


@pytest.mark.parametrize(
    "edit, expect",
    [
        (("mass_kg = { value = 1.36", "mass_kg = { value = -1.0"), "body.mass_kg"),
        (("I_zz_kg_m2 = { value = 0.0323", "I_zz_kg_m2 = { value = nan"), "body.I_zz_kg_m2"),
        (("enabled = { value = true, source = \"paper eq. (25)\" }", "enabled = { value = 3, source = \"x\" }"),
         "effects.tail_gyro.enabled"),
        (("[sticks]", "[sticks]\nbogus_key = { value = 1, source = \"x\" }"), "sticks.bogus_key"),
        (("speed_rpm = { value = 1190.0, source = \"paper table (Omega)\" }", ""), "rotor.speed_rpm"),
        (("speed_rpm = { value = 1190.0, source = \"paper table (Omega)\" }", "speed_rpm = { value = 1190.0 }"),
         "rotor.speed_rpm"),
        (("[body]", "[body"), "not valid TOML"),
    ],
)
def test_bad_files_name_the_key(edit, expect):
    from importlib import resources

    text = resources.files("sitl").joinpath("data", "ikarus_eco.toml").read_text()
    assert edit[0] in text
    with pytest.raises(ParamError, match=expect.replace("(", r"\(").replace(")", r"\)")):
        parse(text.replace(edit[0], edit[1], 1))


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ParamError, match="does not exist"):
        load_params(tmp_path / "nope.toml")


def test_with_values_rejects_and_leaves_original():
    p = load_params()
    with pytest.raises(ParamError, match="body.I_xx_kg_m2"):
        p.with_values({"body.I_xx_kg_m2": -0.1})
    assert p["body.I_xx_kg_m2"] == 0.137


def test_mavlink_names_fit_16_chars_and_are_unique():
    names = load_params().mavlink_names()
    assert len(names) == len(SCHEMA)
    assert all(len(n) <= 16 for n in names)


def test_layout_index_constants_agree_with_table():
    for i, name in enumerate(layout.KERNEL_FIELDS):
        assert getattr(layout, f"P_{name.upper()}") == i
    assert layout.N_STATE == sum(n for _, n in layout.STATE_FIELDS)
