"""The import graph: dependencies point one way (model -> batch -> sweep -> cli), no cycles.

Read statically from the source (every ``import`` statement, including those
inside functions), so a lazy import cannot hide a back edge.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Layers, lowest first: a module may import from its own layer or a lower one only.
LAYERS = [
    ("base", ("jaxforce._version", "jaxforce.validation", "jaxforce._pytree", "jaxforce._xla", "jaxforce.paths", "jaxforce.units")),
    ("model", ("jaxforce.world", "jaxforce.reference", "jaxforce.controllers", "jaxforce.arguments")),
    ("loop", ("jaxforce.simulate", "jaxforce.analysis.status")),  # the status detectors run inside the scan
    ("runner", ("jaxforce.batch", "jaxforce.analysis")),
    ("services", ("jaxforce.io", "jaxforce.rundir", "jaxforce.plotting", "jaxforce.export", "jaxforce.runs",
                  "jaxforce.sweep")),
    ("cli", ("jaxforce.cli",)),
]


def _modules(package: str) -> dict[str, Path]:
    out = {}
    for f in sorted((ROOT / package).rglob("*.py")):
        parts = list(f.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _imports(mod: str, path: Path, modules=()) -> set[str]:
    """Every module ``mod`` imports; ``from pkg import sub`` counts as ``pkg.sub`` alone when ``sub`` is a module."""
    tree = ast.parse(path.read_text())
    pkg = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            subs = {f"{target}.{a.name}" for a in node.names}
            found.update(subs & set(modules))
            if not subs <= set(modules):
                found.add(target)
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules("jaxforce")
    graph = {}
    for m, p in mods.items():
        graph[m] = {t for t in _imports(m, p, mods) if t in mods and t != m}
    return graph


def _layer(mod: str) -> int:
    if mod == "jaxforce":
        return len(LAYERS)  # the public API re-exports everything
    best, length = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for pre in prefixes:
            if (mod == pre or mod.startswith(pre + ".")) and len(pre) > length:  # the most specific prefix
                best, length = i, len(pre)
    assert best is not None, f"{mod} is in no layer of tests/test_imports.py: add it"
    return best


def _name(layer: int) -> str:
    return LAYERS[layer][0] if layer < len(LAYERS) else "public API"


def test_the_library_imports_nothing_from_tuning_or_experiments():
    for m, p in _modules("jaxforce").items():
        bad = {t for t in _imports(m, p) if t.split(".")[0] in ("tuning", "experiments")}
        assert not bad, f"{m} imports {sorted(bad)}"


def test_dependencies_point_one_way():
    graph = _graph()
    back = []
    for m, targets in graph.items():
        for t in targets:
            # a package's __init__ may re-export its own submodules
            if t.startswith(m + "."):
                continue
            if _layer(t) > _layer(m):
                back.append(f"{m} ({_name(_layer(m))}) -> {t} ({_name(_layer(t))})")
    assert not back, "imports against the layering:\n" + "\n".join(sorted(back))


def test_no_import_cycles():
    graph = _graph()
    # package __init__ -> own submodule edges are re-exports, not dependencies of the submodules
    edges = {m: {t for t in ts if not t.startswith(m + ".")} for m, ts in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(edges.get(m, ())):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_tuning_and_experiments_use_the_public_api_only():
    # tuning/ and experiments/ may import jaxforce and its documented public submodules
    allowed = {"jaxforce", "jaxforce.io", "jaxforce.batch", "jaxforce.paths", "jaxforce.plotting", "jaxforce.sweep",
               "jaxforce.rundir", "jaxforce.units", "jaxforce.simulate", "jaxforce.reference", "jaxforce.world",
               "jaxforce.controllers", "jaxforce.analysis", "jaxforce.cli", "jaxforce.export"}
    bad = []
    for pkg in ("tuning", "experiments"):
        for m, p in _modules(pkg).items():
            for t in _imports(m, p):
                if t.startswith("jaxforce") and t not in allowed and not any(t.startswith(a + ".") for a in allowed):
                    bad.append(f"{m} -> {t}")
    assert not bad, "private imports:\n" + "\n".join(sorted(bad))
