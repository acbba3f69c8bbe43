"""The library's import direction: ``irujax`` imports nothing from the scripts (``eval``), the
training package (``train``) or the CLI commands (``irujax.commands``, except the CLI entry
points), and no two of its modules import each other, directly or through others.

Every import counts, also the ones inside functions (a lazy import is still an arrow). The
graph is read from the source with ``ast``, so the test imports nothing it checks.
"""

import ast
from pathlib import Path

from tests.conftest import REPO_ROOT

# (module, top-level package it may import): none left; the training core irujax adapt uses
# lives in irujax.training
KNOWN: set[tuple[str, str]] = set()
ENTRY_POINTS = ("irujax.cli", "irujax.__main__", "irujax.commands")


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO_ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(package: str = "irujax") -> dict[str, set[str]]:
    """Module -> the absolute module names it imports (relative imports resolved)."""
    graph: dict[str, set[str]] = {}
    for path in sorted((REPO_ROOT / package).rglob("*.py")):
        name = _module_name(path)
        is_pkg = path.name == "__init__.py"
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_pkg else name.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets.add(mod)
                # ``from irujax.x import y`` may import the module irujax.x.y
                targets.update(f"{mod}.{a.name}" for a in node.names)
        graph[name] = targets
    return graph


def _internal(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The arrows between the package's own modules; a package's arrows to its own
    submodules (its ``__init__`` re-exporting them) are not a circle."""
    out = {}
    for m, targets in graph.items():
        out[m] = {t for t in targets if t in graph and t != m and not t.startswith(m + ".")}
    return out


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_library_imports_no_script_no_training_code_and_no_command():
    graph = import_graph()
    arrows = {(m, t) for m, targets in graph.items() for t in targets
              if t.split(".")[0] in ("eval", "train")
              or (t.startswith("irujax.commands") and not m.startswith(ENTRY_POINTS))}  # fmt: skip
    unknown = {(m, t) for m, t in arrows if (m, t.split(".")[0]) not in KNOWN}
    assert unknown == set()
    # an arrow removed: take it off the list
    assert KNOWN <= {(m, t.split(".")[0]) for m, t in arrows}


def test_no_circle_between_the_library_modules():
    assert circles(_internal(import_graph())) == []


def test_the_checks_see_arrows_and_circles():
    """The graph reader resolves relative and lazy imports, and the circle finder finds one."""
    g = import_graph()
    assert "irujax.types" in g["irujax.pipeline"]
    assert "irujax.metrics.rasterize" in g["irujax.metrics.bands"]
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []
