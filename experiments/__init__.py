"""Designed flights that make logs with a known truth, for tests, benchmarks and docs (layer 6).

The identification tools (:mod:`sysid`) only read logs; the flights that produce them fly the
vehicle (:mod:`mavlink_bridge`) with the virtual pilot and manoeuvres (:mod:`scenarios`), so they
live here, above both:

- :mod:`experiments.stands`: stand flights for the paper's section-4 identification (``fly_stand``);
- :mod:`experiments.discrepancy_flights`: free flights with a hidden effect for the discrepancy
  workflow (``fly``, ``fly_tlog``);
- :mod:`experiments.discrepancy_cases`: the library of hidden-effect cases and their scoring;
- :mod:`experiments.bench_identify`, :mod:`experiments.bench_discrepancy`: the analyses' benchmarks;
- :mod:`experiments.figures`: ``heli-sitl figures``, the paper's figures and the effects' regenerated.
"""

__all__ = ["bench_discrepancy", "bench_identify", "discrepancy_cases", "discrepancy_flights", "figures", "stands"]
