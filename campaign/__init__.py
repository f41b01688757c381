"""Layer 6: Monte Carlo campaigns and batch analysis on Dask (``heli-sitl campaign``, ``heli-sitl batch``).

- :mod:`campaign.spec`: the TOML spec and the seeded run plan.
- :mod:`campaign.flight`, :mod:`campaign.runs`: one run (headless or through MAVLink) -> one result row.
- :mod:`campaign.engine`: the Dask engine (LocalCluster or a scheduler address), streaming, resume, retries.
- :mod:`campaign.summary`: pass rate, distributions, sensitivity, plots and HTML.
- :mod:`campaign.batch`: identify / discrepancy over many logs. See docs/campaigns.md.
"""

__all__ = ["batch", "engine", "flight", "runs", "spec", "summary"]
