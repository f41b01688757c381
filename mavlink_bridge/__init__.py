"""Layer 3: the MAVLink vehicle process. Owns a :class:`sitl.Simulator`, paces it (real time, faster,
lockstep), speaks MAVLink 2 over UDP/TCP (messages, commands, parameters, flight modes, missions), and
writes tlogs (the reader is :mod:`flightlog.tlog`). Imports :mod:`sitl` and :mod:`control` (the
onboard stabiliser).

- :mod:`mavlink_bridge.vehicle`: the vehicle (``Vehicle``), telemetry and the protocol handlers.
- :mod:`mavlink_bridge.modes`, :mod:`mavlink_bridge.commands`, :mod:`mavlink_bridge.missions`: flight modes
  and the onboard stabiliser, the command table, the mission protocol.
- :mod:`mavlink_bridge.runner`, :mod:`mavlink_bridge.endpoints`, :mod:`mavlink_bridge.scheduler`: the live loop.
- :mod:`mavlink_bridge.headless`: the same vehicle flown from a CSV or a callback, no sockets (``simulate``).
- :mod:`mavlink_bridge.tlog`: the tlog writer.
"""

__all__ = ["commands", "endpoints", "framing", "headless", "missions", "modes", "params", "runner", "scheduler",
           "tlog", "vehicle"]
