"""The first run after install says that it compiles the flight model (issue 27), later runs do not."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mavlink_bridge.runner import flight_model_cached

REPO = Path(__file__).resolve().parents[2]
MESSAGE = "compiling the flight model"


def _cached_with(cache_dir) -> bool:
    out = subprocess.run([sys.executable, "-c", "from mavlink_bridge.runner import flight_model_cached as f; "
                          "print(f())"], cwd=REPO, capture_output=True, text=True, timeout=60,
                         env={**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)})
    assert out.returncode == 0, out.stderr
    return out.stdout.strip() == "True"


def test_cold_cache_is_detected_without_compiling(tmp_path):
    from sitl.simulator import Simulator

    Simulator().step(0.01)                 # compiled (or loaded) in this process: the cache is warm
    assert flight_model_cached()
    # an empty numba cache directory is what a fresh install has; checking it compiles nothing
    assert not _cached_with(tmp_path)
    assert [f for f in tmp_path.rglob("*") if f.is_file()] == []


def _run(cache_dir) -> str:
    out = subprocess.run([sys.executable, "-m", "heli_sitl.cli", "run", "--duration", "0.2", "--tcp", "none",
                          "--out", "udp:127.0.0.1:9", "--no-status"], cwd=REPO, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)})
    assert out.returncode == 0, out.stderr
    return out.stderr


@pytest.mark.extended
def test_first_run_says_it_compiles_and_the_second_does_not(tmp_path):
    first = _run(tmp_path)
    assert MESSAGE in first, first
    assert _cached_with(tmp_path)
    second = _run(tmp_path)
    assert MESSAGE not in second, second
