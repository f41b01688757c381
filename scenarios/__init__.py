"""Layer 4: clients that fly the vehicle.

- :mod:`scenarios.maneuvers`: excitation signals (doublet, 3211, chirp, multisine).
- :mod:`scenarios.pilot`: the virtual pilot and the stand pilot of :mod:`control`, by the names the
  scenarios fly them.
- :mod:`scenarios.mission`: the Mission API a scenario is written against (hooks, requests, truth), with
  a worked example.
- :mod:`scenarios.runner`: MAVSDK connection, lockstep frame loop, vehicle process.
- :mod:`scenarios.library`: the scenarios and their verdicts (``heli-sitl scenario``).
- :mod:`scenarios.headless`: pilot and manoeuvres in the headless simulator.

See docs/scenarios.md.
"""

__all__ = ["bench", "cli", "headless", "library", "maneuvers", "mission", "pilot", "runner"]
