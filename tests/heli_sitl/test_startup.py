"""``heli-sitl --help`` starts light: building the parser imports none of the heavy libraries.

The oracle is ``sys.modules`` of a fresh interpreter after :func:`heli_sitl.cli.build_parser`: numba, scipy,
matplotlib, dask, pyarrow and mavsdk load only inside the command handlers that use them (the imports there say
"start-up time"). The wall time itself is a figure of ``heli-sitl bench`` (``cli_startup``), not a test.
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
