"""``mode = "mavlink"``: campaign runs end to end through the vehicle process and MAVSDK, on the engine."""

import math

import pyarrow.parquet as pq
import pytest

from campaign.engine import run_campaign
from campaign.flight import FRAME_US, CampaignManeuver, Weather, fly_mission
from campaign.runs import TIMING_COLUMNS, run_rows
from campaign.spec import model_params, parse_spec, plan, settings_of

pytestmark = [pytest.mark.network, pytest.mark.mavsdk]

# the virtual pilot takes off and holds 1 m through a roll doublet: closed loop over MAVSDK, 8 s of simulation
# (too short to land: both rows fail with the pilot's final phase, "hold")
MAVLINK = """
[campaign]
name = "mavlink-mode"
runs = 2
seed = 7
mode = "mavlink"
[flight]
maneuver = "doublet:roll"
pilot = "hover"
stand = "free"
duration_s = 8.0
[dispersions]
"body.I_xx_kg_m2" = { dist = "uniform", low = 0.7, high = 1.3, relative = true }
"""

# What MAVSDK's judge reads differs from the vehicle's truth only by SIM_STATE's encoding: roll, pitch and
# the NED velocities are float32 (relative 6e-8; 1e-6 leaves room for the maximum of a sum of squares),
# the height is float32 altitude (m) about HOME_POSITION's whole millimetres (1 mm).
TOLERANCE = {"max_tilt_deg": (1e-6, 0.0), "max_speed_m_s": (1e-6, 1e-7), "max_height_m": (0.0, 1.5e-3),
             "max_drift_m": (0.0, 0.012)}   # lat/lon: whole 1e-7 deg, 1.1 cm of latitude


def test_mavlink_rows_are_the_headless_rows_up_to_the_telemetry_encoding(tmp_path, local_client):
    """Two runs through ``heli-sitl run --lockstep`` and MAVSDK: complete rows, and the flights the headless vehicle
    flies for the same rows from the runner's first frame (t = 20 ms); verdicts equal the headless mode's."""
    spec = parse_spec(MAVLINK)
    rep = run_campaign(spec, tmp_path / "mav", client=local_client, progress=False)
    assert (rep["done"], rep["errors"]) == (2, 0), rep
    rows = pq.read_table(rep["table"]).to_pylist()
    assert [r["run"] for r in rows] == [0, 1]
    headless_spec = parse_spec(MAVLINK.replace('mode = "mavlink"', 'mode = "headless"'))
    headless = run_rows(headless_spec, plan(headless_spec))
    for row, plan_row, hl in zip(rows, plan(spec), headless, strict=True):
        assert row["error"] is None and row["status"] in ("passed", "failed"), row
        assert row["p.body.I_xx_kg_m2"] == plan_row["params"]["body.I_xx_kg_m2"] == hl["p.body.I_xx_kg_m2"]
        assert all(row[c] is not None for c in TIMING_COLUMNS + ("sim_time_s", "package_version"))
        metrics = {k[2:]: v for k, v in row.items() if k.startswith("m.")}
        assert set(TOLERANCE) <= set(metrics)
        # the oracle: the in-process vehicle, same row, same first frame as the MAVSDK runner
        params = model_params(spec, plan_row)
        mission = CampaignManeuver(seed=plan_row["seed"], params=params, maneuver=spec.maneuver, pilot=spec.pilot,
                                   stand=spec.stand, duration_s=spec.duration_s,
                                   weather=Weather(params, settings_of(spec, plan_row)))
        ref = fly_mission(mission, params, first_frame_us=FRAME_US)
        assert row["passed"] == ref["passed"] and row["reasons"] == "; ".join(ref["reasons"])
        assert math.isclose(row["sim_time_s"], ref["sim_time_s"], abs_tol=1e-9)
        for k, (rel, abs_) in TOLERANCE.items():
            assert math.isclose(metrics[k], ref["metrics"][k], rel_tol=rel, abs_tol=abs_), (k, metrics[k],
                                                                                             ref["metrics"][k])
        for k in ("blowups", "hard_landings", "final_phase"):
            assert metrics[k] == ref["metrics"][k]
        assert metrics["max_height_m"] > 0.5 and metrics["max_tilt_deg"] > 2.0     # it flew the doublet
        # the headless mode's row (from t = 0: one pilot frame more) has the same verdict
        assert (row["status"], row["reasons"]) == (hl["status"], hl["reasons"])
