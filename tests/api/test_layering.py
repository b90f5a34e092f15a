"""circsim's modules import each other without cycles.

A cycle means two layers that cannot be read, tested or changed apart. The graph is made
from the source: every `import circsim…` and `from circsim… import …`, those a module runs
when it is imported (at module level, also under `if`/`try`) and, separately, the lazy ones
inside functions (a lazy import still ties two modules together). Imports under `if
TYPE_CHECKING:` are annotations, never run, and do not count. Module-level imports must
form no cycle, between modules or between subpackages; a lazy import may close one only at
a seam listed in SEAMS with its reason (none today), and a listed seam that no longer
closes a cycle fails too, so that the list stays true.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2] / "circsim"

# frozenset of modules in a cycle that a lazy import closes -> why it is allowed
SEAMS: dict[frozenset[str], str] = {}


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _type_checking(node: ast.AST) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")
    )


def _imports(tree: ast.Module):
    """(import node, lazy) for every import that can run: lazy when inside a function."""
    todo = [(n, False) for n in tree.body]
    while todo:
        node, lazy = todo.pop()
        if _type_checking(node):
            todo.extend((n, lazy) for n in node.orelse)
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node, lazy
            continue
        inner = lazy or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
        todo.extend((child, inner) for child in ast.iter_child_nodes(node))


def _graph(mods: dict[str, Path], lazy: bool) -> dict[str, set[str]]:
    """Module -> the circsim modules it imports (with `lazy`, also inside functions)."""
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        for node, is_lazy in _imports(ast.parse(path.read_text())):
            if is_lazy and not lazy:
                continue
            targets = []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                targets = [f"{node.module}.{a.name}" for a in node.names] + [node.module]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            for t in targets:
                if t in mods and t != name and t != "circsim":
                    graph[name].add(t)
                    break  # `from pkg import module` counts as the module only
    return graph


def _packages(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The graph between circsim's subpackages (and top-level modules)."""

    def package(m: str) -> str:
        return ".".join(m.split(".")[:2])

    out: dict[str, set[str]] = {}
    for a, targets in graph.items():
        out.setdefault(package(a), set()).update(
            package(b) for b in targets if package(b) != package(a)
        )
    return {k: {b for b in v if b in out} for k, v in out.items()}


def _cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_module_level_imports_form_no_cycle():
    graph = _graph(_modules(), lazy=False)
    assert not _cycles(graph), [sorted(c) for c in _cycles(graph)]


def test_subpackages_are_layered():
    """solve/ and devices/ (and every other pair of subpackages) do not import each other
    both ways, lazily or not: what both need is a base layer below them (circsim.mna under
    solve and devices; fast/stepping.py and fast/holds.py under solve; circsim.native under
    fast, results and rig)."""
    cycles = _cycles(_packages(_graph(_modules(), lazy=True)))
    new = [sorted(c) for c in cycles if c not in SEAMS]
    assert not new, f"subpackages importing each other: {new}"


def test_lazy_imports_close_cycles_only_at_documented_seams():
    cycles = set(_cycles(_graph(_modules(), lazy=True)))
    new = [sorted(c) for c in cycles if c not in SEAMS]
    assert not new, f"import cycles: {new}"
    gone = [sorted(c) for c in SEAMS if c not in cycles]
    assert not gone, f"no longer cycles, remove them from SEAMS: {gone}"


def test_the_finder_sees_a_cycle_and_skips_annotations():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [frozenset({"a", "b", "c"})]
    tree = ast.parse(
        "import x\nif TYPE_CHECKING:\n    import y\nelse:\n    import w\ndef f():\n    import z\n"
    )
    found = {(n.names[0].name, lazy) for n, lazy in _imports(tree)}
    assert found == {("x", False), ("w", False), ("z", True)}
