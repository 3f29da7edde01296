"""The import graph of sb3_fed and sagin_envs: no cycles, not even through imports inside functions.

A cycle that only works because one side imports inside a function is a cycle all the same (it
breaks as soon as someone moves the import to the top), so the graph below has every import of
every module: top-level, inside functions and classes, but not the ``if TYPE_CHECKING:`` ones,
which never run. Importing ``pkg.sub`` first initialises ``pkg``, so the graph has that edge
too, unless ``pkg`` is an ancestor of the importing module (Python initialised it before the
module began): ``pkg/__init__`` importing ``pkg.sub`` is no cycle, but ``other`` importing
``pkg.sub`` while ``pkg/__init__`` imports a module that imports ``other`` is one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sb3_fed", "sagin_envs")


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, package: str, modules: set[str]) -> set[str]:
    """The project modules ``tree`` imports (``package``: the module's package, for relative imports)."""
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, base] if base else parent)
            found.add(base)
            for alias in node.names:  # `from pkg import module` imports the module
                if f"{base}.{alias.name}" in modules:
                    found.add(f"{base}.{alias.name}")
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return {name for name in found if name in modules}


def import_graph(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> dict[str, set[str]]:
    """Module -> the project modules it imports anywhere in its body."""
    files = {module_name(p, root): p for package in packages for p in sorted((root / package).rglob("*.py"))}
    modules = set(files)
    graph = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        imported = _imports(ast.parse(path.read_text(), str(path)), package, modules)
        own = {".".join(name.split(".")[:i]) for i in range(1, len(name.split(".")) + 1)}
        parents = {".".join(m.split(".")[:i]) for m in imported for i in range(1, len(m.split(".")))}
        graph[name] = (imported | (parents & modules)) - own
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as [a, b, ..., a], or None (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for start in sorted(graph):
        if state.get(start):
            continue
        path, stack = [start], [iter(sorted(graph[start]))]
        state[start] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph[nxt])))
    return None


def test_the_cycle_finder_finds_a_cycle_and_only_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_graph_sees_imports_inside_functions(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "one.py").write_text("def f():\n    from pkg import two\n")
    (package / "two.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.one import f\nfrom . import one\n"
    )
    graph = import_graph(tmp_path, ("pkg",))
    # `from pkg import two` initialises pkg, an ancestor of both: initialised before them, no edge
    assert graph["pkg.one"] == {"pkg.two"} and graph["pkg.two"] == {"pkg.one"}
    assert find_cycle(graph) in (["pkg.one", "pkg.two", "pkg.one"], ["pkg.two", "pkg.one", "pkg.two"])


def test_the_graph_sees_the_parent_package_a_submodule_import_initialises(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("from pkg.sub.a import f\n")
    (package / "sub" / "a.py").write_text("from pkg.other import g\n")
    (package / "sub" / "b.py").write_text("")
    (package / "other.py").write_text("from pkg.sub.b import h\n")  # runs pkg/sub/__init__ first
    graph = import_graph(tmp_path, ("pkg",))
    assert graph["pkg.other"] == {"pkg.sub", "pkg.sub.b"}
    assert graph["pkg.sub.a"] == {"pkg.other"}  # its own package pkg.sub is initialised first
    assert find_cycle(graph) == ["pkg.other", "pkg.sub", "pkg.sub.a", "pkg.other"]


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_cycle(package):
    graph = import_graph()
    inside = {k for k in graph if k.split(".")[0] == package}
    cycle = find_cycle({k: graph[k] & inside for k in inside})
    assert cycle is None, f"import cycle: {' -> '.join(cycle)}"


def test_the_experiments_package_imports_one_way():
    graph = import_graph()
    assert "sb3_fed.experiments.runner" not in graph["sb3_fed.distributed.ray_tune"]
    assert "sb3_fed.experiments.runner" not in graph["sb3_fed.experiments.validation"]
    for module in ("results", "grid", "backends"):  # the light layers import no heavy one
        light = graph[f"sb3_fed.experiments.{module}"]
        assert not light & {"sb3_fed.experiments.runner", "sb3_fed.experiments.models", "sb3_fed.fedpg"}
