"""Layering rules, read from the source: one direction between core, server and the CLI.

- `core/` never imports `server`: not statically (anywhere in a module, functions
  included) and not by name (no string constant naming a `server` module).
- No import cycle between `core`'s packages (`core.sim.envs` belongs to `sim`, a
  top-level module `core/foo.py` to `foo`); imports inside a package are free.
  `if TYPE_CHECKING:` imports are left out: they never run.
- `server/` never imports the CLI package `coachlab`, nor `bench` or `tests` (which are
  not installed).
"""

from __future__ import annotations

import ast
import itertools
import re
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SERVER_NAME = re.compile(r"^server(\.|$)")


@dataclass(frozen=True)
class Import:
    module: str
    """The absolute module named (for `from X import a`: X.a, since a may be a module)."""
    where: str
    """file:line, relative to the repository root."""
    type_checking: bool


def _modules(package: str) -> Iterator[tuple[Path, str]]:
    """(file, dotted module name) of every module under ROOT/package."""
    for path in sorted((ROOT / package).rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        yield path, ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _base(path: Path, module: str, node: ast.ImportFrom) -> str:
    """The absolute module `from <base> import ...` names (relative imports resolved)."""
    if node.level == 0:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    package = package[: len(package) - (node.level - 1)]
    return ".".join([*package, *([node.module] if node.module else [])])


def _imports(path: Path, module: str) -> Iterator[Import]:
    tree = ast.parse(path.read_text(), filename=str(path))
    rel = path.relative_to(ROOT).as_posix()

    def visit(node: ast.AST, type_checking: bool) -> Iterator[Import]:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                yield from visit(child, True)
            for child in node.orelse:
                yield from visit(child, type_checking)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Import(alias.name, f"{rel}:{node.lineno}", type_checking)
        elif isinstance(node, ast.ImportFrom):
            base = _base(path, module, node)
            yield Import(base, f"{rel}:{node.lineno}", type_checking)
            for alias in node.names:
                if alias.name != "*":
                    yield Import(f"{base}.{alias.name}", f"{rel}:{node.lineno}", type_checking)
        for inner in ast.iter_child_nodes(node):
            yield from visit(inner, type_checking)

    yield from visit(tree, False)


def _names_server(path: Path) -> Iterator[str]:
    """file:line of every string constant that names a `server` module."""
    rel = path.relative_to(ROOT).as_posix()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and SERVER_NAME.match(node.value)
        ):
            yield f"{rel}:{node.lineno} {node.value!r}"


def _top(name: str, package: str) -> str | None:
    """The first component of `name` below `package` (None: outside it, or the package)."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == package else None


def _importing(package: str, banned: set[str]) -> list[str]:
    """One line per import statement under `package` that names a `banned` top level."""
    found: dict[str, str] = {}
    for path, module in _modules(package):
        for imp in _imports(path, module):
            if imp.module.split(".")[0] in banned:
                found.setdefault(imp.where, f"{imp.where} imports {imp.module}")
    return list(found.values())


def test_core_never_imports_server() -> None:
    found = _importing("core", {"server"})
    found += [
        f"{hit} names a server module"
        for path, _ in _modules("core")
        for hit in _names_server(path)
    ]
    assert found == [], "core/ must not import server:\n" + "\n".join(found)


def test_server_never_imports_the_cli_bench_or_tests() -> None:
    found = _importing("server", {"coachlab", "bench", "tests"})
    assert found == [], "server/ must not import coachlab, bench or tests:\n" + "\n".join(found)


Edges = dict[str, dict[str, list[str]]]
"""package -> imported package -> file:line of each import that makes the edge."""


def core_package_edges() -> Edges:
    packages = {p.stem if p.is_file() else p.name for p in (ROOT / "core").iterdir()}
    edges: Edges = defaultdict(lambda: defaultdict(list))
    for path, module in _modules("core"):
        src = _top(module, "core")
        if src is None:  # core/__init__.py
            continue
        for imp in _imports(path, module):
            dst = _top(imp.module, "core")
            if imp.type_checking or dst is None or dst == src or dst not in packages:
                continue
            if imp.where not in edges[src][dst]:
                edges[src][dst].append(imp.where)
    return edges


def strongly_connected(edges: Edges) -> list[list[str]]:
    """Tarjan's strongly connected components of the graph (each sorted)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, {}):
            if w not in index:
                connect(w)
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
            out.append(sorted(component))

    nodes = sorted({*edges, *(w for targets in edges.values() for w in targets)})
    for v in nodes:
        if v not in index:
            connect(v)
    return out


def _shortest_cycle(edges: Edges, component: list[str]) -> list[str]:
    """A shortest cycle through the component's first node, staying inside it."""
    start, members = component[0], set(component)
    paths = {start: [start]}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(edges.get(v, {})):
            if w == start:
                return [*paths[v], start]
            if w in members and w not in paths:
                paths[w] = [*paths[v], w]
                queue.append(w)
    raise AssertionError(f"no cycle in {component}")  # pragma: no cover


def describe_cycles(edges: Edges) -> list[str]:
    lines = []
    for component in strongly_connected(edges):
        if len(component) < 2:
            continue
        cycle = _shortest_cycle(edges, component)
        lines.append(f"cycle between core packages {component}: {' -> '.join(cycle)}")
        for a, b in itertools.pairwise(cycle):
            lines.append(f"  {a} -> {b}: " + ", ".join(edges[a][b]))
    return lines


def test_no_import_cycle_between_core_packages() -> None:
    lines = describe_cycles(core_package_edges())
    assert lines == [], "\n".join(lines)


def test_cycle_finder_reports_each_edge() -> None:
    edges: Edges = {
        "a": {"b": ["core/a/x.py:3"]},
        "b": {"c": ["core/b/y.py:4"], "d": ["core/b/y.py:5"]},
        "c": {"a": ["core/c/z.py:6"]},
    }
    assert describe_cycles(edges) == [
        "cycle between core packages ['a', 'b', 'c']: a -> b -> c -> a",
        "  a -> b: core/a/x.py:3",
        "  b -> c: core/b/y.py:4",
        "  c -> a: core/c/z.py:6",
    ]
    assert describe_cycles({"a": {"b": ["x:1"]}, "b": {}}) == []
