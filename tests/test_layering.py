"""The import graph of bsel, parsed from the source (every ``import`` and ``from ... import`` of every module
under ``bsel/``, at module level and inside functions): no two packages import each other, directly or through
others, and the product never imports the research reproduction (``bsel.experiments``) that sits on top of it."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: What sits on top of the product and may import everything: the research reproduction and the front ends
#: that expose it (the command line and the benchmarks).
TOP = {"bsel.experiments", "bsel.cli", "bsel.bench"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _package(module: str) -> str:
    """``bsel.validation.refine`` -> ``bsel.validation``; a top-level module is its own package."""
    return ".".join(module.split(".")[:2])


def _imports(path: Path) -> set[str]:
    """Every bsel module ``path`` imports, wherever the import statement is (functions included)."""
    module = _module_name(path)
    is_package = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = module.split(".")[: len(module.split(".")) - node.level + int(is_package)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.add(name)
            found.update(f"{name}.{a.name}" for a in node.names)  # ``from bsel import cli`` names a module
    return {n for n in found if n == "bsel" or n.startswith("bsel.")}


def import_graph() -> dict[str, dict[str, set[str]]]:
    """package -> imported package -> the ``module imports module`` lines behind that edge."""
    modules = {_module_name(p) for p in (ROOT / "bsel").rglob("*.py")}
    graph: dict[str, dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
    for path in (ROOT / "bsel").rglob("*.py"):
        src = _module_name(path)
        for target in _imports(path):
            while target not in modules and "." in target:  # ``bsel.x.name`` -> the module ``bsel.x``
                target = target.rsplit(".", 1)[0]
            if target == "bsel" or target not in modules:
                continue
            a, b = _package(src), _package(target)
            if a != b:
                graph[a][b].add(f"{src} imports {target}")
    return graph


def _cycles(graph) -> list[list[str]]:
    """The strongly connected components of more than one package (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(set(graph) | {w for edges in graph.values() for w in edges}):
        if v not in index:
            visit(v)
    return out


def test_the_parser_sees_imports_inside_functions():
    graph = import_graph()
    # bsel.workflows.select imports bsel.validation.baseline inside best_fixed_anchor only
    assert "bsel.workflows.select imports bsel.validation.baseline" in graph["bsel.workflows"]["bsel.validation"]
    # bsel.cli.selection imports bsel.workflows.select inside its commands only
    assert any("bsel.workflows" in line for line in graph["bsel.cli"]["bsel.workflows"])


def test_no_import_cycle_between_packages():
    graph = import_graph()
    problems = []
    for component in _cycles(graph):
        edges = [line for a in component for b in component if b in graph[a] for line in sorted(graph[a][b])]
        problems.append(f"{' <-> '.join(component)}: " + "; ".join(edges))
    assert not problems, "packages import each other:\n" + "\n".join(problems)


def test_the_product_never_imports_the_research_reproduction():
    graph = import_graph()
    bad = [line for a, edges in graph.items() if a not in TOP for line in sorted(edges.get("bsel.experiments", ()))]
    for page in [ROOT / "app.py", *sorted((ROOT / "pages").glob("*.py"))]:  # the app's pages are product too
        bad += [f"{page.name} imports {n}" for n in sorted(_imports(page)) if n.startswith("bsel.experiments")]
    assert not bad, "the product imports bsel.experiments (move what it needs below the product):\n" + "\n".join(bad)


def test_parallel_execution_is_below_every_stage():
    graph = import_graph()
    assert not graph.get("bsel.parallel"), f"bsel.parallel imports other parts of bsel: {dict(graph['bsel.parallel'])}"
