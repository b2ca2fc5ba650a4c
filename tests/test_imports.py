"""The package's import graph has no cycles (lazy imports inside functions included)."""

from __future__ import annotations

import ast
from pathlib import Path

import kgn_viz

ROOT = Path(kgn_viz.__file__).parent


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = ("kgn_viz", *p.relative_to(ROOT).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        pkg = m.split(".") if p.name == "__init__.py" else m.split(".")[:-1]
        for n in ast.walk(ast.parse(p.read_text())):
            if isinstance(n, ast.ImportFrom):
                base = pkg[: len(pkg) - n.level + 1] if n.level else []
                target = ".".join(base + (n.module.split(".") if n.module else []))
                for c in (target, *(f"{target}.{a.name}" for a in n.names)):
                    # a package's __init__ re-exporting its own submodules is not a cycle
                    if c in mods and c != m and not (p.name == "__init__.py" and c.startswith(m + ".")):
                        edges[m].add(c)
            elif isinstance(n, ast.Import):
                edges[m].update(a.name for a in n.names if a.name in mods and a.name != m)
    return edges


def _cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(v: str) -> list[str] | None:
        state[v] = 1
        path.append(v)
        for w in sorted(edges[v]):
            if state.get(w) == 1:
                return path[path.index(w):] + [w]
            if w not in state and (found := visit(w)):
                return found
        state[v] = 2
        path.pop()
        return None

    for v in sorted(edges):
        if v not in state and (found := visit(v)):
            return found
    return None


def test_no_import_cycles():
    mods = _modules()
    assert {"kgn_viz.io", "kgn_viz.io_rrd", "kgn_viz.recording", "kgn_viz.reference"} <= set(mods)
    cyc = _cycle(_edges(mods))
    assert cyc is None, " -> ".join(cyc)


def test_the_checker_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
