"""The layout's import rule, checked on every import in the package (lazy and TYPE_CHECKING ones too).

A module imports only the shared vocabulary at the package root, its own folder and earlier
stages; only ``app``, ``commands`` and ``ablation`` import across stages. The import graph also
has no cycles. docs/layout.md names every module of the package.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import kgn_viz

ROOT = Path(kgn_viz.__file__).parent
# The data flow, in order: a stage may import the ones before it.
STAGES = ("io", "synth", "network", "decode", "doctor", "trials", "evaluate", "recording")
VOCABULARY = {"types", "conventions", "keypoints", "gripper", "style", "limits", "rates", "blueprint", "jsonout", "settings"}
INFRASTRUCTURE = {"backends"}  # imports only the vocabulary; any stage may run its jobs on it
CROSS = {"app", "commands", "ablation"}


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = ("kgn_viz", *p.relative_to(ROOT).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _imports(m: str, p: Path, mods: dict[str, Path]) -> set[str]:
    """kgn_viz modules that ``m`` (file ``p``) imports."""
    out: set[str] = set()
    pkg = m.split(".") if p.name == "__init__.py" else m.split(".")[:-1]
    for n in ast.walk(ast.parse(p.read_text())):
        if isinstance(n, ast.ImportFrom):
            base = pkg[: len(pkg) - n.level + 1] if n.level else []
            target = ".".join(base + (n.module.split(".") if n.module else []))
            for c in (target, *(f"{target}.{a.name}" for a in n.names)):
                if c in mods and c != m and c != "kgn_viz":
                    out.add(c)
        elif isinstance(n, ast.Import):
            out.update(a.name for a in n.names if a.name in mods and a.name != m)
    return out


def _edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    edges = {}
    for m, p in mods.items():
        # a package's __init__ re-exporting its own submodules is not a cycle
        edges[m] = {c for c in _imports(m, p, mods) if not (p.name == "__init__.py" and c.startswith(m + "."))}
    return edges


def room(module: str) -> str:
    """The folder (stage) of a module, or the vocabulary module's own name at the root."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def rule_violation(importer: str, imported: str) -> str | None:
    """Why ``importer`` may not import ``imported`` (None: allowed)."""
    a, b = room(importer), room(imported)
    if a == b or b in VOCABULARY or b == "":
        return None
    if a in CROSS:
        return None
    if a in VOCABULARY or a == "":
        return f"{importer} is shared vocabulary and imports {imported} (the {b} stage)"
    if b in INFRASTRUCTURE:
        return None
    if a in INFRASTRUCTURE:
        return f"{importer} (infrastructure) imports {imported}"
    if b in CROSS:
        return f"{importer} imports {imported}: only app, commands and ablation are above the stages"
    if a not in STAGES or b not in STAGES:
        return f"{importer} or {imported} lies in no known folder: add it to STAGES in tests/test_imports.py"
    if STAGES.index(b) > STAGES.index(a):
        return f"{importer} (stage {a}) imports {imported} from a later stage ({b}); stages run {' -> '.join(STAGES)}"
    return None


def violations(edges: dict[str, set[str]]) -> list[str]:
    return sorted(v for m, targets in edges.items() for t in targets if (v := rule_violation(m, t)))


def _cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(v: str) -> list[str] | None:
        state[v] = 1
        path.append(v)
        for w in sorted(edges.get(v, ())):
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


def test_every_import_follows_the_stage_rule():
    mods = _modules()
    assert {"kgn_viz.io.frames", "kgn_viz.decode.pipeline", "kgn_viz.recording.recorder"} <= set(mods)
    bad = violations(_edges(mods))
    assert not bad, "\n".join(bad)


def test_the_rule_catches_a_wrong_import():
    edges = {"kgn_viz.decode.pipeline": {"kgn_viz.evaluate.metrics"}, "kgn_viz.types": {"kgn_viz.decode.pnp"},
             "kgn_viz.app.state": {"kgn_viz.evaluate.metrics"}, "kgn_viz.evaluate.views": {"kgn_viz.decode.pipeline"}}
    bad = violations(edges)
    assert len(bad) == 2
    assert "kgn_viz.decode.pipeline (stage decode) imports kgn_viz.evaluate.metrics from a later stage" in bad[0]
    assert "kgn_viz.types is shared vocabulary" in bad[1]


def test_no_import_cycles():
    cyc = _cycle(_edges(_modules()))
    assert cyc is None, " -> ".join(cyc)


def test_the_checker_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_layout_doc_names_every_module():
    doc = (ROOT.parent / "docs" / "layout.md").read_text()
    named = set(re.findall(r"`([\w/]+\.py)`", doc))
    missing = [str(p.relative_to(ROOT.parent)) for p in sorted(ROOT.rglob("*.py"))
               if p.name != "__init__.py" and str(p.relative_to(ROOT.parent)) not in named]
    assert not missing, "docs/layout.md does not name: " + ", ".join(missing)


def test_readme_command_table_lists_every_command():
    from kgn_viz.commands.cli import COMMANDS

    readme = (ROOT.parent / "README.md").read_text()
    table = set(re.findall(r"^\| `kgn-viz (\w+)", readme, re.M))
    assert table == set(COMMANDS), f"README command table: {sorted(table)}; commands: {sorted(COMMANDS)}"
