"""No module of ``algoprior/`` or ``examples/`` imports itself back through others.

Every ``import`` counts: at module level, inside functions (the lazy imports that keep
pybullet or matplotlib out of processes that do not need them) and under ``TYPE_CHECKING``.
A cycle works only while its modules happen to be imported in one order, and it ties their
code together; the cure is a module below both that holds what they share.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("algoprior", "examples")


def module_files(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` file of ``packages`` under ``root``."""
    found = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _imported(name: str, path: Path, modules: dict[str, Path]) -> Iterator[str]:
    """The modules of ``modules`` that the file of module ``name`` imports, anywhere in it."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(package[: len(package) - node.level + 1] + [node.module or ""]) if node.level \
                else node.module
            base = base.rstrip(".")
            # ``from pkg import sub`` imports the submodule; ``from pkg import name`` the package's __init__
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:  # ``import a.b.c`` of a name inside a module
                target = target.rpartition(".")[0]
            if target and target != name:
                yield target


def import_graph(root: Path = ROOT, packages=PACKAGES) -> dict[str, set[str]]:
    """Each module of ``packages`` and the modules of ``packages`` it imports."""
    modules = module_files(root, packages)
    return {name: set(_imported(name, path, modules)) for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as ``[a, b, ..., a]``, or None.

    Example:
        >>> find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
        ['a', 'b', 'c', 'a']
        >>> find_cycle({"a": {"b"}, "b": set()}) is None
        True
    """
    done: set[str] = set()
    for start in sorted(graph):
        if start in done:
            continue
        path, on_path, stack = [start], {start}, [(start, iter(sorted(graph[start])))]
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                stack.pop()
                path.pop()
                on_path.discard(node)
                done.add(node)
            elif child in on_path:
                return path[path.index(child):] + [child]
            elif child not in done:
                stack.append((child, iter(sorted(graph.get(child, ())))))
                path.append(child)
                on_path.add(child)
    return None


def test_the_walk_sees_imports_inside_functions_and_type_checking_blocks(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.b import B\n")
    (package / "b.py").write_text("def f():\n    from . import a\n")
    assert find_cycle(import_graph(tmp_path, ("pkg",))) == ["pkg.a", "pkg.b", "pkg.a"]
    (package / "b.py").write_text("from . import c\n")  # a submodule import does not go through __init__
    assert find_cycle(import_graph(tmp_path, ("pkg",))) is None


def test_no_module_imports_itself_back():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def package_graph(graph: dict[str, set[str]], depth: int = 3) -> dict[str, set[str]]:
    """``graph`` with each module merged into its package ``depth`` names deep.

    ``examples.navnet.evaluation.closed_loop`` becomes ``examples.navnet.evaluation``; a module
    no deeper (``examples.navnet.evaluate``) stays itself.

    Example:
        >>> package_graph({"x.a.p.m": {"x.a.q.n"}, "x.a.q.n": {"x.a.p.o"}, "x.a.p.o": set()})
        {'x.a.p': {'x.a.q'}, 'x.a.q': {'x.a.p'}}
    """
    def package(name: str) -> str:
        return ".".join(name.split(".")[:depth])

    merged: dict[str, set[str]] = {}
    for name, targets in graph.items():
        merged.setdefault(package(name), set()).update(package(t) for t in targets if package(t) != package(name))
    return merged


def test_the_package_walk_sees_packages_that_import_each_other(tmp_path):
    for folder in ("pkg", "pkg/ex", "pkg/ex/a", "pkg/ex/b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "__init__.py").write_text("")
    (tmp_path / "pkg/ex/a/one.py").write_text("from pkg.ex.b import two\n")
    (tmp_path / "pkg/ex/b/two.py").write_text("")
    (tmp_path / "pkg/ex/a/three.py").write_text("")
    assert find_cycle(package_graph(import_graph(tmp_path, ("pkg",)))) is None
    (tmp_path / "pkg/ex/b/four.py").write_text("def f():\n    from pkg.ex.a import three\n")  # no module cycle
    assert find_cycle(import_graph(tmp_path, ("pkg",))) is None
    assert find_cycle(package_graph(import_graph(tmp_path, ("pkg",)))) == ["pkg.ex.a", "pkg.ex.b", "pkg.ex.a"]


def test_no_package_imports_another_that_imports_it_back():
    """Packages are layers: ``pretrained`` above ``evaluation``, ``evaluation`` above ``data``, and so on."""
    cycle = find_cycle(package_graph(import_graph()))
    assert cycle is None, "packages import each other: " + " -> ".join(cycle)
