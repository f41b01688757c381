"""The schema of ``discrepancy.json`` as docs/discrepancy.md documents it ("The whole document, key by key"),
read from the doc itself, and a check of a document against it (keys and JSON types)."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "discrepancy.md"
SCALARS = {"str", "float", "int", "bool", "null", "dict", "list"}


def _block(text: str) -> list[str]:
    i = text.index("The whole document, key by key")
    start = text.index("```text\n", i) + len("```text\n")
    return text[start:text.index("```", start)].splitlines()


def load_schema(path: Path = DOC) -> dict:
    """``{"document": node, <named record>: node}``; a node is ``{"types", "optional", "children"}``."""
    roots = {"document": {"types": ["dict"], "optional": False, "children": {}}}
    stack = [(-1, roots["document"])]
    for line in _block(path.read_text(encoding="utf-8")):
        if not line.strip():
            continue
        depth = (len(line) - len(line.lstrip(" "))) // 2
        m = re.fullmatch(r"\s*(\S+)\s*([:=])\s*(\S+)(\s+\(optional\))?\s*", line)
        if not m:
            raise ValueError(f"schema line not understood: {line!r}")
        name, sep, types, optional = m.groups()
        node = {"types": types.split("|"), "optional": bool(optional), "children": {}}
        while stack[-1][0] >= depth:
            stack.pop()
        if sep == "=":
            if depth != 0:
                raise ValueError(f"a named record is defined at the top level: {line!r}")
            roots[name] = node
        else:
            stack[-1][1]["children"][name] = node
        stack.append((depth, node))
    return roots


def _json_type(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "bool"
    return {int: "int", float: "float", str: "str", dict: "dict", list: "list"}.get(type(v), type(v).__name__)


def check(doc, schema: dict | None = None) -> list[str]:
    """What in ``doc`` (a loaded discrepancy.json) departs from the documented schema, one line per problem."""
    schema = schema or load_schema()
    problems = []

    def resolve(node, t):
        return schema[t] if t in schema and t != "document" else None

    def visit(v, node, where):
        actual = _json_type(v)
        allowed = []
        for t in node["types"]:
            ref = resolve(node, t)
            allowed += ref["types"] if ref else [t]
        unknown = [t for t in allowed if t not in SCALARS]
        if unknown:
            problems.append(f"{where}: unknown type {unknown} in the schema")
            return
        if actual not in allowed:
            problems.append(f"{where}: {actual}, the schema says {'|'.join(node['types'])}")
            return
        children = dict(node["children"])
        for t in node["types"]:
            ref = resolve(node, t)
            if ref and _json_type(v) in ref["types"]:
                children = {**ref["children"], **children}
        if actual == "dict" and children:
            if "*" in children:
                for k, x in v.items():
                    visit(x, children["*"], f"{where}.{k}")
                return
            for k, c in children.items():
                if k not in v and not c["optional"]:
                    problems.append(f"{where}: key {k!r} missing")
            for k, x in v.items():
                if k not in children:
                    problems.append(f"{where}: key {k!r} not in the schema")
                else:
                    visit(x, children[k], f"{where}.{k}")
        elif actual == "list" and "-" in children:
            for i, x in enumerate(v):
                visit(x, children["-"], f"{where}[{i}]")

    visit(doc, schema["document"], "discrepancy.json")
    return problems
