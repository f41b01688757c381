"""The least noise floor of an estimator's outputs (sysid.discrepancy.statistics, flightlog.dataflash)."""

from __future__ import annotations

import math

import numpy as np

from flightlog.dataflash import ESTIMATOR_FLOOR
from sysid.discrepancy.statistics import channel_metrics


def test_floor_by_hand():
    # a smooth residual (an estimator's error): a constant 0.08 deg on roll, first differences zero
    r = np.zeros((4, 50, 6))
    r[:, :, 3] = math.radians(0.08)
    ym = np.ones((4, 50, 6))
    plain = channel_metrics(r, ym)["roll"]
    assert plain["noise_rms"] == 0.0 and plain["excess_rms"] > 0      # 0.08 deg of "excess" over a zero floor
    floor = np.array([0.005] * 3 + [math.radians(0.1)] * 3)
    held = channel_metrics(r, ym, floor=floor)["roll"]
    assert held["noise_rms"] == math.radians(0.1)
    # mse_adj = 0.08^2 * 50/48 deg^2 is below the floor's 0.1^2: no excess
    assert held["excess_rms"] == 0.0
    # a larger error, 0.3 deg: excess = sqrt(0.3^2 * 50/48 - 0.1^2) deg
    r[:, :, 3] = math.radians(0.3)
    big = channel_metrics(r, ym, floor=floor)["roll"]
    assert abs(math.degrees(big["excess_rms"]) - math.sqrt(0.09 * 50 / 48 - 0.01)) < 1e-9


def test_dataflash_attitude_declares_the_floor(tmp_path):
    from flightlog import read_log
    from tests.flightlog.dataflash_writer import dataflash_params, write_dataflash

    t_us = np.arange(0, 2_000_000, 20_000)
    n = t_us.size
    att = {"TimeUS": t_us, "Roll": np.zeros(n), "Pitch": np.zeros(n), "Yaw": np.zeros(n), "DesRoll": np.zeros(n)}
    rcin = {"TimeUS": t_us, **{f"C{c}": np.full(n, 1500.0) for c in range(1, 15)}}
    write_dataflash(tmp_path / "a.bin", {"ATT": att, "RCIN": rcin}, dataflash_params())
    rec = read_log(tmp_path / "a.bin")
    assert rec.meta["estimator_floor"]["attitude_deg"] == ESTIMATOR_FLOOR["attitude_deg"]
