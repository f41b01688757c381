"""The public API of the flight model: ``import sitl``, a simulator from a parameter file, inputs checked
before they are converted, and an immutable parameter set that hashes by value."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys

import numpy as np
import pytest

import sitl
from sitl.params import load_params


def test_import_sitl_exposes_the_simulator_from_a_file(tmp_path):
    p = load_params().with_values({"body.I_xx_kg_m2": 0.2})
    f = tmp_path / "my.toml"
    p.to_toml(f)
    sim = sitl.Simulator(str(f), stand="roll")
    assert sim.params == p and sim.params["body.I_xx_kg_m2"] == 0.2
    sim.step(1.0)
    assert sim.time_s == pytest.approx(1.0)
    assert set(sitl.__all__) >= {"Simulator", "load_params", "Params", "ParamError"}
    with pytest.raises(sitl.ParamError, match="missing.toml. does not exist"):
        sitl.Simulator(str(tmp_path / "missing.toml"))
    with pytest.raises(sitl.ParamError, match="params must be"):
        sitl.Simulator(42)


def test_importing_a_module_of_sitl_does_not_load_the_simulator():
    code = "import sys, sitl.sticks; print('sitl.simulator' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "False", out.stderr


@pytest.mark.parametrize("bad", [math.nan, math.inf, -0.02, True, "1.0", None])
def test_step_checks_its_argument_before_converting_it(bad):
    sim = sitl.Simulator(stand="roll")
    with pytest.raises(sitl.ParamError, match="duration_s"):
        sim.step(bad)
    assert sim.time_s == 0.0


@pytest.mark.parametrize("bad", [True, math.nan, math.inf, "0.5"])
def test_set_sticks_rejects_non_numbers_and_booleans(bad):
    sim = sitl.Simulator()
    with pytest.raises(sitl.ParamError, match="stick collective"):
        sim.set_sticks(collective=bad)
    sim.set_sticks(collective=np.float64(0.4), roll=np.int64(0))  # numpy numbers are numbers


def test_params_are_immutable_and_hash_by_value():
    a, b = load_params(), load_params()
    c = a.with_values({"body.I_xx_kg_m2": 0.2})
    assert a == b and hash(a) == hash(b) and a != c
    assert {a: "x"}[b] == "x" and len({a, b, c}) == 2
    with pytest.raises(AttributeError, match="immutable"):
        a.path = "elsewhere.toml"
    with pytest.raises(AttributeError, match="immutable"):
        a._values = {}
    assert pickle.loads(pickle.dumps(c)) == c  # Dask workers and process pools get an equal set
    assert a["body.I_xx_kg_m2"] != 0.2  # with_values left the original as it was
