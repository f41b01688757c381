"""What reached the swashplate: a closed loop's actuator commands as the identification input.

Between a pilot's sticks and the rotor of a stabilised helicopter stands a controller (ArduPilot's
attitude and rate loops in every mode but a flybar ACRO, PX4's, this vehicle's own STABILIZE and
ALT_HOLD). Its sticks then say what the pilot asked for, not what moved the swashplate, and a model
fitted from them describes the loop, not the helicopter. Where a log holds the actuator commands,
they are the input: mapped back through the log's own mixer and linkage to the paper's commands
(:mod:`sitl.swashplate`), then to the normalised sticks that give those commands through the model's
stick mapping (:func:`sitl.sticks.commands_arrays_to_sticks`), so that everything downstream reads
the four ``stick_*`` signals as before.

Sources, per format (each reader calls :func:`use_actuators`):

- DataFlash (ArduPilot TradHeli, the log has ``H_SW_TYPE``): ``RATE.ROut/POut/AOut/YOut``, the mixer
  commands (the system-identification injection included; at the loop rate with the fast attitude
  logging, in SYSTEMID always), through ``H_CYC_MAX``, ``H_COL_*``, ``H_COL2YAW`` and the servo layout;
  else ``RCOU`` demixed through the swashplate (ArduPilot logs RCOU at 10 Hz only).
- tlog: ``SERVO_OUTPUT_RAW`` of an ArduPilot TradHeli (its parameters in PARAM_VALUE) demixed; this
  vehicle's ``DEBUG_FLOAT_ARRAY`` "ROTOR" commands in use (the stabiliser's output included).

The rule: the actuator commands are used when the log has them and they are not the sticks' own
commands (a closed loop stood between: the RMS difference of the two exceeds
:data:`SAME_AS_STICKS_RMS` of the stick range on some axis), or when the log has no sticks; the
sticks are kept when the two agree (an open loop: the same input either way). ``meta["input_kind"]``
says which, and ``meta["input_reason"]`` why.
"""

from __future__ import annotations

import numpy as np

from flightlog.record import STICKS, Signal
from sitl.params import load_params
from sitl.sticks import commands_arrays_to_sticks

#: Commands that differ from the sticks' own by more than this (RMS, in stick units) on some axis were
#: not the pilot's: a closed loop moved the swashplate.
SAME_AS_STICKS_RMS = 0.02
_AXES = ("roll", "pitch", "collective", "yaw")


def model_params(params):
    """The model's parameters (their stick mapping turns commands into stick equivalents)."""
    if params is not None:
        return params
    return load_params()


def command_sticks(t_s, commands: dict, params, source: str, stamp_source: str) -> list[Signal]:
    """The four ``stick_*`` signals that give ``commands`` (``delta_phi_m`` .. ``delta_psi_deg`` arrays)
    through the model's stick mapping."""
    s = commands_arrays_to_sticks(commands["delta_phi_m"], commands["delta_theta_m"], commands["delta_o_deg"],
                                  commands["delta_psi_deg"], model_params(params))
    return [Signal.from_samples(f"stick_{a}", t_s, s[a], source, stamp_source) for a in _AXES]


def _held(sig: Signal, t_s: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(sig.t_s, t_s, side="right") - 1, 0, sig.n - 1)
    return sig.values[i]


def differs_from_sticks(rec, sigs: list[Signal]) -> tuple[bool, dict]:
    """Whether the actuator stick-equivalents ``sigs`` differ from the record's sticks (RMS per axis over
    their common span, zero-order hold at the actuator stamps), and the RMS of each axis."""
    rms = {}
    for sg in sigs:
        st = rec.get(sg.name)
        if st is None or not st.n or not sg.n:
            continue
        lo, hi = max(st.t_s[0], sg.t_s[0]), min(st.t_s[-1], sg.t_s[-1])
        m = (sg.t_s >= lo) & (sg.t_s <= hi)
        if m.sum() < 10:
            continue
        rms[sg.name] = float(np.sqrt(np.mean((_held(st, sg.t_s[m]) - sg.values[m]) ** 2)))
    return (not rms) or any(v > SAME_AS_STICKS_RMS for v in rms.values()), rms


def use_actuators(rec, sigs: list[Signal], source: str, how: str, forced: bool) -> bool:
    """Make the actuator commands ``sigs`` the record's input when :func:`differs_from_sticks` (or when
    ``forced``: asked for with ``--input``); record the choice and its reason in ``meta``. Returns
    whether they were used."""
    rec.meta["servo_outputs"] = True
    rec.meta["servo_source"] = f"{source} ({how})"
    had_sticks = all(n in rec for n in STICKS)
    differ, rms = differs_from_sticks(rec, sigs) if had_sticks else (True, {})
    if not (forced or differ):
        rec.meta["input_kind"] = "sticks"
        rec.meta["input_reason"] = (f"the sticks ({rec.meta.get('input')}) give the commands {source} shows "
                                    f"(RMS difference at most {max(rms.values()):.3f}): an open loop, the same "
                                    "input either way")
        return False
    if forced:
        why = f"asked for with --input {source}"
    elif not had_sticks:
        why = "the log has no sticks"
    else:
        worst = max(rms, key=rms.get)
        why = (f"{source} differs from the commands the sticks would give by {rms[worst]:.3f} RMS on {worst} (more "
               f"than {SAME_AS_STICKS_RMS}): a closed loop stood between the sticks and the swashplate, or the "
               "sticks' channel map is not the vehicle's")
    stick_source = rec.meta.get("input")
    for sg in sigs:
        rec.add(sg)
    rec.meta["input"] = source
    rec.meta["input_kind"] = "servo_outputs"
    rec.meta["input_reason"] = f"{how}; used because {why}"
    if stick_source and stick_source != source:
        rec.meta["sticks_source"] = stick_source
    rec.meta.pop("input_by_stick", None)
    rec.note(f"input from {source}: {how} (what reached the swashplate); {why}")
    return True


def sticks_kind(rec, why: str) -> None:
    """Record that the input is the pilot's sticks (no actuator commands in the log, or not used)."""
    if rec.meta.get("input") is not None:
        rec.meta.setdefault("input_kind", "sticks")
        rec.meta.setdefault("input_reason", why)
    rec.meta.setdefault("servo_outputs", False)


__all__ = ["SAME_AS_STICKS_RMS", "command_sticks", "differs_from_sticks", "model_params", "sticks_kind",
           "use_actuators"]
