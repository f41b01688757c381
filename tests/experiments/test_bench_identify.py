"""experiments.bench_identify: the identification benchmarks run and report their figures (quick mode).

Their timings are for ``heli-sitl bench`` to report against the issue's targets, not
asserted here: the suite must pass on a slow, busy machine."""

import pytest

from experiments.bench_identify import BENCHMARKS


@pytest.mark.extended
def test_benchmarks_run_and_report():
    assert set(BENCHMARKS) == {"identify_40s", "identify_heave_40s", "identify_10x10min"}
    r = BENCHMARKS["identify_40s"](quick=True)
    assert r["log_s"] == 40.0 and r["target_s"] == 1.0 and r["seconds"] > 0
    assert r["rms_error"] <= 1.2 * 2.0
    h = BENCHMARKS["identify_heave_40s"](quick=True)
    assert h["axis"] == "heave" and h["seconds"] > 0 and h["rms_error"] <= 1.2 * 0.0127
    q = BENCHMARKS["identify_10x10min"](quick=True)
    assert q["sessions"] == 10 and q["seconds"] > 0
