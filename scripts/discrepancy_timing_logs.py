"""The discrepancy workflow's timing set (docs/discrepancy.md, "Designed flights", "Run time"): headless-vehicle tlogs
of hidden-effect cases, 30-120 s, each with the model file given to the workflow (the effect off).

    python scripts/discrepancy_timing_logs.py OUTDIR [NAME ...]

writes OUTDIR/NAME.tlog and OUTDIR/NAME.toml for every case of :data:`CASES` (or the names given); time each with

    /usr/bin/time -v heli-sitl discrepancy OUTDIR/NAME.tlog --params OUTDIR/NAME.toml --out DIR --json

The truths are the detection-power grid's (``experiments.discrepancy_cases.power_spec``), flown by the virtual pilot
on the hover tour through the vehicle (as ``experiments.discrepancy_flights.fly_tlog``): the fuselage drag (missed on
30 s, named on 120 s), the issue's turbulence alone (2x: the base model is then mis-specified) and at the file's
intensities (named turbulence), a gusty 3 m/s wind (the wind tested against the gusts), servo dynamics (a declared
look-alike of servo_delay on 30 s, named on the 120 s load flight), collective compliance (missed), the tail gyro
(named) and nothing hidden. Seeds 7701-7711 (used nowhere else).
"""

from __future__ import annotations

import argparse
from pathlib import Path

#: name: (detection-power effect, strength, duration s, multisine scale, axis scales, seed)
CASES = {
    "drag_30": ("fuselage_drag", 1.0, 30.0, 1.0, (), 7701),
    "drag_120": ("fuselage_drag", 1.0, 120.0, 1.0, (), 7702),
    "turb_30": ("edit:turbulence", 2.0, 30.0, 1.0, (), 7703),
    "turb1_30": ("edit:turbulence", 1.0, 30.0, 1.0, (), 7709),
    "turb1_60": ("edit:turbulence", 1.0, 60.0, 1.0, (), 7710),
    "gusty_60": ("edit:gusty_wind", 1.0, 60.0, 1.0, (), 7704),
    "servodyn_30": ("servo_dynamics", 1.0, 30.0, 1.0, (), 7711),
    "servodyn_120": ("servo_dynamics", 1.0, 120.0, 3.0, (("heave", 2.0),), 7705),
    "compliance_30": ("collective_compliance", 1.0, 30.0, 1.0, (), 7706),
    "gyro_30": ("tail_gyro", 1.0, 30.0, 1.0, (), 7707),
    "none_30": ("none", 1.0, 30.0, 1.0, (), 7708),
}


def write_case(out: Path, name: str) -> None:
    """OUT/NAME.tlog (the truth flown) and OUT/NAME.toml (the model given: the hidden effect off)."""
    from experiments.discrepancy_cases import power_spec
    from experiments.discrepancy_flights import FlightPilot
    from experiments.discrepancy_loop import truth_params
    from mavlink_bridge.headless import simulate
    from sitl.params import load_params
    from sitl.sticks import sticks_to_pwm

    effect, strength, duration_s, excitation, axis_scale, seed = CASES[name]
    spec = power_spec(effect, strength, seed, "hold")
    truth, _ = truth_params(spec)
    load_params().with_values({f"effects.{e}.enabled": False for e in spec.effects}).to_toml(out / f"{name}.toml")
    pilot = FlightPilot(truth, seed, excitation, tour="hover", axis_scale=axis_scale)

    def provider(tel):
        m = tel.measurement
        return sticks_to_pwm(pilot.step(m.time_s, m.pos_I_m, m.euler_rad), truth)

    simulate(truth, None, tlog=str(out / f"{name}.tlog"), seed=seed, duration_s=duration_s, input_provider=provider)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="directory for the tlogs and model files")
    ap.add_argument("names", nargs="*", help=f"cases (default all: {', '.join(CASES)})")
    args = ap.parse_args(argv)
    unknown = [n for n in args.names if n not in CASES]
    if unknown:
        ap.error(f"unknown case {unknown[0]!r}; the cases: {', '.join(CASES)}")
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.names or CASES:
        write_case(args.out, name)
        print(f"{args.out / name}.tlog")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
