"""The flight pack: voltage, current and charge from the rotor's shaft power, for SYS_STATUS and BATTERY_STATUS.

The paper's Ikarus ECO 8 is electric; the paper gives no pack, so this one is assumed (each value says
why). It is telemetry only: the motor's torque (eq. 23, or the governor of effect ``rotor_speed``) does
not depend on it, so an empty pack does not bring the helicopter down; it is there so that ground
stations show a battery that drains and sags, and failsafe scenarios have one to watch.

Electrical power drawn:  P = Q_m Omega / eta + P_avionics  (armed; P_avionics alone disarmed),
with Q_m the motor torque and Omega the rotor speed of the flight model's state (at hover, the paper's
K_m delta_o = 0.87 N m at 124.6 rad/s: 108 W on the shaft, 148 W from the pack). The pack is
``cells`` NiMH cells in series with an internal resistance: its terminal voltage is
V = V_oc(SoC) - I R, and the current follows from P = V I:

    I = (V_oc - sqrt(V_oc^2 - 4 R P)) / (2 R)

(the smaller root; at P > V_oc^2 / 4R, more than the pack can deliver, I = V_oc / 2R). The charge
drawn, integrated over simulation time, sets the state of charge SoC = 1 - consumed / capacity.
V_oc per cell: 1.40 V full, 1.20 V at SoC 0.1 (linear, the NiMH plateau), 1.00 V empty (linear).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Cells in series: the ECO 8 is named for its 8-cell pack (assumed NiMH, 9.6 V nominal).
CELLS = 8
#: Internal resistance per cell, ohm (assumed: a sub-C NiMH power cell, 12-18 mOhm).
R_CELL_OHM = 0.015
#: Motor, gearbox and speed controller efficiency, shaft over electrical power (assumed: a brushed can motor).
EFFICIENCY = 0.73
#: Receiver, servos and gyro, W (assumed).
AVIONICS_W = 2.0
#: Remaining charge (%) below which BATTERY_STATUS says LOW, and CRITICAL (ArduPilot's and PX4's defaults).
LOW_PCT, CRITICAL_PCT = 15, 7


def cell_open_circuit_v(soc: float) -> float:
    """Open-circuit voltage of one cell (V) at state of charge ``soc`` (0..1)."""
    soc = min(max(soc, 0.0), 1.0)
    if soc >= 0.1:
        return 1.20 + (soc - 0.1) / 0.9 * 0.20
    return 1.00 + soc / 0.1 * 0.20


def pack_current_a(v_oc: float, r_ohm: float, power_w: float) -> float:
    """The current (A) at which a source of ``v_oc`` behind ``r_ohm`` delivers ``power_w``."""
    if power_w <= 0.0:
        return 0.0
    disc = v_oc * v_oc - 4.0 * r_ohm * power_w
    if disc <= 0.0:
        return v_oc / (2.0 * r_ohm)
    return (v_oc - math.sqrt(disc)) / (2.0 * r_ohm)


@dataclass
class Pack:
    """One flight pack of ``capacity_mah``; :meth:`draw` advances it, the properties are its readings."""

    capacity_mah: float
    cells: int = CELLS
    consumed_mah: float = 0.0
    current_a: float = 0.0

    @property
    def soc(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def r_ohm(self) -> float:
        return self.cells * R_CELL_OHM

    def cell_v(self) -> float:
        """Terminal voltage of one cell (V) at the present current."""
        return max(cell_open_circuit_v(self.soc) - self.current_a * R_CELL_OHM, 0.0)

    @property
    def voltage_v(self) -> float:
        return self.cell_v() * self.cells

    @property
    def remaining_pct(self) -> int:
        return int(round(100.0 * self.soc))

    def draw(self, power_w: float, dt_s: float) -> None:
        """Deliver ``power_w`` (W, electrical) for ``dt_s`` (s): the current of the start, charge integrated."""
        self.current_a = pack_current_a(cell_open_circuit_v(self.soc) * self.cells, self.r_ohm, power_w)
        self.consumed_mah += self.current_a * dt_s / 3.6


def electrical_power_w(q_motor_nm: float, omega_rad_s: float, armed: bool) -> float:
    """What the pack delivers (W): the shaft power over the drive's efficiency, and the avionics."""
    shaft = max(q_motor_nm * omega_rad_s, 0.0) if armed else 0.0
    return shaft / EFFICIENCY + AVIONICS_W
