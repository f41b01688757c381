"""``heli-sitl --help`` starts light: building the parser imports none of the heavy libraries.

The oracle is ``sys.modules`` of a fresh interpreter after :func:`heli_sitl.cli.build_parser`: numba, scipy,
matplotlib, dask, pyarrow and mavsdk load only inside the command handlers that use them (the imports there say
"start-up time"); the top-level help (the commands read from the source, :func:`declared_commands`) loads not even
numpy, and says what the parser built from every module says. The wall time itself is a figure of
``heli-sitl bench`` (``cli_startup``), not a test.
"""

import json
import subprocess
import sys

HEAVY = ("numba", "scipy", "matplotlib", "dask", "pyarrow", "mavsdk")

_PROBE = """
import json, sys
from heli_sitl.cli import build_parser
text = build_parser().format_help()
print(json.dumps({"heavy": sorted(m for m in %r if m in sys.modules), "help": text}))
""" % (HEAVY,)


def test_building_the_parser_imports_no_heavy_library():
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120, check=True)
    probe = json.loads(out.stdout)
    assert probe["heavy"] == []
    # every package still contributes its commands (the lazy imports did not drop one)
    for name in ("effects", "linearize", "log", "run", "simulate", "identify", "discrepancy", "campaign",
                 "figures", "bench"):
        assert f"\n    {name}" in probe["help"], name


def test_help_lists_the_commands_and_exits_0():
    out = subprocess.run([sys.executable, "-m", "heli_sitl.cli", "--help"], capture_output=True, text=True,
                         timeout=120, check=True)
    assert "discrepancy" in out.stdout and "identify" in out.stdout and "Traceback" not in out.stderr


def test_the_discrepancy_package_still_exports_its_stages():
    """The package imports its stages on first use; then its names are the stages' (the functions
    ``replay``, ``localise`` and ``candidates`` shadow the submodules of the same name)."""
    code = ("import json, sys; import sysid.discrepancy.cli; light = 'numba' not in sys.modules; "
            "from sysid import discrepancy as D; from sysid.discrepancy import workflow; "
            "print(json.dumps({'light': light, 'replay_callable': callable(D.replay), "
            "'candidates_callable': callable(D.candidates), 'run': D.run is workflow.run, "
            "'all': 'run' in D.__all__ and 'Options' in D.__all__}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert json.loads(out.stdout) == {"light": True, "replay_callable": True, "candidates_callable": True,
                                      "run": True, "all": True}


_FAST = """
import json, sys
from heli_sitl.cli import build_parser
parser = build_parser(%r, full=False)
try:
    parser.parse_args(%r)
except SystemExit:
    pass
print(json.dumps(sorted(m for m in ("numpy", "pymavlink", "campaign", "flightlog", "scenarios") if m in sys.modules)))
"""


def _fast(argv):
    from heli_sitl.cli import _command_of

    out = subprocess.run([sys.executable, "-c", _FAST % (_command_of(argv), argv)], capture_output=True, text=True,
                         timeout=120, check=True)
    lines = out.stdout.splitlines()
    return "\n".join(lines[:-1]) + "\n", json.loads(lines[-1])


def _full(argv):
    code = ("from heli_sitl.cli import build_parser\ntry:\n    build_parser().parse_args(%r)\nexcept SystemExit:\n"
            "    pass" % (argv,))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          check=True).stdout


def test_top_level_help_is_the_full_parsers_and_loads_no_numpy():
    from heli_sitl.cli import COMMAND_MODULES, declared_commands

    declared = declared_commands()
    assert declared is not None and {m for m, _ in declared.values()} == set(COMMAND_MODULES)
    text, loaded = _fast(["--help"])
    assert text == _full(["--help"])
    assert loaded == []


def test_a_command_builds_its_own_options_alike():
    """identify (with the batch options of layer 5), simulate (with the scenarios' pilot) and log: each
    command's help is the full parser's, and the other packages' modules stay unloaded."""
    for argv in (["identify", "--help"], ["simulate", "--help"], ["log", "info", "--help"]):
        text, loaded = _fast(argv)
        assert text == _full(argv), argv
        assert "--scheduler" in text if argv[0] == "identify" else True
        assert "--flight-plan" in text if argv[0] == "simulate" else True
        if argv[0] == "log":
            assert "scenarios" not in loaded and "campaign" not in loaded
