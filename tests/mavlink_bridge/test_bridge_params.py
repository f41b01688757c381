"""The vehicle's parameter table: model and vehicle parameters, validation, types."""

import math

import pytest

from mavlink_bridge.params import VEHICLE_PARAMS, ParamTable
from sitl.params import load_params
from sitl.simulator import Simulator


@pytest.fixture
def table():
    sim = Simulator(load_params())
    changes = []
    t = ParamTable(sim, lambda name, value: changes.append((name, value)))
    t.changes = changes
    t.sim = sim
    return t


def test_names_index_and_values(table):
    model = load_params().mavlink_names()
    assert table.names[:len(model)] == list(model)
    assert table.names[len(model):] == [p.name for p in VEHICLE_PARAMS]
    assert all(len(n) <= 16 for n in table.names)
    assert table.get("IXX") == pytest.approx(0.137)
    assert table.get("FX_FLYBAR") == 1.0
    assert table.get("FX_FLYBAR_MODEL") in (0.0, 1.0)
    assert table.get("RC_OVERRIDE_TIME") == 3.0


def test_model_writes_go_through_the_simulator(table):
    assert table.set("IXX", 0.2) is None
    assert table.sim.params.get("body.I_xx_kg_m2") == pytest.approx(0.2)
    for bad in (math.nan, math.inf, -1.0, 1e9):
        reason = table.set("IXX", bad)
        assert reason and "IXX" in reason
        assert table.sim.params.get("body.I_xx_kg_m2") == pytest.approx(0.2)
    assert table.set("FX_GROUND_EFF", 0.0) is None
    assert table.sim.params.get("effects.ground_effect.enabled") is False
    assert "0 or 1" in table.set("FX_GROUND_EFF", 0.5)
    assert table.set("FX_FLYBAR_MODEL", 1.0) is None
    assert table.sim.params.get("effects.flybar.model") == "quasi_steady"
    assert "index" in table.set("FX_FLYBAR_MODEL", 2.0)
    assert "integer" in table.set("RC_CH_ROLL", 1.5)
    assert "cannot change" in table.set("SIM_DT_AVG", 0.002)
    assert "unknown" in table.set("NO_SUCH", 1.0)


def test_vehicle_params(table):
    assert table.set("SIM_DIST_MX", 0.5) is None
    assert table.changes == [("SIM_DIST_MX", 0.5)] and table.get("SIM_DIST_MX") == 0.5
    assert "outside" in table.set("SIM_DIST_MX", 1e6)
    assert table.set("RC_OVERRIDE_TIME", -1.0) is None
    assert "must be -1" in table.set("RC_OVERRIDE_TIME", 0.0)
    assert "integer" in table.set("SYSID_MYGCS", 254.5)
    assert table.get("SIM_DIST_MX") == 0.5
