"""Each name has one import path: no module imports a name from a module that only imported it.

A plain module that passes on another's name (``from examples.common.integrity import DataError``
in ``shards.py``, then ``from examples.common.shards import DataError`` elsewhere) gives the
name a second address, which outlives a move of the name and hides where it is defined.
Packages' ``__init__`` modules are their public face and may gather names; other modules
are imported from only for what they define.
"""

from __future__ import annotations

import ast
from pathlib import Path

from test_import_cycles import module_files

ROOT = Path(__file__).resolve().parents[2]
DEFINING = ("algoprior", "examples")
IMPORTING = ("algoprior", "examples", "tests")


def _top_level(body: list[ast.stmt]):
    """The statements of a module's top level, inside its ``if`` and ``try`` blocks too."""
    for node in body:
        yield node
        if isinstance(node, (ast.If, ast.Try)):
            for block in ("body", "orelse", "finalbody"):
                yield from _top_level(getattr(node, block, []))
            for handler in getattr(node, "handlers", ()):
                yield from _top_level(handler.body)


def passed_on(source: str) -> set[str]:
    """The names a module binds by importing them at its top level.

    Example:
        >>> sorted(passed_on("from a import b, c as d\\nimport e\\ndef f():\\n    from g import h\\n"))
        ['b', 'd']
    """
    return {alias.asname or alias.name for node in _top_level(ast.parse(source).body)
            if isinstance(node, ast.ImportFrom) for alias in node.names}


def _absolute(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    package = module.split(".") if is_package else module.split(".")[:-1]
    return ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))


def second_paths(root: Path = ROOT) -> list[str]:
    """``FILE:LINE NAME from MODULE`` for each import of a name from a plain module that only imported it."""
    defining = {name: path for name, path in module_files(root, DEFINING).items() if path.name != "__init__.py"}
    bound = {name: passed_on(path.read_text()) for name, path in defining.items()}
    found = []
    for module, path in module_files(root, IMPORTING).items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.ImportFrom):
                continue
            source = _absolute(node, module, path.name == "__init__.py")
            for alias in node.names:
                if alias.name in bound.get(source, ()) and f"{source}.{alias.name}" not in defining:
                    found.append(f"{path.relative_to(root)}:{node.lineno} {alias.name} from {source}")
    return found


def test_the_walk_finds_a_name_imported_through_a_module_that_imported_it(tmp_path):
    for folder in ("algoprior", "examples", "tests"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "__init__.py").write_text("from algoprior.a import A\n")  # a package may gather names
    (tmp_path / "algoprior/a.py").write_text("class A:\n    pass\n")
    (tmp_path / "algoprior/b.py").write_text("from algoprior.a import A\n")
    (tmp_path / "tests/t.py").write_text("from algoprior.b import A\nfrom algoprior import A\n")
    assert second_paths(tmp_path) == ["tests/t.py:1 A from algoprior.b"]


def test_each_name_has_one_import_path():
    found = second_paths()
    assert not found, "import each name from the module that defines it: " + "; ".join(found)


def exported_imports(source: str) -> list[str]:
    """The names of a module's ``__all__`` that it imports rather than defines.

    Example:
        >>> exported_imports("from a import b\\nc = 1\\n__all__ = ['b', 'c']\\n")
        ['b']
    """
    tree = ast.parse(source)
    exported = [ast.literal_eval(node.value) for node in tree.body if isinstance(node, ast.Assign)
                and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets)]
    imported = passed_on(source)
    return [name for names in exported for name in names if name in imported]


def test_a_plain_modules_all_names_only_what_it_defines():
    found = [f"{path.relative_to(ROOT)}: {', '.join(names)}" for module, path in module_files(ROOT, DEFINING).items()
             if path.name != "__init__.py" and (names := exported_imports(path.read_text()))]
    assert not found, "__all__ lists imported names (a second import path): " + "; ".join(found)
