"""Shared stand flights (sysid, flightlog tests): each tlog is flown once per session by the real vehicle."""

import pytest

from experiments.stands import fly_stand, quasi_steady
from sitl.params import load_params


@pytest.fixture(scope="session")
def stand_log(tmp_path_factory):
    """``stand_log(name, axis, updates={}, duration_s=120, seed=0, fidelity="averaged", flybar="quasi_steady")``
    -> (path, params): a cached stand tlog flown with the given parameter updates."""
    cache = {}
    root = tmp_path_factory.mktemp("stand_logs")

    def get(name, axis, updates=None, duration_s=120.0, seed=0, fidelity="averaged", flybar="quasi_steady",
            pilot=None):
        key = name
        if key not in cache:
            base = load_params().with_values({"effects.flybar.model": flybar})
            params = base.with_values(updates or {})
            path = root / f"{name}.tlog"
            fly_stand(path, params, axis, duration_s=duration_s, seed=seed, fidelity=fidelity, pilot=pilot)
            cache[key] = (path, params)
        return cache[key]

    return get


__all__ = ["quasi_steady"]
