"""Importing this module warms the process for campaign work (test helper, see conftest.py).

It imports what a worker runs (campaign, scenarios with their pilot designs, sysid, flightlog:
several seconds of scipy and design work on a busy machine) and flies one 0.5 s roll-stand
flight with a tlog, then reads that tlog back, so the numba kernels of the vehicle and of the
tlog reader are compiled (or loaded from numba's on-disk cache) and the gust scenario's hover
design is made.

The test process imports it first (it compiles and writes numba's cache); the forkserver the
LocalCluster's workers are forked from imports it next (it loads that cache), so every worker
of that cluster, including the one its nanny restarts after a SIGKILL, starts warm instead of
paying the imports and kernel loads itself. It runs nothing in parallel (no threads of its own).
"""

import tempfile


def warm() -> None:
    import flightlog
    import sysid.identify  # noqa: F401 - the identify imports (scipy.signal)
    from campaign import batch, engine  # noqa: F401
    from campaign.flight import make_mission
    from campaign.runs import run_rows
    from campaign.spec import SETTINGS, parse_spec, plan
    from sitl.params import load_params

    spec = parse_spec('[campaign]\nname = "warm"\n[flight]\nmaneuver = "doublet:roll"\npilot = "none"\n'
                      'stand = "roll"\nduration_s = 0.5\n[record]\ntlog = true\n')
    with tempfile.TemporaryDirectory(prefix="heli-warm-") as d:
        row = run_rows(spec, plan(spec), d)[0]
        if row["status"] == "error":
            raise RuntimeError(f"the warm-up flight failed: {row['error']}")
        flightlog.read_log(row["tlog"])
    make_mission("gust", 0, load_params(), dict(SETTINGS))


warm()
