"""Subcommands of the flight-model layer: ``effects`` and ``linearize``."""

from __future__ import annotations

import json


def effects_table(params) -> list[dict]:
    from sitl.params import EFFECTS  # start-up time: the parser is built without numpy

    rows = []
    for name, text in EFFECTS.items():
        rows.append({"name": name, "enabled": params.effect_enabled(name), "description": text,
                     "parameters": params.effect_parameters(name)})
    return rows


def _effects(args) -> int:
    from sitl.params import load_params  # start-up time

    params = load_params(args.params)
    rows = effects_table(params)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        state = "on " if r["enabled"] else "off"
        print(f"{r['name']:22s} [{state}] {r['description']}")
        for k, v in r["parameters"].items():
            print(f"{'':29s}{k.rsplit('.', 1)[1]} = {v}")
    return 0


def _fmt_poly(c) -> str:
    n = len(c) - 1
    terms = []
    for i, v in enumerate(c):
        k = n - i
        if v == 0:
            continue
        s = "s" if k == 1 else (f"s^{k}" if k > 1 else "")
        terms.append(f"{v:.4g}{(' ' + s) if s else ''}")
    return " + ".join(terms) if terms else "0"


def _linearize(args) -> int:
    from sitl.linearize import siso_transfer_functions  # start-up time
    from sitl.params import load_params  # start-up time

    params = load_params(args.params)
    if args.flybar:
        params = params.with_values({"effects.flybar.model": args.flybar}, source="command line")
    result = siso_transfer_functions(params)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    t = result["trim"]
    print(f"hover trim (hub {t['hub_height_m']:.2f} m): collective {t['delta_o_deg']:.3f} deg, "
          f"tail pitch {t['delta_psi_deg']:.3f} deg, roll {t['roll_deg']:.3f} deg, pitch {t['pitch_deg']:.3f} deg, "
          f"thrust {t['thrust_N']:.3f} N")
    print("  sticks: " + ", ".join(f"{k} {v:+.3f}" for k, v in t["sticks"].items()))
    for axis in ("roll", "pitch", "yaw", "heave"):
        r = result[axis]
        print(f"\n{axis}: {r['output']} [{r['output_unit']}] / {r['input']} [{r['input_unit']}]")
        print(f"  num: {_fmt_poly(r['num'])}")
        print(f"  den: {_fmt_poly(r['den'])}")
        poles = ", ".join(f"{re:.4g}{im:+.4g}j" if abs(im) > 1e-9 else f"{re:.4g}" for re, im in r["poles"])
        print(f"  poles: {poles}")
        if axis == "heave":
            f1, f2 = r["factors"]
            print(f"  = {r['gain']:.4g} / ((s^2 + {f1[1]:.4g} s + {f1[2]:.4g})(s^2 + {f2[1]:.4g} s + {f2[2]:.4g}))")
        else:
            print(f"  ~ {r['simplified']['K']:.4g} / (s (s + {r['simplified']['a']:.4g}))")
    return 0


def register(sub) -> None:
    p = sub.add_parser("effects", help="list the switchable physical effects")
    p.add_argument("--params", metavar="FILE", help="parameter file (default: shipped Ikarus ECO)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_effects)
    p = sub.add_parser("linearize", help="hover trim and the four SISO transfer functions")
    p.add_argument("--params", metavar="FILE", help="parameter file (default: shipped Ikarus ECO)")
    p.add_argument("--flybar", choices=["quasi_steady", "first_harmonic"], help="override the flybar model")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_linearize)
