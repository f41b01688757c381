"""The layers hold: each package imports only the layers below it, and no module imports another
module's private names. Walks every module's imports with ast (function-level imports included),
in every top-level package of the repository and in scripts/.

Layers (../shared/DESIGN.md, docs/architecture.md): sitl (1) <- flightlog (1b: logs; sitl only) <-
control (2: sitl only) <- mavlink_bridge (3: sitl, control) <- scenarios (4: sitl, control,
mavlink_bridge) <- sysid (5: sitl, flightlog, control) <- campaign, experiments, heli_sitl and
scripts/ (6: anything, but no private names).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: every top-level package of the repository (a directory with an __init__.py)
PACKAGES = tuple(sorted(p.parent.name for p in ROOT.glob("*/__init__.py")))
#: what the walk covers: the packages and the loose scripts
WALKED = PACKAGES + ("scripts",)
OURS = PACKAGES
ALLOWED = {
    "sitl": {"sitl"},
    "flightlog": {"flightlog", "sitl"},
    "control": {"control", "sitl"},
    "mavlink_bridge": {"mavlink_bridge", "control", "sitl"},
    "scenarios": {"scenarios", "mavlink_bridge", "control", "sitl"},
    "sysid": {"sysid", "flightlog", "control", "sitl"},
    "campaign": set(OURS),
    "experiments": set(OURS),
    "heli_sitl": set(OURS),
    "scripts": set(OURS),
}


def test_every_package_has_a_layer():
    """A new top-level package must be given its place in the layers (and so gets walked)."""
    assert {"sitl", "flightlog", "control", "mavlink_bridge", "scenarios", "sysid", "campaign", "experiments",
            "heli_sitl"} <= set(PACKAGES)
    assert set(WALKED) == set(ALLOWED), f"packages without a layer: {sorted(set(WALKED) - set(ALLOWED))}"


def test_sitl_holds_no_controller():
    """The flight model holds no controller: the LQG, the pilots and the stabiliser are in control/."""
    assert not (ROOT / "sitl" / "control.py").exists()
    assert not (ROOT / "sitl" / "control").exists()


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
    for pkg in WALKED:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            yield pkg, path


@pytest.mark.parametrize("pkg", WALKED)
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
    for _, path in _modules():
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
                where = ROOT / Path(*full.split("."))
                if where.with_suffix(".py").exists() or where.is_dir():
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
            if not (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")):
                continue
            # the module the attribute is read from: an alias, or a dotted chain through one (flightlog.grid._x)
            chain, v = [], node.value
            while isinstance(v, ast.Attribute):
                chain.insert(0, v.attr)
                v = v.value
            if isinstance(v, ast.Name) and v.id in aliases:
                mod = ".".join([aliases[v.id], *chain])
                where = ROOT / Path(*mod.split("."))
                if mod != here and (where.with_suffix(".py").exists() or where.is_dir()):
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno} {'.'.join([v.id, *chain])}.{node.attr}")
    assert not bad, "private names of other modules used:\n" + "\n".join(bad)


#: The longest a non-test file may be (issue 25: files of one job; split by job, not by size).
MAX_LINES = 700


def test_no_file_is_over_the_line_limit():
    long = [f"{path.relative_to(ROOT)}: {n} lines" for _, path in _modules()
            if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_LINES]
    assert not long, f"files over {MAX_LINES} lines (split them by job):\n" + "\n".join(long)


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def test_no_import_circle_at_module_level():
    """The modules' top-level imports form no circle (function-level imports, deferred for start-up time, are
    left out: they run after every module involved has loaded). A circle is found by depth-first search and
    printed as its chain of modules."""
    files = {_module_name(p): p for pkg, p in _modules() if pkg != "scripts"}
    graph = {}
    for mod, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        deps = set()
        for node in tree.body:
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for name in names:
                # the module itself, or its package (importing a.b.c runs a/__init__ and a/b/__init__ first)
                parts = name.split(".")
                deps |= {".".join(parts[:i]) for i in range(1, len(parts) + 1)} & set(files)
        graph[mod] = deps - {mod}
    state, stack, circles = {}, [], []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            # (a package and its own submodules are one unit: its __init__ re-exports them)
            if state.get(d) == 1 and not (d.startswith(m + ".") or m.startswith(d + ".")):
                circles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not circles, "import circles:\n" + "\n".join(circles[:10])
