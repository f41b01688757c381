"""sysid.bench: the benchmarks run and report their figures (quick mode)."""

from sysid.bench import BENCHMARKS


def test_benchmarks_run_and_identify_40s_meets_its_target():
    assert set(BENCHMARKS) == {"identify_40s", "identify_10x10min"}
    r = BENCHMARKS["identify_40s"](quick=True)
    assert r["log_s"] == 40.0 and r["target_s"] == 1.0
    assert r["seconds"] < r["target_s"]  # measured ~0.3 s on the shared 2-core machine
    assert r["rms_error"] <= 1.2 * 2.0
    q = BENCHMARKS["identify_10x10min"](quick=True)
    assert q["sessions"] == 10 and q["seconds"] > 0
