"""The layers hold: each package imports only the layers below it, and no module imports another
module's private names. Walks every module's imports with ast (function-level imports included).

Layers (docs/architecture.md): sitl (1) <- flightlog (1b: logs; sitl only) <- mavlink_bridge (2: sitl
only) <- scenarios (3: sitl, mavlink_bridge) <- sysid (4: sitl, flightlog) <- campaign, experiments,
heli_sitl (5: anything).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("sitl", "flightlog", "mavlink_bridge", "scenarios", "sysid", "campaign", "experiments", "heli_sitl")
ALLOWED = {
    "sitl": {"sitl"},
    "flightlog": {"flightlog", "sitl"},
    "mavlink_bridge": {"mavlink_bridge", "sitl"},
    "scenarios": {"scenarios", "mavlink_bridge", "sitl"},
    "sysid": {"sysid", "flightlog", "sitl"},
    "campaign": set(OURS),
    "experiments": set(OURS),
    "heli_sitl": set(OURS),
}


def _imports(path: Path):
    """(line, imported module, imported names) of every import in a file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, []
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module, [a.name for a in node.names]


def _modules():
    for pkg in OURS:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            yield pkg, path


@pytest.mark.parametrize("pkg", OURS)
def test_packages_import_only_the_layers_below(pkg):
    bad = []
    for owner, path in _modules():
        if owner != pkg:
            continue
        for line, mod, _ in _imports(path):
            top = mod.split(".")[0]
            if top in OURS and top not in ALLOWED[pkg]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    assert not bad, f"{pkg} may import only {sorted(ALLOWED[pkg])}:\n" + "\n".join(bad)


def test_no_private_names_across_modules():
    bad = []
    for owner, path in _modules():
        here = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        for line, mod, names in _imports(path):
            if mod.split(".")[0] not in OURS or mod == here:
                continue
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private or any(part.startswith("_") and not part.startswith("__") for part in mod.split(".")):
                bad.append(f"{path.relative_to(ROOT)}:{line} from {mod} import {', '.join(private) or '...'}")
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


def _module_aliases(tree):
    """Local names bound to one of our modules by ``import a.b as m`` / ``from a import b`` (b a module)."""
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in OURS:
                    out[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and \
                node.module.split(".")[0] in OURS:
            for a in node.names:
                full = f"{node.module}.{a.name}"
                if (ROOT / Path(*full.split("."))).with_suffix(".py").exists() or (ROOT / Path(*full.split("."))).is_dir():
                    out[a.asname or a.name] = full
    return out


def test_no_private_attributes_of_other_modules():
    """``module._name`` through an imported module of ours (e.g. ``bridge_cli._duration``) is the same
    crossing as importing the private name."""
    bad = []
    for _, path in _modules():
        here = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        aliases = _module_aliases(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and \
                    node.value.id in aliases and aliases[node.value.id] != here and \
                    node.attr.startswith("_") and not node.attr.startswith("__"):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.value.id}.{node.attr}")
    assert not bad, "private names of other modules used:\n" + "\n".join(bad)
