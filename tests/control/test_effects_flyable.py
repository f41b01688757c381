"""Every library effect is flyable: alone and all together, at its default values, the virtual pilot
takes off and holds hover in ``heli-sitl simulate --pilot hover``.

The oracle is the pilot's own flight plan (:class:`control.pilot.FlightPlan`): spool up, climb to the
hover height (1 m) and hold it over the point it took off from. A design that fails (the servo
dynamics' states once made the LQR unsolvable), a filter that diverges or a loop that is unstable with
an effect on shows as an exit code, a helicopter that never leaves the ground or one that drifts off.
"""

from __future__ import annotations

import numpy as np
import pytest

from control.pilot import FlightPlan
from flightlog.tlog import read_tlog
from heli_sitl import cli
from sitl.params import EFFECTS, load_params

FLIGHT_S = 7.0   # spool 1 s, climb 1 m at 0.4 m/s, then about 3.5 s of hold
HOLD_FROM_S = 5.5


def _fly(tmp_path, updates):
    ptoml = tmp_path / "params.toml"
    load_params().with_values(updates).to_toml(ptoml)
    tlog = tmp_path / "hover.tlog"
    rc = cli.main(["simulate", "--params", str(ptoml), "--pilot", "hover", "--duration", str(FLIGHT_S),
                   "--tlog", str(tlog)])
    assert rc == 0
    return read_tlog(tlog)


@pytest.mark.parametrize("effect", [*EFFECTS, "all"])
def test_every_effect_flies_hover(tmp_path, effect):
    names = list(EFFECTS) if effect == "all" else [effect]
    log = _fly(tmp_path, {f"effects.{n}.enabled": True for n in names})
    lp, sim = log["LOCAL_POSITION_NED"], log["SIM_STATE"]
    t = lp["_time_s"] - lp["_time_s"][0]
    x, y, z = (np.asarray(lp[k], float) for k in ("x", "y", "z"))
    height = z[0] - z
    drift = np.hypot(x - x[0], y - y[0])
    hover_m = FlightPlan().hover_height_m
    hold = t >= HOLD_FROM_S
    assert t[-1] >= FLIGHT_S - 0.1 and hold.sum() > 50
    assert np.all(np.isfinite(height)) and np.all(np.isfinite(drift))
    # airborne and at the plan's height through the hold
    assert np.all(np.abs(height[hold] - hover_m) < 0.35 * hover_m), (height[hold].min(), height[hold].max())
    # bounded: held over the take-off point, attitude small all the way
    assert drift.max() < 0.75, drift.max()
    tilt = np.maximum(np.abs(np.asarray(sim["roll"], float)), np.abs(np.asarray(sim["pitch"], float)))
    assert tilt.max() < np.radians(20.0), np.degrees(tilt.max())
