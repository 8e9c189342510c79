"""No import cycles between ems modules (an AST walk, every import counted).

Function-level imports count too: they only hide a cycle from Python's
import order, not from a reader. Any cycle, inside one package or between
packages (a front end and a library module, strategies and the simulation
loop), fails this test with its path.
"""

from __future__ import annotations

import ast
from pathlib import Path

import ems

ROOT = Path(ems.__file__).resolve().parent

#: Cycles allowed: none. The last five (each inside one package) went when their shared
#: piece moved to the lower module or a small new one (write_csv beside DriveCycle,
#: ems.convex.model, policy_dtype in ems.limits, ems.diagnosis.residual, ems.diagnosis.issue).
ALLOWED: set[frozenset[str]] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Module -> the ems modules it imports anywhere in its body."""
    modules = {_module_name(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
                targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
            else:
                continue
            for target in targets:
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    graph[name].add(target)
    return graph


def cycles(graph) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def _path(graph, component):
    """One import loop through the component (breadth-first back to its first module)."""
    members = set(component)
    start = component[0]
    previous = {start: None}
    queue = [start]
    while queue:
        node = queue.pop(0)
        for child in sorted(graph[node] & members):
            if child == start:
                loop = [start]
                while node is not None:
                    loop.append(node)
                    node = previous[node]
                return " -> ".join(reversed(loop))
            if child not in previous:
                previous[child] = node
                queue.append(child)
    return ", ".join(component)


def test_no_import_cycles_beyond_the_documented_ones():
    graph = import_graph()
    new = [c for c in cycles(graph) if frozenset(c) not in ALLOWED]
    assert not new, "import cycles: " + "; ".join(_path(graph, c) for c in new)


def test_the_walk_finds_a_cycle():
    # The detector itself: a made-up graph with one loop and one chain.
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    # And on the real tree it sees the function-level imports (bench imports the DP inside
    # run_pair): an edge a top-level-only walk would miss.
    assert "ems.dp" in import_graph()["ems.bench"]


def test_front_end_and_strategies_layering():
    graph = import_graph()
    library = [m for m in graph if not m.endswith(".cli") and m != "ems.cli"
               and m != "ems.__main__"]
    for module in library:
        fronts = {t for t in graph[module] if t == "ems.cli" or t.endswith(".cli")}
        assert not fronts, f"{module} imports the front end {sorted(fronts)}"
    for module in (m for m in graph if m.startswith("ems.strategies")):
        assert "ems.simulate" not in graph[module], f"{module} imports ems.simulate"
        assert not any(t.startswith("ems.convex") for t in graph[module]), module
