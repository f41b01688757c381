"""Pieces of the runner that need no vehicle."""

import numpy as np
import pytest

from scenarios import runner as rn
from scenarios.cli import format_result
from sitl.params import load_params
from sitl.sticks import sticks_to_pwm


def test_pwm_fast_path_matches_sitl_mapping():
    p = load_params()
    chan = rn.channel_map(p)
    rng = np.random.default_rng(0)
    for _ in range(200):
        s = {"roll": rng.uniform(-1.3, 1.3), "pitch": rng.uniform(-1.3, 1.3),
             "collective": rng.uniform(-0.2, 1.2), "yaw": rng.uniform(-1.3, 1.3)}
        ref = sticks_to_pwm(s, p)
        got = rn.pwm_from_sticks(s, chan)
        assert set(got) == set(ref)
        for ch in ref:
            assert got[ch] == pytest.approx(ref[ch], abs=1e-9)


def test_bounded_call_times_out_with_reason():
    import time

    with pytest.raises(rn.ScenarioError, match="no answer from the vehicle within 0.2 s"):
        rn._bounded(lambda: time.sleep(2.0), 0.2, "arm")
    with pytest.raises(rn.ScenarioError, match="arm failed: boom"):
        rn._bounded(lambda: (_ for _ in ()).throw(RuntimeError("boom")), 1.0, "arm")


def test_vehicle_process_that_dies_at_start_reports_its_log(tmp_path):
    port = rn.free_udp_port()
    vp = rn.VehicleProcess(port, params=str(tmp_path / "missing.toml"), start_timeout_s=20.0)
    with pytest.raises(rn.ScenarioError, match="exited at start"):
        vp.start()
    vp.stop()
    vp.cleanup()


def test_format_result_verdict_line():
    text = format_result({"scenario": "hover", "seed": 3, "passed": False, "sim_time_s": 10.0, "wall_s": 2.0,
                          "metrics": {"max_position_error_m": 0.41, "nested": {"a": 1}},
                          "reasons": ["position error 0.410 m > 0.3 m"]})
    assert text.splitlines()[0] == "FAIL hover (seed 3): 10.00 s simulated in 2.00 s (5.0x)"
    assert "  max_position_error_m = 0.41" in text
    assert "  reason: position error 0.410 m > 0.3 m" in text
