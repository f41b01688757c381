"""The virtual pilot: the LQG of :mod:`control`, as the scenarios fly it.

The controller's design (hover model, Bryson weights, LQR and Kalman filter,
:mod:`control.design`) and its run-time law (:mod:`control.pilot`,
:mod:`control.stand`) live in the control layer, where the vehicle's onboard
stabiliser (:mod:`mavlink_bridge.modes`) uses them too. This module keeps the
names the scenarios, their tests and their figures have always used.
"""

from __future__ import annotations

from control.design import (
    EUL,
    POS,
    STICK_HI,
    STICK_LO,
    STICKS,
    VEL,
    AxisDesign,
    HoverModel,
    PilotDesign,
    Weights,
    design,
    design_axis,
    hover_model,
    stand_model,
)
from control.pilot import FlightPlan, VirtualPilot
from control.stand import StandPilot
from sitl.errors import HeliSitlError

__all__ = ["EUL", "POS", "STICK_HI", "STICK_LO", "STICKS", "VEL", "AxisDesign", "FlightPlan", "HeliSitlError",
           "HoverModel", "PilotDesign", "StandPilot", "VirtualPilot", "Weights", "design", "design_axis",
           "hover_model", "stand_model"]
