"""The virtual pilot: the LQG of :mod:`sitl.control`, as the scenarios fly it.

The controller's design (hover model, Bryson weights, LQR and Kalman filter)
and its run-time law are physics-side maths, pure and deterministic, so they
live in :mod:`sitl.control`, where the vehicle's onboard stabiliser
(:mod:`mavlink_bridge.modes`) uses them too. This module keeps the names the
scenarios, their tests and their figures have always used.
"""

from __future__ import annotations

from sitl.control import (EUL, POS, STICK_HI, STICK_LO, STICKS, VEL, AxisDesign, FlightPlan, HoverModel,
                          PilotDesign, StandPilot, VirtualPilot, Weights, design, design_axis, hover_model,
                          stand_model)
from sitl.errors import HeliSitlError

__all__ = ["EUL", "POS", "STICK_HI", "STICK_LO", "STICKS", "VEL", "AxisDesign", "FlightPlan", "HeliSitlError",
           "HoverModel", "PilotDesign", "StandPilot", "VirtualPilot", "Weights", "design", "design_axis",
           "hover_model", "stand_model"]
